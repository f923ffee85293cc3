//! Bindings of `relpose_core::retrieval`: candidate pairs of images without poses.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyList;
use relpose_core::retrieval::{self, RetrievalImage, RetrievalOptions};

use crate::errors::to_pyerr;
use crate::model::Estimator;

/// Candidate pairs of ``images`` (a folder, whose png/jpg files are taken in name order, or
/// a list of image paths) by the similarity of ``estimator``'s encoder embeddings: for every
/// image its ``k`` most similar others, each unordered pair once, as pair-list dicts without
/// ground truth or intrinsics (``relpose pairs --images DIR --retrieval K``). Exact up to
/// ``exact_max`` images, approximate (HNSW) above. With ``keep_going`` an image that cannot be
/// read is left out with a warning instead of raising.
#[pyfunction]
#[pyo3(signature = (estimator, images, k, exact_max = retrieval::DEFAULT_EXACT_MAX, scene = None, keep_going = false))]
fn retrieval_pairs<'py>(
    py: Python<'py>,
    estimator: &Estimator,
    images: &Bound<'py, PyAny>,
    k: usize,
    exact_max: usize,
    scene: Option<String>,
    keep_going: bool,
) -> PyResult<Bound<'py, PyList>> {
    let (default_scene, paths): (String, Vec<PathBuf>) = match images.extract::<PathBuf>() {
        Ok(dir) => {
            let name = dir.file_name().map_or_else(String::new, |n| n.to_string_lossy().into());
            (name, py.detach(|| retrieval::list_images(&dir)).map_err(to_pyerr)?)
        }
        Err(_) => (String::new(), images.extract::<Vec<PathBuf>>()?),
    };
    let scene = scene.unwrap_or(default_scene);
    let images = RetrievalImage::from_paths(paths).map_err(to_pyerr)?;
    let options = RetrievalOptions::new(k).with_exact_max(exact_max).with_keep_going(keep_going);
    let model = estimator.cnn()?;
    let retrieved = py
        .detach(|| retrieval::retrieve_pairs(model, &scene, &images, &options))
        .map_err(to_pyerr)?;
    if let Some(note) = retrieved.skipped_note(images.len()) {
        let warnings = py.import("warnings")?;
        warnings.call_method1("warn", (note,))?;
    }
    crate::records::to_list(py, &retrieved.pairs)
}

/// Registers the functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(retrieval_pairs, m)?)?;
    Ok(())
}
