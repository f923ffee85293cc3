//! One pair of images in memory by any method (`relpose infer a b`, the Python
//! `Estimator.estimate`): the same estimate record as a pair list gives.

use std::path::Path;
use std::time::Instant;

use image::RgbImage;
use nalgebra::Matrix3;

use super::EstimateError;
use super::intrinsics::{ImageRef, resolve_pair_intrinsics};
use super::two_stage::{
    Method, MethodOptions, Networks, PairEstimate, estimate_pair, is_too_small,
};
use crate::camera::ImageSize;
use crate::features::FeatureError;
use crate::records::{EstimateRecord, PairRecord};

/// One image of the pair.
#[derive(Debug, Clone, Copy)]
pub struct InputImage<'a> {
    /// The decoded image.
    pub image: &'a RgbImage,
    /// Its file, for the EXIF focal length (`None` for an image that is not a file).
    pub path: Option<&'a Path>,
    /// K given for it (stored-image pixels).
    pub k: Option<Matrix3<f64>>,
}

fn image_ref<'a>(i: &InputImage<'a>, name: &'a Option<String>) -> ImageRef<'a> {
    ImageRef {
        name: name.as_deref().unwrap_or_default(),
        path: i.path,
        size: ImageSize::new(i.image.width(), i.image.height()),
        k: i.k,
    }
}

/// The estimate record of `method` on images `a` and `b` of `pair` (whose `image_a` /
/// `image_b` name them, and whose `k_a` / `k_b` are used first), with the [`Networks`] the
/// method needs. A method that finds no pose gives a failed record (`q`, `t` null), not an
/// error.
pub fn estimate_images(
    nets: Networks<'_>,
    method: &MethodOptions,
    record_method: &str,
    pair: &PairRecord,
    a: &InputImage<'_>,
    b: &InputImage<'_>,
) -> Result<EstimateRecord, EstimateError> {
    let Networks { cnn: model, xfeat, glue } = nets;
    let started = Instant::now();
    let cnn = match method.method {
        Method::Features => None,
        Method::Cnn | Method::TwoStage => {
            let model = model.ok_or(EstimateError::MissingModel { what: "the CNN" })?;
            Some(model.estimate(a.image, b.image)?)
        }
    };
    if method.method == Method::Cnn {
        let ms = started.elapsed().as_secs_f64() * 1e3;
        return Ok(EstimateRecord::new(record_method, pair, cnn.as_ref(), ms));
    }
    let xfeat = xfeat.ok_or(EstimateError::MissingModel { what: "XFeat" })?;
    let detect = |i: &InputImage<'_>, name: &Option<String>| {
        xfeat.detect(i.image).map_err(|e| match e {
            FeatureError::Model(m) => EstimateError::Model(m),
            other => EstimateError::Features {
                image: name.clone().unwrap_or_else(|| "image".to_owned()),
                source: Box::new(other),
            },
        })
    };
    let (fa, fb) = rayon::join(|| detect(a, &pair.image_a), || detect(b, &pair.image_b));
    let (fa, fb) = match (fa, fb) {
        (Ok(fa), Ok(fb)) => (fa, fb),
        // an image below XFeat's 32-pixel cell: two-stage falls back to the CNN's pose
        (Err(e), _) | (_, Err(e)) if method.method == Method::TwoStage && is_too_small(&e) => {
            let ms = started.elapsed().as_secs_f64() * 1e3;
            return Ok(PairEstimate::cnn_only(cnn.as_ref()).record(record_method, pair, ms));
        }
        (fa, fb) => (fa?, fb?),
    };
    let (ia, ib) = (image_ref(a, &pair.image_a), image_ref(b, &pair.image_b));
    let k = resolve_pair_intrinsics(pair, &ia, &ib, &method.intrinsics)?;
    let e = estimate_pair(&fa, &fb, k.as_ref(), cnn.as_ref(), &method.two_stage, glue)?;
    Ok(e.record(record_method, pair, started.elapsed().as_secs_f64() * 1e3))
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
