//! What every run reads and reports, whichever networks it runs: where an image comes from
//! ([`ImageSource`]: a file or an image in memory), an image that could not be read
//! ([`ImageFailure`]), how far a run is ([`Progress`]) and how to stop it ([`Cancel`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::Matrix3;

use crate::preprocess::{self, PreprocessError, RgbImage};

/// Something a run can read an image from: a file, or an image in memory.
pub trait ImageSource: Sync {
    /// The decoded RGB image.
    fn load(&self) -> Result<RgbImage, PreprocessError>;
    /// How to name it in messages.
    fn label(&self) -> String;
    /// Its file, when it is one (the EXIF focal length is read from it).
    fn path(&self) -> Option<&Path> {
        None
    }
    /// K given with it (pixels of the image upright, as decoded), when there is one.
    fn given_k(&self) -> Option<Matrix3<f64>> {
        None
    }
}

impl<T: ImageSource + ?Sized> ImageSource for &T {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        (**self).load()
    }
    fn label(&self) -> String {
        (**self).label()
    }
    fn path(&self) -> Option<&Path> {
        (**self).path()
    }
    fn given_k(&self) -> Option<Matrix3<f64>> {
        (**self).given_k()
    }
}

impl ImageSource for PathBuf {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        self.as_path().load()
    }
    fn label(&self) -> String {
        self.as_path().label()
    }
    fn path(&self) -> Option<&Path> {
        Some(self)
    }
}

impl ImageSource for Path {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        preprocess::load_rgb(self)
    }
    fn label(&self) -> String {
        self.display().to_string()
    }
    fn path(&self) -> Option<&Path> {
        Some(self)
    }
}

impl ImageSource for RgbImage {
    fn load(&self) -> Result<RgbImage, PreprocessError> {
        Ok(self.clone())
    }
    fn label(&self) -> String {
        format!("{}x{} array", self.width(), self.height())
    }
}

/// Progress of a run: steps done out of all steps (images prepared plus pairs estimated).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Steps done.
    pub done: usize,
    /// All steps.
    pub total: usize,
}

/// An image that could not be read during a `keep_going` run.
#[derive(Debug)]
pub struct ImageFailure {
    /// The image's index.
    pub index: usize,
    /// Its label (path).
    pub label: String,
    /// What went wrong.
    pub error: PreprocessError,
}

/// A cancellation flag shared with whoever may stop a run (a Ctrl-C handler): once set, the
/// run stops before its next batch of images or pair and returns
/// [`crate::pipeline::EstimateError::Cancelled`].
#[derive(Debug, Clone, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A flag that is not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag shared with `flag` (as a signal handler registers it).
    pub fn from_flag(flag: Arc<AtomicBool>) -> Self {
        Self(flag)
    }

    /// Sets the flag.
    pub fn cancel(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether the flag is set.
    pub fn is_cancelled(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

impl PartialEq for Cancel {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl Eq for Cancel {}
