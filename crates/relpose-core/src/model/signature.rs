//! Checking a CNN's encoder and head against docs/FORMATS.md: input and output names, element
//! types and shapes ([`check_signatures`]).

use std::path::Path;

use ort::session::Session;
use ort::value::ValueType;

use super::error::ModelError;
use crate::preprocess::InputPolicy;

fn describe(t: &ValueType) -> String {
    match t {
        ValueType::Tensor { ty, shape, .. } => {
            format!("{} [{}]", format!("{ty:?}").to_lowercase(), dims_text(shape))
        }
        other => format!("{other:?}"),
    }
}

/// Dimensions as `3, ?, ?` (`?` where dynamic, i.e. negative).
pub(super) fn dims_text(dims: &[i64]) -> String {
    dims.iter()
        .map(|&d| if d < 0 { "?".to_owned() } else { d.to_string() })
        .collect::<Vec<_>>()
        .join(", ")
}

fn tensor_f32_dims(t: &ValueType) -> Option<Vec<i64>> {
    match t {
        ValueType::Tensor { ty: ort::value::TensorElementType::Float32, shape, .. } => {
            Some(shape.iter().copied().collect())
        }
        _ => None,
    }
}

/// Checks names, types and shapes against docs/FORMATS.md; returns the embedding shape
/// without the batch dimension.
pub(super) fn check_signatures(
    encoder: &Session,
    head: &Session,
    policy: &InputPolicy,
    enc_path: &Path,
    head_path: &Path,
) -> Result<Vec<i64>, ModelError> {
    let sig = |path: &Path, what: String, expected: String, got: String| ModelError::Signature {
        path: path.to_path_buf(),
        what,
        expected,
        got,
    };
    let names = |outlets: &[ort::value::Outlet]| -> String {
        let n: Vec<&str> = outlets.iter().map(|o| o.name()).collect();
        format!("[{}]", n.join(", "))
    };
    // Encoder: one input `image` float32 [N, 3, H, W].
    let inputs = encoder.inputs();
    if inputs.len() != 1 || inputs[0].name() != "image" {
        return Err(sig(
            enc_path,
            "the inputs".into(),
            "one input named `image`".into(),
            names(inputs),
        ));
    }
    let image = &inputs[0];
    let expected_image = match policy.size {
        Some(s) => format!("float32 [N, 3, {}, {}] (relpose.input_size is {s})", s.height, s.width),
        None => "float32 [N, 3, H, W]".to_owned(),
    };
    let dims = tensor_f32_dims(image.dtype()).ok_or_else(|| {
        sig(enc_path, "input `image`".into(), expected_image.clone(), describe(image.dtype()))
    })?;
    let size_ok = match policy.size {
        Some(s) => {
            dims.len() == 4
                && dims[1] == 3
                && (dims[2] == i64::from(s.height) || dims[2] < 0)
                && (dims[3] == i64::from(s.width) || dims[3] < 0)
        }
        None => dims.len() == 4 && dims[1] == 3,
    };
    if !size_ok {
        return Err(sig(enc_path, "input `image`".into(), expected_image, describe(image.dtype())));
    }
    let outputs = encoder.outputs();
    let Some(embedding) = outputs.iter().find(|o| o.name() == "embedding") else {
        return Err(sig(
            enc_path,
            "the outputs".into(),
            "an output named `embedding`".into(),
            names(outputs),
        ));
    };
    let emb_dims =
        tensor_f32_dims(embedding.dtype()).filter(|d| d.len() >= 2).ok_or_else(|| {
            sig(
                enc_path,
                "output `embedding`".into(),
                "float32 [N, ...]".into(),
                describe(embedding.dtype()),
            )
        })?;
    let emb_rest: Vec<i64> = emb_dims[1..].to_vec();

    // Head: inputs `embedding_a`, `embedding_b` shaped as the embedding; outputs q [N, 4], t [N, 3].
    let hin = head.inputs();
    let mut head_names: Vec<&str> = hin.iter().map(|o| o.name()).collect();
    head_names.sort_unstable();
    if head_names != ["embedding_a", "embedding_b"] {
        return Err(sig(
            head_path,
            "the inputs".into(),
            "`embedding_a` and `embedding_b`".into(),
            names(hin),
        ));
    }
    let mut known_rest = emb_rest.clone();
    for input in hin {
        let d = tensor_f32_dims(input.dtype()).filter(|d| d.len() == emb_dims.len()).ok_or_else(
            || {
                sig(
                    head_path,
                    format!("input `{}`", input.name()),
                    format!(
                        "float32 shaped as the encoder's embedding {}",
                        describe(embedding.dtype())
                    ),
                    describe(input.dtype()),
                )
            },
        )?;
        for (k, (&h, e)) in d[1..].iter().zip(known_rest.iter_mut()).enumerate() {
            if h >= 0 && *e >= 0 && h != *e {
                return Err(sig(
                    head_path,
                    format!("input `{}` dimension {}", input.name(), k + 1),
                    format!("{} (the encoder's embedding {})", e, describe(embedding.dtype())),
                    describe(input.dtype()),
                ));
            }
            if *e < 0 {
                *e = h;
            }
        }
    }
    let hout = head.outputs();
    for (name, width) in [("q", 4), ("t", 3)] {
        let Some(o) = hout.iter().find(|o| o.name() == name) else {
            return Err(sig(
                head_path,
                "the outputs".into(),
                "outputs named `q` and `t`".into(),
                names(hout),
            ));
        };
        let ok =
            tensor_f32_dims(o.dtype()).is_some_and(|d| d.len() == 2 && (d[1] == width || d[1] < 0));
        if !ok {
            return Err(sig(
                head_path,
                format!("output `{name}`"),
                format!("float32 [N, {width}]"),
                describe(o.dtype()),
            ));
        }
    }
    Ok(known_rest)
}
