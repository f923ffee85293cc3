//! The `relpose` command line inside Python: what the package's `relpose` script and
//! `python -m relpose` run, so that one `pip install` gives the command and the module.

use std::ffi::OsString;

use pyo3::prelude::*;

/// Runs the `relpose` command line on `argv` (the program name first) and returns its exit
/// code. The ONNX Runtime of this interpreter's `onnxruntime` package is the host runtime.
#[pyfunction]
fn run_cli(py: Python<'_>, argv: Vec<OsString>) -> u8 {
    if let Some(host) = crate::model::this_pythons_onnxruntime(py) {
        relpose_cli::set_host_runtime_library(host);
    }
    py.detach(|| relpose_cli::run(argv))
}

/// Adds the command line to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(run_cli, m)?)
}
