//! The essential matrix: five-point (Nistér 2004) and normalised eight-point (Hartley 1997)
//! solvers, decomposition into the four (R, t) candidates and the cheirality test.
//!
//! Convention: `x_2 = R x_1 + t`, so `E = [t]_x R` and `x_2^T E x_1 = 0` for the bearing
//! vectors (or normalised image points `K^-1 (u, v, 1)`) of one scene point in both views.

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::poly;

/// A rotation and a unit translation `(R, t)`.
pub type Motion = (Matrix3<f64>, Vector3<f64>);

/// The cross-product matrix `[v]_x` (`[v]_x w = v x w`).
#[inline]
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The essential matrix `[t]_x R` of a relative pose.
pub fn essential_from_pose(r: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix3<f64> {
    skew(t) * r
}

/// Orthonormal basis vectors of the null space of the rows of a `K x 9` system, found with
/// Householder reflections of its transpose: returns the last `9 - K` columns of `Q`.
pub(crate) fn null_space<const K: usize, const M: usize>(rows: &[[f64; 9]; K]) -> [[f64; 9]; M] {
    // a: 9 x K, column k = rows[k].
    let mut a = rows.map(|r| r);
    let mut vs = [[0.0f64; 9]; K];
    for k in 0..K {
        let norm = (k..9).map(|i| a[k][i] * a[k][i]).sum::<f64>().sqrt();
        let alpha = if a[k][k] > 0.0 { -norm } else { norm };
        let mut v = [0.0f64; 9];
        v[k..9].copy_from_slice(&a[k][k..9]);
        v[k] -= alpha;
        let vn = (k..9).map(|i| v[i] * v[i]).sum::<f64>().sqrt();
        if vn > 0.0 {
            for vi in v.iter_mut().skip(k) {
                *vi /= vn;
            }
        }
        // Apply H = I - 2 v v^T to the remaining columns.
        for col in a.iter_mut().skip(k) {
            let d: f64 = (k..9).map(|i| v[i] * col[i]).sum();
            for i in k..9 {
                col[i] -= 2.0 * d * v[i];
            }
        }
        vs[k] = v;
    }
    let mut out = [[0.0f64; 9]; M];
    for (j, q) in out.iter_mut().enumerate() {
        q[K + j] = 1.0;
        for v in vs.iter().rev() {
            let d: f64 = (0..9).map(|i| v[i] * q[i]).sum();
            for i in 0..9 {
                q[i] -= 2.0 * d * v[i];
            }
        }
    }
    out
}

/// The epipolar constraint row of one correspondence: `row . vec(E) = x2^T E x1` with `E`
/// in row-major order.
#[inline]
fn constraint_row(x1: &Vector3<f64>, x2: &Vector3<f64>) -> [f64; 9] {
    [
        x2.x * x1.x,
        x2.x * x1.y,
        x2.x * x1.z,
        x2.y * x1.x,
        x2.y * x1.y,
        x2.y * x1.z,
        x2.z * x1.x,
        x2.z * x1.y,
        x2.z * x1.z,
    ]
}

/// A row-major 9-vector as a 3x3 matrix.
#[inline]
pub(crate) fn mat_from_row_major(v: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8])
}

// Polynomials in (x, y, z) of degree <= 3, stored compactly: a linear one as the coefficients
// of `LIN`, a quadratic one as those of `QUAD`, a cubic one as those of `COLUMNS`, each
// monomial x^a y^b z^c named by its code 16a + 4b + c (multiplying monomials adds codes).
const LIN: [usize; 4] = [16, 4, 1, 0];
const QUAD: [usize; 10] = [32, 20, 17, 8, 5, 2, 16, 4, 1, 0];

/// The position of monomial `code` in `order`.
const fn position(order: &[usize], code: usize) -> usize {
    let mut i = 0;
    while order[i] != code {
        i += 1;
    }
    i
}

/// Where the product of monomials `left[i]` and `right[j]` lies in `order`.
const fn products<const A: usize, const B: usize>(
    left: &[usize; A],
    right: &[usize; B],
    order: &[usize],
) -> [[usize; B]; A] {
    let mut t = [[0; B]; A];
    let mut i = 0;
    while i < A {
        let mut j = 0;
        while j < B {
            t[i][j] = position(order, left[i] + right[j]);
            j += 1;
        }
        i += 1;
    }
    t
}

/// Where the product of `LIN[i]` and `LIN[j]` lies in `QUAD`.
const LIN_LIN: [[usize; 4]; 4] = products(&LIN, &LIN, &QUAD);
/// Where the product of `QUAD[i]` and `LIN[j]` lies in `COLUMNS`.
const QUAD_LIN: [[usize; 4]; 10] = products(&QUAD, &LIN, &COLUMNS);

#[inline]
fn mul_lin_lin(p: &[f64; 4], q: &[f64; 4], out: &mut [f64; 10], s: f64) {
    for i in 0..4 {
        let pi = p[i] * s;
        for j in 0..4 {
            out[LIN_LIN[i][j]] += pi * q[j];
        }
    }
}

#[inline]
fn mul_quad_lin(p: &[f64; 10], q: &[f64; 4], out: &mut [f64; 20], s: f64) {
    for i in 0..10 {
        let pi = p[i] * s;
        for j in 0..4 {
            out[QUAD_LIN[i][j]] += pi * q[j];
        }
    }
}

/// Monomial order of the 10 x 20 constraint matrix (Nistér's): the first ten columns are
/// eliminated; rows 4..10 then pair up as `(x^2 z, x^2)`, `(y^2 z, y^2)`, `(xyz, xy)`.
const COLUMNS: [usize; 20] = [
    48, // x^3
    12, // y^3
    36, // x^2 y
    24, // x y^2
    33, // x^2 z
    32, // x^2
    9,  // y^2 z
    8,  // y^2
    21, // x y z
    20, // x y
    18, // x z^2
    17, // x z
    16, // x
    6,  // y z^2
    5,  // y z
    4,  // y
    3,  // z^3
    2,  // z^2
    1,  // z
    0,  // 1
];

/// A polynomial in z of degree <= 10 (ascending coefficients, `n` of them), on the stack:
/// the five-point solver builds about thirty of these per sample.
#[derive(Clone, Copy)]
struct ZPoly {
    c: [f64; 11],
    n: usize,
}

impl ZPoly {
    fn new(c: &[f64]) -> Self {
        let mut out = [0.0; 11];
        out[..c.len()].copy_from_slice(c);
        Self { c: out, n: c.len() }
    }

    fn coefs(&self) -> &[f64] {
        &self.c[..self.n]
    }

    fn mul(&self, o: &Self) -> Self {
        let mut c = [0.0; 11];
        for (i, x) in self.coefs().iter().enumerate() {
            for (j, y) in o.coefs().iter().enumerate() {
                c[i + j] += x * y;
            }
        }
        Self { c, n: self.n + o.n - 1 }
    }

    fn add_scaled(&self, o: &Self, s: f64) -> Self {
        let mut c = self.c;
        for (ci, oi) in c.iter_mut().zip(o.coefs()) {
            *ci += s * oi;
        }
        Self { c, n: self.n.max(o.n) }
    }

    /// `z * self`.
    fn shifted(&self) -> Self {
        let mut c = [0.0; 11];
        c[1..=self.n].copy_from_slice(self.coefs());
        Self { c, n: self.n + 1 }
    }
}

/// Every essential matrix (up to 10, unit Frobenius norm) consistent with five
/// correspondences `x2^T E x1 = 0` (Nistér 2004: a 10 x 20 elimination, a degree-10
/// polynomial in z solved with Sturm sequences, x and y from a 3 x 3 null vector, then up to four
/// Gauss-Newton steps on the ten cubic constraints).
///
/// The points are bearing vectors or normalised image points (any non-zero scale). Fewer
/// than ten matrices come back when roots are complex; none for degenerate samples.
pub fn five_point(x1: &[Vector3<f64>; 5], x2: &[Vector3<f64>; 5]) -> Vec<Matrix3<f64>> {
    five_point_with(x1, x2, true)
}

/// [`five_point`], with the Gauss-Newton polishing of each root optional: RANSAC skips it
/// (its hypotheses come from noisy samples and are refined anyway; the polishing is about
/// a third of the solver's time), the exact solver keeps it.
#[allow(clippy::needless_range_loop)] // (i, j) index several 3 x 3 tables at once
pub fn five_point_with(
    x1: &[Vector3<f64>; 5],
    x2: &[Vector3<f64>; 5],
    polish_roots: bool,
) -> Vec<Matrix3<f64>> {
    let rows: [[f64; 9]; 5] = std::array::from_fn(|i| constraint_row(&x1[i], &x2[i]));
    let basis: [[f64; 9]; 4] = null_space::<5, 4>(&rows);
    // E = x X + y Y + z Z + W, entry (i, j) is a linear polynomial.
    let e: [[[f64; 4]; 3]; 3] = std::array::from_fn(|i| {
        std::array::from_fn(|j| std::array::from_fn(|v| basis[v][3 * i + j]))
    });
    // S = E E^T (quadratic), symmetric.
    let mut s = [[[0.0; 10]; 3]; 3];
    for i in 0..3 {
        for k in i..3 {
            let mut acc = [0.0; 10];
            for j in 0..3 {
                mul_lin_lin(&e[i][j], &e[k][j], &mut acc, 1.0);
            }
            s[i][k] = acc;
            s[k][i] = acc;
        }
    }
    let mut trace = [0.0; 10];
    for (i, si) in s.iter().enumerate() {
        for (t, v) in trace.iter_mut().zip(si[i].iter()) {
            *t += v;
        }
    }
    // The ten cubic constraints, coefficients in `COLUMNS` order.
    let mut m = [[0.0f64; 20]; 10];
    // Row 0: det(E) = e_0 . (e_1 x e_2).
    for j in 0..3 {
        let (a, b) = ((j + 1) % 3, (j + 2) % 3);
        let mut c = [0.0; 10];
        mul_lin_lin(&e[1][a], &e[2][b], &mut c, 1.0);
        mul_lin_lin(&e[1][b], &e[2][a], &mut c, -1.0);
        mul_quad_lin(&c, &e[0][j], &mut m[0], 1.0);
    }
    // Rows 1..10: 2 E E^T E - tr(E E^T) E = 0.
    for i in 0..3 {
        for l in 0..3 {
            let row = &mut m[1 + 3 * i + l];
            for k in 0..3 {
                mul_quad_lin(&s[i][k], &e[k][l], row, 2.0);
            }
            mul_quad_lin(&trace, &e[i][l], row, -1.0);
        }
    }
    let Some(g) = eliminate(&m) else {
        return Vec::new();
    };
    // Row r: monomial_r + sum_k g[r, k] m_{10 + k} = 0. Split each into the coefficients of
    // x, y and 1 as polynomials in z (ascending).
    let xpart = |r: usize| ZPoly::new(&[g[r][2], g[r][1], g[r][0]]);
    let ypart = |r: usize| ZPoly::new(&[g[r][5], g[r][4], g[r][3]]);
    let cpart = |r: usize| ZPoly::new(&[g[r][9], g[r][8], g[r][7], g[r][6]]);
    // k = <e> - z <f> with (e, f) = rows (4, 5), (6, 7), (8, 9).
    let combine = |re: usize, rf: usize| -> [ZPoly; 3] {
        [
            xpart(re).add_scaled(&xpart(rf).shifted(), -1.0),
            ypart(re).add_scaled(&ypart(rf).shifted(), -1.0),
            cpart(re).add_scaled(&cpart(rf).shifted(), -1.0),
        ]
    };
    let bm = [combine(4, 5), combine(6, 7), combine(8, 9)];
    // det B(z): degree 10.
    let minor = |r1: usize, c1: usize, r2: usize, c2: usize| {
        bm[r1][c1].mul(&bm[r2][c2]).add_scaled(&bm[r1][c2].mul(&bm[r2][c1]), -1.0)
    };
    let det = bm[0][0]
        .mul(&minor(1, 1, 2, 2))
        .add_scaled(&bm[0][1].mul(&minor(1, 0, 2, 2)), -1.0)
        .add_scaled(&bm[0][2].mul(&minor(1, 0, 2, 1)), 1.0);
    let mut roots = [0.0; 10];
    let count = poly::real_roots_into(det.coefs(), &mut roots);
    let mut out = Vec::with_capacity(count);
    for &z in &roots[..count] {
        let rows: [Vector3<f64>; 3] = std::array::from_fn(|r| {
            Vector3::new(
                poly::eval(bm[r][0].coefs(), z),
                poly::eval(bm[r][1].coefs(), z),
                poly::eval(bm[r][2].coefs(), z),
            )
        });
        let candidates =
            [rows[0].cross(&rows[1]), rows[0].cross(&rows[2]), rows[1].cross(&rows[2])];
        let Some(v) =
            candidates.iter().max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))
        else {
            continue;
        };
        if v.z.abs() <= 1e-14 * v.norm() || !v.iter().all(|c| c.is_finite()) {
            continue;
        }
        let (x, y, z) = if polish_roots {
            polish(&m, v.x / v.z, v.y / v.z, z)
        } else {
            (v.x / v.z, v.y / v.z, z)
        };
        let mut ev = [0.0f64; 9];
        for (k, evk) in ev.iter_mut().enumerate() {
            *evk = x * basis[0][k] + y * basis[1][k] + z * basis[2][k] + basis[3][k];
        }
        let em = mat_from_row_major(&ev);
        let n = em.norm();
        if n > 0.0 && n.is_finite() {
            out.push(em / n);
        }
    }
    out
}

/// The rows 4..10 of `G = A^-1 B` for the constraint matrix `[A | B]` (`A`: the first ten
/// columns), which is all the solver reads: Gaussian elimination with partial pivoting, then
/// back substitution from the last row up to row 4 only. `None` when `A` is singular or the
/// result is not finite.
fn eliminate(m: &[[f64; 20]; 10]) -> Option<[[f64; 10]; 10]> {
    let mut m = *m;
    for k in 0..10 {
        let p = (k..10).max_by(|&a, &b| m[a][k].abs().total_cmp(&m[b][k].abs()))?;
        m.swap(k, p);
        let pivot = m[k][k];
        if !(pivot != 0.0) || !pivot.is_finite() {
            return None;
        }
        let (top, below) = m.split_at_mut(k + 1);
        let row = &top[k];
        for r in below.iter_mut() {
            let f = r[k] / pivot;
            if f != 0.0 {
                for j in k + 1..20 {
                    r[j] -= f * row[j];
                }
            }
        }
    }
    let mut g = [[0.0f64; 10]; 10];
    for r in (4..10).rev() {
        let (head, later) = g[r..].split_at_mut(1);
        for (c, out) in head[0].iter_mut().enumerate() {
            let mut v = m[r][10 + c];
            for (j, gj) in later.iter().enumerate() {
                v -= m[r][r + 1 + j] * gj[c];
            }
            *out = v / m[r][r];
        }
    }
    g[4..].iter().flatten().all(|v| v.is_finite()).then_some(g)
}

/// Gauss-Newton polishing of a root (x, y, z) of the ten cubic constraints (rows of `m`,
/// monomials in [`COLUMNS`] order): up to four steps, each kept only if it lowers the
/// residual.
fn polish(m: &[[f64; 20]; 10], mut x: f64, mut y: f64, mut z: f64) -> (f64, f64, f64) {
    let residual = |x: f64, y: f64, z: f64| -> (nalgebra::SVector<f64, 10>, SMatrix<f64, 10, 3>) {
        let pw = |v: f64| [1.0, v, v * v, v * v * v];
        let (px, py, pz) = (pw(x), pw(y), pw(z));
        let mut mono = [0.0f64; 20];
        let mut d = [[0.0f64; 3]; 20];
        for (k, &idx) in COLUMNS.iter().enumerate() {
            let (a, b, c) = (idx / 16, (idx / 4) % 4, idx % 4);
            mono[k] = px[a] * py[b] * pz[c];
            if a > 0 {
                d[k][0] = a as f64 * px[a - 1] * py[b] * pz[c];
            }
            if b > 0 {
                d[k][1] = b as f64 * px[a] * py[b - 1] * pz[c];
            }
            if c > 0 {
                d[k][2] = c as f64 * px[a] * py[b] * pz[c - 1];
            }
        }
        // The products by hand: over arrays they unroll, where nalgebra's generic product
        // of these shapes went through a strided loop.
        let row = |i: usize| -> (f64, [f64; 3]) {
            let (mut r, mut j) = (0.0, [0.0; 3]);
            for (k, &mik) in m[i].iter().enumerate() {
                r += mik * mono[k];
                for (jc, dc) in j.iter_mut().zip(&d[k]) {
                    *jc += mik * dc;
                }
            }
            (r, j)
        };
        let rows: [(f64, [f64; 3]); 10] = std::array::from_fn(row);
        (
            nalgebra::SVector::<f64, 10>::from_fn(|i, _| rows[i].0),
            SMatrix::<f64, 10, 3>::from_fn(|i, c| rows[i].1[c]),
        )
    };
    for _ in 0..4 {
        let (r, j) = residual(x, y, z);
        let Some(step) = (j.transpose() * j).cholesky().map(|c| c.solve(&(j.transpose() * r)))
        else {
            break;
        };
        let (nx, ny, nz) = (x - step[0], y - step[1], z - step[2]);
        if !(nx.is_finite() && ny.is_finite() && nz.is_finite()) {
            break;
        }
        if residual(nx, ny, nz).0.norm_squared() < r.norm_squared() {
            (x, y, z) = (nx, ny, nz);
        } else {
            break;
        }
    }
    (x, y, z)
}

/// Hartley's normalising similarity for points with z = 1: centroid to the origin, mean
/// distance sqrt(2). Returns (T, points mapped by T).
fn normalising_transform(points: &[Vector3<f64>]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let (mut cx, mut cy) = (0.0, 0.0);
    for p in points {
        cx += p.x / p.z;
        cy += p.y / p.z;
    }
    cx /= n;
    cy /= n;
    let mean_dist = points
        .iter()
        .map(|p| ((p.x / p.z - cx).powi(2) + (p.y / p.z - cy).powi(2)).sqrt())
        .sum::<f64>()
        / n;
    if !(mean_dist > 1e-300) || !mean_dist.is_finite() {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Some(Matrix3::new(s, 0.0, -s * cx, 0.0, s, -s * cy, 0.0, 0.0, 1.0))
}

/// The 3x3 matrix (row-major null vector) minimising `sum w_i (x2_i^T M x1_i)^2` at unit
/// norm, after Hartley normalisation of both point sets. `None` when degenerate.
pub(crate) fn linear_bilinear_fit(
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Option<Matrix3<f64>> {
    let t1 = normalising_transform(x1)?;
    let t2 = normalising_transform(x2)?;
    let mut ata = SMatrix::<f64, 9, 9>::zeros();
    for (i, (a, b)) in x1.iter().zip(x2).enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        if w == 0.0 {
            continue;
        }
        let row = SVector::<f64, 9>::from(constraint_row(&(t1 * (a / a.z)), &(t2 * (b / b.z))));
        ata += (row * row.transpose()) * w;
    }
    if ata.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let eig = ata.symmetric_eigen();
    let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let v = eig.eigenvectors.column(imin);
    let m = Matrix3::new(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]);
    Some(t2.transpose() * m * t1)
}

/// The nearest essential matrix (singular values (1, 1, 0)) to a 3x3 matrix.
pub fn project_to_essential(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = m.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let e = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0)) * vt;
    let n = e.norm();
    (n > 0.0 && n.is_finite()).then(|| e / n)
}

/// The normalised eight-point essential matrix of `N >= 8` correspondences (normalised
/// image points; optional per-point weights), projected onto the essential manifold.
pub fn eight_point(
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Option<Matrix3<f64>> {
    if x1.len() < 8 || x1.len() != x2.len() || weights.is_some_and(|w| w.len() != x1.len()) {
        return None;
    }
    project_to_essential(&linear_bilinear_fit(x1, x2, weights)?)
}

/// The four (R, t) factorisations `E ~ [t]_x R` (unit t): `(Ra, t), (Ra, -t), (Rb, t),
/// (Rb, -t)`, `Rb` being `Ra` turned half a circle about `t` (the twisted pair).
///
/// Uses the closed form `|t|^2 R = cof(E) - [t]_x E` with `t t^T = tr(E E^T)/2 I - E E^T`;
/// `E` is first projected onto the essential manifold, so any rank-2-ish input works.
pub fn decompose_essential(e: &Matrix3<f64>) -> Option<[(Matrix3<f64>, Vector3<f64>); 4]> {
    let e = project_to_essential(e)? * std::f64::consts::SQRT_2;
    Some(decompose_exact(&e))
}

/// [`decompose_essential`] for a matrix already on the manifold with `|E|_F = sqrt(2)`.
fn decompose_exact(e: &Matrix3<f64>) -> [(Matrix3<f64>, Vector3<f64>); 4] {
    let eet = e * e.transpose();
    let tt = Matrix3::identity() * (0.5 * eet.trace()) - eet;
    let (k, _) =
        (0..3).map(|i| (i, tt[(i, i)])).fold((0, f64::MIN), |a, b| if b.1 > a.1 { b } else { a });
    let t = tt.column(k) / tt[(k, k)].max(1e-300).sqrt();
    let t = t.normalize();
    // Cofactor matrix of E.
    let r0 = e.row(0).transpose();
    let r1 = e.row(1).transpose();
    let r2 = e.row(2).transpose();
    let cof = Matrix3::from_rows(&[
        r1.cross(&r2).transpose(),
        r2.cross(&r0).transpose(),
        r0.cross(&r1).transpose(),
    ]);
    let tx_e = skew(&t) * e;
    let ra = orthonormalised(&(cof - tx_e));
    let rb = orthonormalised(&(cof + tx_e));
    [(ra, t), (ra, -t), (rb, t), (rb, -t)]
}

/// The rotation nearest to a near-rotation (via a unit quaternion).
fn orthonormalised(m: &Matrix3<f64>) -> Matrix3<f64> {
    let r = nalgebra::Rotation3::from_matrix_unchecked(*m);
    nalgebra::UnitQuaternion::from_rotation_matrix(&r).to_rotation_matrix().into_inner()
}

/// The midpoint triangulation of `d2 x2 = d1 R x1 + t` before its division: the normal
/// equations `[aa -ab; -ab bb] [d1; d2] = [-at; bt]` give `d1 = n1 / det`, `d2 = n2 / det`
/// with `det > 0`; returns `(n1, n2, det)`, or `Err(ab)` (`(R x1) . x2`) for parallel rays.
#[inline]
fn depth_numerators(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    x1: &Vector3<f64>,
    x2: &Vector3<f64>,
) -> Result<(f64, f64, f64), f64> {
    let a = r * x1;
    let (aa, ab, bb) = (a.dot(&a), a.dot(x2), x2.dot(x2));
    let (at, bt) = (a.dot(t), x2.dot(t));
    let det = aa * bb - ab * ab;
    if det <= 1e-12 * aa * bb {
        return Err(ab);
    }
    Ok((ab * bt - at * bb, aa * bt - ab * at, det))
}

/// The depths `(d1, d2)` of the midpoint triangulation of `d2 x2 = d1 R x1 + t`; `None` for
/// parallel rays.
#[inline]
pub fn triangulate_depths(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    x1: &Vector3<f64>,
    x2: &Vector3<f64>,
) -> Option<(f64, f64)> {
    depth_numerators(r, t, x1, x2).ok().map(|(n1, n2, det)| (n1 / det, n2 / det))
}

/// Whether a correspondence triangulates in front of both cameras. Parallel rays (points
/// at infinity) pass when they point the same way. The signs of the depths need no
/// division (`det > 0`): this runs for every inlier of every RANSAC hypothesis.
#[inline]
pub fn in_front(r: &Matrix3<f64>, t: &Vector3<f64>, x1: &Vector3<f64>, x2: &Vector3<f64>) -> bool {
    match depth_numerators(r, t, x1, x2) {
        Ok((n1, n2, _)) => n1 > 0.0 && n2 > 0.0,
        Err(ab) => ab > 0.0,
    }
}

/// The factorisations of `E` under which every given correspondence lies in front of both
/// cameras (usually one; none for an inconsistent sample).
pub fn poses_in_front(
    e: &Matrix3<f64>,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
) -> Vec<(Matrix3<f64>, Vector3<f64>)> {
    let n = e.norm();
    if !(n > 0.0) || !n.is_finite() {
        return Vec::new();
    }
    let candidates = decompose_exact(&(e * (std::f64::consts::SQRT_2 / n)));
    candidates
        .into_iter()
        .filter(|(r, t)| x1.iter().zip(x2).all(|(a, b)| in_front(r, t, a, b)))
        .collect()
}

/// The factorisation of `E` with the most correspondences in front of both cameras, and
/// that count.
pub fn best_factorisation(
    e: &Matrix3<f64>,
    x1: &[Vector3<f64>],
    x2: &[Vector3<f64>],
) -> Option<(Motion, usize)> {
    let candidates = decompose_essential(e)?;
    candidates
        .into_iter()
        .map(|(r, t)| {
            let count = x1.iter().zip(x2).filter(|(a, b)| in_front(&r, &t, a, b)).count();
            ((r, t), count)
        })
        .max_by_key(|(_, c)| *c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::testdata::{Scene, random_scene};
    use proptest::prelude::*;

    fn same_up_to_scale(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        let (a, b) = (a / a.norm(), b / b.norm());
        (a - b).norm().min((a + b).norm())
    }

    fn check_five_point(scene: &Scene) -> f64 {
        let x1: [Vector3<f64>; 5] = std::array::from_fn(|i| scene.y1[i]);
        let x2: [Vector3<f64>; 5] = std::array::from_fn(|i| scene.y2[i]);
        let truth = essential_from_pose(&scene.r, &scene.t);
        let sols = five_point(&x1, &x2);
        assert!(sols.len() <= 10);
        for e in &sols {
            // Every solution satisfies the constraints on its sample.
            for (a, b) in x1.iter().zip(&x2) {
                assert!((b.transpose() * e * a)[0].abs() < 1e-8);
            }
        }
        sols.iter().map(|e| same_up_to_scale(e, &truth)).fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn five_point_finds_the_true_essential_matrix_on_exact_data() {
        // Forward, sideways and rotations up to 90 degrees; many seeds.
        let mut worst = 0.0f64;
        let mut errors = Vec::new();
        for seed in 0..600u64 {
            let kind = (seed % 3) as u8;
            let scene = random_scene(seed, 5, kind, 0.0, 0.0);
            let err = check_five_point(&scene);
            errors.push(err);
            worst = worst.max(err);
        }
        errors.sort_by(f64::total_cmp);
        // Every scene: the true E among the solutions to 1e-8 (relative, Frobenius).
        assert!(worst < 1e-8, "worst {worst:e}, median {:e}", errors[errors.len() / 2]);
    }

    #[test]
    fn eight_point_is_exact_on_noise_free_data() {
        for seed in 0..50u64 {
            let scene = random_scene(seed, 30, (seed % 3) as u8, 0.0, 0.0);
            let e = eight_point(&scene.y1, &scene.y2, None).unwrap();
            let truth = essential_from_pose(&scene.r, &scene.t);
            assert!(same_up_to_scale(&e, &truth) < 1e-9);
            let ((r, t), count) = best_factorisation(&e, &scene.y1, &scene.y2).unwrap();
            assert_eq!(count, 30);
            assert!((r - scene.r).norm() < 1e-8);
            assert!((t - scene.t.normalize()).norm() < 1e-8);
        }
        assert!(eight_point(&[Vector3::z(); 7], &[Vector3::z(); 7], None).is_none());
    }

    #[test]
    fn degenerate_samples_give_no_solution_instead_of_a_panic() {
        let x = [Vector3::new(0.1, 0.2, 1.0); 5];
        let sols = five_point(&x, &x);
        assert!(sols.iter().all(|e| e.iter().all(|v| v.is_finite())));
        let nan = [Vector3::new(f64::NAN, 0.0, 1.0); 5];
        assert!(five_point(&nan, &x).is_empty());
    }

    proptest! {
        #[test]
        fn decomposition_gives_four_candidates_one_in_front(seed in 0u64..10_000) {
            let scene = random_scene(seed, 20, (seed % 3) as u8, 0.0, 0.0);
            let e = essential_from_pose(&scene.r, &scene.t) * 3.7;
            let cands = decompose_essential(&e).unwrap();
            let tu = scene.t.normalize();
            let mut matches = 0;
            let mut in_front_all = 0;
            for (r, t) in &cands {
                // Each candidate is a rotation and reproduces E up to scale.
                prop_assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-9);
                prop_assert!((r.determinant() - 1.0).abs() < 1e-9);
                prop_assert!((t.norm() - 1.0).abs() < 1e-12);
                prop_assert!(same_up_to_scale(&essential_from_pose(r, t), &e) < 1e-9);
                if (r - scene.r).norm() < 1e-8 && (t - tu).norm() < 1e-8 {
                    matches += 1;
                }
                if scene.y1.iter().zip(&scene.y2).all(|(a, b)| in_front(r, t, a, b)) {
                    in_front_all += 1;
                }
            }
            // The truth is one of the four and the only one with every point in front.
            prop_assert_eq!(matches, 1);
            prop_assert_eq!(in_front_all, 1);
            let front = poses_in_front(&e, &scene.y1, &scene.y2);
            prop_assert_eq!(front.len(), 1);
            prop_assert!((front[0].0 - scene.r).norm() < 1e-8);
        }
    }
}
