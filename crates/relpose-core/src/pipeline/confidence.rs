//! The confidence of a pose: the probability that it is within 10 degrees of the truth
//! (the larger of ROE and RTE), a logistic model of what the estimate knows about itself.
//! The weights ([`confidence_fit`](super::confidence_fit)) are fitted by
//! `benches/confidence_calibration.py --fit` on real and synthetic scenes; that script also
//! measures the calibration with every scene held out of the fit (docs/RESULTS.md).

use super::confidence_fit::{CNN, CNN_METHOD, WITH_CNN, WITHOUT_CNN};
use super::intrinsics::IntrinsicsSource;
use super::two_stage::UNDETERMINED_CONFIDENCE;
use crate::pose::PoseDegeneracy;

/// The inputs of a pose from matches, in the order of the fitted weights (after the
/// intercept): ln(inliers), inliers / matches, LighterGlue's mean probability over the
/// inliers (0.5 without one), K unknown, degeneracy `focal_unknown`, degeneracy `planar`,
/// min(angle to the CNN's rotation, 45) / 15 (two-stage), and ln of the inliers' median
/// rotation-compensated parallax in degrees (at least 0.01; 1 where unknown): the smaller,
/// the less the translation direction is determined; ln of the standard deviations of the
/// rotation and of the translation direction in degrees (at least 0.001; 1 where unknown),
/// the flatness of the cost around the pose.
pub const MATCH_FEATURES: [&str; 10] = [
    "log_inliers",
    "inlier_ratio",
    "match_score",
    "k_unknown",
    "focal_unknown",
    "planar",
    "cnn_far",
    "log_parallax",
    "log_rotation_sigma",
    "log_translation_sigma",
];

/// What a pose from matches says about itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchEvidence {
    /// Inliers of the pose.
    pub inliers: usize,
    /// Putative matches it was solved from.
    pub matches: usize,
    /// LighterGlue's mean matching probability over the inliers.
    pub match_score: Option<f64>,
    /// Where K came from.
    pub intrinsics: IntrinsicsSource,
    /// What the matches leave undetermined.
    pub degeneracy: PoseDegeneracy,
    /// The angle between its rotation and the CNN's, degrees (two-stage).
    pub cnn_deg: Option<f64>,
    /// The inliers' median rotation-compensated parallax, degrees.
    pub parallax_deg: Option<f64>,
    /// Standard deviations of the rotation and the translation direction, degrees.
    pub sigmas_deg: Option<(f64, f64)>,
}

fn k_unknown(source: IntrinsicsSource) -> bool {
    matches!(
        source,
        IntrinsicsSource::SharedFocal
            | IntrinsicsSource::PriorFocal
            | IntrinsicsSource::CnnFocal
            | IntrinsicsSource::None
    )
}

fn logistic(weights: &[f64], features: &[f64]) -> f64 {
    let z = weights.first().copied().unwrap_or(0.0)
        + weights.iter().skip(1).zip(features).map(|(w, x)| w * x).sum::<f64>();
    1.0 / (1.0 + (-z).exp())
}

impl MatchEvidence {
    /// The model's inputs ([`MATCH_FEATURES`]).
    pub fn features(&self) -> [f64; 10] {
        let inliers = self.inliers.max(1) as f64;
        let matches = (self.matches as f64).max(inliers);
        [
            inliers.ln(),
            inliers / matches,
            self.match_score.unwrap_or(0.5),
            f64::from(u8::from(k_unknown(self.intrinsics))),
            f64::from(u8::from(self.degeneracy == PoseDegeneracy::FocalUnknown)),
            f64::from(u8::from(self.degeneracy == PoseDegeneracy::Planar)),
            self.cnn_deg.map_or(0.0, |d| d.min(45.0) / 15.0),
            self.parallax_deg.map_or(0.0, |p| p.max(0.01).ln()),
            self.sigmas_deg.map_or(0.0, |s| s.0.max(0.001).ln()),
            self.sigmas_deg.map_or(0.0, |s| s.1.max(0.001).ln()),
        ]
    }

    /// The probability that the pose is within 10 degrees; at most
    /// [`UNDETERMINED_CONFIDENCE`] for a pure rotation (its translation is arbitrary).
    pub fn confidence(&self) -> f64 {
        let weights: &[f64] = if self.cnn_deg.is_some() { &WITH_CNN } else { &WITHOUT_CNN };
        let p = logistic(weights, &self.features());
        if self.degeneracy == PoseDegeneracy::PureRotation {
            p.min(UNDETERMINED_CONFIDENCE)
        } else {
            p
        }
    }
}

/// The probability that the CNN's pose is within 10 degrees, where two-stage gives it (the
/// matches were weak): `k_unknown` when no K was known for the pair.
pub fn cnn_confidence(k_unknown: bool) -> f64 {
    logistic(&CNN, &[f64::from(u8::from(k_unknown))])
}

/// The probability that a pose of `--method cnn` (the CNN alone, on any pair) is within 10
/// degrees: how often it is on scenes the CNN never saw.
pub fn cnn_method_confidence() -> f64 {
    logistic(&CNN_METHOD, &[])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evidence(inliers: usize) -> MatchEvidence {
        MatchEvidence {
            inliers,
            matches: 2 * inliers,
            match_score: Some(0.7),
            intrinsics: IntrinsicsSource::PairList,
            degeneracy: PoseDegeneracy::None,
            cnn_deg: Some(1.0),
            parallax_deg: Some(3.0),
            sigmas_deg: Some((0.1, 0.5)),
        }
    }

    #[test]
    fn confidences_are_probabilities_of_the_fitted_logistic() {
        for n in [1, 5, 30, 300, 3000] {
            let e = evidence(n);
            let p = e.confidence();
            assert!((0.0..=1.0).contains(&p), "{n}: {p}");
            // the intercept plus the weighted features, through the logistic
            let z = WITH_CNN[0]
                + WITH_CNN[1..].iter().zip(e.features()).map(|(w, x)| w * x).sum::<f64>();
            assert!((p - 1.0 / (1.0 + (-z).exp())).abs() < 1e-12);
        }
        assert_eq!(WITH_CNN.len(), MATCH_FEATURES.len() + 1);
        assert_eq!(WITHOUT_CNN.len(), MATCH_FEATURES.len() + 1);
        // without a CNN (features) the other weights, which ignore the CNN's angle
        let alone = MatchEvidence { cnn_deg: None, ..evidence(100) };
        let z = WITHOUT_CNN[0]
            + WITHOUT_CNN[1..].iter().zip(alone.features()).map(|(w, x)| w * x).sum::<f64>();
        assert!((alone.confidence() - 1.0 / (1.0 + (-z).exp())).abs() < 1e-12);
        assert_eq!(WITHOUT_CNN[1 + 6], 0.0, "cnn_far is unused without a CNN");
        // a pure rotation keeps its cap
        let rotation = MatchEvidence { degeneracy: PoseDegeneracy::PureRotation, ..evidence(1000) };
        assert!(rotation.confidence() <= UNDETERMINED_CONFIDENCE);
        for k_unknown in [true, false] {
            assert!((0.0..=1.0).contains(&cnn_confidence(k_unknown)));
        }
        let alone = cnn_method_confidence();
        assert!((alone - 1.0 / (1.0 + (-CNN_METHOD[0]).exp())).abs() < 1e-12);
    }
}
