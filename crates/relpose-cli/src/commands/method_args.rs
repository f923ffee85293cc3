//! `--method` and `--intrinsics` of `relpose infer` and `relpose eval`: which estimator runs
//! (the CNN, XFeat matches + the robust solver, or the two-stage estimator) and with which
//! intrinsics.

use std::path::{Path, PathBuf};

use anyhow::Context;
use relpose_core::features::LighterGlueOptions;
use relpose_core::pipeline::config::record_method_name;
use relpose_core::pipeline::config::{
    DEFAULT_KEYPOINTS, DEFAULT_MAX_KEYPOINTS, DEFAULT_MAX_SIDE, MIN_FOCAL_SUPPORT, MIN_MATCH_SCORE,
    Matcher, Method, PRIOR_FOCAL, PRIOR_FOCAL_RANGE, TwoStageOptions,
};
use relpose_core::pipeline::images::InputImage;
use relpose_core::pipeline::intrinsics::{
    IntrinsicsOptions, IntrinsicsSource, IntrinsicsTable, k_from_params,
};
use relpose_core::pipeline::{Estimate, Estimator, EstimatorConfig, PairListOptions, PairListRun};
use relpose_core::pose::PoseDegeneracy;
use relpose_core::preprocess::RgbImage;
use relpose_core::records::{EstimateRecord, PairRecord};
use relpose_core::source::Progress;

use super::model_args::ModelArgs;

/// Estimator selection.
#[derive(clap::Args, Debug, Clone)]
pub struct MethodArgs {
    /// The estimator: two-stage (XFeat + LighterGlue matches solved with the CNN's pose as
    /// the guide, the CNN where matching fails; the default), cnn (the Siamese CNN alone,
    /// fastest) or features (matches and the robust solver, no CNN). Without intrinsics the
    /// focal length comes from the matches, or, where they do not fix it, the CNN chooses.
    #[arg(help_heading = "Method", long, default_value = "two-stage", value_name = "METHOD")]
    pub method: Method,
    /// Intrinsics of every image, pixels of the stored images: fx,fy,cx,cy (for images without
    /// K in the pair list or the --intrinsics-file; docs/FORMATS.md has the order).
    #[arg(help_heading = "Intrinsics", long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics)]
    pub intrinsics: Option<[f64; 4]>,
    /// Per-image intrinsics: CSV (image,fx,fy,cx,cy[,width,height]) or JSON (docs/FORMATS.md).
    #[arg(help_heading = "Intrinsics", long, value_name = "FILE")]
    pub intrinsics_file: Option<PathBuf>,
    /// Do not read focal lengths from the images' EXIF (their EXIF orientation is applied all
    /// the same: images are taken upright, as displayed).
    #[arg(help_heading = "Intrinsics", long)]
    pub no_exif: bool,
    /// How features and two-stage match XFeat keypoints: lighterglue (XFeat's learned
    /// matcher) or mnn (mutual nearest neighbours). CNN-guided re-matching is always mnn.
    #[arg(help_heading = "Matching", long, default_value = "lighterglue", value_name = "MATCHER")]
    pub matcher: Matcher,
    /// LighterGlue's match threshold: keep mutual matches whose probability is above it.
    #[arg(help_heading = "Matching", long, default_value_t = LighterGlueOptions::default().min_score, value_name = "P")]
    pub match_threshold: f32,
    /// XFeat keypoints per image matched first, the best scored (features and two-stage).
    #[arg(help_heading = "Matching", long, default_value_t = DEFAULT_KEYPOINTS, value_name = "N")]
    pub keypoints: usize,
    /// Keypoints per image matched again when the first matching gives a weak pose (wide
    /// baselines, little texture); at most --keypoints turns the second matching off.
    #[arg(help_heading = "Matching", long, default_value_t = DEFAULT_MAX_KEYPOINTS, value_name = "N")]
    pub max_keypoints: usize,
    /// XFeat's working resolution: images whose longer side exceeds this many pixels are
    /// downscaled to it for feature detection (keypoints are scaled back); 0 detects at the
    /// stored size (slow and memory-hungry on large photographs).
    #[arg(help_heading = "Matching", long, default_value_t = DEFAULT_MAX_SIDE, value_name = "PIXELS", value_parser = parse_max_side)]
    pub feature_max_side: u32,
    /// LighterGlue's mean matching probability over a pose's inliers below which the pose is
    /// weak (textureless shading, repeated structure): its pair is matched again with every
    /// keypoint, and the pose of the two with the higher confidence is replaced by the CNN's
    /// where the CNN's confidence is higher (two-stage); 0 turns it off.
    #[arg(help_heading = "Matching", long, default_value_t = MIN_MATCH_SCORE, value_name = "P", value_parser = parse_probability)]
    pub min_match_score: f64,
    /// Without intrinsics: a focal length counts as supported by the matches when its pose
    /// has at least this share of the best pose's inliers; the CNN chooses among them
    /// (two-stage), else the one nearest --prior-focal.
    #[arg(help_heading = "Matching", long, default_value_t = MIN_FOCAL_SUPPORT, value_name = "SHARE", value_parser = parse_share)]
    pub focal_support: f64,
    /// Never return a pose from fewer inlier matches than this: the pair fails (features,
    /// which otherwise returns its best pose, however weak, with a low confidence) or gets
    /// the CNN's pose (two-stage, which also does so below 30 unless the pose's confidence is
    /// higher than the CNN's).
    #[arg(help_heading = "Matching", long, default_value_t = 0, value_name = "N")]
    pub min_inliers: usize,
    /// Without intrinsics or a CNN (features): the preferred focal length, in multiples of the
    /// image's long side, where the matches do not determine it.
    #[arg(help_heading = "Matching", long, default_value_t = PRIOR_FOCAL, value_name = "RATIO", value_parser = parse_prior_focal)]
    pub prior_focal: f64,
}

/// Parses a probability in [0, 1].
fn parse_probability(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        _ => Err(format!("expected a probability in [0, 1], got '{s}'")),
    }
}

/// Parses a working resolution: 0 (the stored size) or at least 32 pixels.
fn parse_max_side(s: &str) -> Result<u32, String> {
    match s.trim().parse::<u32>() {
        Ok(v) if v == 0 || v >= 32 => Ok(v),
        _ => {
            Err(format!("expected 0 (full resolution) or a side of at least 32 pixels, got '{s}'"))
        }
    }
}

/// Parses a share in (0, 1].
fn parse_share(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err(format!("expected a share in (0, 1], got '{s}'")),
    }
}

/// Parses a focal length in multiples of the long side: finite, in [0.05, 50].
fn parse_prior_focal(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if PRIOR_FOCAL_RANGE.contains(&v) => Ok(v),
        _ => Err(format!("expected a multiple of the long side in [0.05, 50], got '{s}'")),
    }
}

/// Parses `fx,fy,cx,cy`: four finite numbers, positive focal lengths.
pub fn parse_intrinsics(s: &str) -> Result<[f64; 4], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [fx, fy, cx, cy] = parts.as_slice() else {
        return Err(format!("expected four numbers fx,fy,cx,cy, got {} in '{s}'", parts.len()));
    };
    let mut v = [0.0; 4];
    for (out, (name, text)) in v.iter_mut().zip([("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy)]) {
        *out = text
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{name} '{text}' is not a finite number"))?;
    }
    if !(v[0] > 0.0 && v[1] > 0.0) {
        return Err(format!("focal lengths must be positive, got fx {} fy {}", v[0], v[1]));
    }
    Ok(v)
}

impl MethodArgs {
    fn two_stage(&self) -> TwoStageOptions {
        TwoStageOptions {
            matcher: self.matcher,
            keypoints: self.keypoints,
            max_keypoints: self.max_keypoints,
            max_side: (self.feature_max_side > 0).then_some(self.feature_max_side),
            min_match_score: self.min_match_score,
            lighterglue: LighterGlueOptions { min_score: self.match_threshold },
            min_focal_support: self.focal_support,
            prior_focal: self.prior_focal,
            required_inliers: self.min_inliers,
            ..TwoStageOptions::default()
        }
    }

    /// The estimator's configuration: these flags, `model`'s CNN and runtime, the
    /// intrinsics file read.
    pub fn config(&self, model: &ModelArgs) -> anyhow::Result<EstimatorConfig> {
        let table = match &self.intrinsics_file {
            Some(f) => IntrinsicsTable::read(f).context("reading --intrinsics-file")?,
            None => IntrinsicsTable::default(),
        };
        Ok(EstimatorConfig {
            method: self.method,
            model: model.model.clone(),
            runtime: model.runtime_options(),
            two_stage: self.two_stage(),
            intrinsics: IntrinsicsOptions { every: self.intrinsics, table, exif: !self.no_exif },
        })
    }

    /// Loads the estimator (the networks of the method only).
    pub fn load(&self, model: &ModelArgs) -> anyhow::Result<Estimator> {
        let config = self.config(model)?;
        let what = match (&config.model, config.needs_cnn()) {
            (Some(dir), true) => format!("loading model {}", dir.display()),
            _ => "loading the estimator's networks".to_owned(),
        };
        Estimator::load(config).context(what)
    }

    /// The same options with another method (`relpose eval --compare-method`).
    pub fn with_method(&self, method: Method) -> Self {
        Self { method, ..self.clone() }
    }

    /// Inputs `relpose infer/eval` must not write over: the intrinsics file.
    pub fn inputs(&self) -> Vec<(&'static str, &Path)> {
        self.intrinsics_file.iter().map(|f| ("--intrinsics-file", f.as_path())).collect()
    }

    /// The method name written into the records: `cnn:<model>`, `features:xfeat`,
    /// `two-stage:<model>`.
    pub fn name(&self, model: &ModelArgs) -> String {
        record_method_name(self.method, &model.method())
    }

    /// Runs the method over a pair list.
    pub fn run_list(
        &self,
        model: &ModelArgs,
        pairs: &[PairRecord],
        options: &PairListOptions,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> anyhow::Result<PairListRun> {
        let run = self.load(model)?.run_pair_list(pairs, options, progress)?;
        warn_about(&run.records);
        Ok(run)
    }

    /// The estimate of two images (`relpose infer a b`, read from `paths`), with K given for
    /// each (`--intrinsics-a/-b`): its record and the correspondences of a pose from matches.
    pub fn run_two(
        &self,
        model: &ModelArgs,
        pair: &PairRecord,
        images: [(&RgbImage, &Path, Option<[f64; 4]>); 2],
    ) -> anyhow::Result<Estimate> {
        let estimator = self.load(model)?;
        let [a, b] = images.map(|(image, path, k)| InputImage {
            image,
            path: Some(path),
            k: k.map(k_from_params),
        });
        let estimate = estimator.estimate(pair, &a, &b).context("estimating the relative pose")?;
        warn_estimated_focal(std::slice::from_ref(&estimate.record));
        warn_undetermined_translation(std::slice::from_ref(&estimate.record));
        Ok(estimate)
    }
}

/// Says on stderr how many poses have a translation direction the matches do not determine
/// (`degeneracy: pure_rotation`).
/// The notes on stderr about a run's records: poses solved without intrinsics, translations
/// the matches leave undetermined.
pub fn warn_about(records: &[EstimateRecord]) {
    warn_estimated_focal(records);
    warn_undetermined_translation(records);
}

fn warn_undetermined_translation(records: &[EstimateRecord]) {
    let rotation_only = |r: &&EstimateRecord| {
        r.degeneracy.as_deref().and_then(PoseDegeneracy::from_name)
            == Some(PoseDegeneracy::PureRotation)
    };
    let n = records.iter().filter(rotation_only).count();
    if n > 0 {
        eprintln!(
            "note: in {n} of {} poses the matches fit a rotation alone (identical images, a \
             camera turning in place, a tiny baseline): the rotation is determined, the \
             translation direction is not (degeneracy pure_rotation, confidence at most {})",
            records.len(),
            relpose_core::pipeline::two_stage::UNDETERMINED_CONFIDENCE
        );
    }
}

/// Says on stderr how many poses were solved without intrinsics (the focal length estimated
/// from the matches, chosen by the CNN or assumed): their rotation angles scale with the
/// focal length, which the matches do not determine when the optical axes (nearly) meet
/// (object-centric rigs, turntables) or are parallel (a camera moving along its axis).
fn warn_estimated_focal(records: &[EstimateRecord]) {
    let n = records
        .iter()
        .filter(|r| r.q.is_some())
        .filter(|r| {
            r.intrinsics
                .as_deref()
                .and_then(IntrinsicsSource::from_name)
                .is_some_and(|s| s.is_focal_estimated())
        })
        .count();
    if n > 0 {
        eprintln!(
            "note: {n} of {} poses were solved without intrinsics (the focal length estimated \
             from the matches, or chosen where they do not determine it, as when the cameras \
             look at a common point: the rotation may be off); give K with --intrinsics, \
             --intrinsics-a/-b, --intrinsics-file or the pair list's k_a/k_b",
            records.len()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        method: MethodArgs,
    }

    #[test]
    fn the_matcher_is_lighterglue_unless_asked() {
        use clap::Parser;
        let d = Cli::try_parse_from(["relpose"]).unwrap().method;
        assert_eq!((d.matcher, d.keypoints), (Matcher::LighterGlue, DEFAULT_KEYPOINTS));
        assert_eq!((d.method, d.max_keypoints), (Method::TwoStage, DEFAULT_MAX_KEYPOINTS));
        assert_eq!(d.two_stage().lighterglue, LighterGlueOptions::default());
        let m = Cli::try_parse_from(["relpose", "--matcher", "mnn", "--match-threshold", "0.3"])
            .unwrap()
            .method;
        assert_eq!((m.matcher, m.two_stage().lighterglue.min_score), (Matcher::Mnn, 0.3));
        let err = Cli::try_parse_from(["relpose", "--matcher", "sift"]).err().unwrap();
        assert!(err.to_string().contains("mnn or lighterglue"), "{err}");
        for (flag, value) in
            [("--focal-support", "0"), ("--focal-support", "1.5"), ("--prior-focal", "nan")]
        {
            let err = Cli::try_parse_from(["relpose", flag, value]).err().unwrap();
            assert!(err.to_string().contains(flag), "{err}");
        }
        let o = Cli::try_parse_from(["relpose", "--focal-support", "0.8", "--prior-focal", "1.2"])
            .unwrap()
            .method;
        assert_eq!((o.two_stage().min_focal_support, o.two_stage().prior_focal), (0.8, 1.2));
    }

    #[test]
    fn intrinsics_are_four_finite_numbers() {
        assert_eq!(parse_intrinsics("500, 510,320,240"), Ok([500.0, 510.0, 320.0, 240.0]));
        assert!(parse_intrinsics("500,510,320").unwrap_err().contains("four numbers"));
        assert!(parse_intrinsics("500,x,320,240").unwrap_err().contains("fy 'x'"));
        assert!(parse_intrinsics("0,500,320,240").unwrap_err().contains("positive"));
        assert!(parse_intrinsics("inf,500,320,240").is_err());
    }
}
