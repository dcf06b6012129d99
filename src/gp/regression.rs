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
    let n = x.n;
    let mut l = kernel.gram(x);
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
        Some((0..kernel.theta.len()).map(|j| 0.5 * dot(&alpha, &c.products[j][0]) - 0.5 * c.trace[j]).collect())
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
    #[serde(skip)]
    l: Option<Mat<f64>>,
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
            l: Some(post.l.clone()),
        }
    }
}

impl GprModel {
    /// Reads the JSON written by `gpr_train` and refactors each K + σn²I.
    pub fn load(path: &Path) -> Result<GprModel, GpError> {
        let io = |m: String| GpError::Io { path: path.to_path_buf(), message: m };
        let text = std::fs::read_to_string(path).map_err(|e| io(e.to_string()))?;
        let mut m: GprModel = serde_json::from_str(&text).map_err(|e| io(format!("not a gpr model: {e}")))?;
        let n = m.x_train.n;
        if m.features.len() != m.x_train.d
            || m.x_train.data.len() != n * m.x_train.d
            || m.outputs.iter().any(|o| o.alpha.len() != n)
        {
            return Err(io("inconsistent model sizes (training inputs, weights and features disagree)".into()));
        }
        for o in &mut m.outputs {
            let mut k = o.kernel.gram(&m.x_train);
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
    pub fn predict(&self, z: &[f64]) -> Vec<(f64, f64)> {
        let zs = self.standardizer.apply(z);
        self.outputs
            .iter()
            .map(|o| {
                let l = o.l.as_ref().expect("GprModel::load or a fitted model provides the factor");
                let ks = o.kernel.cross(&self.x_train, &zs);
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
}
