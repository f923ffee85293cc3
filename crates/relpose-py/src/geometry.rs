//! Bindings of `relpose_core::geometry`: robust two-view estimation and the minimal solvers.

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use relpose_core::geometry::{
    self, Degeneracy, PosePrior, PoseSource, RansacOptions, RansacStats, RefineOptions, RobustLoss,
    essential, focal,
};
use relpose_core::nalgebra::{Matrix3, Vector2, Vector3};

use crate::arrays::{FloatArray1, FloatArray2};
use crate::errors::to_pyerr;
use crate::pose::PyRelativePose;

type Points<'py> = FloatArray2<'py>;

fn points2(a: &Points<'_>, what: &str) -> PyResult<Vec<Vector2<f64>>> {
    let v = a.as_array();
    if v.ncols() != 2 {
        return Err(PyValueError::new_err(format!(
            "{what} must be an (N, 2) array of pixels, got {} columns",
            v.ncols()
        )));
    }
    Ok(v.rows().into_iter().map(|r| Vector2::new(r[0], r[1])).collect())
}

/// (N, 2) normalised points (z = 1 appended) or (N, 3) bearing vectors.
fn points3(a: &Points<'_>, what: &str, n: Option<usize>) -> PyResult<Vec<Vector3<f64>>> {
    let v = a.as_array();
    if let Some(n) = n
        && v.nrows() != n
    {
        return Err(PyValueError::new_err(format!("{what} must have {n} rows, got {}", v.nrows())));
    }
    match v.ncols() {
        2 => Ok(v.rows().into_iter().map(|r| Vector3::new(r[0], r[1], 1.0)).collect()),
        3 => Ok(v.rows().into_iter().map(|r| Vector3::new(r[0], r[1], r[2])).collect()),
        c => Err(PyValueError::new_err(format!(
            "{what} must be (N, 2) normalised points or (N, 3) bearing vectors, got {c} columns"
        ))),
    }
}

fn matrix3(a: &Points<'_>, what: &str) -> PyResult<Matrix3<f64>> {
    let v = a.as_array();
    if v.nrows() != 3 || v.ncols() != 3 {
        return Err(PyValueError::new_err(format!(
            "{what} must be a 3x3 matrix, got {:?}",
            v.shape()
        )));
    }
    Ok(Matrix3::from_fn(|i, j| v[[i, j]]))
}

fn matrix_to_py<'py>(py: Python<'py>, m: &Matrix3<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, m.transpose().as_slice().to_vec()).reshape([3, 3])
}

fn parse_loss(name: &str, scale: f64) -> PyResult<RobustLoss> {
    RobustLoss::from_name(name, scale).map_err(PyValueError::new_err)
}

fn stats_dict<'py>(py: Python<'py>, s: &RansacStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("iterations", s.iterations)?;
    d.set_item("num_inliers", s.num_inliers)?;
    d.set_item("inlier_ratio", s.inlier_ratio)?;
    d.set_item("refinements", s.refinements)?;
    d.set_item("model_score", s.model_score)?;
    d.set_item("time_s", s.time_s)?;
    d.set_item("num_correspondences", s.num_correspondences)?;
    d.set_item("num_after_prior_filter", s.num_after_prior_filter)?;
    d.set_item("refine_iterations", s.refine.iterations)?;
    d.set_item("refine_initial_cost", s.refine.initial_cost)?;
    d.set_item("refine_final_cost", s.refine.final_cost)?;
    d.set_item("homography_inlier_ratio", s.homography_inlier_ratio)?;
    d.set_item("rotation_only_ratio", s.rotation_only_ratio)?;
    d.set_item("median_parallax_deg", s.median_parallax_deg)?;
    d.set_item("rotation_sigma_deg", s.rotation_sigma_deg)?;
    d.set_item("translation_sigma_deg", s.translation_sigma_deg)?;
    Ok(d)
}

/// The result of a robust two-view estimation.
///
/// ``pose`` (a ``RelativePose``), ``inliers`` (bool mask over the correspondences),
/// ``stats`` (dict: iterations, num_inliers, inlier_ratio, refinements, model_score,
/// time_s, ...), ``degeneracy`` (``"none"``, ``"planar"``, ``"pure_rotation"`` or
/// ``"not_checked"``), ``source`` (``"ransac"``, ``"prior_refined"`` or ``"prior"``) and
/// ``focal`` (pixels; only for the shared-focal estimator, else ``None``).
#[pyclass(name = "TwoViewEstimate", module = "relpose.geometry", frozen)]
pub struct PyTwoViewEstimate {
    pose: PyRelativePose,
    inliers: Vec<bool>,
    stats: RansacStats,
    degeneracy: Degeneracy,
    source: PoseSource,
    focal: Option<f64>,
}

#[pymethods]
impl PyTwoViewEstimate {
    /// The relative pose (camera 1 to camera 2, unit t).
    #[getter]
    fn pose(&self) -> PyRelativePose {
        self.pose.clone()
    }
    /// Inlier mask.
    #[getter]
    fn inliers<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        PyArray1::from_slice(py, &self.inliers)
    }
    /// Number of inliers.
    #[getter]
    fn num_inliers(&self) -> usize {
        self.stats.num_inliers
    }
    /// Statistics as a dict.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        stats_dict(py, &self.stats)
    }
    /// What the homography guard found.
    #[getter]
    fn degeneracy(&self) -> &'static str {
        self.degeneracy.name()
    }
    /// Where the pose came from.
    #[getter]
    fn source(&self) -> &'static str {
        self.source.name()
    }
    /// The shared focal length in pixels (shared-focal estimator only).
    #[getter]
    fn focal(&self) -> Option<f64> {
        self.focal
    }
    fn __repr__(&self) -> String {
        format!(
            "TwoViewEstimate(rotation_deg={:.3}, inliers={}/{}, degeneracy={:?}, source={:?}{})",
            self.pose.inner.rotation_angle_deg(),
            self.stats.num_inliers,
            self.stats.num_correspondences,
            self.degeneracy.name(),
            self.source.name(),
            self.focal.map_or(String::new(), |f| format!(", focal={f:.2}"))
        )
    }
}

#[allow(clippy::too_many_arguments)]
fn options(
    threshold: f64,
    seed: u64,
    max_iterations: usize,
    min_iterations: usize,
    success_probability: f64,
    local_optimisation: bool,
    refine: bool,
    loss: &str,
    loss_scale: f64,
    check_degeneracy: bool,
) -> PyResult<RansacOptions> {
    Ok(RansacOptions {
        max_epipolar_error: threshold,
        seed,
        max_iterations,
        min_iterations,
        success_probability,
        local_optimisation,
        final_refinement: refine,
        refine: RefineOptions { loss: parse_loss(loss, loss_scale)?, ..RefineOptions::default() },
        check_degeneracy,
        ..RansacOptions::default()
    })
}

/// Robust relative pose of pixel correspondences between two calibrated views.
///
/// ``x1``, ``x2``: (N, 2) pixels; ``K1``, ``K2``: 3x3 intrinsics; ``threshold``: inlier
/// Sampson error in pixels; ``scores``: optional (N,) match scores (higher better, PROSAC
/// ordering); ``prior``: optional ``RelativePose`` with ``prior_sigma_deg`` (filters,
/// penalises, refined when too few matches). The GIL is released while it runs.
/// Raises ``GeometryError`` (a ``ValueError``) for degenerate input.
#[pyfunction]
#[pyo3(signature = (x1, x2, K1, K2, threshold = 1.0, prior = None, seed = 0, scores = None, prior_sigma_deg = 10.0, prior_weight = 1.0, prior_filter_sigmas = 3.0, max_iterations = 100_000, min_iterations = 1000, success_probability = 0.9999, local_optimisation = true, refine = true, loss = "cauchy", loss_scale = 1.0, check_degeneracy = true))]
#[allow(clippy::too_many_arguments, non_snake_case)]
fn estimate_relative_pose(
    py: Python<'_>,
    x1: Points<'_>,
    x2: Points<'_>,
    K1: Points<'_>,
    K2: Points<'_>,
    threshold: f64,
    prior: Option<PyRef<'_, PyRelativePose>>,
    seed: u64,
    scores: Option<FloatArray1<'_>>,
    prior_sigma_deg: f64,
    prior_weight: f64,
    prior_filter_sigmas: f64,
    max_iterations: usize,
    min_iterations: usize,
    success_probability: f64,
    local_optimisation: bool,
    refine: bool,
    loss: &str,
    loss_scale: f64,
    check_degeneracy: bool,
) -> PyResult<PyTwoViewEstimate> {
    let (a, b) = (points2(&x1, "x1")?, points2(&x2, "x2")?);
    let (k1, k2) = (matrix3(&K1, "K1")?, matrix3(&K2, "K2")?);
    let scores: Option<Vec<f64>> = scores.map(|s| s.as_array().to_vec());
    let prior = prior.map(|p| PosePrior {
        pose: p.inner,
        sigma_deg: prior_sigma_deg,
        filter_sigmas: prior_filter_sigmas,
        weight: prior_weight,
    });
    let opts = options(
        threshold,
        seed,
        max_iterations,
        min_iterations,
        success_probability,
        local_optimisation,
        refine,
        loss,
        loss_scale,
        check_degeneracy,
    )?;
    let est = py
        .detach(|| {
            geometry::estimate_relative_pose(
                &a,
                &b,
                &k1,
                &k2,
                scores.as_deref(),
                prior.as_ref(),
                &opts,
            )
        })
        .map_err(to_pyerr)?;
    Ok(PyTwoViewEstimate {
        pose: PyRelativePose { inner: est.pose },
        inliers: est.inliers,
        stats: est.stats,
        degeneracy: est.degeneracy,
        source: est.source,
        focal: None,
    })
}

/// Robust relative pose and shared focal length of two views from one camera with unknown
/// focal length (square pixels, principal points ``pp1``, ``pp2``, default the origin:
/// pass the image centres). Returns a ``TwoViewEstimate`` whose ``focal`` is set.
#[pyfunction]
#[pyo3(signature = (x1, x2, pp1 = (0.0, 0.0), pp2 = (0.0, 0.0), threshold = 1.0, seed = 0, scores = None, max_iterations = 100_000, min_iterations = 1000, success_probability = 0.9999, local_optimisation = true, refine = true, loss = "cauchy", loss_scale = 1.0))]
#[allow(clippy::too_many_arguments)]
fn estimate_shared_focal_relative_pose(
    py: Python<'_>,
    x1: Points<'_>,
    x2: Points<'_>,
    pp1: (f64, f64),
    pp2: (f64, f64),
    threshold: f64,
    seed: u64,
    scores: Option<FloatArray1<'_>>,
    max_iterations: usize,
    min_iterations: usize,
    success_probability: f64,
    local_optimisation: bool,
    refine: bool,
    loss: &str,
    loss_scale: f64,
) -> PyResult<PyTwoViewEstimate> {
    let (a, b) = (points2(&x1, "x1")?, points2(&x2, "x2")?);
    let scores: Option<Vec<f64>> = scores.map(|s| s.as_array().to_vec());
    let opts = options(
        threshold,
        seed,
        max_iterations,
        min_iterations,
        success_probability,
        local_optimisation,
        refine,
        loss,
        loss_scale,
        false,
    )?;
    let (p1, p2) = (Vector2::new(pp1.0, pp1.1), Vector2::new(pp2.0, pp2.1));
    let est = py
        .detach(|| {
            geometry::estimate_shared_focal_relative_pose(
                &a,
                &b,
                &p1,
                &p2,
                scores.as_deref(),
                &opts,
            )
        })
        .map_err(to_pyerr)?;
    Ok(PyTwoViewEstimate {
        pose: PyRelativePose { inner: est.pose },
        inliers: est.inliers,
        stats: est.stats,
        degeneracy: Degeneracy::NotChecked,
        source: PoseSource::Ransac,
        focal: Some(est.focal),
    })
}

/// Every essential matrix (up to 10, unit norm) of five correspondences ``x2^T E x1 = 0``:
/// (5, 2) normalised points or (5, 3) bearing vectors.
#[pyfunction]
fn five_point<'py>(
    py: Python<'py>,
    x1: Points<'py>,
    x2: Points<'py>,
) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
    let (a, b) = (points3(&x1, "x1", Some(5))?, points3(&x2, "x2", Some(5))?);
    let a: [Vector3<f64>; 5] = std::array::from_fn(|i| a[i]);
    let b: [Vector3<f64>; 5] = std::array::from_fn(|i| b[i]);
    essential::five_point(&a, &b).iter().map(|e| matrix_to_py(py, e)).collect()
}

/// The normalised eight-point essential matrix of N >= 8 correspondences (normalised
/// points), or ``None`` when degenerate.
#[pyfunction]
fn eight_point<'py>(
    py: Python<'py>,
    x1: Points<'py>,
    x2: Points<'py>,
) -> PyResult<Option<Bound<'py, PyArray2<f64>>>> {
    let (a, b) = (points3(&x1, "x1", None)?, points3(&x2, "x2", None)?);
    if a.len() != b.len() || a.len() < 8 {
        return Err(PyValueError::new_err(format!(
            "eight_point needs two equal lists of at least 8 points, got {} and {}",
            a.len(),
            b.len()
        )));
    }
    essential::eight_point(&a, &b, None).map(|e| matrix_to_py(py, &e)).transpose()
}

/// Every fundamental matrix (up to 3) of seven correspondences (homogeneous points).
#[pyfunction]
fn seven_point<'py>(
    py: Python<'py>,
    x1: Points<'py>,
    x2: Points<'py>,
) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
    let (a, b) = (points3(&x1, "x1", Some(7))?, points3(&x2, "x2", Some(7))?);
    let a: [Vector3<f64>; 7] = std::array::from_fn(|i| a[i]);
    let b: [Vector3<f64>; 7] = std::array::from_fn(|i| b[i]);
    focal::seven_point(&a, &b).iter().map(|f| matrix_to_py(py, f)).collect()
}

/// The shared focal length implied by a fundamental matrix of points centred on the
/// principal point (square pixels), or ``None``.
#[pyfunction]
#[allow(non_snake_case)]
fn shared_focal_from_fundamental(F: Points<'_>) -> PyResult<Option<f64>> {
    Ok(focal::shared_focal_from_fundamental(&matrix3(&F, "F")?))
}

/// The four (R, t) factorisations of an essential matrix, as (R, t) numpy pairs.
#[pyfunction]
#[allow(non_snake_case, clippy::type_complexity)]
fn decompose_essential<'py>(
    py: Python<'py>,
    E: Points<'py>,
) -> PyResult<Vec<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>)>> {
    let e = matrix3(&E, "E")?;
    let cands = essential::decompose_essential(&e)
        .ok_or_else(|| PyValueError::new_err("E could not be decomposed (not finite or zero)"))?;
    cands
        .iter()
        .map(|(r, t)| Ok((matrix_to_py(py, r)?, PyArray1::from_slice(py, t.as_slice()))))
        .collect()
}

/// The essential matrix ``[t]_x R`` of a relative pose.
#[pyfunction]
fn essential_from_pose<'py>(
    py: Python<'py>,
    pose: PyRef<'py, PyRelativePose>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let p = pose.inner;
    matrix_to_py(py, &essential::essential_from_pose(&p.rotation_matrix(), &p.direction))
}

/// Adds this module's functions and classes to the extension module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyTwoViewEstimate>()?;
    m.add_function(wrap_pyfunction!(estimate_relative_pose, m)?)?;
    m.add_function(wrap_pyfunction!(estimate_shared_focal_relative_pose, m)?)?;
    m.add_function(wrap_pyfunction!(five_point, m)?)?;
    m.add_function(wrap_pyfunction!(eight_point, m)?)?;
    m.add_function(wrap_pyfunction!(seven_point, m)?)?;
    m.add_function(wrap_pyfunction!(shared_focal_from_fundamental, m)?)?;
    m.add_function(wrap_pyfunction!(decompose_essential, m)?)?;
    m.add_function(wrap_pyfunction!(essential_from_pose, m)?)?;
    Ok(())
}
