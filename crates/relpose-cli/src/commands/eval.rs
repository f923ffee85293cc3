//! `relpose eval` (placeholder until implemented).

/// Arguments of `relpose eval`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `relpose eval`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("relpose eval is not implemented yet")
}
