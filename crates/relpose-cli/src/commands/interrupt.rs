//! Ctrl-C during the long runs (`infer --pairs`, `eval`): the first one stops the run before
//! its next batch, nothing is written, one line is printed and the exit status is 130; a
//! second one ends the process at once (also 130; outputs are written atomically, so no
//! file is left half-written either way).

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context as _;
use relpose_core::pipeline::EstimateError;
use relpose_core::source::Cancel;
use signal_hook::consts::SIGINT;

/// Exit status of a run stopped by Ctrl-C (128 + SIGINT, as shells report it).
pub const EXIT_INTERRUPTED: u8 = 130;

/// A cancellation flag that Ctrl-C sets from now on.
pub fn cancel_on_ctrl_c() -> anyhow::Result<Cancel> {
    let flag = Arc::new(AtomicBool::new(false));
    // Registered first, so it sees the flag before the second handler sets it: a second Ctrl-C
    // (the flag already set) exits at once.
    signal_hook::flag::register_conditional_shutdown(SIGINT, i32::from(EXIT_INTERRUPTED), {
        Arc::clone(&flag)
    })
    .context("installing the Ctrl-C handler")?;
    signal_hook::flag::register(SIGINT, Arc::clone(&flag))
        .context("installing the Ctrl-C handler")?;
    Ok(Cancel::from_flag(flag))
}

/// Fails with [`EstimateError::Cancelled`] if Ctrl-C was pressed.
pub fn check(cancel: &Cancel) -> anyhow::Result<()> {
    if cancel.is_cancelled() { Err(EstimateError::Cancelled.into()) } else { Ok(()) }
}

/// Whether `e` is a run stopped by Ctrl-C.
pub fn is_interrupted(e: &anyhow::Error) -> bool {
    e.chain().any(|c| matches!(c.downcast_ref::<EstimateError>(), Some(EstimateError::Cancelled)))
}
