//! Repeated correspondences counted once. A match given twice is one observation: were it
//! counted twice, five points each given twenty times would be 100 inliers, and the minimal
//! solver's exact fit of five points a well-supported pose. The solvers run on the distinct
//! correspondences and report each input's inlier flag as its first copy's.

use std::collections::HashMap;

use nalgebra::Vector2;

/// The distinct correspondences of a list that has repeats.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Distinct {
    /// The index of each distinct correspondence's first occurrence.
    keep: Vec<usize>,
    /// For every input, the position in `keep` of its first copy.
    of: Vec<usize>,
}

/// The distinct correspondences of `x1[i] <-> x2[i]` (equal when all four coordinates are;
/// `-0.0` equals `0.0`), or `None` when there are no repeats (nothing to copy). `x1` and `x2`
/// must have the same length.
pub(crate) fn distinct(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Option<Distinct> {
    let key =
        |p: &Vector2<f64>, q: &Vector2<f64>| [p.x, p.y, q.x, q.y].map(|v| (v + 0.0).to_bits());
    let mut first: HashMap<[u64; 4], usize> = HashMap::with_capacity(x1.len());
    let mut keep = Vec::with_capacity(x1.len());
    let of: Vec<usize> = x1
        .iter()
        .zip(x2)
        .enumerate()
        .map(|(i, (p, q))| {
            *first.entry(key(p, q)).or_insert_with(|| {
                keep.push(i);
                keep.len() - 1
            })
        })
        .collect();
    (keep.len() < x1.len()).then_some(Distinct { keep, of })
}

impl Distinct {
    /// The values of the distinct correspondences (`values` has one per input).
    pub(crate) fn pick<T: Copy>(&self, values: &[T]) -> Vec<T> {
        self.keep.iter().map(|&i| values[i]).collect()
    }

    /// Each input's flag: its first copy's (`flags` has one per distinct correspondence).
    pub(crate) fn spread(&self, flags: &[bool]) -> Vec<bool> {
        self.of.iter().map(|&j| flags[j]).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_are_found_and_flags_spread_back() {
        let p = |x: f64, y: f64| Vector2::new(x, y);
        let x1 = [p(1.0, 2.0), p(3.0, 4.0), p(1.0, 2.0), p(-0.0, 0.0), p(0.0, 0.0)];
        let x2 = [p(5.0, 6.0), p(7.0, 8.0), p(5.0, 6.0), p(1.0, 1.0), p(1.0, 1.0)];
        let d = distinct(&x1, &x2).unwrap();
        assert_eq!(d.pick(&[10, 11, 12, 13, 14]), [10, 11, 13]);
        assert_eq!(d.spread(&[true, false, true]), [true, false, true, true, true]);
        // The same point in image 1 with another in image 2 is another correspondence.
        assert!(distinct(&x1[..2], &x2[..2]).is_none());
        assert!(distinct(&[p(1.0, 2.0); 2], &[p(5.0, 6.0), p(5.0, 7.0)]).is_none());
    }
}
