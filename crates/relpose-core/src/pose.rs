//! Rigid poses and relative poses in the project convention.
//!
//! A [`Pose`] maps world to camera coordinates, `x_cam = R x_world + t`. The relative pose
//! of a pair (1, 2) is the pose of camera 2 in the frame of camera 1: `x_2 = R x_1 + t` with
//! `R = R2 R1^T` and `t = t2 - R t1`. A [`RelativePose`] keeps that rotation and the unit
//! direction of `t` (monocular relative pose has no scale).

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Quaternion, Rotation3, Unit, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Tolerance for orthonormality checks of user-given rotation matrices.
const ROTATION_TOLERANCE: f64 = 1e-6;

/// A geometric input that was degenerate or not finite.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GeometryError {
    /// A vector or quaternion had a non-finite component.
    #[error("{what} has a non-finite component: {values:?}")]
    NonFinite {
        /// What was being built.
        what: &'static str,
        /// The offending values.
        values: Vec<f64>,
    },
    /// A vector or quaternion that must be normalised had (nearly) zero length.
    #[error(
        "{what} {values:?} has length {length:e}, too short to have a direction (the least \
         normalised is {MIN_NORM:e})"
    )]
    ZeroLength {
        /// What was being built.
        what: &'static str,
        /// Its length.
        length: f64,
        /// The offending values.
        values: Vec<f64>,
    },
    /// A matrix that must be a rotation was not orthonormal with determinant +1.
    #[error("not a rotation matrix (|R^T R - I| = {orthogonality_error:.3e}, det = {det:.6})")]
    NotARotation {
        /// Frobenius norm of `R^T R - I`.
        orthogonality_error: f64,
        /// Determinant of the matrix.
        det: f64,
    },
}

fn check_finite(what: &'static str, values: &[f64]) -> Result<(), GeometryError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(GeometryError::NonFinite { what, values: values.to_vec() })
    }
}

/// Vectors shorter than this cannot be normalised (their direction is rounding noise).
pub const MIN_NORM: f64 = 1e-12;

/// The Euclidean norm without overflow or underflow: `m |v / m|` with `m = max |v_i|`.
pub fn safe_norm(values: &[f64]) -> f64 {
    let m = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    m * values.iter().map(|v| (v / m) * (v / m)).sum::<f64>().sqrt()
}

/// `raw / |raw|`: scaled before squaring, so that any finite vector of length at least
/// [`MIN_NORM`] is normalised exactly (`[1e308, 1e308, 0]` too). Errors on a non-finite
/// component or a shorter vector. The one normalisation every quaternion and translation
/// direction of relpose goes through (metrics, records, network outputs).
pub fn normalized<const N: usize>(
    what: &'static str,
    raw: [f64; N],
) -> Result<[f64; N], GeometryError> {
    check_finite(what, &raw)?;
    let norm = safe_norm(&raw);
    if !(norm >= MIN_NORM) {
        return Err(GeometryError::ZeroLength { what, length: norm, values: raw.to_vec() });
    }
    let m = raw.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let scaled = raw.map(|v| v / m);
    let n = safe_norm(&scaled);
    Ok(scaled.map(|v| v / n))
}

/// Normalises a raw 4-vector (w, x, y, z) to a unit quaternion with `w >= 0`.
///
/// This is how network outputs become rotations. Errors on non-finite or zero input.
pub fn unit_quaternion_from_wxyz(raw: [f64; 4]) -> Result<UnitQuaternion<f64>, GeometryError> {
    let q = normalized("quaternion", raw)?;
    Ok(canonical(UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]))))
}

/// Normalises a raw 3-vector to a unit direction. Errors on non-finite or zero input.
pub fn unit_direction(raw: [f64; 3]) -> Result<Unit<Vector3<f64>>, GeometryError> {
    let v = normalized("translation direction", raw)?;
    Ok(Unit::new_unchecked(Vector3::from(v)))
}

/// Flips the sign of a unit quaternion so that `w >= 0` (both signs are the same rotation).
pub fn canonical(q: UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    if q.w < 0.0 { UnitQuaternion::new_unchecked(-q.into_inner()) } else { q }
}

/// The (w, x, y, z) components of a unit quaternion, sign fixed to `w >= 0`.
pub fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    let q = canonical(*q);
    [q.w, q.i, q.j, q.k]
}

/// Checks that a 3x3 matrix is a rotation and returns it as one.
pub fn rotation_from_matrix(m: &Matrix3<f64>) -> Result<Rotation3<f64>, GeometryError> {
    check_finite("rotation matrix", m.as_slice())?;
    let orthogonality_error = (m.transpose() * m - Matrix3::identity()).norm();
    let det = m.determinant();
    if orthogonality_error > ROTATION_TOLERANCE.sqrt()
        || (det - 1.0).abs() > ROTATION_TOLERANCE.sqrt()
    {
        return Err(GeometryError::NotARotation { orthogonality_error, det });
    }
    // Re-orthonormalise to remove the small error that text files carry.
    Ok(Rotation3::from_matrix_eps(m, 1e-12, 100, Rotation3::identity()))
}

/// A rigid world-to-camera transform: `x_cam = R x_world + t`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// The rotation R.
    pub rotation: UnitQuaternion<f64>,
    /// The translation t.
    pub translation: Vector3<f64>,
}

impl Default for Pose {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose {
    /// The identity transform.
    pub fn identity() -> Self {
        Self { rotation: UnitQuaternion::identity(), translation: Vector3::zeros() }
    }

    /// A pose from a rotation and a translation.
    pub fn new(rotation: UnitQuaternion<f64>, translation: Vector3<f64>) -> Self {
        Self { rotation, translation }
    }

    /// A pose from a rotation matrix (checked) and a translation.
    pub fn from_rt(r: &Matrix3<f64>, t: &Vector3<f64>) -> Result<Self, GeometryError> {
        check_finite("translation", t.as_slice())?;
        let rotation = rotation_from_matrix(r)?;
        Ok(Self { rotation: UnitQuaternion::from_rotation_matrix(&rotation), translation: *t })
    }

    /// A pose from a 3x4 matrix `[R | t]`.
    pub fn from_matrix3x4(m: &Matrix3x4<f64>) -> Result<Self, GeometryError> {
        let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let t: Vector3<f64> = m.column(3).into_owned();
        Self::from_rt(&r, &t)
    }

    /// A pose from a 4x4 homogeneous matrix whose last row is (0, 0, 0, 1).
    pub fn from_matrix4(m: &Matrix4<f64>) -> Result<Self, GeometryError> {
        check_finite("pose matrix", m.as_slice())?;
        let m34: Matrix3x4<f64> = m.fixed_view::<3, 4>(0, 0).into_owned();
        Self::from_matrix3x4(&m34)
    }

    /// The pose of a camera with centre `c` and rotation `R`: `t = -R c`.
    pub fn from_center(rotation: UnitQuaternion<f64>, center: &Vector3<f64>) -> Self {
        Self { rotation, translation: -(rotation * center) }
    }

    /// The rotation matrix R.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// The 3x4 matrix `[R | t]`.
    pub fn matrix3x4(&self) -> Matrix3x4<f64> {
        let mut m = Matrix3x4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation_matrix());
        m.set_column(3, &self.translation);
        m
    }

    /// The 4x4 homogeneous matrix.
    pub fn matrix4(&self) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 4>(0, 0).copy_from(&self.matrix3x4());
        m
    }

    /// Maps a point: `R x + t`.
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * x + self.translation
    }

    /// The inverse transform: `(R^T, -R^T t)`.
    pub fn inverse(&self) -> Self {
        let r_inv = self.rotation.inverse();
        Self { rotation: r_inv, translation: -(r_inv * self.translation) }
    }

    /// `self ∘ other`: first `other`, then `self` (`x -> R_s (R_o x + t_o) + t_s`).
    pub fn compose(&self, other: &Pose) -> Self {
        Self {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// The camera centre in world coordinates, `c = -R^T t`.
    pub fn center(&self) -> Vector3<f64> {
        -(self.rotation.inverse() * self.translation)
    }

    /// The relative transform from camera `self` (1) to camera `other` (2):
    /// `R = R2 R1^T`, `t = t2 - R t1`, with metric translation.
    pub fn relative_to(&self, other: &Pose) -> Pose {
        other.compose(&self.inverse())
    }
}

/// A relative pose with unit translation direction: `x_2 = R x_1 + t`, `|t| = 1`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelativePose {
    /// The relative rotation R (from camera 1 to camera 2).
    pub rotation: UnitQuaternion<f64>,
    /// The unit translation direction t.
    pub direction: Unit<Vector3<f64>>,
}

impl RelativePose {
    /// A relative pose from a rotation and a (not necessarily unit) translation.
    pub fn new(
        rotation: UnitQuaternion<f64>,
        translation: &Vector3<f64>,
    ) -> Result<Self, GeometryError> {
        Ok(Self {
            rotation: canonical(rotation),
            direction: unit_direction([translation.x, translation.y, translation.z])?,
        })
    }

    /// The relative pose from camera 1 to camera 2; errors if the two centres coincide.
    pub fn between(pose1: &Pose, pose2: &Pose) -> Result<Self, GeometryError> {
        let rel = pose1.relative_to(pose2);
        Self::new(rel.rotation, &rel.translation)
    }

    /// Normalises raw network outputs: a quaternion (w, x, y, z) and a translation 3-vector.
    pub fn from_raw(q_wxyz: [f64; 4], t: [f64; 3]) -> Result<Self, GeometryError> {
        Ok(Self { rotation: unit_quaternion_from_wxyz(q_wxyz)?, direction: unit_direction(t)? })
    }

    /// A relative pose from a rotation matrix (checked) and a translation.
    pub fn from_rt(r: &Matrix3<f64>, t: &Vector3<f64>) -> Result<Self, GeometryError> {
        let rotation = rotation_from_matrix(r)?;
        Self::new(UnitQuaternion::from_rotation_matrix(&rotation), t)
    }

    /// The quaternion (w, x, y, z) with `w >= 0`.
    pub fn q_wxyz(&self) -> [f64; 4] {
        wxyz(&self.rotation)
    }

    /// The unit translation (x, y, z).
    pub fn t(&self) -> [f64; 3] {
        [self.direction.x, self.direction.y, self.direction.z]
    }

    /// The rotation matrix R.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// The 4x4 matrix `[R | t; 0 1]` with unit t.
    pub fn matrix4(&self) -> Matrix4<f64> {
        Pose::new(self.rotation, self.direction.into_inner()).matrix4()
    }

    /// The rotation angle in degrees, in [0, 180].
    pub fn rotation_angle_deg(&self) -> f64 {
        self.rotation.angle().to_degrees()
    }

    /// The pose from camera 2 to camera 1: `(R^T, -R^T t)`, still with unit t.
    pub fn inverse(&self) -> Self {
        let r_inv = self.rotation.inverse();
        Self {
            rotation: canonical(r_inv),
            direction: Unit::new_unchecked(-(r_inv * self.direction.into_inner())),
        }
    }

    /// `self ∘ other` (first `other`, 1 -> 2, then `self`, 2 -> 3), treating both unit
    /// translations as equal in length; the result is normalised again. Errors when the
    /// composed translation vanishes (the two motions cancel).
    pub fn compose(&self, other: &RelativePose) -> Result<Self, GeometryError> {
        let p = Pose::new(self.rotation, self.direction.into_inner())
            .compose(&Pose::new(other.rotation, other.direction.into_inner()));
        Self::new(p.rotation, &p.translation)
    }
}

/// What the matches leave undetermined in a relative pose estimated from matches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoseDegeneracy {
    /// The matches determine the pose.
    None,
    /// A homography explains the inliers (a dominant plane) but they have parallax: the
    /// pose is still determined with intrinsics.
    Planar,
    /// The rotation alone explains the inliers (identical images, a pure rotation, a tiny
    /// baseline): the rotation is determined, the translation direction is not.
    PureRotation,
    /// Solved without intrinsics, and the matches support focal lengths a factor of two or
    /// more apart: the focal length, hence the rotation angle, was chosen, not measured.
    FocalUnknown,
    /// Too few inliers to check.
    NotChecked,
}

impl PoseDegeneracy {
    /// Every value, in [`Self::name`] order of the docs.
    pub const ALL: [Self; 5] =
        [Self::None, Self::Planar, Self::PureRotation, Self::FocalUnknown, Self::NotChecked];

    /// The degeneracy a record names (its `degeneracy` field), if it names one.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|d| d.name() == name)
    }

    /// `none`, `planar`, `pure_rotation`, `focal_unknown` or `not_checked`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::None => "none",
            Self::Planar => "planar",
            Self::PureRotation => "pure_rotation",
            Self::FocalUnknown => "focal_unknown",
            Self::NotChecked => "not_checked",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn arb_pose() -> impl Strategy<Value = Pose> {
        (prop::array::uniform3(-3.0f64..3.0), prop::array::uniform3(-10.0f64..10.0)).prop_map(
            |(axis_angle, t)| {
                Pose::new(
                    UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle)),
                    Vector3::from(t),
                )
            },
        )
    }

    #[test]
    fn relative_pose_matches_the_convention() {
        let p1 = Pose::new(
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let p2 = Pose::new(
            UnitQuaternion::from_euler_angles(-0.3, 0.2, 0.05),
            Vector3::new(-1.0, 0.5, 2.0),
        );
        let rel = p1.relative_to(&p2);
        let r_expected = p2.rotation_matrix() * p1.rotation_matrix().transpose();
        let t_expected = p2.translation - r_expected * p1.translation;
        assert_relative_eq!(rel.rotation_matrix(), r_expected, epsilon = 1e-12);
        assert_relative_eq!(rel.translation, t_expected, epsilon = 1e-12);
        // A world point seen by camera 1 maps to camera 2's coordinates.
        let x = Vector3::new(0.3, -0.7, 5.0);
        assert_relative_eq!(rel.apply(&p1.apply(&x)), p2.apply(&x), epsilon = 1e-12);
    }

    #[test]
    fn raw_outputs_are_normalised() {
        let rp = RelativePose::from_raw([-2.0, 0.0, 0.0, 0.0], [0.0, 0.0, 5.0]).unwrap();
        assert_eq!(rp.q_wxyz(), [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(rp.t(), [0.0, 0.0, 1.0]);
        assert!(matches!(
            RelativePose::from_raw([0.0; 4], [1.0, 0.0, 0.0]),
            Err(GeometryError::ZeroLength { what: "quaternion", .. })
        ));
        assert!(matches!(
            RelativePose::from_raw([1.0, 0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0]),
            Err(GeometryError::NonFinite { .. })
        ));
        assert!(RelativePose::from_raw([1.0, 0.0, 0.0, 0.0], [0.0; 3]).is_err());
    }

    #[test]
    fn huge_and_tiny_inputs_normalise_without_overflow() {
        // Squaring 1e308 overflows; scaling first keeps the direction.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = unit_quaternion_from_wxyz([1e308, 1e308, 0.0, 0.0]).unwrap();
        assert_relative_eq!(wxyz(&q)[0], h, epsilon = 1e-15);
        assert_relative_eq!(wxyz(&q)[1], h, epsilon = 1e-15);
        assert_relative_eq!(q.angle().to_degrees(), 90.0, epsilon = 1e-9);
        let t = unit_direction([-1e200, 0.0, 1e200]).unwrap();
        assert_relative_eq!(t.into_inner(), Vector3::new(-h, 0.0, h), epsilon = 1e-15);
        let small = normalized("v", [3e-10, 4e-10]).unwrap();
        assert_relative_eq!(small[0], 0.6, epsilon = 1e-15);
        assert_relative_eq!(small[1], 0.8, epsilon = 1e-15);
        assert!(matches!(normalized("v", [1e-13, 0.0]), Err(GeometryError::ZeroLength { .. })));
        let msg = normalized("quaternion", [1e-300; 4]).unwrap_err().to_string();
        assert!(msg.contains("has length 2e-300, too short"), "{msg}");
        assert!(normalized("v", [f64::INFINITY, 0.0]).is_err());
        assert_eq!(safe_norm(&[1e300, 1e300]), 1e300 * 2f64.sqrt());
        assert_eq!(safe_norm(&[0.0, 0.0]), 0.0);
    }

    #[test]
    fn non_rotation_matrices_are_rejected() {
        let m = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0);
        assert!(matches!(rotation_from_matrix(&m), Err(GeometryError::NotARotation { .. })));
        assert!(rotation_from_matrix(&(Matrix3::identity() * 2.0)).is_err());
    }

    #[test]
    fn coincident_centres_have_no_direction() {
        let p = Pose::new(
            UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            Vector3::new(1.0, 0.0, 0.0),
        );
        assert!(RelativePose::between(&p, &p).is_err());
    }

    proptest! {
        #[test]
        fn inverse_composes_to_identity(p in arb_pose()) {
            let id = p.inverse().compose(&p);
            prop_assert!(id.rotation.angle() < 1e-9);
            prop_assert!(id.translation.norm() < 1e-9);
            let id2 = p.compose(&p.inverse());
            prop_assert!(id2.translation.norm() < 1e-9);
        }

        #[test]
        fn relative_poses_chain(p1 in arb_pose(), p2 in arb_pose(), p3 in arb_pose()) {
            let r12 = p1.relative_to(&p2);
            let r23 = p2.relative_to(&p3);
            let r13 = p1.relative_to(&p3);
            let chained = r23.compose(&r12);
            prop_assert!(chained.rotation.angle_to(&r13.rotation) < 1e-9);
            prop_assert!((chained.translation - r13.translation).norm() < 1e-8);
        }

        #[test]
        fn centre_is_fixed_point_of_inverse(p in arb_pose()) {
            prop_assert!(p.apply(&p.center()).norm() < 1e-9);
        }

        #[test]
        fn relative_inverse_swaps_cameras(p1 in arb_pose(), p2 in arb_pose()) {
            prop_assume!((p1.center() - p2.center()).norm() > 1e-3);
            let a = RelativePose::between(&p1, &p2).unwrap();
            let b = RelativePose::between(&p2, &p1).unwrap();
            let inv = a.inverse();
            prop_assert!(inv.rotation.angle_to(&b.rotation) < 1e-9);
            prop_assert!((inv.direction.into_inner() - b.direction.into_inner()).norm() < 1e-9);
            prop_assert!(a.q_wxyz()[0] >= 0.0);
        }

        #[test]
        fn matrix_round_trip(p in arb_pose()) {
            let back = Pose::from_matrix4(&p.matrix4()).unwrap();
            prop_assert!(back.rotation.angle_to(&p.rotation) < 1e-9);
            prop_assert!((back.translation - p.translation).norm() < 1e-9);
            let q = wxyz(&p.rotation);
            let back_q = unit_quaternion_from_wxyz(q).unwrap();
            prop_assert!(back_q.angle_to(&p.rotation) < 1e-12);
        }
    }
}
