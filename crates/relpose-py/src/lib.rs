//! Python bindings of relpose-core: one submodule per core module, each registering its
//! functions and classes on the extension module `relpose._relpose`.

use pyo3::prelude::*;

mod arrays;
mod cli;
mod datasets;
mod errors;
mod features;
mod geometry;
mod methods;
mod metrics;
mod model;
mod pose;
mod preprocess;
mod records;
mod retrieval;
mod synth;

/// The compiled part of the `relpose` package.
#[pymodule]
fn _relpose(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    cli::register(m)?;
    errors::register(m)?;
    datasets::register(m)?;
    features::register(m)?;
    geometry::register(m)?;
    metrics::register(m)?;
    model::register(m)?;
    pose::register(m)?;
    preprocess::register(m)?;
    records::register(m)?;
    retrieval::register(m)?;
    synth::register(m)?;
    Ok(())
}
