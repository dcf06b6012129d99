//! Covariance functions and their derivatives with respect to
//! log-hyperparameters.
//!
//! | kind           | k(x, x')                                        | θ (all natural logs)              |
//! |----------------|-------------------------------------------------|-----------------------------------|
//! | `se_iso`       | sf²·exp(−‖x − x'‖²/(2ℓ²))  (GPML eq. 2.31)      | [ln ℓ, ln sf²]                    |
//! | `se_ard`       | v0·exp(−½ Σ_d α_d (x_d − x'_d)²)                | [ln v0, ln α_1, …, ln α_D]        |
//! | `se_iso_noise` | `se_iso` + σn²·δ                                | [ln ℓ, ln sf², ln σn²]            |
//! | `se_ard_noise` | `se_ard` + v1·δ  (seed 000 eq. 10)              | [ln v0, ln α_1, …, ln α_D, ln v1] |
//!
//! Optimising in log space keeps every hyperparameter positive and makes
//! the gradient scale-free: ∂K/∂ln ℓ = K ⊙ r²/ℓ², ∂K/∂ln sf² = K,
//! ∂K/∂ln α_d = −½ α_d (x_d − x'_d)² K, ∂K/∂ln v1 = v1·I.
//!
//! The gradients of all marginal likelihoods here (GPML eqs. 5.9, 5.23–5.25,
//! Alg. 5.2) need only two contractions of each ∂K/∂θ_j with data computed
//! once per evaluation: a trace tr(M ∂K_j) with a symmetric matrix M, and
//! products ∂K_j v. [`Kernel::contract`] forms both in one parallel pass over
//! the columns without storing any ∂K_j, so memory stays at O(n²) for
//! any number of hyperparameters.

use super::linalg::dot_lanes;
use faer::{Mat, MatRef};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    SeIso,
    SeArd,
    SeIsoNoise,
    SeArdNoise,
}

impl KernelKind {
    pub fn is_ard(self) -> bool {
        matches!(self, KernelKind::SeArd | KernelKind::SeArdNoise)
    }
    pub fn has_noise(self) -> bool {
        matches!(self, KernelKind::SeIsoNoise | KernelKind::SeArdNoise)
    }
    /// Number of hyperparameters for inputs of dimension `d`.
    pub fn n_params(self, d: usize) -> usize {
        let se = if self.is_ard() { 1 + d } else { 2 };
        se + usize::from(self.has_noise())
    }
}

/// Training or test inputs: `n` points of dimension `d`, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Inputs {
    pub n: usize,
    pub d: usize,
    pub data: Vec<f64>,
}

impl Inputs {
    pub fn from_rows(rows: &[Vec<f64>]) -> Self {
        let d = rows.first().map(|r| r.len()).unwrap_or(0);
        let mut data = Vec::with_capacity(rows.len() * d);
        for r in rows {
            data.extend_from_slice(r);
        }
        Inputs { n: rows.len(), d, data }
    }
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.d..(i + 1) * self.d]
    }
}

/// A covariance function with its log-hyperparameters θ (layout in the module table).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Kernel {
    pub kind: KernelKind,
    pub theta: Vec<f64>,
}

/// Result of [`Kernel::contract`], per hyperparameter j.
#[derive(Debug, Clone)]
pub struct Contraction {
    /// tr(M ∂K_j).
    pub trace: Vec<f64>,
    /// `products[j][v]` = ∂K_j · vecs[v].
    pub products: Vec<Vec<Vec<f64>>>,
}

impl Kernel {
    /// A kernel from natural-scale values: length scale ℓ (ARD: every α_d = 1/ℓ²),
    /// signal variance sf², and noise variance (ignored without a noise term).
    pub fn new(kind: KernelKind, d: usize, length_scale: f64, signal_variance: f64, noise_variance: f64) -> Self {
        let mut theta = Vec::with_capacity(kind.n_params(d));
        if kind.is_ard() {
            theta.push(signal_variance.ln());
            theta.extend(std::iter::repeat_n(-2.0 * length_scale.ln(), d));
        } else {
            theta.push(length_scale.ln());
            theta.push(signal_variance.ln());
        }
        if kind.has_noise() {
            theta.push(noise_variance.ln());
        }
        Kernel { kind, theta }
    }

    /// Hyperparameter names in θ order (for reports).
    pub fn param_names(&self, features: &[String]) -> Vec<String> {
        let mut v = Vec::new();
        if self.kind.is_ard() {
            v.push("signal_variance".to_string());
            for f in features {
                v.push(format!("alpha_{f}"));
            }
        } else {
            v.push("length_scale".to_string());
            v.push("signal_variance".to_string());
        }
        if self.kind.has_noise() {
            v.push("noise_variance".to_string());
        }
        v
    }

    /// Natural-scale values in θ order (ℓ, sf², α_d, noise variance).
    pub fn natural(&self) -> Vec<f64> {
        self.theta.iter().map(|t| t.exp()).collect()
    }

    pub fn signal_variance(&self) -> f64 {
        if self.kind.is_ard() {
            self.theta[0].exp()
        } else {
            self.theta[1].exp()
        }
    }

    /// ℓ for `se_iso*`; for ARD the geometric-mean length scale (Π α_d)^(−1/(2D)).
    pub fn length_scale(&self) -> f64 {
        if self.kind.is_ard() {
            let d = self.alpha_count();
            let s: f64 = self.theta[1..1 + d].iter().sum();
            (-0.5 * s / d.max(1) as f64).exp()
        } else {
            self.theta[0].exp()
        }
    }

    pub fn noise_variance(&self) -> f64 {
        if self.kind.has_noise() {
            self.theta[self.theta.len() - 1].exp()
        } else {
            0.0
        }
    }

    fn alpha_count(&self) -> usize {
        self.theta.len() - 1 - usize::from(self.kind.has_noise())
    }

    /// Per-dimension factors s_d with k = sf²·exp(−½ Σ (s_d (x_d − x'_d))²).
    fn scales(&self, d: usize) -> Vec<f64> {
        if self.kind.is_ard() {
            self.theta[1..1 + d].iter().map(|la| (0.5 * la).exp()).collect()
        } else {
            vec![(-self.theta[0]).exp(); d]
        }
    }

    /// Inputs multiplied by the per-dimension factors (row-major, same layout).
    fn scaled(&self, x: &Inputs) -> Vec<f64> {
        let s = self.scales(x.d);
        x.data.chunks(x.d.max(1)).flat_map(|r| r.iter().zip(&s).map(|(a, b)| a * b)).collect()
    }

    /// Scaled inputs stored dimension by dimension (entry t·n + i is point i's
    /// coordinate t times s_t), so that loops over points vectorise.
    fn scaled_by_dim(&self, x: &Inputs) -> Vec<f64> {
        by_dim(x, &self.scales(x.d))
    }

    /// The Gram matrix K(X, X), noise on the diagonal included. The lower
    /// triangle is built column by column in parallel and mirrored (K is
    /// exactly symmetric: (a − b)² = (b − a)²); each entry is computed
    /// independently, so the result does not depend on the thread count.
    pub fn gram(&self, x: &Inputs) -> Mat<f64> {
        self.gram_in(x, None)
    }

    /// [`Kernel::gram`] written into `buf` when it is n × n (every entry is
    /// overwritten: same bits), else into a new matrix.
    pub fn gram_in(&self, x: &Inputs, buf: Option<Mat<f64>>) -> Mat<f64> {
        let (n, d) = (x.n, x.d);
        let xt = self.scaled_by_dim(x);
        let (sf2, noise) = (self.signal_variance(), self.noise_variance());
        symmetric_by_columns(super::linalg::square_buffer(buf, n), |j, low| {
            sq_dist_col(&xt, n, d, j, j, low);
            for v in low.iter_mut() {
                *v = sf2 * (-0.5 * *v).exp();
            }
            low[0] += noise;
        })
    }

    /// The Gram matrix of an isotropic kernel from the squared distances `d2`
    /// of [`sq_distances`]: sf²·exp(−½ d²_ij/ℓ²), noise on the diagonal,
    /// written into `buf` when it is n × n. The same matrix as
    /// [`Kernel::gram`] up to the rounding of r² (its r² is the distance of
    /// the scaled points), but without the O(n²d) distance pass, which a
    /// hyperparameter search then does once instead of at every evaluation.
    ///
    /// # Panics
    /// For an ARD kernel, or if `d2` is not square.
    pub fn gram_from_sq_dist(&self, d2: &Mat<f64>, buf: Option<Mat<f64>>) -> Mat<f64> {
        assert!(!self.kind.is_ard(), "gram_from_sq_dist is for isotropic kernels");
        let n = d2.nrows();
        assert_eq!(d2.ncols(), n, "sq_dist must be n × n");
        let inv_l2 = (-2.0 * self.theta[0]).exp();
        let (sf2, noise) = (self.signal_variance(), self.noise_variance());
        symmetric_by_columns(super::linalg::square_buffer(buf, n), |j, low| {
            let src = &d2.col(j).try_as_col_major().expect("owned matrices are column-major").as_slice()[j..];
            for (v, r) in low.iter_mut().zip(src) {
                *v = sf2 * (-0.5 * (r * inv_l2)).exp();
            }
            low[0] += noise;
        })
    }

    /// k(X, x*) for one test point (noise excluded: latent covariance).
    pub fn cross(&self, x: &Inputs, xstar: &[f64]) -> Vec<f64> {
        let s = self.scales(x.d);
        let sf2 = self.signal_variance();
        let zs: Vec<f64> = xstar.iter().zip(&s).map(|(a, b)| a * b).collect();
        (0..x.n)
            .map(|i| {
                let r2: f64 = x.row(i).iter().zip(&s).zip(&zs).map(|((a, sd), z)| (a * sd - z) * (a * sd - z)).sum();
                sf2 * (-0.5 * r2).exp()
            })
            .collect()
    }

    /// k(x*, x*) of the latent function (noise excluded).
    pub fn prior_variance(&self) -> f64 {
        self.signal_variance()
    }

    /// For every hyperparameter j, tr(M ∂K_j) (M symmetric; only its lower
    /// triangle is read, so M may share storage with a Cholesky factor's
    /// complement) and ∂K_j·v for each v in `vecs`. One parallel pass over
    /// columns; per-column results are summed in column order (deterministic).
    pub fn contract(&self, x: &Inputs, m: Option<MatRef<'_, f64>>, vecs: &[&[f64]]) -> Contraction {
        self.contract_with_gram(x, None, m, vecs, None)
    }

    /// [`Kernel::contract`] given this kernel's Gram matrix `gram` = K(X, X)
    /// (as from [`Kernel::gram`]), whose entries are reused instead of
    /// recomputing the exponentials: the same sums, up to rounding (se_iso
    /// sums each column in eight lanes, see [`dot_lanes`]; the other kinds
    /// give the same bits).
    /// For an isotropic kernel whose `gram` came from
    /// [`Kernel::gram_from_sq_dist`], pass the same `sq_dist`: r² is then
    /// read from it as that Gram matrix was (ARD kernels ignore it).
    pub fn contract_with_gram(
        &self,
        x: &Inputs,
        gram: Option<MatRef<'_, f64>>,
        m: Option<MatRef<'_, f64>>,
        vecs: &[&[f64]],
        sq_dist: Option<MatRef<'_, f64>>,
    ) -> Contraction {
        let n = x.n;
        let d = x.d;
        let p = self.theta.len();
        let nv = vecs.len();
        let xs = self.scaled(x);
        let xt = self.scaled_by_dim(x);
        let sf2 = self.signal_variance();
        let noise = self.noise_variance();
        let ard = self.kind.is_ard();
        let has_noise = self.kind.has_noise();
        if let Some(g) = gram {
            assert!(g.nrows() == n && g.ncols() == n, "gram must be n × n");
        }
        if let Some(d2) = sq_dist {
            assert!(d2.nrows() == n && d2.ncols() == n, "sq_dist must be n × n");
        }
        // 1/ℓ², for r² = ‖x_i − x_k‖²/ℓ² read from `sq_dist` (isotropic kernels).
        let inv_l2 = if ard { f64::NAN } else { (-2.0 * self.theta[0]).exp() };
        // Per column k: [trace_j for j in 0..p] then [(∂K_j v)_k for j, v].
        let per_col: Vec<Vec<f64>> = (0..n)
            .into_par_iter()
            .map(|k| {
                let mut out = vec![0.0; p + p * nv];
                let xk = &xs[k * d..(k + 1) * d];
                let mcol = m.map(|m| m.col(k).try_as_col_major().expect("m must be column-major").as_slice());
                let gcol = gram.map(|g| g.col(k).try_as_col_major().expect("gram must be column-major").as_slice());
                // Squared distances of column k, vectorised over points, summed over
                // dimensions in the same order as a per-entry loop (same bits).
                let mut r2c = vec![0.0; n];
                match sq_dist {
                    Some(d2) if !ard => {
                        let col = d2.col(k).try_as_col_major().expect("sq_dist must be column-major").as_slice();
                        for (r, v) in r2c.iter_mut().zip(col) {
                            *r = v * inv_l2;
                        }
                    }
                    _ => sq_dist_col(&xt, n, d, k, 0, &mut r2c),
                }
                if let (false, false, Some(mc), Some(g)) = (ard, has_noise, mcol, gcol) {
                    // se_iso with M and K given: ∂K/∂log ℓ = K∘r², ∂K/∂log sf² = K, so
                    // every sum is a dot product over the column, in eight fixed lanes
                    // (vectorised, the same whatever the thread count). The traces read
                    // M's lower triangle only: twice the part below the diagonal plus it.
                    debug_assert!(vecs.iter().all(|v| v.len() == n), "vecs must have n entries");
                    let mut kc = g.to_vec();
                    kc[k] = sf2; // sf²·e⁰: K's own entry without anything added to its diagonal
                    let kr: Vec<f64> = kc.iter().zip(&r2c).map(|(a, b)| a * b).collect();
                    let below = k + 1..n;
                    out[0] = 2.0 * dot_lanes(&kr[below.clone()], &mc[below.clone()]) + kr[k] * mc[k];
                    out[1] = 2.0 * dot_lanes(&kc[below.clone()], &mc[below]) + kc[k] * mc[k];
                    for (v, vec) in vecs.iter().enumerate() {
                        out[p + v] = dot_lanes(&kr, vec);
                        out[p + nv + v] = dot_lanes(&kc, vec);
                    }
                    return out;
                }
                let mut dk = vec![0.0; p];
                for i in 0..n {
                    let xi = &xs[i * d..(i + 1) * d];
                    let r2 = r2c[i];
                    // K's own entry off the diagonal (noise only sits on it); sf²·e⁰ = sf² on it.
                    let kse = match gcol {
                        Some(g) if i != k => g[i],
                        _ => sf2 * (-0.5 * r2).exp(),
                    };
                    if ard {
                        dk[0] = kse;
                        for (t, (a, b)) in xi.iter().zip(xk).enumerate() {
                            dk[1 + t] = -0.5 * (a - b) * (a - b) * kse;
                        }
                    } else {
                        dk[0] = kse * r2;
                        dk[1] = kse;
                    }
                    if has_noise {
                        dk[p - 1] = if i == k { noise } else { 0.0 };
                    }
                    if let Some(mc) = mcol {
                        if i >= k {
                            let w = if i == k { 1.0 } else { 2.0 } * mc[i];
                            for j in 0..p {
                                out[j] += w * dk[j];
                            }
                        }
                    }
                    for (v, vec) in vecs.iter().enumerate() {
                        let vi = vec[i];
                        for j in 0..p {
                            out[p + j * nv + v] += dk[j] * vi;
                        }
                    }
                }
                out
            })
            .collect();
        let mut trace = vec![0.0; p];
        let mut products = vec![vec![vec![0.0; n]; nv]; p];
        for (k, col) in per_col.iter().enumerate() {
            for j in 0..p {
                trace[j] += col[j];
                for v in 0..nv {
                    products[j][v][k] = col[p + j * nv + v];
                }
            }
        }
        Contraction { trace, products }
    }
}

/// ‖x_i − x_j‖² of the unscaled inputs, full n × n (exactly symmetric,
/// zero diagonal), for [`Kernel::gram_from_sq_dist`] and
/// [`Kernel::contract_with_gram`].
pub fn sq_distances(x: &Inputs) -> Mat<f64> {
    let (n, d) = (x.n, x.d);
    let xt = by_dim(x, &vec![1.0; d]);
    symmetric_by_columns(Mat::<f64>::zeros(n, n), |j, low| sq_dist_col(&xt, n, d, j, j, low))
}

/// Inputs stored dimension by dimension, coordinate t multiplied by s_t
/// (entry t·n + i is point i's), so that loops over points vectorise.
fn by_dim(x: &Inputs, s: &[f64]) -> Vec<f64> {
    let (n, d) = (x.n, x.d);
    let mut out = vec![0.0; n * d];
    for (t, st) in s.iter().enumerate() {
        let o = &mut out[t * n..(t + 1) * n];
        for (i, v) in o.iter_mut().enumerate() {
            *v = x.data[i * d + t] * st;
        }
    }
    out
}

/// A symmetric matrix in `m` (n × n): `fill(j, low)` writes column j from
/// the diagonal down (`low[0]` is entry (j, j)), columns in parallel, then
/// the lower triangle is mirrored. Each entry is computed on its own, so the
/// result does not depend on the thread count.
fn symmetric_by_columns(mut m: Mat<f64>, fill: impl Fn(usize, &mut [f64]) + Sync) -> Mat<f64> {
    super::linalg::par_columns_mut(&mut m, |j, col| fill(j, &mut col[j..]));
    super::linalg::symmetrize_from_lower(&mut m);
    m
}

/// out[i − lo] = Σ_t (x_it − x_jt)² for points i ≥ lo, from dimension-major
/// inputs `xt` (n points, d dims); summed over t in order, like a per-entry loop.
fn sq_dist_col(xt: &[f64], n: usize, d: usize, j: usize, lo: usize, out: &mut [f64]) {
    debug_assert_eq!(out.len(), n - lo);
    out.fill(0.0);
    for t in 0..d {
        let xj = xt[t * n + j];
        for (o, a) in out.iter_mut().zip(&xt[t * n + lo..(t + 1) * n]) {
            let diff = a - xj;
            *o += diff * diff;
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    pub(crate) fn random_inputs(n: usize, d: usize, seed: u64) -> Inputs {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Inputs { n, d, data: (0..n * d).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect() }
    }

    fn kinds(d: usize) -> Vec<Kernel> {
        let mut ard = Kernel::new(KernelKind::SeArdNoise, d, 0.8, 1.3, 0.05);
        for (t, v) in ard.theta[1..1 + d].iter_mut().enumerate() {
            *v += 0.3 * t as f64 - 0.2;
        }
        vec![
            Kernel::new(KernelKind::SeIso, d, 0.7, 1.5, 0.0),
            Kernel::new(KernelKind::SeIsoNoise, d, 0.7, 1.5, 0.1),
            Kernel::new(KernelKind::SeArd, d, 0.9, 0.6, 0.0),
            ard,
        ]
    }

    #[test]
    fn gram_is_symmetric_with_signal_plus_noise_diagonal() {
        let x = random_inputs(7, 3, 1);
        for k in kinds(3) {
            let g = k.gram(&x);
            for i in 0..7 {
                assert!((g[(i, i)] - k.signal_variance() - k.noise_variance()).abs() < 1e-15);
                for j in 0..7 {
                    assert_eq!(g[(i, j)], g[(j, i)]);
                }
            }
            let c = k.cross(&x, x.row(2));
            for i in 0..7 {
                let want = g[(i, 2)] - if i == 2 { k.noise_variance() } else { 0.0 };
                assert!((c[i] - want).abs() < 1e-14);
            }
        }
    }

    #[test]
    fn gram_is_bit_identical_to_the_per_entry_formula_and_contractions_agree() {
        let (n, d) = (70, 5);
        let x = random_inputs(n, d, 11);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(12);
        let m = Mat::<f64>::from_fn(n, n, |_, _| rng.random::<f64>() - 0.5);
        let v: Vec<f64> = (0..n).map(|i| (i as f64 * 0.61).cos()).collect();
        for k in kinds(d) {
            // The row-major per-entry formula the Gram matrix must reproduce exactly.
            let xs = k.scaled(&x);
            let g = k.gram(&x);
            for j in 0..n {
                for i in 0..n {
                    let r2: f64 = xs[i * d..(i + 1) * d]
                        .iter()
                        .zip(&xs[j * d..(j + 1) * d])
                        .map(|(a, b)| (a - b) * (a - b))
                        .sum();
                    let want = k.signal_variance() * (-0.5 * r2).exp() + if i == j { k.noise_variance() } else { 0.0 };
                    assert_eq!(g[(i, j)].to_bits(), want.to_bits(), "{:?} ({i}, {j})", k.kind);
                }
            }
            let a = k.contract(&x, Some(m.as_ref()), &[&v]);
            let b = k.contract_with_gram(&x, Some(g.as_ref()), Some(m.as_ref()), &[&v], None);
            let all = |c: &Contraction| {
                c.trace.iter().chain(c.products.iter().flatten().flatten()).copied().collect::<Vec<_>>()
            };
            for (p, q) in all(&a).iter().zip(all(&b)) {
                if k.kind == KernelKind::SeIso {
                    // Summed in lanes instead of in order: equal up to rounding.
                    assert!((p - q).abs() <= 1e-13 * p.abs().max(1.0), "{:?}: {p} vs {q}", k.kind);
                } else {
                    assert_eq!(p.to_bits(), q.to_bits(), "{:?}", k.kind);
                }
            }
        }
    }

    #[test]
    fn squared_distance_path_matches_the_scaled_one() {
        // Isotropic kernels: the Gram matrix and contractions from the cached
        // squared distances equal those from the scaled points up to rounding.
        let x = random_inputs(70, 4, 31);
        let d2 = sq_distances(&x);
        let m = Mat::<f64>::from_fn(x.n, x.n, |i, j| ((i + j) as f64 * 0.37).sin());
        let v: Vec<f64> = (0..x.n).map(|i| (i as f64 * 0.21).cos()).collect();
        for k in
            [Kernel::new(KernelKind::SeIso, 4, 0.7, 1.5, 0.0), Kernel::new(KernelKind::SeIsoNoise, 4, 1.3, 0.4, 0.1)]
        {
            let g = k.gram(&x);
            let h = k.gram_from_sq_dist(&d2, None);
            for j in 0..x.n {
                assert_eq!(d2[(j, j)], 0.0);
                for i in 0..x.n {
                    assert_eq!(h[(i, j)].to_bits(), h[(j, i)].to_bits());
                    assert!(
                        (g[(i, j)] - h[(i, j)]).abs() <= 1e-14 * g[(i, j)].abs().max(1e-300),
                        "{:?} ({i}, {j})",
                        k.kind
                    );
                }
            }
            let a = k.contract(&x, Some(m.as_ref()), &[&v]);
            let b = k.contract_with_gram(&x, Some(h.as_ref()), Some(m.as_ref()), &[&v], Some(d2.as_ref()));
            let close = |p: f64, q: f64| (p - q).abs() <= 1e-12 * p.abs().max(1.0);
            for j in 0..k.theta.len() {
                assert!(close(a.trace[j], b.trace[j]), "{:?} trace {j}", k.kind);
                for (p, q) in a.products[j][0].iter().zip(&b.products[j][0]) {
                    assert!(close(*p, *q), "{:?} product {j}", k.kind);
                }
            }
        }
    }

    #[test]
    fn iso_matches_formula() {
        let x = Inputs { n: 2, d: 1, data: vec![0.0, 1.0] };
        let k = Kernel::new(KernelKind::SeIso, 1, 2.0, 3.0, 0.0);
        let g = k.gram(&x);
        assert!((g[(0, 1)] - 3.0 * (-1.0f64 / 8.0).exp()).abs() < 1e-15);
    }

    #[test]
    fn contraction_matches_finite_difference_of_gram() {
        let n = 9;
        let x = random_inputs(n, 3, 2);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let m = Mat::<f64>::from_fn(n, n, |_, _| rng.random::<f64>() - 0.5);
        let m = Mat::<f64>::from_fn(n, n, |i, j| m[(i, j)] + m[(j, i)]);
        let v: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        for k in kinds(3) {
            let c = k.contract(&x, Some(m.as_ref()), &[&v]);
            for j in 0..k.theta.len() {
                let h = 1e-6;
                let mut kp = k.clone();
                kp.theta[j] += h;
                let mut km = k.clone();
                km.theta[j] -= h;
                let (gp, gm) = (kp.gram(&x), km.gram(&x));
                let mut tr = 0.0;
                let mut prod = vec![0.0; n];
                for a in 0..n {
                    for b in 0..n {
                        let dk = (gp[(a, b)] - gm[(a, b)]) / (2.0 * h);
                        tr += m[(a, b)] * dk;
                        prod[a] += dk * v[b];
                    }
                }
                assert!(
                    (c.trace[j] - tr).abs() < 1e-7 * tr.abs().max(1.0),
                    "{:?} θ{j}: {} vs {tr}",
                    k.kind,
                    c.trace[j]
                );
                for a in 0..n {
                    assert!((c.products[j][0][a] - prod[a]).abs() < 1e-7, "{:?} θ{j} row {a}", k.kind);
                }
            }
        }
    }
}
