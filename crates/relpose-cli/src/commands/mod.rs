//! One module per subcommand, and what they share: printing, checking outputs, Ctrl-C.

pub mod eval;
pub mod export_colmap;
pub mod format;
pub mod infer;
pub mod interrupt;
pub mod method_args;
pub mod model_args;
pub mod outputs;
pub mod pairs;
pub mod synth;

use std::io::Write as _;

use anyhow::Context as _;

/// The exit code of a run that finished under `--keep-going` with some of its input left out
/// (pairs failed by an input error, images that could not be read): its outputs are written.
/// Distinct from 2, clap's usage errors.
pub const EXIT_PARTIAL: u8 = 3;

/// `--keep-going` left out images (`relpose pairs`): the outputs are written, the exit code is
/// [`EXIT_PARTIAL`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImagesSkipped {
    /// Images left out.
    pub count: usize,
    /// Images given.
    pub total: usize,
}

impl std::fmt::Display for ImagesSkipped {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (n, total) = (self.count, self.total);
        let s = if total == 1 { "" } else { "s" };
        write!(f, "{n} of the {total} image{s} could not be read and were left out (--keep-going)")
    }
}

impl std::error::Error for ImagesSkipped {}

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
    elide(&parts.join(": "), MAX_MESSAGE_BYTES)
}

/// The longest error message printed, in bytes: a path or value longer than that (a 10 MB
/// file name) is cut in the middle.
const MAX_MESSAGE_BYTES: usize = 4096;

/// `text`, or its start and end around a note of how much was left out, when it is longer
/// than `max` bytes.
fn elide(text: &str, max: usize) -> String {
    if text.len() <= max {
        return text.to_owned();
    }
    let floor = |mut i: usize| {
        while !text.is_char_boundary(i) {
            i -= 1;
        }
        i
    };
    let head = floor(max * 2 / 3);
    let tail = floor(text.len() - max / 3);
    format!("{} [... {} bytes left out ...] {}", &text[..head], tail - head, &text[tail..])
}

/// `n` and the noun, singular or plural: "1 pair", "55 pairs".
pub fn count(n: usize, noun: &str) -> String {
    if n == 1 { format!("1 {noun}") } else { format!("{n} {noun}s") }
}

/// Writes `text` to standard output. A closed pipe (`relpose ... | head`) comes back as an
/// error that [`is_broken_pipe`] recognises, never as a panic.
pub fn print(text: &str) -> anyhow::Result<()> {
    print_bytes(text.as_bytes())
}

/// [`print`] for bytes (a Parquet file on standard output).
pub fn print_bytes(bytes: &[u8]) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(bytes).and_then(|()| out.flush()).context("writing to standard output")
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_say_one_pair_and_two_pairs() {
        assert_eq!(
            (count(1, "pair"), count(0, "pair"), count(55, "pair")),
            ("1 pair".into(), "0 pairs".into(), "55 pairs".into())
        );
    }

    #[test]
    fn long_messages_are_cut_in_the_middle_on_character_boundaries() {
        let path = format!("/data/{}.png", "é".repeat(5_000_000));
        let e = anyhow::anyhow!("no such file").context(format!("reading {path}"));
        let msg = one_sentence(&e);
        assert!(msg.len() < MAX_MESSAGE_BYTES + 100, "{}", msg.len());
        assert!(
            msg.starts_with("reading /data/é") && msg.ends_with(".png: no such file"),
            "{msg:.80}"
        );
        assert!(msg.contains("bytes left out"));
        let short = anyhow::anyhow!("b").context("a");
        assert_eq!(one_sentence(&short), "a: b");
    }
}
