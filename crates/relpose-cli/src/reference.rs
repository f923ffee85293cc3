//! The command-line reference, docs/CLI.md: every subcommand's `--help`, as clap renders it.
//! A test keeps the file equal to the help (`RELPOSE_BLESS=1 cargo test -p relpose-cli --lib
//! reference` writes it anew after a change to the options).

use clap::CommandFactory as _;

/// docs/CLI.md as the current options give it.
pub fn markdown() -> String {
    let mut cli = crate::Cli::command();
    cli.build();
    let mut out = String::from(
        "# Command-line reference\n\n\
         Every subcommand's `--help`, generated from the command's own definition by\n\
         `crates/relpose-cli/src/reference.rs` (a test fails when this file and the options\n\
         disagree; `RELPOSE_BLESS=1 cargo test -p relpose-cli --lib reference` writes it anew).\n\
         Recipes: [GUIDE.md](GUIDE.md); file formats and exit codes: [FORMATS.md](FORMATS.md).\n",
    );
    let mut section = |title: &str, help: String| {
        out.push_str(&format!("\n## `{title}`\n\n```text\n{}\n```\n", help.trim_end()));
    };
    section("relpose", cli.render_long_help().to_string());
    let names: Vec<String> =
        cli.get_subcommands().map(|s| s.get_name().to_owned()).filter(|n| n != "help").collect();
    for name in names {
        if let Some(sub) = cli.find_subcommand_mut(&name) {
            section(&format!("relpose {name}"), sub.render_long_help().to_string());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    #[test]
    fn the_reference_is_the_help() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/CLI.md");
        let current = super::markdown();
        if std::env::var_os("RELPOSE_BLESS").is_some() {
            std::fs::write(&path, &current).unwrap();
        }
        let written = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            written == current,
            "docs/CLI.md is not the current --help: run RELPOSE_BLESS=1 cargo test -p \
             relpose-cli --lib reference"
        );
        for sub in ["pairs", "synth", "infer", "eval", "export-colmap"] {
            assert!(current.contains(&format!("## `relpose {sub}`")), "{sub}");
        }
    }
}
