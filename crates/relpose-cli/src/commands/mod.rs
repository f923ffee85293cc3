//! One module per subcommand.

pub mod eval;
pub mod infer;
pub mod model_args;
pub mod pairs;
pub mod synth;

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
