//! What the methods of `relpose infer/eval --method` are and how they are set: [`Method`],
//! [`Matcher`], [`EstimateSource`], [`TwoStageOptions`] with their defaults, and the
//! [`Networks`] and [`MethodOptions`] a run is given ([`super::two_stage`] runs one pair,
//! [`super::feature_cache`] a pair list).

use std::path::{Path, PathBuf};
use std::str::FromStr;

use super::EstimateError;
use super::intrinsics::IntrinsicsOptions;
use crate::camera::ImageSize;
use crate::features::{
    FeatureError, LighterGlue, LighterGlueOptions, MatchOptions, XFeat, XFeatOptions,
};
use crate::geometry::RansacOptions;
use crate::model::{Model, ModelOptions};

/// Which estimator a pair list runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// The Siamese CNN alone.
    Cnn,
    /// XFeat matches and the robust solver (no CNN).
    Features,
    /// The CNN's pose as the prior of matching and solving, the CNN where matching fails.
    TwoStage,
}

impl Method {
    /// The name on the command line and in the records (`cnn`, `features`, `two-stage`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Cnn => "cnn",
            Self::Features => "features",
            Self::TwoStage => "two-stage",
        }
    }
}

impl FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "cnn" => Ok(Self::Cnn),
            "features" => Ok(Self::Features),
            "two-stage" | "two_stage" => Ok(Self::TwoStage),
            other => Err(format!("unknown method {other:?}; expected cnn, features or two-stage")),
        }
    }
}

/// How the features of a pair are matched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Matcher {
    /// Mutual nearest neighbours of the descriptors (XFeat's `match`).
    Mnn,
    /// LighterGlue, XFeat's learned matcher (the default).
    #[default]
    LighterGlue,
}

impl Matcher {
    /// The name on the command line (`mnn`, `lighterglue`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Mnn => "mnn",
            Self::LighterGlue => "lighterglue",
        }
    }
}

impl FromStr for Matcher {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "mnn" => Ok(Self::Mnn),
            "lighterglue" | "lg" => Ok(Self::LighterGlue),
            other => Err(format!("unknown matcher {other:?}; expected mnn or lighterglue")),
        }
    }
}

/// Where an estimate's pose came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimateSource {
    /// Feature matches and the robust solver (with the CNN prior in two-stage).
    Matches,
    /// The CNN.
    Cnn,
}

impl EstimateSource {
    /// `matches` or `cnn`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Matches => "matches",
            Self::Cnn => "cnn",
        }
    }
}

/// XFeat keypoints per image matched first by `features` and `two-stage`: twice 1024 halves
/// the median ROE on outdoor photographs for about a quarter more time a pair
/// (benches/README.md, "Keypoints of the first matching").
pub const DEFAULT_KEYPOINTS: usize = 2048;

/// XFeat keypoints per image matched when the first [`DEFAULT_KEYPOINTS`] give a weak pose
/// (fewer than [`TwoStageOptions::guided_below`] inliers): wide baselines and little
/// texture need more (docs/RESULTS.md, two-stage).
pub const DEFAULT_MAX_KEYPOINTS: usize = 4096;

/// XFeat's working resolution in `features` and `two-stage`: images whose longer side exceeds
/// this many pixels are downscaled for detection (keypoints are scaled back to the stored
/// image, and the solver's inlier threshold with them). Every image of the measured sets is
/// at most 1536 pixels wide, so none is affected; a 4608x3072 photograph takes 29 s and
/// 3.5 GB through the full-resolution pipeline (docs/RESULTS.md, two-stage).
pub const DEFAULT_MAX_SIDE: u32 = 1600;

/// [`TwoStageOptions::feature_cache_bytes`]'s default, 4 GiB: about 3,900 images at 4096
/// keypoints (1.1 MB each).
pub const DEFAULT_FEATURE_CACHE_BYTES: usize = 4 << 30;

/// Options of the `features` and `two-stage` methods. Defaults, and how they were chosen:
/// docs/RESULTS.md (two-stage).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoStageOptions {
    /// The matcher of plain (unguided) matching.
    pub matcher: Matcher,
    /// Keypoints per image of the first plain matching (the best scored of the image's).
    pub keypoints: usize,
    /// Keypoints per image of a second plain matching when the first gives fewer than
    /// [`Self::guided_below`] inliers (no second matching when not above `keypoints`). The
    /// features are detected once, with this many.
    pub max_keypoints: usize,
    /// The most memory the feature cache of a pair list takes, bytes: beyond it the list is
    /// run in stretches of consecutive pairs, each stretch's images detected anew
    /// ([`Self::cached_images`]).
    pub feature_cache_bytes: usize,
    /// XFeat's working resolution: the longest image side features are detected at (`None`:
    /// the stored size). The inlier threshold of [`Self::ransac`] grows by the same factor.
    pub max_side: Option<u32>,
    /// LighterGlue's match threshold (with [`Matcher::LighterGlue`]).
    pub lighterglue: LighterGlueOptions,
    /// Mutual-nearest-neighbour matching (as XFeat's `match_xfeat`): plain matching with
    /// [`Matcher::Mnn`], and the CNN-guided re-matching with either matcher (LighterGlue
    /// cannot be restricted to candidate pairs).
    pub matching: MatchOptions,
    /// The robust solver (inlier threshold in pixels of the stored images).
    pub ransac: RansacOptions,
    /// The CNN prior's angular sigma, degrees.
    pub prior_sigma_deg: f64,
    /// Fewer inliers than this and a pose from matches is never returned: the CNN's instead
    /// (two-stage), a failed pair (features); 0 (the default) asks for nothing
    /// (`--min-inliers`).
    pub required_inliers: usize,
    /// A pose from LighterGlue matches whose inliers' mean matching probability is below
    /// this is weak: it gets the second matching (not the CNN's guide). On shading without texture LighterGlue finds 30-200 consistent
    /// matches at probabilities of 0.2-0.45 that give wrong poses; on texture, 0.5-0.95
    /// (docs/RESULTS.md, two-stage). 0 turns the test off; not used with [`Matcher::Mnn`]
    /// (its scores are cosine similarities).
    pub min_match_score: f64,
    /// Plain matching with fewer inliers than this is matched again with every keypoint (as
    /// is one below [`Self::min_match_score`]) and retried guided by the CNN (two-stage). A
    /// pose with fewer inliers, or scored below `min_match_score`, is weak: the CNN's pose
    /// replaces it where the fitted confidence gives the CNN's the better odds.
    pub guided_below: usize,
    /// Half-width of the guide's epipolar band in prior sigmas.
    pub guide_sigmas: f64,
    /// Without intrinsics: the focal lengths the matches support are those whose pose has at
    /// least this share of the best-supported pose's inliers (the shared-focal solver's and
    /// the calibrated solver's at each of [`FOCAL_HYPOTHESES`]). Among them the CNN's rotation
    /// chooses when one is within [`Self::prior_sigma_deg`] of it (two-stage), else the one
    /// nearest [`Self::prior_focal`]: where the optical axes meet or are parallel, or the
    /// scene is nearly planar, the matches support a whole range.
    pub min_focal_support: f64,
    /// The focal length preferred without intrinsics or a CNN, as a multiple of the image's
    /// long side.
    pub prior_focal: f64,
}

impl Default for TwoStageOptions {
    fn default() -> Self {
        Self {
            matcher: Matcher::default(),
            keypoints: DEFAULT_KEYPOINTS,
            max_keypoints: DEFAULT_MAX_KEYPOINTS,
            max_side: Some(DEFAULT_MAX_SIDE),
            feature_cache_bytes: DEFAULT_FEATURE_CACHE_BYTES,
            lighterglue: LighterGlueOptions::default(),
            matching: MatchOptions::default(),
            // 10 000 samples at most (PoseLib's default is 100 000): as accurate on the
            // validation scans, five times faster (docs/RESULTS.md, two-stage)
            ransac: RansacOptions { max_iterations: 10_000, ..RansacOptions::default() },
            prior_sigma_deg: 15.0,
            required_inliers: 0,
            min_match_score: MIN_MATCH_SCORE,
            // re-matching guided by the CNN only for weaker pairs: at 100 its poses replaced
            // right poses of 45-85 inliers by the CNN's on the textured validation scan
            // (benches/two_stage_validation.py --cli)
            guided_below: 30,
            guide_sigmas: 1.0,
            min_focal_support: MIN_FOCAL_SUPPORT,
            prior_focal: PRIOR_FOCAL,
        }
    }
}

impl TwoStageOptions {
    /// The XFeat options features are detected with: the larger of the two keypoint counts.
    pub fn xfeat_options(&self) -> XFeatOptions {
        XFeatOptions::default()
            .with_top_k(self.keypoints.max(self.max_keypoints))
            .with_max_side(self.max_side)
    }

    /// How many images' features fit [`Self::feature_cache_bytes`] (at least 2): each holds
    /// up to `max(keypoints, max_keypoints)` keypoints of a descriptor, a position and a score.
    pub fn cached_images(&self) -> usize {
        let keypoints = self.keypoints.max(self.max_keypoints).max(1);
        let per_image = keypoints * (crate::features::DIM * 4 + 8 + 4);
        (self.feature_cache_bytes / per_image).max(2)
    }

    /// How much larger a stored-image pixel is than a pixel features were detected at, over
    /// the two images (their mean; 1 when neither is downscaled): the solver's inlier
    /// threshold is scaled by it.
    pub fn working_scale(&self, a: ImageSize, b: ImageSize) -> f64 {
        let scale = |size: ImageSize| {
            let long = f64::from(size.width.max(size.height));
            self.max_side.map_or(1.0, |m| (long / f64::from(m)).max(1.0))
        };
        0.5 * (scale(a) + scale(b))
    }

    /// Checks the options: `keypoints` at least 1 (`max_keypoints` below it means no second
    /// matching), the working resolution, the thresholds, the focal-length options and the
    /// matcher's options.
    pub fn check(&self) -> Result<(), FeatureError> {
        if self.keypoints == 0 {
            return Err(FeatureError::InvalidOption {
                name: "keypoints",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        if let Some(m) = self.max_side
            && m < 32
        {
            return Err(FeatureError::InvalidOption {
                name: "max_side",
                value: f64::from(m),
                reason: "must be at least 32 pixels (XFeat's cell)",
            });
        }
        if !(0.0..=1.0).contains(&self.min_match_score) {
            return Err(FeatureError::InvalidOption {
                name: "min_match_score",
                value: self.min_match_score,
                reason: "must be a probability in [0, 1]",
            });
        }
        if !(self.min_focal_support > 0.0 && self.min_focal_support <= 1.0) {
            return Err(FeatureError::InvalidOption {
                name: "min_focal_support",
                value: self.min_focal_support,
                reason: "must be a share in (0, 1]",
            });
        }
        if !PRIOR_FOCAL_RANGE.contains(&self.prior_focal) {
            return Err(FeatureError::InvalidOption {
                name: "prior_focal",
                value: self.prior_focal,
                reason: "must be a multiple of the long side in [0.05, 50]",
            });
        }
        self.lighterglue.check()
    }
}

/// [`TwoStageOptions::min_match_score`]'s default: chosen on the synthetic validation scans,
/// textured and textureless (docs/RESULTS.md, two-stage).
pub const MIN_MATCH_SCORE: f64 = 0.4;

/// [`TwoStageOptions::min_focal_support`]'s default (docs/RESULTS.md, "Without intrinsics").
pub const MIN_FOCAL_SUPPORT: f64 = 0.9;

/// [`TwoStageOptions::prior_focal`]'s default: a 53-degree field of view across the long
/// side, between phone cameras and indoor datasets (0.75-0.9) and COLMAP's prior (1.2).
pub const PRIOR_FOCAL: f64 = 1.0;

/// The values [`TwoStageOptions::prior_focal`] may take, multiples of the long side.
pub const PRIOR_FOCAL_RANGE: std::ops::RangeInclusive<f64> = 0.05..=50.0;

/// The focal lengths tried without intrinsics, as multiples of the image's long side: fields
/// of view of 108 to 14 degrees across it, in steps of a factor of 1.41.
pub const FOCAL_HYPOTHESES: [f64; 7] = [0.5, 0.707, 1.0, 1.414, 2.0, 2.828, 4.0];

/// The networks a method runs, each needed by some methods only: the CNN (`cnn`,
/// `two-stage`), XFeat (`features`, `two-stage`) and LighterGlue (their
/// [`Matcher::LighterGlue`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct Networks<'a> {
    /// The Siamese CNN.
    pub cnn: Option<&'a Model>,
    /// XFeat keypoints and descriptors.
    pub xfeat: Option<&'a XFeat>,
    /// The LighterGlue matcher.
    pub glue: Option<&'a LighterGlue>,
}

/// How a `features` / `two-stage` pair list is run.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodOptions {
    /// The method.
    pub method: Method,
    /// The methods' options.
    pub two_stage: TwoStageOptions,
    /// How the images' intrinsics are found beyond the pair list ([`super::intrinsics`]).
    pub intrinsics: IntrinsicsOptions,
}

/// Everything that decides what an [`super::Estimator`] does: the method, the CNN, how the
/// networks run, the matching and solving options and where intrinsics come from. The CLI
/// builds it from its flags, the Python `Estimator` from its keyword arguments; the
/// defaults are the same.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorConfig {
    /// The method (default: two-stage).
    pub method: Method,
    /// The CNN's model folder (`encoder.onnx` + `head.onnx`); `None`: the embedded default.
    pub model: Option<PathBuf>,
    /// How the networks are loaded and run (runtime library, threads, encoder batch).
    pub runtime: ModelOptions,
    /// Matching and solving options of `features` and `two-stage`.
    pub two_stage: TwoStageOptions,
    /// Where the images' intrinsics come from beyond those given with a pair.
    pub intrinsics: IntrinsicsOptions,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        Self {
            method: Method::TwoStage,
            model: None,
            runtime: ModelOptions::default(),
            two_stage: TwoStageOptions::default(),
            intrinsics: IntrinsicsOptions::default(),
        }
    }
}

impl EstimatorConfig {
    /// Checks the options before anything is loaded: the matching options (keypoint counts,
    /// working resolution, thresholds, the focal-length options) and the encoder batch.
    pub fn validate(&self) -> Result<(), EstimateError> {
        crate::model::check_batch_size(
            i128::try_from(self.runtime.batch_size).unwrap_or(i128::MAX),
        )?;
        if let Some(t) = self.runtime.threads {
            crate::onnx::check_threads(i64::try_from(t).unwrap_or(i64::MAX))?;
        }
        self.two_stage
            .check()
            .map_err(|source| EstimateError::Matching { source: Box::new(source) })
    }

    /// The method name written into the records: `cnn:<model>`, `features:xfeat` or
    /// `two-stage:<model>`.
    pub fn record_method(&self) -> String {
        record_method_name(self.method, &cnn_name(self.model.as_deref()))
    }

    /// Whether the method runs the CNN (`cnn`, `two-stage`).
    pub fn needs_cnn(&self) -> bool {
        self.method != Method::Features
    }

    /// Whether the method runs XFeat (`features`, `two-stage`).
    pub fn needs_xfeat(&self) -> bool {
        self.method != Method::Cnn
    }

    /// Whether the method runs LighterGlue (XFeat's, with [`Matcher::LighterGlue`]).
    pub fn needs_lighterglue(&self) -> bool {
        self.needs_xfeat() && self.two_stage.matcher == Matcher::LighterGlue
    }
}

/// The CNN's name in the records: `cnn:default` (the embedded model) or `cnn:<folder name>`.
pub fn cnn_name(model_dir: Option<&Path>) -> String {
    match model_dir {
        None => "cnn:default".to_owned(),
        Some(dir) => {
            let name = dir
                .canonicalize()
                .ok()
                .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()));
            format!("cnn:{}", name.unwrap_or_else(|| dir.display().to_string()))
        }
    }
}

/// The method name in the records: `cnn:<model>`, `features:xfeat` or `two-stage:<model>`,
/// with `cnn` the [`cnn_name`].
pub fn record_method_name(method: Method, cnn: &str) -> String {
    match method {
        Method::Cnn => cnn.to_owned(),
        Method::Features => "features:xfeat".to_owned(),
        Method::TwoStage => format!("two-stage:{}", cnn.trim_start_matches("cnn:")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip() {
        for m in [Method::Cnn, Method::Features, Method::TwoStage] {
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
        let err = "sift".parse::<Method>().unwrap_err();
        assert!(err.contains("cnn, features or two-stage"), "{err}");
    }

    #[test]
    fn keypoints_must_be_positive() {
        let bad = TwoStageOptions { keypoints: 0, ..TwoStageOptions::default() };
        assert!(bad.check().unwrap_err().to_string().contains("keypoints"));
        let d = TwoStageOptions::default();
        assert_eq!(d.xfeat_options().top_k, DEFAULT_MAX_KEYPOINTS);
        let one_pass = TwoStageOptions { max_keypoints: 0, ..d };
        assert_eq!(one_pass.xfeat_options().top_k, DEFAULT_KEYPOINTS);
    }

    #[test]
    fn matcher_names_round_trip() {
        for m in [Matcher::Mnn, Matcher::LighterGlue] {
            assert_eq!(m.name().parse::<Matcher>().unwrap(), m);
        }
        assert_eq!(TwoStageOptions::default().matcher, Matcher::LighterGlue);
        assert!("sift".parse::<Matcher>().unwrap_err().contains("mnn or lighterglue"));
    }
}
