//! The co-visibility of the views of a COLMAP model, from the tracks of its `points3D`.

use std::collections::BTreeMap;

/// Which views see points in common, from the tracks of `points3D`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Covisibility {
    /// The number of 3D points each view (by index in the scene) sees.
    pub points_seen: Vec<usize>,
    /// `(a, b) -> n`, `a < b`: the number of 3D points views a and b both see (pairs that see
    /// none are absent).
    pub shared: BTreeMap<(usize, usize), usize>,
}

impl Covisibility {
    /// The co-visibility overlap of views a and b: shared points over the smaller of their point
    /// counts, in [0, 1].
    pub fn overlap(&self, a: usize, b: usize) -> f64 {
        let key = if a < b { (a, b) } else { (b, a) };
        let shared = self.shared.get(&key).copied().unwrap_or(0);
        let fewer = self.points_seen[a].min(self.points_seen[b]);
        if fewer == 0 { 0.0 } else { shared as f64 / fewer as f64 }
    }
}

#[cfg(test)]
mod tests {
    use crate::datasets::colmap::read;
    use crate::datasets::colmap::tests::{fixture, write_model};
    use crate::pairs::{PairsError, covisible};

    #[test]
    fn covisibility_pairs() {
        let rec = read(&fixture("1")).unwrap();
        let cov = rec.covisibility.as_ref().unwrap();
        assert_eq!(cov.points_seen.len(), 3);
        let all = covisible(&rec.scene, cov, 0.0).unwrap();
        assert_eq!(
            all.pairs.iter().map(|p| (p.index_a, p.index_b)).collect::<Vec<_>>(),
            [(0, 1), (0, 2), (1, 2)]
        );
        for p in &all.pairs {
            let expected = cov.shared[&(p.index_a, p.index_b)] as f64
                / cov.points_seen[p.index_a].min(cov.points_seen[p.index_b]) as f64;
            assert_eq!(p.overlap, expected);
            assert!(p.overlap > 0.0 && p.overlap <= 1.0);
        }
        let most = all.pairs.iter().map(|p| p.overlap).fold(0.0, f64::max);
        let strict = covisible(&rec.scene, cov, most).unwrap();
        assert!(strict.pairs.iter().all(|p| p.overlap == most) && !strict.pairs.is_empty());
        assert!(matches!(covisible(&rec.scene, cov, 1.5), Err(PairsError::InvalidMinOverlap(_))));
    }

    #[test]
    fn covisible_views_that_share_a_centre_are_listed_not_dropped() {
        let d = tempfile::tempdir().unwrap();
        write_model(d.path(), "1 PINHOLE 100 80 100 100 50 40");
        let images = d.path().join("images.txt");
        let good = std::fs::read_to_string(&images).unwrap();
        // b rotated about a's centre: no baseline.
        std::fs::write(&images, good.replace("0 -1 0 0 1 b.png", "0 0 0 0 1 b.png")).unwrap();
        std::fs::write(d.path().join("points3D.txt"), "7 0 0 5 1 2 3 0.5 1 0 2 0\n").unwrap();
        let rec = read(d.path()).unwrap();
        let set = covisible(&rec.scene, rec.covisibility.as_ref().unwrap(), 0.0).unwrap();
        assert!(set.pairs.is_empty());
        assert_eq!(set.no_baseline, [(0, 1)]);
        assert!(set.no_baseline_note(&rec.scene).unwrap().contains("a-b"));
    }
}
