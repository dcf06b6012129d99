//! Exact GP regression (GPML Alg. 2.1) with type-II maximum likelihood
//! (GPML eq. 5.9), one independent GP per target column.
//!
//! L = chol(K + σn²I), α = Lᵀ\(L\y),
//! log p(y|X) = −½yᵀα − Σ ln L_ii − (n/2) ln 2π,
//! ∂/∂θ_j = ½ αᵀ(∂K/∂θ_j)α − ½ tr(K⁻¹ ∂K/∂θ_j).
//! The noise variance is a kernel hyperparameter (`se_*_noise` kinds).
//!
//! With output normalisation, y is standardised before fitting; the reported
//! log marginal likelihood is converted back to the original units
//! (log p(y) = log p(y_std) − n ln s_y), so values with and without
//! normalisation are comparable.

use std::path::Path;

use faer::Mat;
use serde::{Deserialize, Serialize};

use super::kernel::{Inputs, Kernel};
use super::linalg::{chol_in_place, dot, half_log_det, inverse_from_chol, solve_lower, solve_lower_t};
use super::optimise::{minimize, OptOptions, StopReason};
use super::special::HALF_LN_2PI;
use super::{restart_starts, GpError, HyperBounds, Standardizer};

/// A fitted regression GP for one target on the (already scaled) inputs.
#[derive(Debug, Clone)]
pub struct GprPosterior {
    pub lml: f64,
    pub alpha: Vec<f64>,
    /// Lower Cholesky factor of K + σn²I (+ jitter).
    pub l: Mat<f64>,
    pub jitter: f64,
}

/// Log marginal likelihood (Alg. 2.1) and, if asked, its gradient in θ (eq. 5.9).
pub fn gpr_lml(
    kernel: &Kernel,
    x: &Inputs,
    y: &[f64],
    with_grad: bool,
) -> Result<(GprPosterior, Option<Vec<f64>>), GpError> {
    gpr_lml_kinv(kernel, x, y, with_grad, false).map(|(p, g)| (p, g.map(|g| g.grad)))
}

/// The gradient of [`gpr_lml`] with what it was computed from.
struct LmlGradient {
    grad: Vec<f64>,
    /// (K + σn²I)⁻¹.
    kinv: Mat<f64>,
    /// K + σn²I (a copy taken before the factorisation), if asked for.
    gram: Option<Mat<f64>>,
}

/// [`gpr_lml`] that also returns the inverse its gradient was computed with
/// and, with `keep_gram`, the Gram matrix.
fn gpr_lml_kinv(
    kernel: &Kernel,
    x: &Inputs,
    y: &[f64],
    with_grad: bool,
    keep_gram: bool,
) -> Result<(GprPosterior, Option<LmlGradient>), GpError> {
    let n = x.n;
    let gram = kernel.gram(x);
    let keep = with_grad && keep_gram;
    let (mut l, gram) = if keep { (gram.clone(), Some(gram)) } else { (gram, None) };
    let jitter = chol_in_place(&mut l, "regression covariance K + noise")?;
    let mut alpha = y.to_vec();
    solve_lower(&l, &mut alpha);
    solve_lower_t(&l, &mut alpha);
    let lml = -0.5 * dot(y, &alpha) - half_log_det(&l) - n as f64 * HALF_LN_2PI;
    if !lml.is_finite() {
        return Err(GpError::NonFinite { what: "regression log marginal likelihood".into() });
    }
    let grad = if with_grad {
        let kinv = inverse_from_chol(&l);
        let c = kernel.contract(x, Some(kinv.as_ref()), &[&alpha]);
        let grad = (0..kernel.theta.len()).map(|j| 0.5 * dot(&alpha, &c.products[j][0]) - 0.5 * c.trace[j]).collect();
        Some(LmlGradient { grad, kinv, gram })
    } else {
        None
    };
    Ok((GprPosterior { lml, alpha, l, jitter }, grad))
}

/// Predictive mean and latent variance at one (scaled) point: k*ᵀα, k** − vᵀv, v = L\k*.
pub fn gpr_predict(kernel: &Kernel, x: &Inputs, post: &GprPosterior, xstar: &[f64]) -> (f64, f64) {
    let ks = kernel.cross(x, xstar);
    let mean = dot(&ks, &post.alpha);
    let mut v = ks;
    solve_lower(&post.l, &mut v);
    let var = (kernel.prior_variance() - dot(&v, &v)).max(0.0);
    (mean, var)
}

/// What an optimisation did.
#[derive(Debug, Clone)]
pub struct FitReport {
    pub evaluations: usize,
    pub iterations: usize,
    pub stop: StopReason,
    /// Restart index (0 = the given start) that won.
    pub best_start: usize,
}

/// Type-II ML over θ within `bounds`, from `kernel0` and `restarts` seeded random starts.
pub fn fit_gpr(
    x: &Inputs,
    y: &[f64],
    kernel0: &Kernel,
    optimize: bool,
    restarts: usize,
    seed: u64,
    bounds: &HyperBounds,
) -> Result<(Kernel, GprPosterior, FitReport), GpError> {
    if !optimize {
        let (post, _) = gpr_lml(kernel0, x, y, false)?;
        return Ok((
            kernel0.clone(),
            post,
            FitReport { evaluations: 1, iterations: 0, stop: StopReason::Fixed, best_start: 0 },
        ));
    }
    let (lo, hi) = bounds.for_kernel(kernel0, x.d);
    let mut best: Option<(f64, Vec<f64>, usize)> = None;
    let mut evaluations = 0;
    let mut iterations = 0;
    let mut stop = StopReason::Fixed;
    for (r, start) in restart_starts(&kernel0.theta, &lo, &hi, restarts, seed).into_iter().enumerate() {
        let obj = |theta: &[f64]| -> (f64, Vec<f64>) {
            let k = Kernel { kind: kernel0.kind, theta: theta.to_vec() };
            match gpr_lml(&k, x, y, true) {
                Ok((p, Some(g))) => (-p.lml, g.iter().map(|v| -v).collect()),
                _ => (f64::INFINITY, vec![f64::NAN; theta.len()]),
            }
        };
        let res = minimize(obj, &start, &lo, &hi, &OptOptions::default());
        evaluations += res.evaluations;
        iterations += res.iterations;
        if res.f.is_finite() && best.as_ref().is_none_or(|b| res.f < b.0) {
            best = Some((res.f, res.x.clone(), r));
            stop = res.stop;
        }
    }
    let (_, theta, best_start) =
        best.ok_or_else(|| GpError::NonFinite { what: "regression marginal likelihood at every start".into() })?;
    let kernel = Kernel { kind: kernel0.kind, theta };
    let (post, _) = gpr_lml(&kernel, x, y, false)?;
    Ok((kernel, post, FitReport { evaluations, iterations, stop, best_start }))
}

/// `x` with one more column: each row's group latent `w[groups[i]]`.
pub fn with_latent(x: &Inputs, groups: &[usize], w: &[f64]) -> Inputs {
    let mut data = Vec::with_capacity(x.n * (x.d + 1));
    for i in 0..x.n {
        data.extend_from_slice(x.row(i));
        data.push(w[groups[i]]);
    }
    Inputs { n: x.n, d: x.d + 1, data }
}

/// Sd of the seeded N(0, sd²) start of the latents (0 would be a saddle:
/// with equal latents every input gradient vanishes).
const LATENT_START_SD: f64 = 0.3;
/// Latents are searched within ±this (their prior is N(0, 1)).
const LATENT_BOUND: f64 = 4.0;

/// −log p(y | X, w, θ) − log N(w; 0, I) (constants dropped) and its gradient
/// in (θ, w), for a kernel whose last input column is the row's group latent.
/// ∂ log p/∂θ is eq. 5.9; for the latent column c, with A = ααᵀ − K̃⁻¹,
/// ∂ log p/∂z_ic = Σ_j A_ij ∂K_ij/∂z_ic = −α_c Σ_j A_ij K_ij (z_ic − z_jc)
/// (SE-ARD, α_c = 1/ℓ_c²), summed over the rows of each group.
fn latent_objective(
    kind: super::kernel::KernelKind,
    x: &Inputs,
    y: &[f64],
    groups: &[usize],
    params: &[f64],
) -> Result<(f64, Vec<f64>), GpError> {
    let np = kind.n_params(x.d + 1);
    let (theta, w) = params.split_at(np);
    let kernel = Kernel { kind, theta: theta.to_vec() };
    let xa = with_latent(x, groups, w);
    let (post, grad) = gpr_lml_kinv(&kernel, &xa, y, true, true)?;
    let LmlGradient { grad: g_theta, kinv, gram } = grad.expect("asked for the gradient");
    let k = gram.expect("asked for the Gram matrix");
    let c = x.d;
    let alpha_c = theta[1 + c].exp();
    let n = x.n;
    let mut gw = vec![0.0; w.len()];
    let z: Vec<f64> = (0..n).map(|j| xa.data[j * (c + 1) + c]).collect();
    for i in 0..n {
        // Row i read as column i (both matrices are exactly symmetric):
        // contiguous, in the same order. K's noise is on the diagonal only,
        // where zi − zj = 0.
        let (ki, kinv_i) = (k.col_as_slice(i), kinv.col_as_slice(i));
        let mut s = 0.0;
        for j in 0..n {
            let a = post.alpha[i] * post.alpha[j] - kinv_i[j];
            s += a * ki[j] * (z[i] - z[j]);
        }
        gw[groups[i]] -= alpha_c * s;
    }
    let f = -post.lml + 0.5 * dot(w, w);
    let mut g: Vec<f64> = g_theta.iter().map(|v| -v).collect();
    g.extend(gw.iter().zip(w).map(|(gl, wg)| -gl + wg));
    Ok((f, g))
}

/// GP regression with one latent input per group of rows (a "hidden
/// parameter" GP; not in the seed): each group g (one simulator episode) gets
/// a scalar w_g as an extra input column, with prior N(0, 1), found together
/// with the hyperparameters by maximising log p(y | X, w, θ) + log p(w) (MAP;
/// projected L-BFGS). A disturbance that lasts an episode and changes its
/// dynamics (trunk mass, friction) is then part of the mean function instead
/// of white noise. `kernel0` is a fitted kernel on the `x.d` observed inputs
/// (SE-ARD + noise); the latent dimension has α = 1 (fixed) and the latents
/// start at seeded N(0, 0.3²) draws. Returns the kernel on d + 1 inputs, its
/// posterior on [`with_latent`] inputs, and the latents.
pub fn fit_gpr_latent(
    x: &Inputs,
    y: &[f64],
    groups: &[usize],
    kernel0: &Kernel,
    seed: u64,
    bounds: &HyperBounds,
) -> Result<(Kernel, GprPosterior, Vec<f64>, FitReport), GpError> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let kind = kernel0.kind;
    assert!(kind.is_ard() && kind.has_noise(), "episode latents need an SE-ARD + noise kernel");
    assert_eq!(groups.len(), x.n, "one group per row");
    let n_groups = groups.iter().max().map_or(0, |g| g + 1);
    let d = x.d;
    // θ on d + 1 inputs: the fitted one with α = 1 for the latent column.
    let mut theta = kernel0.theta.clone();
    theta.insert(1 + d, 0.0);
    let k1 = Kernel { kind, theta };
    let (mut lo, mut hi) = bounds.for_kernel(&k1, d + 1);
    // The latent column's α stays 1: with it free, w → c·w and α → α/c²
    // leave the likelihood unchanged while the prior keeps shrinking w, so
    // the MAP runs off to w → 0, α → ∞. Fixed, the prior sets the latents' scale.
    (lo[1 + d], hi[1 + d]) = (0.0, 0.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut start = k1.theta.clone();
    for _ in 0..n_groups {
        let e: f64 = StandardNormal.sample(&mut rng);
        start.push(LATENT_START_SD * e);
        lo.push(-LATENT_BOUND);
        hi.push(LATENT_BOUND);
    }
    let obj = |p: &[f64]| match latent_objective(kind, x, y, groups, p) {
        Ok(v) => v,
        Err(_) => (f64::INFINITY, vec![f64::NAN; p.len()]),
    };
    let opts = OptOptions { max_iterations: 500, max_evaluations: 1000, ..OptOptions::default() };
    let res = minimize(obj, &start, &lo, &hi, &opts);
    if !res.f.is_finite() {
        return Err(GpError::NonFinite { what: "regression marginal likelihood with episode latents".into() });
    }
    let np = kind.n_params(d + 1);
    let kernel = Kernel { kind, theta: res.x[..np].to_vec() };
    let w = res.x[np..].to_vec();
    let (post, _) = gpr_lml(&kernel, &with_latent(x, groups, &w), y, false)?;
    Ok((
        kernel,
        post,
        w,
        FitReport { evaluations: res.evaluations, iterations: res.iterations, stop: res.stop, best_start: 0 },
    ))
}

/// Residuals of the training rows, each block predicted from the other rows
/// only (same hyperparameters): for a block B,
/// y_B − μ_{−B}(X_B) = [K̃⁻¹]_BB⁻¹ α_B with K̃ = K + σn²I, α = K̃⁻¹y (the
/// block form of GPML eq. 5.12; no refit). `l` is chol(K̃), `blocks` the
/// row indices of each block (disjoint). Rows in no block get no residual
/// (returned as NaN). In y's (normalised) units.
pub fn block_held_out_residuals(l: &Mat<f64>, alpha: &[f64], blocks: &[Vec<usize>]) -> Vec<f64> {
    let inv = inverse_from_chol(l);
    let mut out = vec![f64::NAN; alpha.len()];
    for rows in blocks.iter().filter(|b| !b.is_empty()) {
        let m = rows.len();
        let mut block = Mat::<f64>::from_fn(m, m, |i, j| inv[(rows[i], rows[j])]);
        let mut r: Vec<f64> = rows.iter().map(|&i| alpha[i]).collect();
        if chol_in_place(&mut block, "held-out block of (K + σn²I)⁻¹").is_err() {
            continue; // numerically singular block: leave its rows without a residual
        }
        solve_lower(&block, &mut r);
        solve_lower_t(&block, &mut r);
        for (&i, v) in rows.iter().zip(r) {
            out[i] = v;
        }
    }
    out
}

/// One target of a saved [`GprModel`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GprTargetModel {
    pub name: String,
    pub kernel: Kernel,
    /// α = (K + σn²I)⁻¹ y on the normalised scale.
    pub alpha: Vec<f64>,
    /// Output normalisation: y_norm = (y − y_mean)/y_scale (0 and 1 without it).
    pub y_mean: f64,
    pub y_scale: f64,
    pub jitter: f64,
    /// Log marginal likelihood in the original units.
    pub lml: f64,
    /// Per group of [`GprModel::groups`], its latent input ([`fit_gpr_latent`]; empty = none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub latent: Vec<f64>,
    #[serde(skip)]
    l: Option<Mat<f64>>,
    /// With a latent: the training inputs with the latent column ([`with_latent`]).
    #[serde(skip)]
    x_aug: Option<Inputs>,
}

/// A saved multi-output regressor: one independent GP per target, shared inputs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GprModel {
    pub features: Vec<String>,
    pub targets: Vec<String>,
    pub standardizer: Standardizer,
    /// Standardised training inputs.
    pub x_train: Inputs,
    pub outputs: Vec<GprTargetModel>,
    /// Per training row, its group (simulator episode) for the targets' latents (empty = none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub groups: Vec<usize>,
}

impl GprTargetModel {
    pub fn new(name: &str, kernel: Kernel, post: &GprPosterior, y_mean: f64, y_scale: f64, n: usize) -> Self {
        GprTargetModel {
            name: name.to_string(),
            kernel,
            alpha: post.alpha.clone(),
            y_mean,
            y_scale,
            jitter: post.jitter,
            lml: post.lml - n as f64 * y_scale.ln(),
            latent: Vec::new(),
            l: Some(post.l.clone()),
            x_aug: None,
        }
    }

    /// The same target fitted with per-group latents `latent` on `x_aug` ([`with_latent`]).
    pub fn with_latent(mut self, latent: Vec<f64>, x_aug: Inputs) -> Self {
        self.latent = latent;
        self.x_aug = Some(x_aug);
        self
    }
}

impl GprModel {
    /// Reads the JSON written by `gpr_train` and refactors each K + σn²I.
    pub fn load(path: &Path) -> Result<GprModel, GpError> {
        let io = |m: String| GpError::Io { path: path.to_path_buf(), message: m };
        let text = std::fs::read_to_string(path).map_err(|e| io(e.to_string()))?;
        let mut m: GprModel = serde_json::from_str(&text).map_err(|e| io(format!("not a gpr model: {e}")))?;
        let n = m.x_train.n;
        let n_groups = m.groups.iter().max().map_or(0, |g| g + 1);
        if m.features.len() != m.x_train.d
            || m.x_train.data.len() != n * m.x_train.d
            || m.outputs.iter().any(|o| o.alpha.len() != n)
            || !(m.groups.is_empty() || m.groups.len() == n)
            || m.outputs.iter().any(|o| !o.latent.is_empty() && o.latent.len() != n_groups)
        {
            return Err(io("inconsistent model sizes (training inputs, weights, groups and features disagree)".into()));
        }
        for o in &mut m.outputs {
            if !o.latent.is_empty() {
                o.x_aug = Some(with_latent(&m.x_train, &m.groups, &o.latent));
            }
            let mut k = o.kernel.gram(o.x_aug.as_ref().unwrap_or(&m.x_train));
            for i in 0..n {
                k[(i, i)] += o.jitter;
            }
            chol_in_place(&mut k, "gpr model covariance").map_err(|e| io(e.to_string()))?;
            o.l = Some(k);
        }
        Ok(m)
    }

    pub fn save(&self, path: &Path) -> Result<(), GpError> {
        let text = serde_json::to_string(self)
            .map_err(|e| GpError::Io { path: path.to_path_buf(), message: e.to_string() })?;
        std::fs::write(path, text).map_err(|e| GpError::Io { path: path.to_path_buf(), message: e.to_string() })
    }

    /// For one raw input row (in `self.features` order): per target, (mean,
    /// variance of a new observation, i.e. noise included), original units.
    ///
    /// # Panics
    /// If the model was deserialised without [`GprModel::load`] (no factor).
    /// A target with episode latents predicts at latent 0 (the prior mean); see
    /// [`GprModel::predict_in_episode`].
    pub fn predict(&self, z: &[f64]) -> Vec<(f64, f64)> {
        self.predict_in(z, None)
    }

    /// Groups whose latents the targets carry (0 = none).
    pub fn episode_count(&self) -> usize {
        // Every target with latents has one per group (checked by `load`).
        self.outputs.iter().map(|o| o.latent.len()).max().unwrap_or(0)
    }

    /// [`GprModel::predict`] in training group `group`: targets with latents
    /// use that group's (the episode's disturbance as the model learned it).
    pub fn predict_in_episode(&self, z: &[f64], group: usize) -> Vec<(f64, f64)> {
        self.predict_in(z, Some(group))
    }

    fn predict_in(&self, z: &[f64], group: Option<usize>) -> Vec<(f64, f64)> {
        let mut zs = self.standardizer.apply(z);
        let d = zs.len();
        self.outputs
            .iter()
            .map(|o| {
                let l = o.l.as_ref().expect("GprModel::load or a fitted model provides the factor");
                // A target with latents sees z with this episode's latent appended (one buffer for all targets).
                let ks = match &o.x_aug {
                    Some(xa) => {
                        zs.truncate(d);
                        zs.push(group.map_or(0.0, |g| o.latent[g]));
                        o.kernel.cross(xa, &zs)
                    }
                    None => o.kernel.cross(&self.x_train, &zs[..d]),
                };
                let mean = dot(&ks, &o.alpha);
                let mut v = ks;
                solve_lower(l, &mut v);
                let var = (o.kernel.prior_variance() - dot(&v, &v)).max(0.0) + o.kernel.noise_variance();
                (o.y_mean + o.y_scale * mean, o.y_scale * o.y_scale * var)
            })
            .collect()
    }

    /// Per raw input row z (in `self.features` order) with observed targets
    /// y and a group id: per row and target, y − μ in original units, where
    /// μ is predicted from the training rows outside the row's group when z
    /// is a training input ([`block_held_out_residuals`]; training rows are
    /// matched by their standardised inputs, bit for bit) and from the whole
    /// fit otherwise. Holding a group out keeps the GP from explaining an
    /// effect the whole group shares by its own rows.
    pub fn group_held_out_residuals(&self, z: &[Vec<f64>], y: &[Vec<f64>], group: &[usize]) -> Vec<Vec<f64>> {
        use std::collections::HashMap;
        let d = self.x_train.d;
        let key = |row: &[f64]| row.iter().map(|v| v.to_bits()).collect::<Vec<u64>>();
        let mut free: HashMap<Vec<u64>, Vec<usize>> = HashMap::new();
        for i in (0..self.x_train.n).rev() {
            free.entry(key(&self.x_train.data[i * d..(i + 1) * d])).or_default().push(i);
        }
        // training row of each input row, if any (each training row used once)
        let train_row: Vec<Option<usize>> =
            z.iter().map(|r| free.get_mut(&key(&self.standardizer.apply(r))).and_then(|v| v.pop())).collect();
        let mut blocks: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
        for (r, t) in train_row.iter().enumerate() {
            if let Some(t) = t {
                blocks.entry(group[r]).or_default().push(*t);
            }
        }
        let blocks: Vec<Vec<usize>> = blocks.into_values().collect();
        let held: Vec<Vec<f64>> = self
            .outputs
            .iter()
            .map(|o| {
                let l = o.l.as_ref().expect("GprModel::load or a fitted model provides the factor");
                block_held_out_residuals(l, &o.alpha, &blocks)
            })
            .collect();
        z.iter()
            .enumerate()
            .map(|(r, row)| {
                let plain = || self.predict(row);
                let mut all = None;
                (0..self.outputs.len())
                    .map(|t| match train_row[r].map(|i| held[t][i]).filter(|v| v.is_finite()) {
                        Some(v) => self.outputs[t].y_scale * v,
                        None => y[r][t] - all.get_or_insert_with(plain)[t].0,
                    })
                    .collect()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::kernel::KernelKind;

    #[test]
    fn block_held_out_residuals_equal_a_refit_without_the_block() {
        // SE + noise on 12 points of one input; blocks {0..4}, {4..9}; rows 9..12 in no block.
        let xs: Vec<f64> = (0..12).map(|i| (i as f64 * 0.37).sin() * 2.0).collect();
        let y: Vec<f64> = xs.iter().enumerate().map(|(i, x)| x.cos() + 0.1 * (i as f64 * 1.3).sin()).collect();
        let k = Kernel::new(KernelKind::SeIsoNoise, 1, 0.8, 1.3, 0.05);
        let x = Inputs { n: 12, d: 1, data: xs.clone() };
        let (post, _) = gpr_lml(&k, &x, &y, false).unwrap();
        let blocks = vec![(0..4).collect::<Vec<_>>(), (4..9).collect()];
        let res = block_held_out_residuals(&post.l, &post.alpha, &blocks);
        for b in &blocks {
            let rest: Vec<usize> = (0..12).filter(|i| !b.contains(i)).collect();
            let xr = Inputs { n: rest.len(), d: 1, data: rest.iter().map(|&i| xs[i]).collect() };
            let yr: Vec<f64> = rest.iter().map(|&i| y[i]).collect();
            let (pr, _) = gpr_lml(&k, &xr, &yr, false).unwrap();
            for &i in b {
                let mu = dot(&k.cross(&xr, &[xs[i]]), &pr.alpha);
                assert!((res[i] - (y[i] - mu)).abs() < 1e-9, "row {i}: {} vs refit {}", res[i], y[i] - mu);
            }
        }
        assert!(res[9..].iter().all(|v| v.is_nan()));
    }

    #[test]
    fn two_point_closed_form() {
        // K = SE(ℓ = 1, sf = 1) + 0.1 I at x = 0, 1; y = (1, −1).
        let x = Inputs { n: 2, d: 1, data: vec![0.0, 1.0] };
        let k = Kernel::new(KernelKind::SeIsoNoise, 1, 1.0, 1.0, 0.1);
        let (p, _) = gpr_lml(&k, &x, &[1.0, -1.0], false).unwrap();
        let a = 1.1;
        let b = (-0.5f64).exp();
        let det = a * a - b * b;
        // yᵀK⁻¹y with y = (1, −1): (a + a + 2b)/det.
        let quad = (2.0 * a + 2.0 * b) / det;
        let want = -0.5 * quad - 0.5 * det.ln() - (2.0 * std::f64::consts::PI).ln();
        assert!((p.lml - want).abs() < 1e-12, "{} vs {want}", p.lml);
        // Predictive mean at a training input equals the closed form k*ᵀK⁻¹y.
        let (m, v) = gpr_predict(&k, &x, &p, &[0.0]);
        let kinv_y = [(a * 1.0 - b * -1.0) / det, (-b * 1.0 + a * -1.0) / det];
        assert!((m - (1.0 * kinv_y[0] + b * kinv_y[1])).abs() < 1e-12);
        let want_v = 1.0 - (a * 1.0 - 2.0 * b * b + a * b * b) / det;
        assert!((v - want_v).abs() < 1e-12, "{v} vs {want_v}");
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let x = crate::gp::kernel::tests::random_inputs(25, 3, 11);
        let y: Vec<f64> = (0..25).map(|i| (x.row(i)[0] * 3.0).sin() + 0.3 * x.row(i)[1]).collect();
        let mut ard = Kernel::new(KernelKind::SeArdNoise, 3, 0.7, 1.2, 0.05);
        ard.theta[2] += 0.4;
        for k in [Kernel::new(KernelKind::SeIsoNoise, 3, 0.6, 0.8, 0.02), ard] {
            let (_, g) = gpr_lml(&k, &x, &y, true).unwrap();
            let g = g.unwrap();
            for j in 0..k.theta.len() {
                let h = 1e-5;
                let mut kp = k.clone();
                kp.theta[j] += h;
                let mut km = k.clone();
                km.theta[j] -= h;
                let num = (gpr_lml(&kp, &x, &y, false).unwrap().0.lml - gpr_lml(&km, &x, &y, false).unwrap().0.lml)
                    / (2.0 * h);
                assert!((g[j] - num).abs() < 1e-5 * num.abs().max(1e-2), "{:?} θ{j}: {} vs {num}", k.kind, g[j]);
            }
        }
    }

    #[test]
    fn optimisation_increases_lml_and_recovers_noise() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let x = crate::gp::kernel::tests::random_inputs(80, 1, 5);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let noise = Normal::new(0.0, 0.1).unwrap();
        let y: Vec<f64> = (0..80).map(|i| (3.0 * x.row(i)[0]).sin() + noise.sample(&mut rng)).collect();
        let k0 = Kernel::new(KernelKind::SeIsoNoise, 1, 1.0, 1.0, 1.0);
        let (k, p, rep) = fit_gpr(&x, &y, &k0, true, 1, 3, &HyperBounds::default()).unwrap();
        let (p0, _) = gpr_lml(&k0, &x, &y, false).unwrap();
        assert!(p.lml > p0.lml + 10.0);
        let sd = k.noise_variance().sqrt();
        assert!(sd > 0.06 && sd < 0.15, "noise sd {sd}, {rep:?}");
    }

    /// Rows of `groups` episodes: y = sin(2x) + c_g x + noise, c_g spread over episodes.
    fn episode_data(groups: usize, per: usize, seed: u64) -> (Inputs, Vec<f64>, Vec<usize>, Vec<f64>) {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.05).unwrap();
        let c: Vec<f64> = (0..groups).map(|g| -0.6 + 1.2 * g as f64 / (groups - 1) as f64).collect();
        let (mut xs, mut y, mut gr) = (Vec::new(), Vec::new(), Vec::new());
        for g in 0..groups {
            for i in 0..per {
                let x = -1.5 + 3.0 * ((i * 7 + g * 3) % per) as f64 / per as f64;
                xs.push(x);
                y.push((2.0 * x).sin() + c[g] * x + noise.sample(&mut rng));
                gr.push(g);
            }
        }
        (Inputs { n: xs.len(), d: 1, data: xs }, y, gr, c)
    }

    #[test]
    fn latent_objective_gradient_matches_finite_differences() {
        let (x, y, groups, _) = episode_data(4, 6, 1);
        let kind = KernelKind::SeArdNoise;
        let mut p = Kernel::new(kind, 2, 0.8, 1.1, 0.05).theta;
        p[2] = 0.4;
        p.extend([0.3, -0.5, 0.1, 0.8]);
        let (_, g) = latent_objective(kind, &x, &y, &groups, &p).unwrap();
        for j in 0..p.len() {
            let h = 1e-6;
            let (mut a, mut b) = (p.clone(), p.clone());
            a[j] += h;
            b[j] -= h;
            let num = (latent_objective(kind, &x, &y, &groups, &a).unwrap().0
                - latent_objective(kind, &x, &y, &groups, &b).unwrap().0)
                / (2.0 * h);
            assert!((g[j] - num).abs() < 1e-5 * num.abs().max(1e-1), "parameter {j}: {} vs {num}", g[j]);
        }
    }

    #[test]
    fn episode_latents_recover_an_episode_effect_the_plain_fit_calls_noise() {
        let (x, y, groups, c) = episode_data(8, 25, 2);
        let k0 = Kernel::new(KernelKind::SeArdNoise, 1, 1.0, 1.0, 0.1);
        let (k, _, _) = fit_gpr(&x, &y, &k0, true, 0, 1, &HyperBounds::default()).unwrap();
        let (kl, post, w, _) = fit_gpr_latent(&x, &y, &groups, &k, 5, &HyperBounds::default()).unwrap();
        // The plain fit explains the slopes' spread as noise; with latents the
        // noise variance comes close to the true 0.05².
        assert!(k.noise_variance() > 0.02, "plain noise {}", k.noise_variance());
        assert!(kl.noise_variance() < 0.005, "latent noise {}", kl.noise_variance());
        // A saved model predicts each episode's own function, and reloads to the same bits.
        let xa = with_latent(&x, &groups, &w);
        let t = GprTargetModel::new("y", kl.clone(), &post, 0.0, 1.0, y.len()).with_latent(w.clone(), xa);
        let m = GprModel {
            features: vec!["x".into()],
            targets: vec!["y".into()],
            standardizer: crate::gp::Standardizer::identity(1),
            x_train: x.clone(),
            outputs: vec![t],
            groups: groups.clone(),
        };
        assert_eq!(m.episode_count(), 8);
        // (The latents need not order the episodes by slope: the SE kernel in w
        // can tell them apart in any arrangement.)
        for g in 0..8 {
            let p = m.predict_in_episode(&[1.0], g)[0].0;
            let want = 2.0f64.sin() + c[g];
            assert!((p - want).abs() < 0.05, "episode {g}: {p} vs {want}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        m.save(&path).unwrap();
        let back = GprModel::load(&path).unwrap();
        assert_eq!(back.predict_in_episode(&[0.3], 3), m.predict_in_episode(&[0.3], 3));
        assert_eq!(back.predict(&[0.3]), m.predict(&[0.3]));
    }
}
