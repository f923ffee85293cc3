//! Real roots of univariate polynomials (Sturm sequences, bisection and Newton polishing).
//!
//! The five-point solver reduces to a degree-10 polynomial and the seven-point solver to a
//! cubic; both need every real root, precisely, and nothing else.

/// Evaluates `sum c[i] x^i` (Horner).
#[inline]
pub fn eval(c: &[f64], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &a| acc * x + a)
}

/// The value and the derivative of `sum c[i] x^i` at `x`.
#[inline]
fn eval_with_derivative(c: &[f64], x: f64) -> (f64, f64) {
    let mut p = 0.0;
    let mut dp = 0.0;
    for &a in c.iter().rev() {
        dp = dp * x + p;
        p = p * x + a;
    }
    (p, dp)
}

/// Drops leading coefficients that are negligible against the largest one.
fn trimmed(c: &[f64]) -> &[f64] {
    let scale = c.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut n = c.len();
    while n > 1 && c[n - 1].abs() <= 1e-14 * scale {
        n -= 1;
    }
    &c[..n]
}

/// The Sturm sequence `f_0 = p, f_1 = p', ..., f_L` of a polynomial, kept as the quotients of
/// its divisions: `f_(k+1) = -(f_(k-1) mod f_k) / s_k` with `s_k > 0`, so that
/// `f_(k-1) = q_k f_k - s_k f_(k+1)`. Evaluating the whole sequence at `x` then costs the last
/// two polynomials and one quotient a step (linear for a generic polynomial), instead of every
/// polynomial of the sequence (the recurrence of PoseLib's `sturm.h`, here for quotients of
/// any degree). The storage is borrowed, so the solvers' polynomials need no allocation.
struct Sturm<'a> {
    /// The quotients' ascending coefficients, `q_1` first.
    quot: &'a [f64],
    /// The number of coefficients of each quotient.
    qlen: &'a [usize],
    /// `s_1, s_2, ...`.
    scale: &'a [f64],
    /// `f_(L-1)`, ascending coefficients.
    second_last: &'a [f64],
    /// `f_L`, ascending coefficients.
    last: &'a [f64],
    /// Sign changes at minus infinity less those at plus infinity: the distinct real roots.
    total: usize,
}

/// Counts the sign changes of a sequence of values fed one by one, zeros skipped.
#[derive(Default)]
struct SignChanges {
    last: f64,
    changes: usize,
}

impl SignChanges {
    #[inline]
    fn push(&mut self, v: f64) {
        if v != 0.0 {
            if self.last != 0.0 && (v > 0.0) != (self.last > 0.0) {
                self.changes += 1;
            }
            self.last = v;
        }
    }
}

/// Scratch storage of a [`Sturm`] sequence: `values` holds `6 m` numbers and `qlen` `m`
/// counts for a polynomial of `m` coefficients.
struct SturmStorage<P, U> {
    values: P,
    qlen: U,
}

impl<P: AsMut<[f64]>, U: AsMut<[usize]>> SturmStorage<P, U> {
    /// The Sturm sequence of `p` (ascending coefficients, degree >= 1, non-zero leading
    /// coefficient): three polynomial slots of `m = p.len()` coefficients, then the quotients
    /// (at most `2 m` coefficients) and the scales (at most `m`).
    fn sequence(&mut self, p: &[f64]) -> Sturm<'_> {
        let m = p.len();
        let (polys, rest) = self.values.as_mut()[..6 * m].split_at_mut(3 * m);
        let (quot, scale) = rest.split_at_mut(2 * m);
        let qlen = self.qlen.as_mut();
        polys[..m].copy_from_slice(p);
        for i in 1..m {
            polys[m + i - 1] = p[i] * i as f64;
        }
        // Leading-coefficient signs at plus and minus infinity.
        let (mut at_pos, mut at_neg) = (SignChanges::default(), SignChanges::default());
        let mut lead = |c: f64, deg: usize| {
            at_pos.push(c);
            at_neg.push(if deg % 2 == 1 { -c } else { c });
        };
        lead(p[m - 1], m - 1);
        lead(polys[2 * m - 2], m - 2);
        // Slots of f_(k-1), f_k and the next remainder, and their lengths.
        let (mut a, mut b, mut c) = (0, 1, 2);
        let mut lens = [m, m - 1, 0];
        let (mut steps, mut qpos) = (0, 0);
        while lens[b] > 1 {
            let (la, lb) = (lens[a], lens[b]);
            polys.copy_within(a * m..a * m + la, c * m);
            let head = polys[b * m + lb - 1];
            let qn = la - lb + 1;
            for len in (lb..=la).rev() {
                let q = polys[c * m + len - 1] / head;
                let shift = len - lb;
                quot[qpos + shift] = q;
                for i in 0..lb {
                    polys[c * m + shift + i] -= q * polys[b * m + i];
                }
            }
            let mut len = lb - 1;
            let amax = polys[a * m..a * m + la].iter().fold(0.0f64, |x, v| x.max(v.abs()));
            let r = &mut polys[c * m..c * m + len];
            let rmax = r.iter().fold(0.0f64, |x, v| x.max(v.abs()));
            if rmax <= 1e-13 * amax {
                break; // a multiple root: the sequence ends with gcd(p, p').
            }
            // Strip negligible leading terms so that the division stays well defined.
            while len > 1 && r[len - 1].abs() <= 1e-13 * rmax {
                len -= 1;
            }
            for v in &mut r[..len] {
                *v = -*v / rmax;
            }
            lead(r[len - 1], len - 1);
            qlen[steps] = qn;
            scale[steps] = rmax;
            qpos += qn;
            steps += 1;
            lens[c] = len;
            (a, b, c) = (b, c, a);
        }
        let total = at_neg.changes.saturating_sub(at_pos.changes);
        let (polys, rest) = self.values.as_mut()[..6 * m].split_at(3 * m);
        let (quot, scale) = rest.split_at(2 * m);
        Sturm {
            quot: &quot[..qpos],
            qlen: &self.qlen.as_mut()[..steps],
            scale: &scale[..steps],
            second_last: &polys[a * m..a * m + lens[a]],
            last: &polys[b * m..b * m + lens[b]],
            total,
        }
    }
}

impl Sturm<'_> {
    /// Sign changes of the sequence at `x`, from `f_L` up to `f_0`.
    fn sign_changes(&self, x: f64) -> usize {
        let mut count = SignChanges::default();
        let mut next = eval(self.last, x);
        let mut cur = eval(self.second_last, x);
        count.push(next);
        count.push(cur);
        let mut end = self.quot.len();
        for (&n, &s) in self.qlen.iter().zip(self.scale).rev() {
            let q = &self.quot[end - n..end];
            end -= n;
            let prev = eval(q, x) * cur - s * next;
            count.push(prev);
            next = cur;
            cur = prev;
        }
        count.changes
    }
}

/// The root of `p` in `(lo, hi]` where `p` changes sign: Newton safeguarded by bisection
/// (a Newton step is taken only inside the bracket and when it is less than half the step
/// before it, so far-away starts on high-degree polynomials still converge fast).
fn refine_bracketed(p: &[f64], mut lo: f64, mut hi: f64) -> f64 {
    let mut flo = eval(p, lo);
    let mut x = 0.5 * (lo + hi);
    let mut prev_step = hi - lo;
    for _ in 0..200 {
        let (fx, dfx) = eval_with_derivative(p, x);
        if fx == 0.0 {
            return x;
        }
        if (fx > 0.0) == (flo > 0.0) {
            lo = x;
            flo = fx;
        } else {
            hi = x;
        }
        let newton = x - fx / dfx;
        // Converged: the Newton correction is at the rounding level of x (quadratic
        // convergence leaves nothing for another step to gain).
        if (newton - x).abs() <= 4.0 * f64::EPSILON * x.abs().max(1e-300) {
            return newton.max(lo).min(hi);
        }
        let next =
            if dfx != 0.0 && newton > lo && newton < hi && (newton - x).abs() < 0.5 * prev_step {
                newton
            } else {
                0.5 * (lo + hi)
            };
        prev_step = (next - x).abs();
        if prev_step <= 4.0 * f64::EPSILON * x.abs().max(1e-300)
            || hi - lo <= 4.0 * f64::EPSILON * hi.abs().max(lo.abs())
        {
            return next;
        }
        x = next;
    }
    x
}

/// Every distinct real root of `sum c[i] x^i`, ascending. Leading coefficients that are
/// negligible are dropped first; a constant or empty polynomial has no roots.
pub fn real_roots(c: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; c.len().saturating_sub(1)];
    let n = real_roots_into(c, &mut out);
    out.truncate(n);
    out
}

/// Polynomials of up to this many coefficients (the five-point solver's degree 10) find their
/// roots without allocating.
const STACK_LEN: usize = 11;

/// [`real_roots`] written into `out` (which needs `c.len() - 1` slots; roots beyond its length
/// are dropped); returns how many there are. Allocates nothing up to degree 10.
pub fn real_roots_into(c: &[f64], out: &mut [f64]) -> usize {
    if c.iter().any(|v| !v.is_finite()) {
        return 0;
    }
    let p = trimmed(c);
    if p.len() <= 1 || out.is_empty() {
        return 0;
    }
    if p.len() == 2 {
        out[0] = -p[0] / p[1];
        return 1;
    }
    let m = p.len();
    if m <= STACK_LEN {
        let mut storage = SturmStorage { values: [0.0; 6 * STACK_LEN], qlen: [0usize; STACK_LEN] };
        roots_with(p, &storage.sequence(p), out)
    } else {
        let mut storage = SturmStorage { values: vec![0.0; 6 * m], qlen: vec![0usize; m] };
        roots_with(p, &storage.sequence(p), out)
    }
}

/// The roots of `p` (trimmed, degree >= 2) isolated with its Sturm sequence `seq`.
fn roots_with(p: &[f64], seq: &Sturm<'_>, out: &mut [f64]) -> usize {
    if seq.total == 0 {
        return 0;
    }
    // Fujiwara's bound on the roots' magnitude: 2 max |a_(n-k) / a_n|^(1/k), the k-th roots
    // taken as exp(ln(a) / k) with one exponential for all of them.
    let deg = p.len() - 1;
    let lead = p[deg];
    let log_max = (1..=deg)
        .map(|k| {
            let a = (p[deg - k] / lead).abs();
            let a = if k == deg { 0.5 * a } else { a };
            if a > 0.0 { a.ln() / k as f64 } else { f64::NEG_INFINITY }
        })
        .fold(f64::NEG_INFINITY, f64::max);
    let bound = 2.0 * log_max.exp() * (1.0 + 1e-12) + 1e-300;
    let mut n = 0;
    let (vlo, vhi) = (seq.sign_changes(-bound), seq.sign_changes(bound));
    isolate(p, seq, (-bound, vlo), (bound, vhi), 0, out, &mut n);
    n
}

/// Pushes the roots of `p` in `(lo, hi]` onto `out`, ascending: bisection on the Sturm counts
/// `vlo`, `vhi` until an interval holds one root and `p` changes sign over it.
fn isolate(
    p: &[f64],
    seq: &Sturm<'_>,
    (lo, vlo): (f64, usize),
    (hi, vhi): (f64, usize),
    depth: usize,
    out: &mut [f64],
    n: &mut usize,
) {
    let count = vlo.saturating_sub(vhi);
    if count == 0 || *n >= out.len() {
        return;
    }
    if count == 1 {
        let (flo, fhi) = (eval(p, lo), eval(p, hi));
        if (flo > 0.0) != (fhi > 0.0) || fhi == 0.0 {
            out[*n] = refine_bracketed(p, lo, hi);
            *n += 1;
            return;
        }
    }
    let mid = 0.5 * (lo + hi);
    if depth > 200 || hi - lo <= 1e-14 * mid.abs().max(1e-300) {
        out[*n] = mid; // a cluster (multiple) root
        *n += 1;
        return;
    }
    let vmid = seq.sign_changes(mid);
    isolate(p, seq, (lo, vlo), (mid, vmid), depth + 1, out, n);
    isolate(p, seq, (mid, vmid), (hi, vhi), depth + 1, out, n);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The ascending coefficients of `prod (x - r)`.
    fn from_roots(roots: &[f64]) -> Vec<f64> {
        let mut c = vec![1.0];
        for r in roots {
            let mut next = vec![0.0; c.len() + 1];
            for (i, a) in c.iter().enumerate() {
                next[i + 1] += a;
                next[i] -= r * a;
            }
            c = next;
        }
        c
    }

    #[test]
    fn finds_the_roots_of_a_cubic_and_a_quadratic_without_real_roots() {
        let r = real_roots(&from_roots(&[-2.0, 0.5, 3.0]));
        assert_eq!(r.len(), 3);
        for (a, b) in r.iter().zip([-2.0, 0.5, 3.0]) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
        assert!(real_roots(&[1.0, 0.0, 1.0]).is_empty());
        assert!(real_roots(&[3.0]).is_empty());
        assert_eq!(real_roots(&[1.0, 2.0]), vec![-0.5]);
        assert!(real_roots(&[f64::NAN, 1.0, 1.0]).is_empty());
    }

    #[test]
    fn degree_ten_with_complex_pairs() {
        // (x^2 + 1)(x^2 + 4) times six real roots.
        let real = [-3.5, -1.25, -0.1, 0.2, 1.7, 6.0];
        let mut c = from_roots(&real);
        for s in [1.0, 4.0] {
            let mut next = vec![0.0; c.len() + 2];
            for (i, a) in c.iter().enumerate() {
                next[i] += s * a;
                next[i + 2] += a;
            }
            c = next;
        }
        let r = real_roots(&c);
        assert_eq!(r.len(), 6, "{r:?}");
        for (a, b) in r.iter().zip(real) {
            assert!((a - b).abs() < 1e-10, "{a} vs {b}");
        }
    }

    proptest! {
        #[test]
        fn recovers_separated_random_roots(mut rs in prop::collection::vec(-20.0f64..20.0, 1..10)) {
            rs.sort_by(f64::total_cmp);
            prop_assume!(rs.windows(2).all(|w| w[1] - w[0] > 0.05));
            let c = from_roots(&rs);
            let found = real_roots(&c);
            prop_assert_eq!(found.len(), rs.len());
            for (i, (a, b)) in found.iter().zip(&rs).enumerate() {
                // The coefficients in f64 already move a root by about eps times its
                // condition number (sum |c_k| |b|^k / |p'(b)|, large for roots close together
                // among large ones): the solver is asked for that, not for more.
                let size: f64 = c.iter().enumerate().map(|(k, ck)| ck.abs() * b.abs().powi(k as i32)).sum();
                let slope: f64 = rs.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, r)| (b - r).abs()).product();
                let tolerance = 1e-6 * (1.0 + b.abs()) + 64.0 * f64::EPSILON * size / slope;
                prop_assert!((a - b).abs() < tolerance, "{} vs {} (tolerance {})", a, b, tolerance);
            }
        }
    }
}
