//! Bindings of `relpose_core::synth` (placeholder until implemented).

use pyo3::prelude::*;

/// Adds this module's functions and classes to the extension module.
pub fn register(_m: &Bound<'_, PyModule>) -> PyResult<()> {
    Ok(())
}
