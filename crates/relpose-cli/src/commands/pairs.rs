//! `relpose pairs` (placeholder until implemented).

/// Arguments of `relpose pairs`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `relpose pairs`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("relpose pairs is not implemented yet")
}
