//! The estimation pipeline: one [`Estimator`] every front end calls (the CLI, the Python
//! package), built from one [`EstimatorConfig`] ([`config`]: the method, matcher, matching,
//! decision and intrinsics options). It loads the networks its method needs and runs one
//! [`engine`] for two images ([`images`]), image batches and pair lists ([`pair_list`]).
//! Per pair, [`two_stage`] matches and solves, [`intrinsics`] finds each image's K,
//! [`confidence`] scores the pose, and [`feature_cache`] holds the features of each image of
//! a run once.

pub mod confidence;
pub mod confidence_fit;
pub mod config;
pub mod correspondences;
pub mod engine;
pub mod estimator;
pub mod feature_cache;
pub mod images;
pub mod intrinsics;
pub mod pair_list;
pub mod two_stage;

pub use config::EstimatorConfig;
pub use correspondences::{Correspondences, Estimate};
pub use engine::RunControl;
pub use estimator::Estimator;
pub use pair_list::{FailedPair, PairListOptions, PairListRun, resolve_image};

use crate::model::ModelError;

/// Why a pair list could not be run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EstimateError {
    /// A pair has no image path (a rig without images, or a hand-written list).
    #[error("pair {pair} has no {side} (null image path)")]
    NoImage {
        /// The pair's position in the list.
        pair: usize,
        /// `image_a` or `image_b`.
        side: &'static str,
    },
    /// The list is empty.
    #[error("the pair list is empty")]
    Empty,
    /// The model failed.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Features of an image could not be computed.
    #[error("{image}: {source}")]
    Features {
        /// The image.
        image: String,
        /// What went wrong.
        #[source]
        source: Box<crate::features::FeatureError>,
    },
    /// Features could not be matched (an invalid matcher option).
    #[error("matching features: {source}")]
    Matching {
        /// What went wrong.
        #[source]
        source: Box<crate::features::FeatureError>,
    },
    /// A network of the method (XFeat, LighterGlue) could not be loaded.
    #[error("loading {what}: {source}")]
    Network {
        /// The network.
        what: &'static str,
        /// What went wrong.
        #[source]
        source: Box<crate::features::FeatureError>,
    },
    /// A method was run without a model it needs.
    #[error("this method needs {what}, which was not loaded")]
    MissingModel {
        /// The model.
        what: &'static str,
    },
    /// A pair's intrinsics were invalid or for another image size.
    #[error(transparent)]
    Intrinsics(#[from] intrinsics::IntrinsicsError),
    /// The run was cancelled (its [`crate::source::Cancel`] was set); nothing was returned.
    #[error("cancelled")]
    Cancelled,
    /// A pair got no estimate for a reason that is not an error of its own (an image skipped
    /// under `keep_going`), where one estimate was asked for.
    #[error("no estimate: {reason}")]
    NotEstimated {
        /// Why.
        reason: String,
    },
}

impl From<crate::onnx::OnnxError> for EstimateError {
    fn from(e: crate::onnx::OnnxError) -> Self {
        Self::Model(e.into())
    }
}
