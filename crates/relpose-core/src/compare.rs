//! Putting other methods' estimate records (`relpose eval --compare`) on a pair list: each
//! record is matched to the list's pair it is for, so that every method is scored on the
//! same pairs against the same ground truth, and records for other pairs are counted, not
//! silently mixed in.

use std::path::Path;

use crate::metrics;
use crate::pose::RelativePose;
use crate::records::{EstimateRecord, PairRecord};

/// Ground truths closer than this (degrees, rotation and translation direction) are the same.
const SAME_GT_DEG: f64 = 1e-3;

/// What identifies a pair across a pair list and estimate files: the view ids and the images'
/// file names, so that relative and absolute paths to one image agree (as Python's
/// `relpose.baselines.records.pair_key`).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct PairKey {
    id_a: Option<String>,
    id_b: Option<String>,
    name_a: Option<String>,
    name_b: Option<String>,
}

impl PairKey {
    fn new(
        id_a: &Option<String>,
        id_b: &Option<String>,
        image_a: &Option<String>,
        image_b: &Option<String>,
    ) -> Self {
        let name = |p: &Option<String>| {
            p.as_ref().map(|p| {
                Path::new(p).file_name().map_or_else(|| p.clone(), |n| n.to_string_lossy().into())
            })
        };
        Self {
            id_a: id_a.clone(),
            id_b: id_b.clone(),
            name_a: name(image_a),
            name_b: name(image_b),
        }
    }

    /// The key of a pair-list entry.
    pub fn of_pair(p: &PairRecord) -> Self {
        Self::new(&p.id_a, &p.id_b, &p.image_a, &p.image_b)
    }

    /// The key of an estimate record.
    pub fn of_record(r: &EstimateRecord) -> Self {
        Self::new(&r.id_a, &r.id_b, &r.image_a, &r.image_b)
    }
}

/// One method's records put on a pair list.
#[derive(Debug, Clone, PartialEq)]
pub struct MethodOnList {
    /// The method.
    pub method: String,
    /// Its records, one per matched pair of the list, in list order, re-scored against the
    /// list's ground truth (failures, and poses that are not valid rotations, as 180 degrees).
    pub records: Vec<EstimateRecord>,
    /// Its records that are for no pair of the list, repeat a pair, or carry another ground
    /// truth than the list's pair.
    pub unmatched: usize,
    /// Pairs of the list it has no record for.
    pub missing: usize,
}

/// Whether a record's ground truth (if it has one) is that of `pair` (if it has one).
fn same_ground_truth(pair: &PairRecord, r: &EstimateRecord) -> bool {
    let rotation = match (pair.q, r.q_gt) {
        (Some(a), Some(b)) => metrics::rotation_error_deg(a, b).is_ok_and(|e| e < SAME_GT_DEG),
        _ => true,
    };
    let translation = match (pair.t, r.t_gt) {
        (Some(a), Some(b)) => {
            metrics::translation_angle_error_deg(a, b).is_ok_and(|e| e < SAME_GT_DEG)
        }
        _ => true,
    };
    rotation && translation
}

/// Puts `records` (any number of methods, in the order they first appear) on `pairs`.
pub fn records_on_list(pairs: &[PairRecord], records: &[EstimateRecord]) -> Vec<MethodOnList> {
    let index: std::collections::HashMap<PairKey, usize> =
        pairs.iter().enumerate().rev().map(|(i, p)| (PairKey::of_pair(p), i)).collect();
    let mut methods: Vec<String> = Vec::new();
    for r in records {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    methods
        .into_iter()
        .map(|method| {
            let mut found: Vec<Option<&EstimateRecord>> = vec![None; pairs.len()];
            let mut unmatched = 0;
            for r in records.iter().filter(|r| r.method == method) {
                match index.get(&PairKey::of_record(r)) {
                    Some(&i) if found[i].is_none() && same_ground_truth(&pairs[i], r) => {
                        found[i] = Some(r);
                    }
                    _ => unmatched += 1,
                }
            }
            let missing = found.iter().filter(|f| f.is_none()).count();
            let records = pairs
                .iter()
                .zip(&found)
                .filter_map(|(pair, r)| {
                    let r = (*r)?;
                    let pose = match (r.failed, r.q, r.t) {
                        (false, Some(q), Some(t)) => RelativePose::from_raw(q, t).ok(),
                        _ => None,
                    };
                    let mut scored = EstimateRecord::new(&method, pair, pose.as_ref(), r.time_ms);
                    scored.inliers = r.inliers;
                    Some(scored)
                })
                .collect();
            MethodOnList { method, records, unmatched, missing }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(i: usize, angle: f64) -> PairRecord {
        PairRecord {
            id_a: Some(format!("{i:03}")),
            id_b: Some(format!("{:03}", i + 1)),
            image_a: Some(format!("images/{i:03}.png")),
            image_b: Some(format!("images/{:03}.png", i + 1)),
            q: Some([(angle / 2.0).cos(), 0.0, (angle / 2.0).sin(), 0.0]),
            t: Some([1.0, 0.0, 0.0]),
            ..PairRecord::default()
        }
    }

    fn perfect(method: &str, p: &PairRecord) -> EstimateRecord {
        let pose = RelativePose::from_raw(p.q.unwrap(), p.t.unwrap()).unwrap();
        EstimateRecord::new(method, p, Some(&pose), 1.0)
    }

    #[test]
    fn records_are_matched_by_ids_and_file_names_in_list_order() {
        let pairs: Vec<PairRecord> = (0..4).map(|i| pair(i, 0.1 * i as f64)).collect();
        // Another spelling of the image paths, reversed order, one pair missing.
        let mut records: Vec<EstimateRecord> = pairs[1..]
            .iter()
            .rev()
            .map(|p| {
                let mut r = perfect("sift", p);
                r.image_a = r.image_a.map(|s| format!("/data/scan/{s}"));
                r
            })
            .collect();
        records.push(EstimateRecord::new("orb", &pairs[0], None, 2.0));
        let on = records_on_list(&pairs, &records);
        assert_eq!(on.len(), 2);
        assert_eq!((on[0].method.as_str(), on[0].records.len()), ("sift", 3));
        assert_eq!((on[0].unmatched, on[0].missing), (0, 1));
        let ids: Vec<_> = on[0].records.iter().map(|r| r.id_a.clone().unwrap()).collect();
        assert_eq!(ids, ["001", "002", "003"]);
        assert!(on[0].records.iter().all(|r| r.roe_deg.unwrap() < 1e-6));
        assert_eq!((on[1].records.len(), on[1].missing), (1, 3));
        assert_eq!(on[1].records[0].roe_or_failure(), Some(180.0));
    }

    #[test]
    fn records_of_another_list_do_not_match() {
        let pairs: Vec<PairRecord> = (0..3).map(|i| pair(i, 0.1)).collect();
        // Same ids and names, other ground truth (another scene): not these pairs.
        let other: Vec<EstimateRecord> = (0..3)
            .map(|i| perfect("sift", &pair(i, 0.7)))
            .chain([perfect("sift", &pair(9, 0.1))])
            .collect();
        let on = records_on_list(&pairs, &other);
        assert_eq!((on[0].records.len(), on[0].unmatched, on[0].missing), (0, 4, 3));
        // A repeated record counts once.
        let twice = vec![perfect("sift", &pairs[0]), perfect("sift", &pairs[0])];
        let on = records_on_list(&pairs, &twice);
        assert_eq!((on[0].records.len(), on[0].unmatched), (1, 1));
    }

    #[test]
    fn errors_are_scored_against_the_lists_ground_truth() {
        let pairs = vec![pair(0, 0.2)];
        // A record without ground truth (an estimate-only run) gets the list's.
        let mut r = perfect("sift", &pairs[0]);
        r.q_gt = None;
        r.t_gt = None;
        r.roe_deg = None;
        r.rte_deg = None;
        let on = records_on_list(&pairs, &[r]);
        assert!(on[0].records[0].roe_deg.unwrap() < 1e-6);
        assert!(on[0].records[0].rte_deg.unwrap() < 1e-6);
    }
}
