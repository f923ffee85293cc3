//! relpose-core: relative camera pose estimation between two images.
//!
//! Conventions (one truth for the whole project):
//! - A camera pose maps world to camera: `x_cam = R x_world + t`, centre `c = -R^T t`,
//!   OpenCV axes (x right, y down, z forward), pixels from the top-left with the centre of
//!   the first pixel at (0, 0).
//! - Images are taken upright, as displayed: an image file's EXIF orientation is applied on
//!   decode ([`orientation`]), and every K and pixel refers to that upright frame.
//! - The relative pose of a pair (1, 2) maps camera 1 to camera 2: `x_2 = R x_1 + t`, so
//!   `R = R2 R1^T`, `t = t2 - R t1`, reported with `|t| = 1` (as OpenCV `recoverPose`).
//! - Quaternions are Hamilton, ordered (w, x, y, z), sign fixed to `w >= 0`.
//! - ROE = `2 acos(|<q_est, q_gt>|)` and RTE = `acos(<t_est, t_gt>)`, both in degrees.

#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used, clippy::panic))]

pub mod atomic;
pub mod camera;
pub mod compare;
pub mod contact_sheet;
pub mod datasets;
pub mod draw;
pub mod error;
pub mod evaluate;
pub mod export;
pub mod features;
pub mod frustum;
pub mod geometry;
pub mod histogram;
pub mod io;
pub mod metrics;
pub mod model;
pub mod onnx;
pub mod orientation;
pub mod pairs;
pub mod pipeline;
pub mod plot;
pub mod pose;
pub mod preprocess;
pub mod records;
pub mod retrieval;
pub mod rng;
pub mod source;
pub mod synth;

pub use camera::{Camera, ImageSize};
pub use error::{Error, Result};
pub use nalgebra;
pub use pipeline::{Estimator, EstimatorConfig};
pub use pose::{Pose, RelativePose};
