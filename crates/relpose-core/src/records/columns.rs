//! The CSV columns of pair lists and estimate records, and a record's row of cells.

use super::{EstimateRecord, PairRecord};

/// The columns of the pair-list CSV, in order (vectors flattened as the reader expects).
pub fn pair_columns() -> Vec<String> {
    let mut c: Vec<String> = [
        "scene", "index_a", "index_b", "id_a", "id_b", "image_a", "image_b", "size_a_w",
        "size_a_h", "size_b_w", "size_b_h",
    ]
    .map(String::from)
    .to_vec();
    c.extend((0..9).map(|i| format!("k_a_{i}")));
    c.extend((0..9).map(|i| format!("k_b_{i}")));
    c.extend(
        ["q_w", "q_x", "q_y", "q_z", "t_x", "t_y", "t_z", "overlap", "baseline", "axis_angle_deg"]
            .map(String::from),
    );
    c
}

pub(super) fn pair_row(r: &PairRecord) -> Vec<String> {
    let mut row = vec![opt(&r.scene), opt(&r.index_a), opt(&r.index_b), opt(&r.id_a), opt(&r.id_b)];
    row.extend([opt(&r.image_a), opt(&r.image_b)]);
    for size in [r.size_a, r.size_b] {
        match size {
            Some(s) => row.extend(s.iter().map(u32::to_string)),
            None => row.extend([String::new(), String::new()]),
        }
    }
    row.extend(vec_cells(&r.k_a));
    row.extend(vec_cells(&r.k_b));
    row.extend(vec_cells(&r.q));
    row.extend(vec_cells(&r.t));
    row.extend([opt(&r.overlap), opt(&r.baseline), opt(&r.axis_angle_deg)]);
    row
}

/// The columns of the estimates CSV, in order (as `relpose.baselines.records` writes them).
pub const ESTIMATE_COLUMNS: [&str; 52] = [
    "method",
    "id_a",
    "id_b",
    "image_a",
    "image_b",
    "q_w",
    "q_x",
    "q_y",
    "q_z",
    "t_x",
    "t_y",
    "t_z",
    "q_gt_w",
    "q_gt_x",
    "q_gt_y",
    "q_gt_z",
    "t_gt_x",
    "t_gt_y",
    "t_gt_z",
    "roe_deg",
    "rte_deg",
    "failed",
    "inliers",
    "time_ms",
    "source",
    "confidence",
    "intrinsics",
    "k_a_0",
    "k_a_1",
    "k_a_2",
    "k_a_3",
    "k_a_4",
    "k_a_5",
    "k_a_6",
    "k_a_7",
    "k_a_8",
    "k_b_0",
    "k_b_1",
    "k_b_2",
    "k_b_3",
    "k_b_4",
    "k_b_5",
    "k_b_6",
    "k_b_7",
    "k_b_8",
    "degeneracy",
    "matches",
    "match_score",
    "cnn_deg",
    "parallax_deg",
    "rotation_sigma_deg",
    "translation_sigma_deg",
];

fn opt<T: ToString>(v: &Option<T>) -> String {
    v.as_ref().map_or_else(String::new, ToString::to_string)
}

fn vec_cells<const N: usize>(v: &Option<[f64; N]>) -> Vec<String> {
    match v {
        Some(a) => a.iter().map(f64::to_string).collect(),
        None => vec![String::new(); N],
    }
}

pub(super) fn estimate_row(r: &EstimateRecord) -> Vec<String> {
    let mut row =
        vec![r.method.clone(), opt(&r.id_a), opt(&r.id_b), opt(&r.image_a), opt(&r.image_b)];
    row.extend(vec_cells(&r.q));
    row.extend(vec_cells(&r.t));
    row.extend(vec_cells(&r.q_gt));
    row.extend(vec_cells(&r.t_gt));
    row.extend([
        opt(&r.roe_deg),
        opt(&r.rte_deg),
        r.failed.to_string(),
        opt(&r.inliers),
        r.time_ms.to_string(),
        opt(&r.source),
        opt(&r.confidence),
        opt(&r.intrinsics),
    ]);
    row.extend(vec_cells(&r.k_a));
    row.extend(vec_cells(&r.k_b));
    row.extend([
        opt(&r.degeneracy),
        opt(&r.matches),
        opt(&r.match_score),
        opt(&r.cnn_deg),
        opt(&r.parallax_deg),
        opt(&r.rotation_sigma_deg),
        opt(&r.translation_sigma_deg),
    ]);
    row
}
