//! The crate-level error type: every module's error converts into it.

use std::path::PathBuf;

/// Any error of relpose-core.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A geometric quantity was degenerate or not finite.
    #[error(transparent)]
    Geometry(#[from] crate::pose::GeometryError),
    /// Two-view geometry could not be estimated.
    #[error(transparent)]
    Solve(#[from] crate::geometry::SolveError),
    /// A camera could not be built.
    #[error(transparent)]
    Camera(#[from] crate::camera::CameraError),
    /// A dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] crate::datasets::DatasetError),
    /// A metric could not be computed.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
    /// Pairs could not be generated.
    #[error(transparent)]
    Pairs(#[from] crate::pairs::PairsError),
    /// A model could not be loaded or run.
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    /// Learned features could not be computed.
    #[error(transparent)]
    Features(#[from] crate::features::FeatureError),
    /// A pair list could not be run.
    #[error(transparent)]
    Estimate(#[from] crate::pipeline::EstimateError),
    /// A picture of an estimate could not be drawn or written.
    #[error(transparent)]
    Draw(#[from] crate::draw::DrawError),
    /// A plot could not be drawn or written.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    /// A pair list or estimates file could not be read or written.
    #[error(transparent)]
    Records(#[from] crate::records::RecordsError),
    /// Candidate pairs could not be retrieved.
    #[error(transparent)]
    Retrieval(#[from] crate::retrieval::RetrievalError),
    /// An image could not be read or prepared, or a model's input policy not parsed.
    #[error(transparent)]
    Preprocess(#[from] crate::preprocess::PreprocessError),
    /// Synthetic data could not be made.
    #[error(transparent)]
    Synth(#[from] crate::synth::SynthError),
    /// A pair list could not be exported as a COLMAP database.
    #[error(transparent)]
    Export(#[from] crate::export::colmap_database::ExportError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
}

/// `Result` with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
