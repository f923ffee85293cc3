//! [`Sampler`], the minimal-sample drawer of the LO-RANSAC loop: uniform or PROSAC.

use crate::rng::Rng;

/// Draws minimal samples: uniformly, or PROSAC-style from a growing prefix of the matches
/// sorted by decreasing score.
pub(super) struct Sampler {
    rng: Rng,
    n: usize,
    m: usize,
    order: Option<Vec<usize>>,
    t: usize,
    subset: usize,
    t_n: f64,
    t_n_prime: f64,
}

impl Sampler {
    pub(super) fn new(seed: u64, n: usize, m: usize, scores: Option<&[f64]>) -> Self {
        let order = scores.map(|s| {
            let mut o: Vec<usize> = (0..n).collect();
            o.sort_by(|&a, &b| s[b].total_cmp(&s[a]).then(a.cmp(&b)));
            o
        });
        // T_N = 200000 samples for the whole set; T_m for the first m.
        let mut t_n = 200_000.0;
        for i in 0..m {
            t_n *= (m - i) as f64 / (n - i) as f64;
        }
        Self { rng: Rng::new(seed, 0x5a4d), n, m, order, t: 0, subset: m, t_n, t_n_prime: 1.0 }
    }

    fn distinct_below(&mut self, limit: usize, out: &mut [usize], start: usize) {
        let mut k = start;
        while k < out.len() {
            let c = self.rng.below(limit);
            if !out[..k].contains(&c) {
                out[k] = c;
                k += 1;
            }
        }
    }

    pub(super) fn sample(&mut self, out: &mut [usize]) {
        debug_assert_eq!(out.len(), self.m);
        if self.order.is_none() {
            self.distinct_below(self.n, out, 0);
            return;
        }
        self.t += 1;
        while (self.t as f64) > self.t_n_prime && self.subset < self.n {
            let next = self.t_n * (self.subset + 1) as f64 / (self.subset + 1 - self.m) as f64;
            self.t_n_prime += (next - self.t_n).ceil().max(1.0);
            self.t_n = next;
            self.subset += 1;
        }
        if self.t_n_prime < self.t as f64 || self.subset >= self.n {
            self.distinct_below(self.subset, out, 0);
        } else {
            out[0] = self.subset - 1;
            // The rest from the first subset - 1.
            let mut k = 1;
            while k < out.len() {
                let c = self.rng.below(self.subset - 1);
                if !out[..k].contains(&c) {
                    out[k] = c;
                    k += 1;
                }
            }
        }
        if let Some(o) = &self.order {
            for v in out.iter_mut() {
                *v = o[*v];
            }
        }
    }
}
