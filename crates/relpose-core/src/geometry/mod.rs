//! Two-view geometry: minimal and non-minimal relative-pose solvers, robust estimation
//! (MSAC scoring, local optimisation, PROSAC ordering, adaptive stopping) and non-linear
//! refinement on the essential manifold.
//!
//! Convention (the crate's): `x_2 = R x_1 + t`, `E = [t]_x R`, `x_2^T E x_1 = 0` for
//! normalised image points `K^-1 (u, v, 1)`; reported translations have `|t| = 1`.
//!
//! - [`essential`]: five-point (Nistér), normalised eight-point, decomposition, cheirality;
//! - [`focal`]: seven-point fundamental matrix and the shared focal length it implies;
//! - [`homography`]: the four-point / DLT homography and the pure-rotation guard;
//! - [`refine`]: Levenberg-Marquardt on the Sampson error with a robust loss;
//! - [`prior`]: a pose prior (a [`RelativePose`] with an angular uncertainty);
//! - [`ransac`]: [`estimate_relative_pose`] and [`estimate_shared_focal_relative_pose`].

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::RelativePose;

mod distinct;
pub mod essential;
pub mod focal;
pub mod homography;
pub mod poly;
pub mod prior;
pub mod ransac;
pub mod refine;

#[cfg(test)]
pub(crate) mod testdata;

pub use prior::PosePrior;
pub use ransac::{
    Degeneracy, PoseSource, RansacOptions, RansacStats, RobustFocalPose, RobustPose,
    estimate_relative_pose, estimate_shared_focal_relative_pose,
};
pub use refine::{RefineOptions, RefineStats, RobustLoss};

/// Why two-view geometry could not be estimated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolveError {
    /// Fewer correspondences than the solver needs.
    #[error("{got} correspondences given, at least {need} are needed")]
    TooFewCorrespondences {
        /// How many were given (after removing non-finite ones, where that applies).
        got: usize,
        /// How many the solver needs.
        need: usize,
    },
    /// The two point lists (or a score list) differ in length.
    #[error("{what}: {a} against {b} entries; they must be equal")]
    LengthMismatch {
        /// Which lists.
        what: &'static str,
        /// The first length.
        a: usize,
        /// The second length.
        b: usize,
    },
    /// A point, score or matrix entry was NaN or infinite.
    #[error("{what} {index} is not finite ({values:?})")]
    NonFinite {
        /// What was not finite ("point 1", "point 2", "score", "K1", ...).
        what: &'static str,
        /// Its index (the correspondence, or the matrix entry in row-major order).
        index: usize,
        /// Its values.
        values: Vec<f64>,
    },
    /// Every point of one image is the same point, so no geometry can be fitted.
    #[error("all {count} points of image {image} are the same point ({x}, {y})")]
    IdenticalPoints {
        /// Image 1 or 2.
        image: u8,
        /// How many points.
        count: usize,
        /// The point.
        x: f64,
        /// The point.
        y: f64,
    },
    /// An intrinsic matrix cannot be inverted or is not a camera matrix.
    #[error("{which} is not a valid intrinsic matrix: {reason}")]
    InvalidIntrinsics {
        /// "K1" or "K2".
        which: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// An option was out of range.
    #[error("option {name} = {value} is invalid: {reason}")]
    InvalidOption {
        /// The option.
        name: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        reason: &'static str,
    },
    /// No hypothesis had enough support (e.g. every match an outlier).
    #[error("no relative pose found: the best hypothesis had {inliers} inliers of {total}")]
    NoModel {
        /// Inliers of the best hypothesis (0 when no sample gave any).
        inliers: usize,
        /// Correspondences.
        total: usize,
    },
}

/// The pixel scale of one view for Sampson errors in pixels: the top-left 2 x 2 block of
/// `K^-T`, `[[a, 0], [b, c]]` (so `F x = K^-T E y` has first two entries `P (E y)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelScale {
    a: f64,
    b: f64,
    c: f64,
}

impl PixelScale {
    /// The scale of a camera with intrinsics `k` (upper triangular, invertible).
    pub fn from_intrinsics(k: &Matrix3<f64>) -> Self {
        let (fx, s, fy) = (k[(0, 0)], k[(0, 1)], k[(1, 1)]);
        Self { a: 1.0 / fx, b: -s / (fx * fy), c: 1.0 / fy }
    }

    /// A view whose "pixels" are its normalised coordinates (or an isotropic focal `f`).
    pub fn isotropic(f: f64) -> Self {
        Self { a: 1.0 / f, b: 0.0, c: 1.0 / f }
    }

    /// `P g` for a 3-vector g.
    #[inline]
    fn apply(&self, g: &Vector3<f64>) -> (f64, f64) {
        (self.a * g.x, self.b * g.x + self.c * g.y)
    }

    /// `P^T P g`.
    #[inline]
    fn gram(&self, g: &Vector3<f64>) -> Vector3<f64> {
        let (p0, p1) = self.apply(g);
        Vector3::new(self.a * p0 + self.b * p1, self.c * p1, 0.0)
    }

    /// The mean focal length in pixels.
    pub fn mean_focal(&self) -> f64 {
        0.5 * (1.0 / self.a + 1.0 / self.c)
    }
}

/// The algebraic error `C = y2^T E y1`, `g = E y1`, `h = E^T y2` and the Sampson
/// denominator `D = |P2 g|^2 + |P1 h|^2`.
#[inline]
pub(crate) fn sampson_parts(
    e: &Matrix3<f64>,
    y1: &Vector3<f64>,
    y2: &Vector3<f64>,
    s1: &PixelScale,
    s2: &PixelScale,
) -> (f64, Vector3<f64>, Vector3<f64>, f64) {
    let g = e * y1;
    let h = e.tr_mul(y2);
    let c = y2.dot(&g);
    let (g0, g1) = s2.apply(&g);
    let (h0, h1) = s1.apply(&h);
    (c, g, h, g0 * g0 + g1 * g1 + h0 * h0 + h1 * h1)
}

/// The squared Sampson error of one correspondence under `E`, in pixels squared.
#[inline]
pub fn sampson_sq(
    e: &Matrix3<f64>,
    y1: &Vector3<f64>,
    y2: &Vector3<f64>,
    s1: &PixelScale,
    s2: &PixelScale,
) -> f64 {
    let (c, _, _, d) = sampson_parts(e, y1, y2, s1, s2);
    if d > 0.0 { c * c / d } else { 0.0 }
}

/// Pixel correspondences of a calibrated pair prepared for the solvers: normalised image
/// points and the pixel scales of both views.
#[derive(Debug, Clone)]
pub struct Correspondences {
    /// Normalised points of image 1 (z = 1).
    pub y1: Vec<Vector3<f64>>,
    /// Normalised points of image 2 (z = 1).
    pub y2: Vec<Vector3<f64>>,
    /// Pixel scale of view 1.
    pub s1: PixelScale,
    /// Pixel scale of view 2.
    pub s2: PixelScale,
}

/// Checks an intrinsic matrix: finite, upper triangular, positive focal lengths.
pub fn check_intrinsics(which: &'static str, k: &Matrix3<f64>) -> Result<Matrix3<f64>, SolveError> {
    for i in 0..3 {
        for j in 0..3 {
            if !k[(i, j)].is_finite() {
                return Err(SolveError::NonFinite {
                    what: which,
                    index: 3 * i + j,
                    values: vec![k[(i, j)]],
                });
            }
        }
    }
    let bad = |reason: String| SolveError::InvalidIntrinsics { which, reason };
    if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 || k[(2, 2)] != 1.0 {
        return Err(bad(format!(
            "expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got last rows [{}, {}, {}], [{}, {}, {}]",
            k[(1, 0)],
            k[(1, 1)],
            k[(1, 2)],
            k[(2, 0)],
            k[(2, 1)],
            k[(2, 2)]
        )));
    }
    if !(k[(0, 0)] > 0.0) || !(k[(1, 1)] > 0.0) {
        return Err(bad(format!(
            "focal lengths must be positive, got fx = {}, fy = {} (not invertible)",
            k[(0, 0)],
            k[(1, 1)]
        )));
    }
    k.try_inverse().ok_or_else(|| bad("it is singular".into()))
}

/// Checks pixel point lists: equal lengths, finite, at least `need`, not all identical.
pub fn check_points(
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    need: usize,
) -> Result<(), SolveError> {
    if x1.len() != x2.len() {
        return Err(SolveError::LengthMismatch {
            what: "points 1 and points 2",
            a: x1.len(),
            b: x2.len(),
        });
    }
    for (what, xs) in [("point 1", x1), ("point 2", x2)] {
        if let Some(i) = xs.iter().position(|p| !p.x.is_finite() || !p.y.is_finite()) {
            return Err(SolveError::NonFinite { what, index: i, values: vec![xs[i].x, xs[i].y] });
        }
    }
    if x1.len() < need {
        return Err(SolveError::TooFewCorrespondences { got: x1.len(), need });
    }
    for (image, xs) in [(1u8, x1), (2u8, x2)] {
        let Some(&first) = xs.first() else {
            continue;
        };
        if xs.len() >= 2 && xs.iter().all(|p| *p == first) {
            return Err(SolveError::IdenticalPoints {
                image,
                count: xs.len(),
                x: first.x,
                y: first.y,
            });
        }
    }
    Ok(())
}

impl Correspondences {
    /// Normalises pixel correspondences with each view's K (both checked).
    pub fn from_pixels(
        x1: &[Vector2<f64>],
        x2: &[Vector2<f64>],
        k1: &Matrix3<f64>,
        k2: &Matrix3<f64>,
    ) -> Result<Self, SolveError> {
        check_points(x1, x2, 5)?;
        let k1i = check_intrinsics("K1", k1)?;
        let k2i = check_intrinsics("K2", k2)?;
        let norm = |ki: &Matrix3<f64>, p: &Vector2<f64>| {
            let y = ki * Vector3::new(p.x, p.y, 1.0);
            y / y.z
        };
        Ok(Self {
            y1: x1.iter().map(|p| norm(&k1i, p)).collect(),
            y2: x2.iter().map(|p| norm(&k2i, p)).collect(),
            s1: PixelScale::from_intrinsics(k1),
            s2: PixelScale::from_intrinsics(k2),
        })
    }

    /// Number of correspondences.
    pub fn len(&self) -> usize {
        self.y1.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.y1.is_empty()
    }

    /// The mean focal length of both views in pixels (threshold conversions).
    pub fn mean_focal(&self) -> f64 {
        0.5 * (self.s1.mean_focal() + self.s2.mean_focal())
    }
}

/// A relative pose from a rotation matrix and a translation, both from the solvers.
pub(crate) fn to_relative_pose(r: &Matrix3<f64>, t: &Vector3<f64>) -> Option<RelativePose> {
    let rot = nalgebra::Rotation3::from_matrix_unchecked(*r);
    RelativePose::new(nalgebra::UnitQuaternion::from_rotation_matrix(&rot), t).ok()
}
