//! Pinhole cameras: intrinsics K, a world-to-camera [`Pose`], and the image size.

use nalgebra::{Matrix3, Matrix3x4, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::{GeometryError, Pose};

/// The size of an image in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct ImageSize {
    /// Width in pixels (columns).
    pub width: u32,
    /// Height in pixels (rows).
    pub height: u32,
}

impl ImageSize {
    /// A size of `width` x `height`.
    pub const fn new(width: u32, height: u32) -> Self {
        Self { width, height }
    }
}

impl std::fmt::Display for ImageSize {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.width, self.height)
    }
}

/// Why a text is not an image size `WxH`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("image size {text:?} is invalid: {reason}")]
pub struct ParseSizeError {
    /// The text given.
    pub text: String,
    /// What is wrong with it.
    pub reason: String,
}

impl std::str::FromStr for ImageSize {
    type Err = ParseSizeError;

    /// Parses `WxH` (or `WXH`; spaces around either number are allowed), both sides
    /// positive: the one reader of sizes for the CLI, the model metadata and the binding.
    fn from_str(text: &str) -> Result<Self, ParseSizeError> {
        let bad = |reason: String| ParseSizeError { text: text.to_owned(), reason };
        let (w, h) =
            text.split_once(['x', 'X']).ok_or_else(|| bad("expected WxH, like 400x300".into()))?;
        let width = w.trim().parse::<u32>().map_err(|e| bad(format!("width {w:?}: {e}")))?;
        let height = h.trim().parse::<u32>().map_err(|e| bad(format!("height {h:?}: {e}")))?;
        if width == 0 || height == 0 {
            return Err(bad("sides must be positive".into()));
        }
        Ok(Self::new(width, height))
    }
}

/// Why a camera could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    /// The projection matrix had a NaN or infinite entry.
    #[error("projection matrix has a non-finite entry")]
    NonFiniteProjection,
    /// The left 3x3 block of the projection matrix is singular.
    #[error("projection matrix is rank-deficient (det of its 3x3 block is {det:.3e})")]
    SingularProjection {
        /// The determinant of the left 3x3 block.
        det: f64,
    },
    /// The intrinsic matrix is not upper triangular with positive focal lengths.
    #[error("intrinsic matrix is invalid: {reason}")]
    InvalidIntrinsics {
        /// What is wrong.
        reason: String,
    },
    /// The extrinsics were not a rigid transform.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
}

/// A pinhole camera: `u ~ K (R x + t)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Intrinsic matrix, upper triangular, `K[2][2] = 1`, positive diagonal.
    pub k: Matrix3<f64>,
    /// World-to-camera pose.
    pub pose: Pose,
}

/// Checks that K is a valid intrinsic matrix.
pub fn check_intrinsics(k: &Matrix3<f64>) -> Result<(), CameraError> {
    if !k.iter().all(|v| v.is_finite()) {
        return Err(CameraError::InvalidIntrinsics { reason: "non-finite entry".into() });
    }
    if k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 {
        return Err(CameraError::InvalidIntrinsics { reason: "not upper triangular".into() });
    }
    if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 {
        return Err(CameraError::InvalidIntrinsics {
            reason: format!(
                "focal lengths must be positive, got fx {} fy {}",
                k[(0, 0)],
                k[(1, 1)]
            ),
        });
    }
    if (k[(2, 2)] - 1.0).abs() > 1e-9 {
        return Err(CameraError::InvalidIntrinsics {
            reason: format!("K[2][2] is {}, expected 1", k[(2, 2)]),
        });
    }
    Ok(())
}

/// The focal lengths K may have, as multiples of the image's longer side: from a 175-degree
/// fisheye-like field of view (0.05) to a 0.6-degree telephoto (100).
pub const PLAUSIBLE_FOCAL_RANGE: (f64, f64) = (0.05, 100.0);

/// The most fx and fy of one K may differ: a factor of 10 either way.
pub const PLAUSIBLE_ASPECT: f64 = 10.0;

/// Checks that K is a valid intrinsic matrix ([`check_intrinsics`]) and plausible for an image
/// of `size`: fx and fy within [`PLAUSIBLE_FOCAL_RANGE`] times the longer side, fx / fy within
/// 1 / [`PLAUSIBLE_ASPECT`] to [`PLAUSIBLE_ASPECT`], and the principal point within the image
/// extended by its own size on every side (`-w <= cx <= 2w`, `-h <= cy <= 2h`).
pub fn check_plausible_intrinsics(k: &Matrix3<f64>, size: ImageSize) -> Result<(), CameraError> {
    check_intrinsics(k)?;
    let (w, h) = (f64::from(size.width), f64::from(size.height));
    let long = w.max(h);
    let (lo, hi) = PLAUSIBLE_FOCAL_RANGE;
    let (fx, fy, cx, cy) = (k[(0, 0)], k[(1, 1)], k[(0, 2)], k[(1, 2)]);
    let bad = |reason: String| Err(CameraError::InvalidIntrinsics { reason });
    for (name, f) in [("fx", fx), ("fy", fy)] {
        if !(lo * long..=hi * long).contains(&f) {
            return bad(format!(
                "{name} {} px is implausible for a {size} image (expected {} to {} px: \
                 {lo} to {hi} times the longer side)",
                short(f),
                short(lo * long),
                short(hi * long)
            ));
        }
    }
    let aspect = fx / fy;
    if !(1.0 / PLAUSIBLE_ASPECT..=PLAUSIBLE_ASPECT).contains(&aspect) {
        return bad(format!(
            "fx {} and fy {} differ by more than a factor of {PLAUSIBLE_ASPECT}",
            short(fx),
            short(fy)
        ));
    }
    if !((-w..=2.0 * w).contains(&cx) && (-h..=2.0 * h).contains(&cy)) {
        return bad(format!(
            "the principal point ({}, {}) is far outside the {size} image (expected \
             {} <= cx <= {}, {} <= cy <= {})",
            short(cx),
            short(cy),
            -w,
            2.0 * w,
            -h,
            2.0 * h
        ));
    }
    Ok(())
}

/// `v` for a message: at most three decimals, or in exponent form when very large or small.
fn short(v: f64) -> String {
    if v != 0.0 && !(1e-3..1e7).contains(&v.abs()) {
        format!("{v:.3e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    }
}

/// RQ decomposition of a 3x3 matrix: `m = r q` with r upper triangular, q orthogonal.
fn rq3(m: &Matrix3<f64>) -> (Matrix3<f64>, Matrix3<f64>) {
    // With the exchange matrix F: QR of (F m)^T = Q' R' gives m = (F R'^T F) (F Q'^T).
    let f = Matrix3::new(0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0);
    let qr = (f * m).transpose().qr();
    let r = f * qr.r().transpose() * f;
    let q = f * qr.q().transpose();
    (r, q)
}

/// Intrinsics for an image resized from `from` to `to` (independently per axis), with pixel
/// centres aligned as in every image resampler: `u' = s (u + 0.5) - 0.5`.
pub fn resized_intrinsics(k: &Matrix3<f64>, from: ImageSize, to: ImageSize) -> Matrix3<f64> {
    let sx = f64::from(to.width) / f64::from(from.width);
    let sy = f64::from(to.height) / f64::from(from.height);
    let mut k = *k;
    k[(0, 0)] *= sx;
    k[(0, 1)] *= sx;
    k[(0, 2)] = sx * (k[(0, 2)] + 0.5) - 0.5;
    k[(1, 1)] *= sy;
    k[(1, 2)] = sy * (k[(1, 2)] + 0.5) - 0.5;
    k
}

impl Camera {
    /// A camera from intrinsics and a pose; K is checked.
    pub fn new(k: Matrix3<f64>, pose: Pose) -> Result<Self, CameraError> {
        check_intrinsics(&k)?;
        Ok(Self { k, pose })
    }

    /// Decomposes a projection matrix `P ~ K [R | t]` (any scale and sign).
    ///
    /// Signs are fixed so that K has a positive diagonal and `det R = +1`; K is scaled to
    /// `K[2][2] = 1`.
    pub fn from_projection(p: &Matrix3x4<f64>) -> Result<Self, CameraError> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(CameraError::NonFiniteProjection);
        }
        let mut p = *p;
        let mut m: Matrix3<f64> = p.fixed_view::<3, 3>(0, 0).into_owned();
        let det = m.determinant();
        let scale = m.norm();
        if !(det.abs() > 1e-12 * scale * scale * scale) {
            return Err(CameraError::SingularProjection { det });
        }
        if det < 0.0 {
            // P and -P are the same camera; pick the sign that makes det R = +1.
            p = -p;
            m = -m;
        }
        let (mut k, mut r) = rq3(&m);
        for i in 0..3 {
            if k[(i, i)] < 0.0 {
                // K D and D R with D = diag(±1): flip column i of K and row i of R.
                k.column_mut(i).neg_mut();
                r.row_mut(i).neg_mut();
            }
        }
        let t = k
            .lu()
            .solve(&p.column(3).into_owned())
            .ok_or(CameraError::SingularProjection { det })?;
        let s = k[(2, 2)];
        k /= s;
        k[(1, 0)] = 0.0;
        k[(2, 0)] = 0.0;
        k[(2, 1)] = 0.0;
        k[(2, 2)] = 1.0;
        let pose = Pose::from_rt(&r, &t)?;
        Self::new(k, pose)
    }

    /// The projection matrix `K [R | t]`.
    pub fn projection(&self) -> Matrix3x4<f64> {
        self.k * self.pose.matrix3x4()
    }

    /// The camera centre in world coordinates.
    pub fn center(&self) -> Vector3<f64> {
        self.pose.center()
    }

    /// The optical axis (camera +z) as a world direction.
    pub fn optical_axis(&self) -> Vector3<f64> {
        self.pose.rotation.inverse() * Vector3::z()
    }

    /// Projects a world point to pixels; `None` if it is not in front of the camera.
    pub fn project(&self, x_world: &Vector3<f64>) -> Option<Vector2<f64>> {
        let x = self.k * self.pose.apply(x_world);
        (x.z > 0.0).then(|| Vector2::new(x.x / x.z, x.y / x.z))
    }

    /// The world point seen at pixel `(u, v)` at depth `depth` (distance along camera z).
    pub fn unproject(&self, pixel: &Vector2<f64>, depth: f64) -> Vector3<f64> {
        let fx = self.k[(0, 0)];
        let fy = self.k[(1, 1)];
        let s = self.k[(0, 1)];
        let cx = self.k[(0, 2)];
        let cy = self.k[(1, 2)];
        let y = (pixel.y - cy) / fy;
        let x = (pixel.x - cx - s * y) / fx;
        let x_cam = Vector3::new(x * depth, y * depth, depth);
        self.pose.inverse().apply(&x_cam)
    }

    /// The same camera for an image resized from `from` to `to` (independently per axis).
    ///
    /// Pixel centres stay aligned as in every image resampler: `u' = s (u + 0.5) - 0.5`.
    pub fn resized(&self, from: ImageSize, to: ImageSize) -> Self {
        Self { k: resized_intrinsics(&self.k, from, to), pose: self.pose }
    }

    /// The same camera for the crop of an image whose top-left pixel is `(x0, y0)`.
    pub fn cropped(&self, x0: f64, y0: f64) -> Self {
        let mut k = self.k;
        k[(0, 2)] -= x0;
        k[(1, 2)] -= y0;
        Self { k, pose: self.pose }
    }
}

/// The point closest (least squares) to the optical axes of `cameras`, if well defined (not
/// when the axes are parallel, as in forward motion). Where no depth range is known, the
/// frusta are truncated around it (`pairs::depth_ranges`).
pub fn common_focus<'a>(cameras: impl IntoIterator<Item = &'a Camera>) -> Option<Vector3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for camera in cameras {
        let d = camera.optical_axis();
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * camera.center();
    }
    // Parallel axes (e.g. forward motion) make this singular.
    let eig = a.symmetric_eigenvalues();
    if eig.min() < 1e-6 * eig.max().max(1e-300) {
        return None;
    }
    a.lu().solve(&b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::UnitQuaternion;
    use proptest::prelude::*;

    #[test]
    fn implausible_intrinsics_are_refused_with_the_reason() {
        let size = ImageSize::new(1536, 1024);
        let k = |fx: f64, fy: f64, cx: f64, cy: f64| {
            Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0)
        };
        // at the edges of the range: 0.05 and 100 times the longer side, fx/fy 10
        for ok in [
            k(1200.0, 1200.0, 767.5, 511.5),
            k(76.9, 76.9, 0.0, 0.0),
            k(153_600.0, 153_600.0, 3072.0, 2048.0),
            k(1000.0, 100.0, -1536.0, -1024.0),
        ] {
            assert!(check_plausible_intrinsics(&ok, size).is_ok(), "{ok}");
        }
        for (bad, needle) in [
            (k(1e12, 1e12, 760.0, 503.0), "fx 1.000e12 px is implausible for a 1536x1024 image"),
            (k(0.001, 0.001, 760.0, 503.0), "fx 0.001 px"),
            (k(76.0, 76.0, 760.0, 503.0), "expected 76.8 to 153600 px"),
            (k(100.0, 1500.0, 760.0, 503.0), "differ by more than a factor of 10"),
            (k(1200.0, 1200.0, -1e6, 503.0), "principal point (-1000000, 503)"),
            (k(1200.0, 1200.0, 760.0, 2049.0), "far outside"),
            (k(f64::NAN, 1200.0, 760.0, 503.0), "non-finite"),
            (k(-1200.0, 1200.0, 760.0, 503.0), "positive"),
        ] {
            let e = check_plausible_intrinsics(&bad, size).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn sizes_parse_and_print_back() {
        for (text, size) in [
            ("400x300", ImageSize::new(400, 300)),
            ("64X48", ImageSize::new(64, 48)),
            (" 7 x 9 ", ImageSize::new(7, 9)),
        ] {
            assert_eq!(text.parse::<ImageSize>(), Ok(size));
        }
        assert_eq!(ImageSize::new(227, 113).to_string().parse(), Ok(ImageSize::new(227, 113)));
        for (text, reason) in [
            ("400", "expected WxH"),
            ("0x3", "positive"),
            ("ax3", "width \"a\""),
            ("3x-1", "height \"-1\""),
            ("x", "width"),
            ("99999999999x1", "width"),
        ] {
            let err = text.parse::<ImageSize>().unwrap_err();
            assert_eq!(err.text, text);
            assert!(err.to_string().contains(reason), "{err} should say {reason}");
        }
    }

    fn sample_camera() -> Camera {
        let k = Matrix3::new(800.0, 0.5, 320.0, 0.0, 780.0, 240.0, 0.0, 0.0, 1.0);
        let pose = Pose::new(
            UnitQuaternion::from_euler_angles(0.2, -0.4, 1.0),
            Vector3::new(0.1, -0.2, 3.0),
        );
        Camera::new(k, pose).unwrap()
    }

    #[test]
    fn decomposition_recovers_k_r_t_for_any_scale_and_sign() {
        let cam = sample_camera();
        for scale in [1.0, -1.0, 1e-3, -250.0] {
            let back = Camera::from_projection(&(cam.projection() * scale)).unwrap();
            assert_relative_eq!(back.k, cam.k, epsilon = 1e-9);
            assert!(back.pose.rotation.angle_to(&cam.pose.rotation) < 1e-12);
            assert_relative_eq!(back.pose.translation, cam.pose.translation, epsilon = 1e-9);
        }
    }

    #[test]
    fn bad_projections_are_rejected() {
        let mut p = sample_camera().projection();
        p[(1, 1)] = f64::NAN;
        assert_eq!(Camera::from_projection(&p), Err(CameraError::NonFiniteProjection));
        let mut p = sample_camera().projection();
        let row0 = p.row(0).into_owned();
        p.set_row(1, &(row0 * 2.0));
        assert!(matches!(Camera::from_projection(&p), Err(CameraError::SingularProjection { .. })));
        assert!(matches!(
            Camera::from_projection(&Matrix3x4::zeros()),
            Err(CameraError::SingularProjection { .. })
        ));
    }

    #[test]
    fn resize_and_crop_keep_projections_consistent() {
        let cam = sample_camera();
        let x = Vector3::new(0.3, 0.2, 1.0);
        let u = cam.project(&x).unwrap();
        let from = ImageSize::new(640, 480);
        let to = ImageSize::new(227, 227);
        let small = cam.resized(from, to).project(&x).unwrap();
        let sx = 227.0 / 640.0;
        let sy = 227.0 / 480.0;
        assert_relative_eq!(small.x, sx * (u.x + 0.5) - 0.5, epsilon = 1e-9);
        assert_relative_eq!(small.y, sy * (u.y + 0.5) - 0.5, epsilon = 1e-9);
        let crop = cam.cropped(10.0, 20.0).project(&x).unwrap();
        assert_relative_eq!(crop, u - Vector2::new(10.0, 20.0), epsilon = 1e-9);
    }

    proptest! {
        #[test]
        fn unproject_inverts_project(u in 0.0f64..640.0, v in 0.0f64..480.0, d in 0.1f64..50.0) {
            let cam = sample_camera();
            let x = cam.unproject(&Vector2::new(u, v), d);
            let back = cam.project(&x).unwrap();
            prop_assert!((back - Vector2::new(u, v)).norm() < 1e-6);
            prop_assert!((cam.pose.apply(&x).z - d).abs() < 1e-9);
        }
    }
}
