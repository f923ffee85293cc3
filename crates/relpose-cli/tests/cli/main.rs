//! End-to-end tests of the `relpose` command line, one test binary (each module links the
//! CLI's dependencies once, not once per file).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

mod colmap;
mod eval_pictures;
mod formats;
mod hloc;
mod infer_eval;
mod limits;
mod methods;
mod orientation;
mod outputs;
mod pairs;
mod security;
