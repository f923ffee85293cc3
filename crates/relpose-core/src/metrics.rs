//! Pose-error metrics (ROE, RTE) and their summaries, as in Melekhov et al. 2017.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// The error a failed estimate counts as, in degrees (the worst possible angle).
pub const FAILURE_ERROR_DEG: f64 = 180.0;

/// The thresholds whose shares a summary reports, in degrees.
pub const THRESHOLDS_DEG: [f64; 4] = [5.0, 10.0, 20.0, 30.0];

/// Why a metric could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MetricsError {
    /// An input vector had zero length or a non-finite component.
    #[error("{what} must be finite and non-zero, got {values:?}")]
    InvalidInput {
        /// Which input.
        what: &'static str,
        /// Its values.
        values: Vec<f64>,
    },
    /// A summary or curve was asked of no errors.
    #[error("no errors to summarise")]
    Empty,
    /// The bins of a cumulative curve are not usable.
    #[error("cumulative curve with step {step_deg} and maximum {max_deg} degrees: {reason}")]
    InvalidCurve {
        /// The bin width asked for.
        step_deg: f64,
        /// The largest error asked for.
        max_deg: f64,
        /// What is wrong.
        reason: String,
    },
    /// A method's errors could not be summarised (no record with ground truth, say).
    #[error("summarising the {what} of {method}: {source}")]
    Summary {
        /// The method.
        method: String,
        /// `ROE` or `RTE`.
        what: &'static str,
        /// Why.
        #[source]
        source: Box<MetricsError>,
    },
    /// An error value was negative or not finite.
    #[error("error value {value} at index {index} is not an angle in [0, 180]")]
    InvalidError {
        /// Position in the input.
        index: usize,
        /// The value.
        value: f64,
    },
}

fn norm(v: &[f64]) -> f64 {
    crate::pose::safe_norm(v)
}

/// The input normalised by the core's one normalisation ([`crate::pose::normalized`]).
fn unit<const N: usize>(what: &'static str, v: [f64; N]) -> Result<[f64; N], MetricsError> {
    crate::pose::normalized(what, v)
        .map_err(|_| MetricsError::InvalidInput { what, values: v.to_vec() })
}

/// ROE: the angle of the rotation between two quaternions (w, x, y, z), in degrees.
///
/// Equal to `2 acos(|<q_est, q_gt>|)` for unit inputs, computed as
/// `2 atan2(|imag(q_est^-1 q_gt)|, |real(q_est^-1 q_gt)|)` so that it stays accurate near
/// 0 and 180 degrees. Inputs are normalised first (scaled before squaring, so any finite
/// quaternion of length at least [`crate::pose::MIN_NORM`] works); the sign of either is
/// irrelevant. A zero or non-finite input is an error, never a score.
pub fn rotation_error_deg(q_est: [f64; 4], q_gt: [f64; 4]) -> Result<f64, MetricsError> {
    let [aw, ax, ay, az] = unit("estimated quaternion", q_est)?;
    let [bw, bx, by, bz] = unit("ground-truth quaternion", q_gt)?;
    // Already unit length: no second normalisation.
    let a = UnitQuaternion::new_unchecked(Quaternion::new(aw, ax, ay, az));
    let b = UnitQuaternion::new_unchecked(Quaternion::new(bw, bx, by, bz));
    // The rotation between them; not `UnitQuaternion::angle`, whose `acos` loses accuracy
    // near 0 and 180 degrees.
    let d = a.inverse() * b;
    let imag = norm(d.imag().as_slice());
    Ok((2.0 * imag.atan2(d.w.abs())).to_degrees())
}

/// RTE: the angle between two translation directions, in degrees (`acos(<t_est, t_gt>)`).
///
/// Inputs are normalised first as in [`rotation_error_deg`]; computed as
/// `atan2(|a x b|, a . b)` for accuracy at 0 and 180.
pub fn translation_angle_error_deg(t_est: [f64; 3], t_gt: [f64; 3]) -> Result<f64, MetricsError> {
    let a = Vector3::from(unit("estimated translation", t_est)?);
    let b = Vector3::from(unit("ground-truth translation", t_gt)?);
    Ok(norm(a.cross(&b).as_slice()).atan2(a.dot(&b)).to_degrees())
}

/// The share of errors at or under a threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThresholdShare {
    /// Threshold in degrees.
    pub threshold_deg: f64,
    /// Share of errors `<= threshold_deg`, in [0, 1].
    pub share: f64,
}

/// Summary statistics of a set of angular errors in degrees. Serialised (docs/FORMATS.md
/// "Summary") with the shares as flat keys `under_5`, `under_10`, `under_20`, `under_30`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "ErrorSummaryJson", try_from = "ErrorSummaryJson")]
pub struct ErrorSummary {
    /// Number of errors.
    pub count: usize,
    /// Median.
    pub median_deg: f64,
    /// Mean.
    pub mean_deg: f64,
    /// 25th percentile.
    pub p25_deg: f64,
    /// 75th percentile.
    pub p75_deg: f64,
    /// 90th percentile.
    pub p90_deg: f64,
    /// Largest error.
    pub max_deg: f64,
    /// Shares under 5, 10, 20 and 30 degrees.
    pub under: Vec<ThresholdShare>,
}

/// [`ErrorSummary`] as serialised: the shares of [`THRESHOLDS_DEG`] as flat keys.
#[derive(Serialize, Deserialize)]
struct ErrorSummaryJson {
    count: usize,
    median_deg: f64,
    mean_deg: f64,
    p25_deg: f64,
    p75_deg: f64,
    p90_deg: f64,
    max_deg: f64,
    under_5: f64,
    under_10: f64,
    under_20: f64,
    under_30: f64,
}

impl From<ErrorSummary> for ErrorSummaryJson {
    fn from(s: ErrorSummary) -> Self {
        let share = |t: f64| s.share_under(t).unwrap_or(f64::NAN);
        Self {
            count: s.count,
            median_deg: s.median_deg,
            mean_deg: s.mean_deg,
            p25_deg: s.p25_deg,
            p75_deg: s.p75_deg,
            p90_deg: s.p90_deg,
            max_deg: s.max_deg,
            under_5: share(5.0),
            under_10: share(10.0),
            under_20: share(20.0),
            under_30: share(30.0),
        }
    }
}

impl TryFrom<ErrorSummaryJson> for ErrorSummary {
    type Error = String;

    fn try_from(j: ErrorSummaryJson) -> Result<Self, String> {
        let shares = [j.under_5, j.under_10, j.under_20, j.under_30];
        if let Some(bad) = shares.iter().find(|s| !(0.0..=1.0).contains(*s)) {
            return Err(format!("a share under a threshold must be in [0, 1], got {bad}"));
        }
        Ok(Self {
            count: j.count,
            median_deg: j.median_deg,
            mean_deg: j.mean_deg,
            p25_deg: j.p25_deg,
            p75_deg: j.p75_deg,
            p90_deg: j.p90_deg,
            max_deg: j.max_deg,
            under: THRESHOLDS_DEG
                .iter()
                .zip(shares)
                .map(|(&threshold_deg, share)| ThresholdShare { threshold_deg, share })
                .collect(),
        })
    }
}

fn validated_sorted(errors: &[f64]) -> Result<Vec<f64>, MetricsError> {
    if errors.is_empty() {
        return Err(MetricsError::Empty);
    }
    if let Some((index, &value)) =
        errors.iter().enumerate().find(|(_, e)| !(e.is_finite() && **e >= 0.0))
    {
        return Err(MetricsError::InvalidError { index, value });
    }
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    Ok(sorted)
}

/// Percentile `p` in [0, 100] of sorted data, with linear interpolation (numpy's default).
/// The thresholds of the pose AUC, degrees: AUC@5, AUC@10 and AUC@20, the field's standard.
pub const AUC_THRESHOLDS_DEG: [f64; 3] = [5.0, 10.0, 20.0];

/// The area under the cumulative curve of pose errors (each pair's max(ROE, RTE), failures as
/// 180 degrees) from 0 to `threshold_deg`, over `threshold_deg`: a share in [0, 1] (1 when every
/// error is 0). The curve goes from (0, 0) through (e_i, i / n) for the sorted errors, linear
/// between them and flat after the last error under the threshold, as in SuperGlue's
/// evaluation (`pose_auc`). `None` for no errors, a non-finite or negative
/// error, or a threshold that is not positive.
pub fn pose_auc(errors: &[f64], threshold_deg: f64) -> Option<f64> {
    if errors.is_empty()
        || !(threshold_deg > 0.0 && threshold_deg.is_finite())
        || errors.iter().any(|e| !(e.is_finite() && *e >= 0.0))
    {
        return None;
    }
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len() as f64;
    let (mut area, mut prev_e, mut prev_r) = (0.0, 0.0, 0.0);
    for (i, &e) in sorted.iter().enumerate() {
        if e > threshold_deg {
            break;
        }
        let r = (i + 1) as f64 / n;
        // linear from (prev_e, prev_r) to (e, r): a trapezoid
        area += 0.5 * (prev_r + r) * (e - prev_e);
        (prev_e, prev_r) = (e, r);
    }
    area += prev_r * (threshold_deg - prev_e);
    Some(area / threshold_deg)
}

fn percentile_sorted(sorted: &[f64], p: f64) -> f64 {
    let pos = (p / 100.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// The share of `sorted` errors that are `<= threshold`.
fn share_at_most(sorted: &[f64], threshold: f64) -> f64 {
    sorted.partition_point(|&e| e <= threshold) as f64 / sorted.len() as f64
}

impl ErrorSummary {
    /// Summarises errors in degrees (failures should already be counted as 180).
    pub fn from_errors(errors: &[f64]) -> Result<Self, MetricsError> {
        let sorted = validated_sorted(errors)?;
        Ok(Self {
            count: sorted.len(),
            median_deg: percentile_sorted(&sorted, 50.0),
            mean_deg: sorted.iter().sum::<f64>() / sorted.len() as f64,
            p25_deg: percentile_sorted(&sorted, 25.0),
            p75_deg: percentile_sorted(&sorted, 75.0),
            p90_deg: percentile_sorted(&sorted, 90.0),
            max_deg: sorted[sorted.len() - 1],
            under: THRESHOLDS_DEG
                .iter()
                .map(|&t| ThresholdShare { threshold_deg: t, share: share_at_most(&sorted, t) })
                .collect(),
        })
    }

    /// The share at or under `threshold_deg`, if it is one of [`THRESHOLDS_DEG`].
    pub fn share_under(&self, threshold_deg: f64) -> Option<f64> {
        self.under.iter().find(|s| s.threshold_deg == threshold_deg).map(|s| s.share)
    }
}

/// A percentile in [0, 100] of errors, linearly interpolated.
pub fn percentile(errors: &[f64], p: f64) -> Result<f64, MetricsError> {
    let sorted = validated_sorted(errors)?;
    Ok(percentile_sorted(&sorted, p.clamp(0.0, 100.0)))
}

/// One point of a normalised cumulative histogram.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// Upper edge of the bin, in degrees.
    pub error_deg: f64,
    /// Share of errors `<= error_deg`, in [0, 1].
    pub share: f64,
}

/// The most bins [`cumulative_curve`] makes.
pub const MAX_CURVE_BINS: usize = 100_000;

/// Checks the bins of a cumulative curve: `step_deg` and `max_deg` finite and positive, at
/// most [`MAX_CURVE_BINS`] bins. Returns the number of bins.
pub fn curve_bins(step_deg: f64, max_deg: f64) -> Result<usize, MetricsError> {
    let invalid = |reason: String| MetricsError::InvalidCurve { step_deg, max_deg, reason };
    if !(step_deg.is_finite() && step_deg > 0.0) {
        return Err(invalid("the step must be a finite number > 0".into()));
    }
    if !(max_deg.is_finite() && max_deg > 0.0) {
        return Err(invalid("the maximum must be a finite number > 0".into()));
    }
    let bins = (max_deg / step_deg).ceil();
    if !(bins <= MAX_CURVE_BINS as f64) {
        return Err(invalid(format!("{bins} bins exceed the {MAX_CURVE_BINS} supported")));
    }
    Ok((bins as usize).max(1))
}

/// The normalised cumulative histogram of the paper's figures: for bin edges
/// `0, step, 2 step, ..., max_deg`, the share of errors at or under each edge. The bins are
/// checked by [`curve_bins`].
pub fn cumulative_curve(
    errors: &[f64],
    step_deg: f64,
    max_deg: f64,
) -> Result<Vec<CurvePoint>, MetricsError> {
    let bins = curve_bins(step_deg, max_deg)?;
    let sorted = validated_sorted(errors)?;
    Ok((0..=bins)
        .map(|i| {
            let edge = (i as f64 * step_deg).min(max_deg);
            CurvePoint { error_deg: edge, share: share_at_most(&sorted, edge) }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_auc_is_the_area_under_the_linear_recall_curve() {
        // (0,0) -> (1,1/3) -> (2,2/3), flat to 5: 1/6 + 1/2 + 2 = 8/3 over 5
        approx::assert_relative_eq!(pose_auc(&[30.0, 2.0, 1.0], 5.0).unwrap(), 8.0 / 15.0);
        assert_eq!(pose_auc(&[0.0, 0.0], 10.0), Some(1.0));
        assert_eq!(pose_auc(&[180.0, 25.0], 20.0), Some(0.0));
        // one error at the threshold adds a trapezoid reaching it
        approx::assert_relative_eq!(pose_auc(&[10.0], 10.0).unwrap(), 0.5);
        for bad in [&[][..], &[f64::NAN], &[-1.0]] {
            assert_eq!(pose_auc(bad, 5.0), None);
        }
        assert_eq!(pose_auc(&[1.0], 0.0), None);
    }
    use approx::assert_relative_eq;
    use nalgebra::{UnitQuaternion, Vector3};
    use proptest::prelude::*;

    fn q(axis_angle: [f64; 3]) -> [f64; 4] {
        let q = UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle));
        [q.w, q.i, q.j, q.k]
    }

    #[test]
    fn rotation_error_known_values() {
        let id = [1.0, 0.0, 0.0, 0.0];
        assert_eq!(rotation_error_deg(id, id).unwrap(), 0.0);
        assert_relative_eq!(
            rotation_error_deg(id, q([0.0, 0.0, 0.5f64.to_radians()])).unwrap(),
            0.5,
            epsilon = 1e-10
        );
        assert_relative_eq!(
            rotation_error_deg(id, [0.0, 1.0, 0.0, 0.0]).unwrap(),
            180.0,
            epsilon = 1e-12
        );
        // Tiny angles stay accurate where acos would round to zero.
        let tiny = rotation_error_deg(id, q([1e-9, 0.0, 0.0])).unwrap();
        assert_relative_eq!(tiny, 1e-9f64.to_degrees(), max_relative = 1e-6);
        // Sign of the quaternion does not matter.
        let a = q([0.1, 0.2, 0.3]);
        assert!(rotation_error_deg(a, a.map(|x| -x)).unwrap() < 1e-12);
        assert!(rotation_error_deg([0.0; 4], id).is_err());
        assert!(rotation_error_deg([f64::NAN, 0.0, 0.0, 0.0], id).is_err());
    }

    #[test]
    fn huge_inputs_are_scaled_not_overflowed() {
        let id = [1.0, 0.0, 0.0, 0.0];
        // |q|^2 overflows for these; the angle is 90 degrees, not 0.
        assert_relative_eq!(rotation_error_deg(id, [1e200, 1e200, 0.0, 0.0]).unwrap(), 90.0);
        assert_relative_eq!(rotation_error_deg([1e308, 1e308, 0.0, 0.0], id).unwrap(), 90.0);
        // The same angle between these two, whatever the scale of the truth.
        let est = q([0.0, 0.0, 0.1]);
        let truth = rotation_error_deg(est, [1.0, 1.0, 0.0, 0.0]).unwrap();
        assert_relative_eq!(rotation_error_deg(est, [1e308, 1e308, 0.0, 0.0]).unwrap(), truth);
        assert!((truth - 90.0).abs() < 5.0, "{truth}");
        assert_relative_eq!(
            translation_angle_error_deg([1e300, 0.0, 0.0], [0.0, 1e300, 1e-300]).unwrap(),
            90.0
        );
        // Zero ground truth is an error naming it.
        let e = rotation_error_deg(id, [0.0; 4]).unwrap_err();
        assert!(e.to_string().contains("ground-truth quaternion"), "{e}");
    }

    #[test]
    fn translation_error_known_values() {
        assert_eq!(translation_angle_error_deg([1.0, 0.0, 0.0], [2.0, 0.0, 0.0]).unwrap(), 0.0);
        assert_relative_eq!(
            translation_angle_error_deg([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]).unwrap(),
            90.0
        );
        assert_relative_eq!(
            translation_angle_error_deg([1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]).unwrap(),
            180.0
        );
        let tiny = translation_angle_error_deg([1.0, 0.0, 0.0], [1.0, 1e-10, 0.0]).unwrap();
        assert_relative_eq!(tiny, 1e-10f64.to_degrees(), max_relative = 1e-6);
        assert!(translation_angle_error_deg([0.0; 3], [1.0, 0.0, 0.0]).is_err());
    }

    #[test]
    fn summary_known_values() {
        let s = ErrorSummary::from_errors(&[1.0, 3.0, 8.0, 15.0, 25.0, 180.0]).unwrap();
        assert_eq!(s.count, 6);
        assert_relative_eq!(s.median_deg, 11.5);
        assert_relative_eq!(s.mean_deg, 232.0 / 6.0);
        assert_eq!(s.share_under(5.0), Some(2.0 / 6.0));
        assert_eq!(s.share_under(10.0), Some(3.0 / 6.0));
        assert_eq!(s.share_under(30.0), Some(5.0 / 6.0));
        assert_eq!(s.max_deg, 180.0);
        assert_eq!(ErrorSummary::from_errors(&[]), Err(MetricsError::Empty));
        assert!(matches!(
            ErrorSummary::from_errors(&[1.0, f64::NAN]),
            Err(MetricsError::InvalidError { index: 1, .. })
        ));
    }

    #[test]
    fn curve_is_cumulative_and_normalised() {
        let c = cumulative_curve(&[0.5, 1.5, 1.5, 9.0], 1.0, 10.0).unwrap();
        assert_eq!(c.len(), 11);
        assert_eq!(c[0], CurvePoint { error_deg: 0.0, share: 0.0 });
        assert_eq!(c[1].share, 0.25);
        assert_eq!(c[2].share, 0.75);
        assert_eq!(c[10].share, 1.0);
        // The last edge is max_deg even when the step does not divide it.
        let c = cumulative_curve(&[0.5], 0.3, 1.0).unwrap();
        assert_eq!(c.len(), 5);
        assert_eq!(c[4].error_deg, 1.0);
    }

    #[test]
    fn curve_bins_are_validated() {
        let e = [1.0, 2.0];
        for (step, max) in [
            (0.5, f64::INFINITY),
            (0.5, f64::NAN),
            (0.5, 0.0),
            (0.5, -1.0),
            (0.0, 10.0),
            (-1.0, 10.0),
            (f64::NAN, 10.0),
            (1e-300, 180.0),
            (0.001, 1e300),
        ] {
            let r = cumulative_curve(&e, step, max);
            assert!(matches!(r, Err(MetricsError::InvalidCurve { .. })), "{step} {max}: {r:?}");
        }
        assert_eq!(curve_bins(0.5, 180.0), Ok(360));
        assert_eq!(curve_bins(1.0, MAX_CURVE_BINS as f64), Ok(MAX_CURVE_BINS));
        assert!(curve_bins(1.0, MAX_CURVE_BINS as f64 + 1.0).is_err());
    }

    proptest! {
        #[test]
        fn rotation_error_is_symmetric(a in prop::array::uniform3(-3.0f64..3.0), b in prop::array::uniform3(-3.0f64..3.0)) {
            let (qa, qb) = (q(a), q(b));
            let ab = rotation_error_deg(qa, qb).unwrap();
            let ba = rotation_error_deg(qb, qa).unwrap();
            prop_assert!((ab - ba).abs() < 1e-9);
            prop_assert!((0.0..=180.0).contains(&ab));
            // Matches the definition 2 acos |<qa, qb>|.
            let dot: f64 = qa.iter().zip(qb.iter()).map(|(x, y)| x * y).sum();
            let def = 2.0 * dot.abs().min(1.0).acos().to_degrees();
            prop_assert!((ab - def).abs() < 1e-5);
        }

        #[test]
        fn translation_error_is_symmetric(a in prop::array::uniform3(-1.0f64..1.0), b in prop::array::uniform3(-1.0f64..1.0)) {
            prop_assume!(norm(&a) > 1e-3 && norm(&b) > 1e-3);
            let ab = translation_angle_error_deg(a, b).unwrap();
            let ba = translation_angle_error_deg(b, a).unwrap();
            prop_assert!((ab - ba).abs() < 1e-9);
            prop_assert!((0.0..=180.0).contains(&ab));
        }
    }
}
