//! Truncated view frusta and their exact intersection, by convex polyhedron clipping.
//!
//! A camera's frustum is the set of world points that project inside its image at a depth
//! between `near` and `far`. Two frusta overlap when the convex polyhedron obtained by
//! clipping one by the six half-spaces of the other has positive volume; the overlap measure
//! is that volume over the smaller frustum's volume.

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::camera::{Camera, ImageSize};

/// The depth range in which a camera sees the scene (distances along the camera's z axis).
///
/// A usable range is finite with `MIN_DEPTH <= near < far <= MAX_DEPTH` and
/// `far <= MAX_DEPTH_RATIO * near` (see [`DepthRange::check`]); the bounds keep every frustum's
/// corners and volume finite and its clipping tolerances meaningful, for scenes in any unit
/// from micrometres to thousands of kilometres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthRange {
    /// Nearest depth.
    pub near: f64,
    /// Farthest depth.
    pub far: f64,
}

impl DepthRange {
    /// The smallest near depth accepted, in dataset units.
    pub const MIN_DEPTH: f64 = 1e-9;
    /// The largest far depth accepted, in dataset units.
    pub const MAX_DEPTH: f64 = 1e12;
    /// The largest far / near ratio accepted.
    pub const MAX_DEPTH_RATIO: f64 = 1e9;

    /// Checks that the range is usable: finite, `0 < near < far`, within
    /// [`MIN_DEPTH`](Self::MIN_DEPTH) .. [`MAX_DEPTH`](Self::MAX_DEPTH) and with
    /// `far / near <= MAX_DEPTH_RATIO`. The error says which condition failed.
    pub fn check(&self) -> Result<(), String> {
        let (near, far) = (self.near, self.far);
        if !(near.is_finite() && far.is_finite()) {
            return Err(format!("near {near:?} and far {far:?} must be finite"));
        }
        if !(near > 0.0 && far > near) {
            return Err(format!("need 0 < near < far, got near {near:?} far {far:?}"));
        }
        if near < Self::MIN_DEPTH || far > Self::MAX_DEPTH {
            return Err(format!(
                "near {near:?} far {far:?} is outside the supported {:e} .. {:e} (dataset units)",
                Self::MIN_DEPTH,
                Self::MAX_DEPTH
            ));
        }
        if far > Self::MAX_DEPTH_RATIO * near {
            return Err(format!(
                "far / near = {:.3e} exceeds {:e}; give a tighter range",
                far / near,
                Self::MAX_DEPTH_RATIO
            ));
        }
        Ok(())
    }
}

/// A plane `n . x = d`; points with `n . x <= d` are inside.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSpace {
    /// Outward unit normal.
    pub normal: Vector3<f64>,
    /// Offset along the normal.
    pub offset: f64,
}

impl HalfSpace {
    /// Signed distance of `x` to the plane (positive outside).
    pub fn distance(&self, x: &Vector3<f64>) -> f64 {
        self.normal.dot(x) - self.offset
    }
}

/// A convex polyhedron as a list of planar convex faces (each a cyclic list of vertices).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ConvexPolyhedron {
    /// The faces.
    pub faces: Vec<Vec<Vector3<f64>>>,
}

impl ConvexPolyhedron {
    /// The mean of all face vertices: an interior point of a non-degenerate polyhedron.
    fn interior_point(&self) -> Vector3<f64> {
        let (sum, n) = self
            .faces
            .iter()
            .flatten()
            .fold((Vector3::zeros(), 0usize), |(s, n), v| (s + v, n + 1));
        if n == 0 { sum } else { sum / n as f64 }
    }

    /// The volume (0 for an empty or flat polyhedron).
    ///
    /// Computed in coordinates scaled by the polyhedron's extent and scaled back once, so that
    /// no intermediate product overflows: the result is infinite only when the volume itself
    /// exceeds `f64::MAX` (and NaN only for non-finite vertices).
    pub fn volume(&self) -> f64 {
        let s = self.scale();
        if !(s > 0.0) {
            return if s.is_nan() { f64::NAN } else { 0.0 };
        }
        self.volume_in_units(s) * s * s * s
    }

    /// The volume in units of `unit` (a length): `volume / unit^3`, without overflow for
    /// polyhedra whose extent is of the order of `unit`.
    pub fn volume_in_units(&self, unit: f64) -> f64 {
        if self.faces.len() < 4 {
            return 0.0;
        }
        let o = self.interior_point();
        let scaled = |v: &Vector3<f64>| (v - o) / unit;
        self.faces
            .iter()
            .map(|face| {
                let a = scaled(&face[0]);
                face.windows(2)
                    .skip(1)
                    .map(|w| a.dot(&scaled(&w[0]).cross(&scaled(&w[1]))).abs() / 6.0)
                    .sum::<f64>()
            })
            .sum()
    }

    /// A characteristic length (largest coordinate extent), for tolerances.
    fn scale(&self) -> f64 {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for v in self.faces.iter().flatten() {
            if !v.iter().all(|x| x.is_finite()) {
                return f64::NAN;
            }
            lo = lo.inf(v);
            hi = hi.sup(v);
        }
        // Half-differences: the extent of coordinates near f64::MAX does not overflow.
        let half = (hi * 0.5 - lo * 0.5).max();
        if half > 0.0 { 2.0 * half } else { 0.0 }
    }

    /// The part of the polyhedron inside a half-space.
    pub fn clip(&self, plane: &HalfSpace) -> ConvexPolyhedron {
        let eps = 1e-12 * self.scale().max(1e-300);
        if self.faces.iter().flatten().all(|v| plane.distance(v) <= eps) {
            // Entirely inside (possibly touching): nothing to cut, and no cap to add, which
            // would otherwise duplicate a face lying on the plane.
            return self.clone();
        }
        let mut faces = Vec::with_capacity(self.faces.len() + 1);
        let mut cut: Vec<Vector3<f64>> = Vec::new();
        for face in &self.faces {
            let mut out = Vec::with_capacity(face.len() + 2);
            for (i, a) in face.iter().enumerate() {
                let b = &face[(i + 1) % face.len()];
                let da = plane.distance(a);
                let db = plane.distance(b);
                if da <= eps {
                    out.push(*a);
                    if da.abs() <= eps {
                        cut.push(*a);
                    }
                }
                if (da < -eps && db > eps) || (da > eps && db < -eps) {
                    let p = a + (b - a) * (da / (da - db));
                    out.push(p);
                    cut.push(p);
                }
            }
            if out.len() >= 3 {
                faces.push(out);
            }
        }
        if let Some(cap) = order_on_plane(&cut, &plane.normal, eps) {
            faces.push(cap);
        }
        ConvexPolyhedron { faces }
    }
}

/// Orders points lying on a plane by angle around their centroid; `None` if fewer than 3
/// distinct points remain.
fn order_on_plane(
    points: &[Vector3<f64>],
    normal: &Vector3<f64>,
    eps: f64,
) -> Option<Vec<Vector3<f64>>> {
    let mut unique: Vec<Vector3<f64>> = Vec::with_capacity(points.len());
    for p in points {
        if !unique.iter().any(|q| (q - p).norm() <= eps * 10.0) {
            unique.push(*p);
        }
    }
    if unique.len() < 3 {
        return None;
    }
    let c = unique.iter().sum::<Vector3<f64>>() / unique.len() as f64;
    let u = (unique[0] - c).normalize();
    let v = normal.cross(&u);
    let mut with_angle: Vec<(f64, Vector3<f64>)> =
        unique.into_iter().map(|p| ((p - c).dot(&v).atan2((p - c).dot(&u)), p)).collect();
    with_angle.sort_by(|a, b| a.0.total_cmp(&b.0));
    Some(with_angle.into_iter().map(|(_, p)| p).collect())
}

/// `v / |v|`, computed as `w / |w|` with `w = v / max |v_i|` so that it does not overflow.
fn direction(v: &Vector3<f64>) -> Vector3<f64> {
    let w = v / v.amax();
    w / w.norm()
}

/// A camera's truncated view frustum.
#[derive(Debug, Clone, PartialEq)]
pub struct Frustum {
    /// Corners: near plane (top-left, top-right, bottom-right, bottom-left), then far plane.
    pub corners: [Vector3<f64>; 8],
    /// The six bounding half-spaces (near, far, four sides).
    pub planes: [HalfSpace; 6],
    /// The frustum as a polyhedron.
    pub polyhedron: ConvexPolyhedron,
}

impl Frustum {
    /// The frustum of `camera` for an image of `size` between the depths of `range`.
    ///
    /// The image extends from pixel edge (-0.5, -0.5) to (w - 0.5, h - 0.5).
    pub fn new(camera: &Camera, size: ImageSize, range: DepthRange) -> Self {
        let (w, h) = (f64::from(size.width) - 0.5, f64::from(size.height) - 0.5);
        let pixels = [
            Vector2::new(-0.5, -0.5),
            Vector2::new(w, -0.5),
            Vector2::new(w, h),
            Vector2::new(-0.5, h),
        ];
        let mut corners = [Vector3::zeros(); 8];
        for (i, p) in pixels.iter().enumerate() {
            corners[i] = camera.unproject(p, range.near);
            corners[i + 4] = camera.unproject(p, range.far);
        }
        let c = &corners;
        let faces = vec![
            vec![c[0], c[1], c[2], c[3]],
            vec![c[4], c[5], c[6], c[7]],
            vec![c[0], c[1], c[5], c[4]],
            vec![c[1], c[2], c[6], c[5]],
            vec![c[2], c[3], c[7], c[6]],
            vec![c[3], c[0], c[4], c[7]],
        ];
        let centre = corners.iter().sum::<Vector3<f64>>() / 8.0;
        let planes: Vec<HalfSpace> = faces
            .iter()
            .map(|f| {
                // Edges scaled to unit size before the cross product, which would overflow
                // for edges longer than about 1e154.
                let mut n = direction(&direction(&(f[1] - f[0])).cross(&direction(&(f[3] - f[0]))));
                if n.dot(&(centre - f[0])) > 0.0 {
                    n = -n;
                }
                HalfSpace { normal: n, offset: n.dot(&f[0]) }
            })
            .collect();
        let planes = [planes[0], planes[1], planes[2], planes[3], planes[4], planes[5]];
        Self { corners, planes, polyhedron: ConvexPolyhedron { faces } }
    }

    /// The frustum's volume.
    pub fn volume(&self) -> f64 {
        self.polyhedron.volume()
    }

    /// The volume over the cube of the frustum's extent (largest coordinate range): about 0.1
    /// to 1 for real cameras, 0 (or rounding noise) for a flat one, NaN for non-finite corners.
    pub fn relative_volume(&self) -> f64 {
        let s = self.polyhedron.scale();
        if !(s > 0.0 && s.is_finite()) {
            return if s == 0.0 { 0.0 } else { f64::NAN };
        }
        self.polyhedron.volume_in_units(s)
    }

    /// Whether a point lies inside (or on) the frustum.
    pub fn contains(&self, x: &Vector3<f64>) -> bool {
        let eps = 1e-9 * self.polyhedron.scale();
        self.planes.iter().all(|p| p.distance(x) <= eps)
    }

    /// The intersection with another frustum (empty polyhedron if they do not meet).
    pub fn intersection(&self, other: &Frustum) -> ConvexPolyhedron {
        other.planes.iter().fold(self.polyhedron.clone(), |poly, plane| {
            if poly.faces.is_empty() { poly } else { poly.clip(plane) }
        })
    }

    /// The intersection volume over the smaller frustum's volume, in [0, 1]; NaN when a
    /// frustum has non-finite corners (callers must check, see `pairs::generate`).
    ///
    /// The three volumes are computed in units of the larger frustum's extent, so that the
    /// ratio does not overflow however far the frusta reach.
    pub fn overlap(&self, other: &Frustum) -> f64 {
        let (sa, sb) = (self.polyhedron.scale(), other.polyhedron.scale());
        let unit = sa.max(sb);
        if !(sa.is_finite() && sb.is_finite()) {
            return f64::NAN;
        }
        if !(unit > 0.0) {
            return 0.0;
        }
        let smaller =
            self.polyhedron.volume_in_units(unit).min(other.polyhedron.volume_in_units(unit));
        if smaller.is_nan() {
            return f64::NAN;
        }
        if smaller <= 0.0 {
            return 0.0;
        }
        (self.intersection(other).volume_in_units(unit) / smaller).clamp(0.0, 1.0)
    }

    /// Whether the two frusta share a region of positive volume.
    pub fn intersects(&self, other: &Frustum) -> bool {
        self.overlap(other) > 1e-12
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;
    use approx::assert_relative_eq;
    use nalgebra::{Matrix3, UnitQuaternion};
    use proptest::prelude::*;

    fn camera(center: Vector3<f64>, yaw: f64) -> Camera {
        let k = Matrix3::new(100.0, 0.0, 99.5, 0.0, 100.0, 49.5, 0.0, 0.0, 1.0);
        Camera::new(k, Pose::from_center(UnitQuaternion::from_euler_angles(0.0, yaw, 0.0), &center))
            .unwrap()
    }

    const SIZE: ImageSize = ImageSize::new(200, 100);
    const RANGE: DepthRange = DepthRange { near: 1.0, far: 3.0 };

    #[test]
    fn frustum_volume_is_exact() {
        // A frustum of a pyramid: image plane 2 x 1 at depth 1 (focal 100, 200x100 pixels).
        let f = Frustum::new(&camera(Vector3::zeros(), 0.0), SIZE, RANGE);
        let pyramid = |d: f64| (2.0 * d) * (1.0 * d) * d / 3.0;
        assert_relative_eq!(f.volume(), pyramid(3.0) - pyramid(1.0), max_relative = 1e-12);
        assert!(f.contains(&Vector3::new(0.0, 0.0, 2.0)));
        assert!(!f.contains(&Vector3::new(0.0, 0.0, 0.5)));
        assert!(!f.contains(&Vector3::new(0.0, 2.0, 2.0)));
        // Extent 6 (x from -3 to 3 at depth 3).
        assert_relative_eq!(f.relative_volume(), f.volume() / 216.0, max_relative = 1e-12);
        let flat = Frustum::new(&camera(Vector3::zeros(), 0.0), ImageSize::new(0, 100), RANGE);
        assert!(flat.relative_volume() < 1e-12, "{}", flat.relative_volume());
    }

    #[test]
    fn self_overlap_is_one_and_disjoint_is_zero() {
        let a = Frustum::new(&camera(Vector3::zeros(), 0.0), SIZE, RANGE);
        assert_relative_eq!(a.overlap(&a), 1.0, epsilon = 1e-9);
        let far = Frustum::new(&camera(Vector3::new(100.0, 0.0, 0.0), 0.0), SIZE, RANGE);
        assert_eq!(a.overlap(&far), 0.0);
        assert!(!a.intersects(&far));
        // Looking away from each other.
        let back = Frustum::new(&camera(Vector3::zeros(), std::f64::consts::PI), SIZE, RANGE);
        assert!(!a.intersects(&back));
    }

    #[test]
    fn shifted_frustum_overlap_matches_analytic_value() {
        // Translating along x by s keeps the frusta parallel; the cross-section at depth z is
        // [-z, z] x [-z/2, z/2] against [s - z, s + z]: overlap width 2z - s (for s < 2z).
        let s = 1.0;
        let a = Frustum::new(&camera(Vector3::zeros(), 0.0), SIZE, RANGE);
        let b = Frustum::new(&camera(Vector3::new(s, 0.0, 0.0), 0.0), SIZE, RANGE);
        // integral over z in [1, 3] of (2z - s) * z dz
        let inter = |z: f64| 2.0 * z * z * z / 3.0 - s * z * z / 2.0;
        let expected = (inter(3.0) - inter(1.0)) / a.volume();
        assert_relative_eq!(a.overlap(&b), expected, max_relative = 1e-9);
    }

    #[test]
    fn huge_depths_neither_overflow_nor_pass_as_nan() {
        // Far 1e150: the volume exceeds f64::MAX, but the overlap is still a ratio in [0, 1].
        let huge = DepthRange { near: 1.0, far: 1e150 };
        let a = Frustum::new(&camera(Vector3::zeros(), 0.0), SIZE, huge);
        assert_eq!(a.volume(), f64::INFINITY);
        assert_relative_eq!(a.overlap(&a), 1.0, epsilon = 1e-9);
        let b = Frustum::new(&camera(Vector3::new(1.0, 0.0, 0.0), 0.0), SIZE, huge);
        let o = a.overlap(&b);
        assert!(o > 0.99 && o <= 1.0, "{o}");
        // Far 1e200: the volume in scaled units still fits (the scale is the extent).
        let far = DepthRange { near: 1.0, far: 1e200 };
        let c = Frustum::new(&camera(Vector3::zeros(), 0.0), SIZE, far);
        assert_relative_eq!(c.overlap(&c), 1.0, epsilon = 1e-9);
        // Far 1e308: corners overflow to infinity; the overlap says so with NaN (never 0).
        let inf = DepthRange { near: 1.0, far: 1e308 };
        let d = Frustum::new(&camera(Vector3::zeros(), 0.0), SIZE, inf);
        assert!(d.volume().is_nan() || d.volume().is_infinite());
        assert!(d.overlap(&a).is_nan() && a.overlap(&d).is_nan());
        // A moderate frustum's volume is unchanged by the scaling.
        let f = Frustum::new(&camera(Vector3::new(1e6, -3e6, 2e6), 0.3), SIZE, RANGE);
        let pyramid = |d: f64| (2.0 * d) * (1.0 * d) * d / 3.0;
        assert_relative_eq!(f.volume(), pyramid(3.0) - pyramid(1.0), max_relative = 1e-6);
    }

    proptest! {
        #[test]
        fn overlap_is_symmetric_and_bounded(
            x in -3.0f64..3.0, y in -1.0f64..1.0, z in -1.0f64..1.0, yaw in -1.5f64..1.5
        ) {
            let a = Frustum::new(&camera(Vector3::zeros(), 0.0), SIZE, RANGE);
            let b = Frustum::new(&camera(Vector3::new(x, y, z), yaw), SIZE, RANGE);
            let ab = a.intersection(&b).volume();
            let ba = b.intersection(&a).volume();
            prop_assert!((ab - ba).abs() <= 1e-9 * a.volume());
            let o = a.overlap(&b);
            prop_assert!((0.0..=1.0).contains(&o));
            // The intersection lies inside both frusta.
            for v in a.intersection(&b).faces.iter().flatten() {
                prop_assert!(a.contains(v) && b.contains(v));
            }
        }
    }
}
