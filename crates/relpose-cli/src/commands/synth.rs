//! `relpose synth` (placeholder until implemented).

/// Arguments of `relpose synth`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `relpose synth`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("relpose synth is not implemented yet")
}
