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

/// A Sturm sequence stored flat (one allocation): polynomial `k` is
/// `coef[k * stride..k * stride + lens[k]]`, ascending coefficients.
struct Sturm {
    coef: Vec<f64>,
    stride: usize,
    lens: Vec<usize>,
    count: usize,
}

impl Sturm {
    /// The Sturm sequence of `p` (ascending coefficients, degree >= 1). Polynomial `k` has
    /// at most `p.len() - k` coefficients, so `p.len()` slots of `p.len()` suffice.
    fn new(p: &[f64]) -> Self {
        let stride = p.len();
        let mut coef = vec![0.0; stride * stride];
        let mut lens = vec![0usize; stride];
        coef[..stride].copy_from_slice(p);
        lens[0] = stride;
        for i in 1..stride {
            coef[stride + i - 1] = p[i] * i as f64;
        }
        lens[1] = stride - 1;
        let mut count = 2;
        while lens[count - 1] > 1 {
            let (prev, rest) = coef.split_at_mut(count * stride);
            let a = &prev[(count - 2) * stride..(count - 2) * stride + lens[count - 2]];
            let b = &prev[(count - 1) * stride..(count - 1) * stride + lens[count - 1]];
            // The remainder a mod b, computed in the next slot.
            let r = &mut rest[..a.len()];
            r.copy_from_slice(a);
            let lead = b[b.len() - 1];
            let mut len = a.len();
            while len >= b.len() {
                let q = r[len - 1] / lead;
                let shift = len - b.len();
                for (i, bi) in b.iter().enumerate() {
                    r[shift + i] -= q * bi;
                }
                len -= 1;
            }
            let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let rmax = r[..len].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if rmax <= 1e-13 * scale {
                break; // a multiple root: the sequence ends with gcd(p, p').
            }
            // Strip negligible leading terms so that the division stays well defined.
            while len > 1 && r[len - 1].abs() <= 1e-13 * rmax {
                len -= 1;
            }
            for v in &mut r[..len] {
                *v = -*v / rmax;
            }
            lens[count] = len;
            count += 1;
        }
        Self { coef, stride, lens, count }
    }

    fn poly(&self, k: usize) -> &[f64] {
        &self.coef[k * self.stride..k * self.stride + self.lens[k]]
    }

    /// Sign changes of the sequence at `x`.
    fn sign_changes(&self, x: f64) -> usize {
        let mut changes = 0;
        let mut last = 0.0f64;
        for k in 0..self.count {
            let v = eval(self.poly(k), x);
            if v != 0.0 {
                if last != 0.0 && (v > 0.0) != (last > 0.0) {
                    changes += 1;
                }
                last = v;
            }
        }
        changes
    }

    /// Sign changes at +infinity or -infinity (signs of the leading coefficients).
    fn sign_changes_at_infinity(&self, positive: bool) -> usize {
        let mut changes = 0;
        let mut last = 0.0f64;
        for k in 0..self.count {
            let p = self.poly(k);
            let deg = p.len() - 1;
            let mut v = p[deg];
            if !positive && deg % 2 == 1 {
                v = -v;
            }
            if v != 0.0 {
                if last != 0.0 && (v > 0.0) != (last > 0.0) {
                    changes += 1;
                }
                last = v;
            }
        }
        changes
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
    if c.iter().any(|v| !v.is_finite()) {
        return Vec::new();
    }
    let p = trimmed(c);
    if p.len() <= 1 {
        return Vec::new();
    }
    if p.len() == 2 {
        return vec![-p[0] / p[1]];
    }
    let seq = Sturm::new(p);
    // Fujiwara's bound on the roots' magnitude: 2 max |a_(n-k) / a_n|^(1/k).
    let deg = p.len() - 1;
    let lead = p[deg];
    let bound = 2.0
        * (1..=deg)
            .map(|k| {
                let a = (p[deg - k] / lead).abs();
                if k == deg { (0.5 * a).powf(1.0 / k as f64) } else { a.powf(1.0 / k as f64) }
            })
            .fold(0.0f64, f64::max)
        * (1.0 + 1e-12)
        + 1e-300;
    let total =
        seq.sign_changes_at_infinity(false).saturating_sub(seq.sign_changes_at_infinity(true));
    let mut roots = Vec::with_capacity(total);
    if total == 0 {
        return roots;
    }
    // Intervals (lo, hi] with their sign-change counts.
    let mut stack = vec![(-bound, bound, seq.sign_changes(-bound), seq.sign_changes(bound), 0)];
    while let Some((lo, hi, vlo, vhi, depth)) = stack.pop() {
        let count = vlo.saturating_sub(vhi);
        if count == 0 {
            continue;
        }
        if count == 1 {
            let (flo, fhi) = (eval(p, lo), eval(p, hi));
            if (flo > 0.0) != (fhi > 0.0) || fhi == 0.0 {
                roots.push(refine_bracketed(p, lo, hi));
                continue;
            }
        }
        let mid = 0.5 * (lo + hi);
        if depth > 200 || hi - lo <= 1e-14 * mid.abs().max(1e-300) {
            roots.push(mid); // a cluster (multiple) root
            continue;
        }
        let vmid = seq.sign_changes(mid);
        stack.push((lo, mid, vlo, vmid, depth + 1));
        stack.push((mid, hi, vmid, vhi, depth + 1));
    }
    roots.sort_by(f64::total_cmp);
    roots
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
