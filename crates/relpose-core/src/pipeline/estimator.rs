//! The estimator: one configuration ([`EstimatorConfig`]), the networks its method needs
//! loaded once, and the entry points every front end calls (the CLI's `infer` and `eval`,
//! the Python `Estimator`): two images, many pairs over a set of images, a pair list.

use std::ops::ControlFlow;
use std::path::PathBuf;

use super::config::{EstimatorConfig, Method, MethodOptions, Networks};
use super::images::{InputImage, estimate_image_pairs, estimate_images};
use super::pair_list::run_pair_list;
use super::{Estimate, EstimateError, PairListOptions, PairListRun};
use crate::features::{FeatureError, LighterGlue, XFeat};
use crate::model::{Model, ModelInfo};
use crate::records::PairRecord;
use crate::source::{ImageSource, Progress};

/// A loaded estimator: the networks of its method (and no others) and its options.
#[derive(Debug)]
pub struct Estimator {
    method: MethodOptions,
    model: Option<PathBuf>,
    cnn: Option<Model>,
    xfeat: Option<XFeat>,
    glue: Option<LighterGlue>,
    name: String,
}

fn loading(what: &'static str) -> impl Fn(FeatureError) -> EstimateError {
    move |e| match e {
        FeatureError::Model(m) => EstimateError::Model(m),
        other => EstimateError::Network { what, source: Box::new(other) },
    }
}

impl Estimator {
    /// Validates `config` and loads the networks its method runs: the CNN for `cnn` and
    /// `two-stage`, XFeat for `features` and `two-stage`, LighterGlue where it matches. The
    /// sessions are built concurrently.
    pub fn load(config: EstimatorConfig) -> Result<Self, EstimateError> {
        config.validate()?;
        let options = &config.runtime;
        let load_cnn =
            || config.needs_cnn().then(|| Model::load_or_default(config.model.as_deref(), options));
        let load_features = || {
            let xfeat = config
                .needs_xfeat()
                .then(|| XFeat::embedded(options, config.two_stage.xfeat_options()))
                .transpose()
                .map_err(loading("XFeat"))?;
            let glue = config
                .needs_lighterglue()
                .then(|| LighterGlue::embedded(options))
                .transpose()
                .map_err(loading("LighterGlue"))?;
            Ok::<_, EstimateError>((xfeat, glue))
        };
        let (cnn, features) = rayon::join(load_cnn, load_features);
        let cnn = cnn.transpose()?;
        let (xfeat, glue) = features?;
        let name = config.record_method();
        let EstimatorConfig { method, model, two_stage, intrinsics, .. } = config;
        Ok(Self {
            method: MethodOptions { method, two_stage, intrinsics },
            model,
            cnn,
            xfeat,
            glue,
            name,
        })
    }

    /// The method.
    pub fn method(&self) -> Method {
        self.method.method
    }

    /// The method's options (matching, solving, intrinsics).
    pub fn options(&self) -> &MethodOptions {
        &self.method
    }

    /// The method name of its records (`two-stage:default`, ...).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The CNN's model folder (`None`: the embedded default).
    pub fn model_dir(&self) -> Option<&std::path::Path> {
        self.model.as_deref()
    }

    /// The CNN, loaded for `cnn` and `two-stage` (`None` for `features`).
    pub fn cnn(&self) -> Option<&Model> {
        self.cnn.as_ref()
    }

    /// The CNN's description, where the method loads it.
    pub fn cnn_info(&self) -> Option<&ModelInfo> {
        self.cnn.as_ref().map(Model::info)
    }

    /// An intrinsics file that names none of a run's images is an error
    /// ([`super::intrinsics::IntrinsicsTable::check_names_any`]).
    fn check_intrinsics_names<'a>(
        &self,
        images: impl IntoIterator<Item = &'a str>,
    ) -> Result<(), EstimateError> {
        Ok(self.method.intrinsics.table.check_names_any(images)?)
    }

    fn networks(&self) -> Networks<'_> {
        Networks { cnn: self.cnn.as_ref(), xfeat: self.xfeat.as_ref(), glue: self.glue.as_ref() }
    }

    /// The estimate of images `a` and `b` of `pair` (whose `image_a` / `image_b` name them
    /// and whose `k_a` / `k_b` come first): its record and, for a pose from matches, the
    /// correspondences it was solved on. A method that finds no pose gives a failed record
    /// (`q`, `t` null), not an error.
    pub fn estimate(
        &self,
        pair: &PairRecord,
        a: &InputImage<'_>,
        b: &InputImage<'_>,
    ) -> Result<Estimate, EstimateError> {
        let names = [&pair.image_a, &pair.image_b];
        self.check_intrinsics_names(names.into_iter().flatten().map(String::as_str))?;
        estimate_images(self.networks(), &self.method, &self.name, pair, a, b)
    }

    /// The estimates of the pairs `jobs` (positions in `images`: records, and the matches of
    /// poses from matches), each image decoded, encoded and detected once; `None` for a pair
    /// skipped under `keep_going`. Breaking from `progress` cancels the run.
    pub fn estimate_image_pairs<S: ImageSource>(
        &self,
        images: &[S],
        jobs: &[(usize, usize)],
        keep_going: bool,
        progress: &(dyn Fn(Progress) -> ControlFlow<()> + Sync),
    ) -> Result<Vec<Option<Estimate>>, EstimateError> {
        if !self.method.intrinsics.table.is_empty() {
            let labels: Vec<String> = images.iter().map(ImageSource::label).collect();
            self.check_intrinsics_names(labels.iter().map(String::as_str))?;
        }
        estimate_image_pairs(
            self.networks(),
            &self.method,
            &self.name,
            images,
            jobs,
            keep_going,
            progress,
        )
    }

    /// Runs the method over a pair list (`relpose infer --pairs`, `relpose eval`); the
    /// records carry this estimator's method name.
    pub fn run_pair_list(
        &self,
        pairs: &[PairRecord],
        options: &PairListOptions,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<PairListRun, EstimateError> {
        self.run_list(pairs, options, false, progress)
    }

    /// [`Estimator::run_pair_list`], also keeping each pair's matches (the run's
    /// `correspondences`, one per pair): for writers that need them, such as the COLMAP
    /// database. They are held in memory for the whole list.
    pub fn run_pair_list_with_matches(
        &self,
        pairs: &[PairRecord],
        options: &PairListOptions,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<PairListRun, EstimateError> {
        self.run_list(pairs, options, true, progress)
    }

    fn run_list(
        &self,
        pairs: &[PairRecord],
        options: &PairListOptions,
        keep_matches: bool,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<PairListRun, EstimateError> {
        let names = pairs.iter().flat_map(|p| [&p.image_a, &p.image_b]).flatten();
        self.check_intrinsics_names(names.map(String::as_str))?;
        run_pair_list(
            self.networks(),
            &self.method,
            &self.name,
            pairs,
            options,
            keep_matches,
            progress,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelOptions;
    use crate::pipeline::config::Matcher;

    #[test]
    fn only_the_networks_of_the_method_are_loaded() {
        let runtime = ModelOptions::default().with_threads(1);
        let load = |method, matcher| {
            let mut config =
                EstimatorConfig { method, runtime: runtime.clone(), ..Default::default() };
            config.two_stage.matcher = matcher;
            Estimator::load(config).unwrap()
        };
        let e = load(Method::Cnn, Matcher::LighterGlue);
        assert!(e.cnn.is_some() && e.xfeat.is_none() && e.glue.is_none());
        assert_eq!(e.name(), "cnn:default");
        let e = load(Method::Features, Matcher::LighterGlue);
        assert!(e.cnn.is_none() && e.xfeat.is_some() && e.glue.is_some());
        assert_eq!(e.name(), "features:xfeat");
        let e = load(Method::TwoStage, Matcher::Mnn);
        assert!(e.cnn.is_some() && e.xfeat.is_some() && e.glue.is_none());
        assert_eq!(e.name(), "two-stage:default");
    }

    #[test]
    fn invalid_options_are_refused_before_loading() {
        let mut config = EstimatorConfig::default();
        config.two_stage.keypoints = 0;
        let err = Estimator::load(config).unwrap_err();
        assert!(err.to_string().contains("keypoints"), "{err}");
        let mut config = EstimatorConfig::default();
        config.two_stage.prior_focal = f64::NAN;
        assert!(Estimator::load(config).unwrap_err().to_string().contains("prior_focal"));
        let mut config = EstimatorConfig::default();
        config.two_stage.min_focal_support = 0.0;
        assert!(Estimator::load(config).unwrap_err().to_string().contains("focal_support"));
        let config = EstimatorConfig {
            runtime: ModelOptions::default().with_batch_size(0),
            ..Default::default()
        };
        assert!(Estimator::load(config).is_err());
    }
}
