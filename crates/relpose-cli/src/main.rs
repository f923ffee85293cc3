//! The `relpose` command line.
fn main() {}
