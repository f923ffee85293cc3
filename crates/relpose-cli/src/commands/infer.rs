//! `relpose infer` (placeholder until implemented).

/// Arguments of `relpose infer`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `relpose infer`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("relpose infer is not implemented yet")
}
