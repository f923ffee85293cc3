//! One module per subcommand, and what they share: printing, checking outputs, Ctrl-C.

pub mod eval;
pub mod export_colmap;
pub mod infer;
pub mod interrupt;
pub mod method_args;
pub mod model_args;
pub mod outputs;
pub mod pairs;
pub mod synth;

use std::io::Write as _;

use anyhow::Context as _;

/// An error and its causes as one line: "reading X: line 2 has 3 numbers, expected 4".
pub fn one_sentence(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let s = cause.to_string();
        // thiserror's `transparent` and `{source}` messages repeat their cause: skip repeats.
        if parts.last().is_none_or(|last| !last.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}

/// Writes `text` to standard output. A closed pipe (`relpose ... | head`) comes back as an
/// error that [`is_broken_pipe`] recognises, never as a panic.
pub fn print(text: &str) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).context("writing to standard output")
}

/// Whether `e` comes from writing into a closed pipe (the reader, e.g. `head`, has quit).
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    use std::io::ErrorKind::BrokenPipe;
    e.chain().any(|cause| {
        cause.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == BrokenPipe)
            || cause
                .downcast_ref::<serde_json::Error>()
                .is_some_and(|j| j.io_error_kind() == Some(BrokenPipe))
            || cause.downcast_ref::<csv::Error>().is_some_and(
                |c| matches!(c.kind(), csv::ErrorKind::Io(io) if io.kind() == BrokenPipe),
            )
    })
}
