//! `--method` and `--intrinsics` of `relpose infer` and `relpose eval`: which estimator runs
//! (the CNN, XFeat matches + the robust solver, or the two-stage estimator) and with which
//! intrinsics.

use anyhow::Context;
use relpose_core::estimate::two_stage::{
    DEFAULT_KEYPOINTS, Matcher, Method, MethodOptions, PairIntrinsics, TwoStageOptions,
    estimate_pair, run_pair_list_method,
};
use relpose_core::estimate::{PairListOptions, PairListRun};
use relpose_core::features::{LighterGlue, LighterGlueOptions, XFeat, XFeatOptions};
use relpose_core::model::{Model, ModelOptions, Progress};
use relpose_core::preprocess::RgbImage;
use relpose_core::records::{EstimateRecord, PairRecord};

use super::model_args::ModelArgs;

/// Estimator selection.
#[derive(clap::Args, Debug)]
pub struct MethodArgs {
    /// The estimator: cnn (the Siamese CNN), features (XFeat matches + the robust solver;
    /// needs intrinsics or estimates a shared focal length) or two-stage (the CNN's pose as
    /// the prior of matching and solving, the CNN where matching fails).
    #[arg(long, default_value = "cnn", value_name = "METHOD")]
    pub method: Method,
    /// Intrinsics of every image, pixels of the stored images: fx,fy,cx,cy (overrides the
    /// pair list's k_a / k_b; without either, features estimate a shared focal length).
    #[arg(long, value_name = "FX,FY,CX,CY", value_parser = parse_intrinsics)]
    pub intrinsics: Option<[f64; 4]>,
    /// How features and two-stage match XFeat keypoints: lighterglue (XFeat's learned
    /// matcher) or mnn (mutual nearest neighbours). CNN-guided re-matching is always mnn.
    #[arg(long, default_value = "lighterglue", value_name = "MATCHER")]
    pub matcher: Matcher,
    /// LighterGlue's match threshold: keep mutual matches whose probability is above it.
    #[arg(long, default_value_t = LighterGlueOptions::default().min_score, value_name = "P")]
    pub match_threshold: f32,
    /// XFeat keypoints per image, the best scored (features and two-stage).
    #[arg(long, default_value_t = DEFAULT_KEYPOINTS, value_name = "N")]
    pub keypoints: usize,
}

/// Parses `fx,fy,cx,cy`: four finite numbers, positive focal lengths.
fn parse_intrinsics(s: &str) -> Result<[f64; 4], String> {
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
            lighterglue: LighterGlueOptions { min_score: self.match_threshold },
            ..TwoStageOptions::default()
        }
    }

    fn options(&self) -> MethodOptions {
        MethodOptions {
            method: self.method,
            two_stage: self.two_stage(),
            intrinsics: self.intrinsics,
        }
    }

    fn model_options(model: &ModelArgs) -> ModelOptions {
        let mut options = ModelOptions::default();
        if let Some(t) = model.threads {
            options = options.with_threads(t);
        }
        if let Some(r) = &model.runtime {
            options = options.with_runtime_library(r);
        }
        options
    }

    /// The CNN, when the method needs it.
    pub fn cnn(&self, model: &ModelArgs) -> anyhow::Result<Option<Model>> {
        (self.method != Method::Features).then(|| model.load()).transpose()
    }

    /// XFeat, when the method needs it.
    pub fn xfeat(&self, model: &ModelArgs) -> anyhow::Result<Option<XFeat>> {
        if self.method == Method::Cnn {
            return Ok(None);
        }
        XFeat::embedded(
            &Self::model_options(model),
            XFeatOptions::default().with_top_k(self.keypoints),
        )
        .map(Some)
        .context("loading the embedded XFeat")
    }

    /// LighterGlue, when the method and the matcher need it.
    pub fn lighterglue(&self, model: &ModelArgs) -> anyhow::Result<Option<LighterGlue>> {
        if self.method == Method::Cnn || self.matcher != Matcher::LighterGlue {
            return Ok(None);
        }
        self.two_stage().lighterglue.check()?;
        LighterGlue::embedded(&Self::model_options(model))
            .map(Some)
            .context("loading the embedded LighterGlue")
    }

    /// The method name written into the records: `cnn:<model>`, `features:xfeat`,
    /// `two-stage:<model>`.
    pub fn name(&self, model: &ModelArgs) -> String {
        let cnn = model.method();
        match self.method {
            Method::Cnn => cnn,
            Method::Features => "features:xfeat".to_owned(),
            Method::TwoStage => format!("two-stage:{}", cnn.trim_start_matches("cnn:")),
        }
    }

    /// Runs the method over a pair list.
    pub fn run_list(
        &self,
        model: &ModelArgs,
        pairs: &[PairRecord],
        options: &PairListOptions,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> anyhow::Result<PairListRun> {
        let cnn = self.cnn(model)?;
        let xfeat = self.xfeat(model)?;
        let glue = self.lighterglue(model)?;
        Ok(run_pair_list_method(
            cnn.as_ref(),
            xfeat.as_ref(),
            glue.as_ref(),
            pairs,
            options,
            &self.options(),
            progress,
        )?)
    }

    /// The estimate record of two images (`relpose infer a b`), with `--intrinsics` when
    /// given.
    pub fn run_two(
        &self,
        model: &ModelArgs,
        pair: &PairRecord,
        a: &RgbImage,
        b: &RgbImage,
    ) -> anyhow::Result<EstimateRecord> {
        let started = std::time::Instant::now();
        let name = self.name(model);
        let cnn = match self.cnn(model)? {
            Some(m) => Some(m.estimate(a, b).context("estimating the relative pose")?),
            None => None,
        };
        let Some(xfeat) = self.xfeat(model)? else {
            let ms = started.elapsed().as_secs_f64() * 1e3;
            return Ok(EstimateRecord::new(&name, pair, cnn.as_ref(), ms));
        };
        let (fa, fb) = rayon::join(|| xfeat.detect(a), || xfeat.detect(b));
        let (fa, fb) =
            (fa.context("XFeat on the first image")?, fb.context("XFeat on the second image")?);
        let k: Option<PairIntrinsics> =
            relpose_core::estimate::two_stage::pair_intrinsics(pair, self.intrinsics);
        let glue = self.lighterglue(model)?;
        let e =
            estimate_pair(&fa, &fb, k.as_ref(), cnn.as_ref(), &self.two_stage(), glue.as_ref())?;
        Ok(e.record(&name, pair, started.elapsed().as_secs_f64() * 1e3))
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
        assert_eq!(d.two_stage().lighterglue, LighterGlueOptions::default());
        let m = Cli::try_parse_from(["relpose", "--matcher", "mnn", "--match-threshold", "0.3"])
            .unwrap()
            .method;
        assert_eq!((m.matcher, m.two_stage().lighterglue.min_score), (Matcher::Mnn, 0.3));
        let err = Cli::try_parse_from(["relpose", "--matcher", "sift"]).err().unwrap();
        assert!(err.to_string().contains("mnn or lighterglue"), "{err}");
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
