//! Fitting a binary GP classifier (Laplace or EP) with hyperparameter search,
//! and the saved model that predicts from raw feature rows.
//!
//! The objective is the approximate log marginal likelihood (Laplace: GPML
//! eq. 3.32 with gradient Alg. 5.1; EP: eq. 3.65 with Alg. 5.2), maximised
//! over log-hyperparameters by [`super::optimise::minimize`]. Between
//! evaluations the Newton mode (a, together with its first-order prediction
//! at the new θ from ∂a/∂θ, and the previous factor of B as buffer and, for
//! large n, preconditioner) or the EP sites (τ̃, ν̃) are carried over as warm
//! starts; each restart begins cold.
//!
//! A [`GpcModel`] stores what prediction needs — kernel, standardisation,
//! standardised training inputs, the predictive weights β (Laplace ∇log p at
//! the mode; EP b of Alg. 5.2) and W½ or S̃½ — and refactors
//! B = I + W½KW½ when loaded, instead of storing an n×n factor.

use std::cell::RefCell;
use std::path::Path;

use faer::Mat;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::ep::{ep_fit_in, ep_gradient_in, EpOptions};
use super::kernel::{sq_distances, Inputs, Kernel};
use super::laplace::{
    laplace_gradient_and_sensitivity_in, laplace_mode_in, laplace_predict_latent_batch, NewtonOptions,
};
use super::likelihood::Likelihood;
use super::linalg::{b_matrix, chol_in_place, Scratch};
use super::optimise::{minimize, OptOptions, StopReason};
use super::regression::FitReport;
use super::{restart_starts, GpError, HyperBounds, Standardizer};

/// Test points per batched solve in [`GpcModel::predict_latent`]: their
/// right-hand sides (n × 32 values, 0.5 MB at n = 2000) stay in a core's cache.
const PREDICT_BLOCK: usize = 32;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Laplace,
    Ep,
}

impl Method {
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Laplace => "laplace",
            Method::Ep => "ep",
        }
    }
}

#[derive(Debug, Clone)]
pub struct GpcConfig {
    pub method: Method,
    pub likelihood: Likelihood,
    /// Initial (or, without optimisation, fixed) kernel.
    pub kernel: Kernel,
    pub optimize: bool,
    pub restarts: usize,
    pub seed: u64,
    pub bounds: HyperBounds,
    pub newton: NewtonOptions,
    pub ep: EpOptions,
    pub opt: OptOptions,
}

impl GpcConfig {
    pub fn new(method: Method, likelihood: Likelihood, kernel: Kernel) -> Self {
        GpcConfig {
            method,
            likelihood,
            kernel,
            optimize: true,
            restarts: 0,
            seed: 0,
            bounds: HyperBounds::default(),
            newton: NewtonOptions::default(),
            ep: EpOptions::default(),
            opt: OptOptions::default(),
        }
    }
}

/// A fitted classifier on standardised inputs.
#[derive(Debug, Clone)]
pub struct GpcFit {
    pub kernel: Kernel,
    pub lml: f64,
    pub beta: Vec<f64>,
    pub sqrt_w: Vec<f64>,
    pub l: Mat<f64>,
    pub jitter: f64,
    pub report: FitReport,
    /// Newton iterations or EP sweeps, summed over all evaluations.
    pub inner_iterations: usize,
    /// EP: did the final sites converge (always true for Laplace).
    pub converged: bool,
}

#[derive(Clone)]
enum Warm {
    None,
    /// The mode's a at θ, and ∂a/∂θ_j there (empty without a gradient).
    Laplace {
        a: Vec<f64>,
        theta: Vec<f64>,
        da: Vec<Vec<f64>>,
    },
    Ep(Vec<f64>, Vec<f64>),
}

struct Eval {
    lml: f64,
    grad: Option<Vec<f64>>,
    beta: Vec<f64>,
    sqrt_w: Vec<f64>,
    l: Mat<f64>,
    jitter: f64,
    inner: usize,
    converged: bool,
    warm: Warm,
}

fn evaluate(
    cfg: &GpcConfig,
    x: &Inputs,
    y: &[f64],
    kernel: &Kernel,
    warm: &Warm,
    with_grad: bool,
    scratch: &mut Scratch,
) -> Result<Eval, GpError> {
    let k = fit_gram(kernel, x, scratch);
    let out = evaluate_on(cfg, x, y, kernel, &k, warm, with_grad, scratch);
    scratch.gram = Some(k);
    out
}

/// The Gram matrix a fit uses, in `scratch.gram`'s buffer: for an
/// isotropic kernel from the squared distances kept in `scratch` (computed
/// on first use), else [`Kernel::gram_in`]. [`GpcModel`] refactors B with
/// the same matrix.
fn fit_gram(kernel: &Kernel, x: &Inputs, scratch: &mut Scratch) -> Mat<f64> {
    if kernel.kind.is_ard() {
        return kernel.gram_in(x, scratch.gram.take());
    }
    let buf = scratch.gram.take();
    let d2 = scratch.sq_dist.get_or_insert_with(|| sq_distances(x));
    kernel.gram_from_sq_dist(d2, buf)
}

/// [`evaluate`] on the Gram matrix `k` of `kernel`.
#[allow(clippy::too_many_arguments)]
fn evaluate_on(
    cfg: &GpcConfig,
    x: &Inputs,
    y: &[f64],
    kernel: &Kernel,
    k: &Mat<f64>,
    warm: &Warm,
    with_grad: bool,
    scratch: &mut Scratch,
) -> Result<Eval, GpError> {
    let spare = scratch.factor.take();
    match cfg.method {
        Method::Laplace => {
            // Warm starts: the previous mode, and its first-order prediction at
            // the new θ from the mode's sensitivities; Newton takes the better.
            let mut cands: Vec<Vec<f64>> = Vec::new();
            if let Warm::Laplace { a, theta, da } = warm {
                if da.len() == theta.len() && theta.len() == kernel.theta.len() {
                    let mut pred = a.clone();
                    for (j, dj) in da.iter().enumerate() {
                        let step = kernel.theta[j] - theta[j];
                        for (p, d) in pred.iter_mut().zip(dj) {
                            *p += d * step;
                        }
                    }
                    if pred.iter().all(|v| v.is_finite()) {
                        cands.push(pred);
                    }
                }
                cands.push(a.clone());
            }
            let refs: Vec<&[f64]> = cands.iter().map(|c| c.as_slice()).collect();
            let p = laplace_mode_in(k, y, cfg.likelihood, &refs, cfg.newton, spare)?;
            let (grad, da) = if with_grad {
                let (g, da) = laplace_gradient_and_sensitivity_in(kernel, x, k, &p, scratch);
                (Some(g), da)
            } else {
                (None, Vec::new())
            };
            Ok(Eval {
                lml: p.lml,
                grad,
                warm: Warm::Laplace { a: p.a.clone(), theta: kernel.theta.clone(), da },
                beta: p.dlogp,
                sqrt_w: p.sqrt_w,
                l: p.l,
                jitter: p.jitter,
                inner: p.newton_iterations,
                converged: true,
            })
        }
        Method::Ep => {
            if cfg.likelihood != Likelihood::Probit {
                return Err(GpError::Invalid("ep supports the probit likelihood only (got logit)".into()));
            }
            let ws = if let Warm::Ep(t, n) = warm { Some((t.as_slice(), n.as_slice())) } else { None };
            let mut p = ep_fit_in(k, y, ws, cfg.ep, (spare, scratch.l_inv.take()))?;
            let grad = with_grad.then(|| ep_gradient_in(kernel, x, k, &p, scratch));
            // The final sweep's L⁻¹ is the next evaluation's buffer.
            if p.l_inv.nrows() == x.n {
                scratch.l_inv = Some(std::mem::replace(&mut p.l_inv, Mat::new()));
            }
            Ok(Eval {
                lml: p.log_z,
                grad,
                warm: Warm::Ep(p.tau.clone(), p.nu.clone()),
                beta: p.b,
                sqrt_w: p.sqrt_tau,
                l: p.l,
                jitter: p.jitter,
                inner: p.sweeps,
                converged: p.converged,
            })
        }
    }
}

/// Fits a classifier to standardised inputs `x` and labels `y` ∈ {−1, +1}.
///
/// # Errors
/// Invalid configuration (EP with logit), fewer than two points, or a
/// numerical failure at the final hyperparameters.
pub fn fit_gpc(x: &Inputs, y: &[f64], cfg: &GpcConfig) -> Result<GpcFit, GpError> {
    if x.n < 2 || y.len() != x.n {
        return Err(GpError::Invalid(format!(
            "need at least two labelled points (got {} inputs, {} labels)",
            x.n,
            y.len()
        )));
    }
    if cfg.method == Method::Ep && cfg.likelihood != Likelihood::Probit {
        return Err(GpError::Invalid("ep supports the probit likelihood only (got logit)".into()));
    }
    let mut inner = 0usize;
    // The n × n buffers every evaluation reuses (the previous factor of B
    // among them), the final one included.
    let scratch = RefCell::new(Scratch::default());
    // Laplace: the search's own evaluation at the optimum (its posterior
    // is the fit's; its factor of B is left in `scratch.factor`), when the
    // last evaluation of the best start was at the point the search returned.
    let mut at_optimum: Option<(Eval, Mat<f64>)> = None;
    let (kernel, report, warm) = if !cfg.optimize {
        (
            cfg.kernel.clone(),
            FitReport { evaluations: 1, iterations: 0, stop: StopReason::Fixed, best_start: 0 },
            Warm::None,
        )
    } else {
        let (lo, hi) = cfg.bounds.for_kernel(&cfg.kernel, x.d);
        // During the search EP sites are converged to 1e-6 times the largest
        // gradient component of the previous evaluation, within [1e-6, 1e-4]
        // (1e-4 at a restart's first evaluation): far from the optimum the
        // optimiser needs the gradient's direction, not its last digits, and
        // log Z, stationary in the sites, is accurate to about the square of
        // the site error. Near the optimum this is 1e-6; the final
        // evaluation uses `cfg.ep`.
        let search_tol = cfg.ep.site_tol.max(1e-6);
        let search_cfg = RefCell::new(cfg.clone());
        let mut best: Option<(f64, Vec<f64>, usize, StopReason, Warm)> = None;
        let (mut evaluations, mut iterations) = (0, 0);
        let starts = restart_starts(&cfg.kernel.theta, &lo, &hi, cfg.restarts, cfg.seed);
        let last_start = starts.len() - 1;
        for (r, start) in starts.into_iter().enumerate() {
            let warm = RefCell::new(Warm::None);
            // The last evaluation: its θ and everything but its factor (which goes to `scratch`).
            let last: RefCell<Option<(Vec<f64>, Eval)>> = RefCell::new(None);
            search_cfg.borrow_mut().ep.site_tol = search_tol.max(1e-4);
            let inner_cell = RefCell::new(0usize);
            // Each restart begins cold: no previous factor (for large n it would precondition).
            scratch.borrow_mut().factor = None;
            let obj = |theta: &[f64]| -> (f64, Vec<f64>) {
                let k = Kernel { kind: cfg.kernel.kind, theta: theta.to_vec() };
                let w = warm.borrow().clone();
                let result = evaluate(&search_cfg.borrow(), x, y, &k, &w, true, &mut scratch.borrow_mut());
                match result {
                    Ok(mut e) => {
                        let g_max = e.grad.as_deref().unwrap_or_default().iter().fold(0.0f64, |m, g| m.max(g.abs()));
                        search_cfg.borrow_mut().ep.site_tol = (1e-6 * g_max).clamp(search_tol, search_tol.max(1e-4));
                        *inner_cell.borrow_mut() += e.inner;
                        *warm.borrow_mut() = e.warm.clone();
                        scratch.borrow_mut().factor = Some(std::mem::replace(&mut e.l, Mat::new()));
                        let out = (-e.lml, e.grad.as_deref().unwrap_or_default().iter().map(|g| -g).collect());
                        *last.borrow_mut() = Some((theta.to_vec(), e));
                        out
                    }
                    Err(_) => {
                        *last.borrow_mut() = None;
                        (f64::INFINITY, vec![f64::NAN; theta.len()])
                    }
                }
            };
            let res = minimize(obj, &start, &lo, &hi, &cfg.opt);
            evaluations += res.evaluations;
            iterations += res.iterations;
            inner += *inner_cell.borrow();
            if res.f.is_finite() && best.as_ref().is_none_or(|b| res.f < b.0) {
                // Reused only if Newton converged there (a mode cut short at
                // `max_iter` is what a warm re-evaluation would refine).
                at_optimum = match last.into_inner() {
                    Some((theta, e))
                        if cfg.method == Method::Laplace && theta == res.x && e.inner < cfg.newton.max_iter =>
                    {
                        scratch.borrow_mut().factor.take().map(|l| (e, l))
                    }
                    _ => None,
                };
                best = Some((res.f, res.x, r, res.stop, warm.into_inner()));
            }
        }
        let (_, theta, best_start, stop, warm) =
            best.ok_or_else(|| GpError::NonFinite { what: "approximate marginal likelihood at every start".into() })?;
        // A final evaluation may start from the last start's factor (a
        // preconditioner for large n) only if that start is the best one.
        if best_start != last_start {
            scratch.borrow_mut().factor = None;
        }
        (Kernel { kind: cfg.kernel.kind, theta }, FitReport { evaluations, iterations, stop, best_start }, warm)
    };
    let e = match at_optimum {
        // The same configuration and hyperparameters: evaluating again would repeat it.
        Some((mut e, l)) => {
            e.l = l;
            e
        }
        None => {
            let e = evaluate(cfg, x, y, &kernel, &warm, false, &mut scratch.borrow_mut())?;
            inner += e.inner;
            e
        }
    };
    Ok(GpcFit {
        kernel,
        lml: e.lml,
        beta: e.beta,
        sqrt_w: e.sqrt_w,
        l: e.l,
        jitter: e.jitter,
        report,
        inner_iterations: inner,
        converged: e.converged,
    })
}

/// A saved classifier: everything prediction from raw rows needs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GpcModel {
    pub label: String,
    /// `ep` or `laplace`.
    pub method: String,
    pub likelihood: Likelihood,
    pub features: Vec<String>,
    pub kernel: Kernel,
    pub standardizer: Standardizer,
    /// Standardised training inputs.
    pub x_train: Inputs,
    /// Predictive mean weights: f̄* = k*ᵀβ.
    pub beta: Vec<f64>,
    /// W½ (Laplace) or S̃½ (EP) at the fit.
    pub sqrt_w: Vec<f64>,
    /// Jitter added to B's diagonal at the fit.
    pub jitter: f64,
    pub lml: f64,
    /// Marginal-likelihood evaluations of the hyperparameter search.
    #[serde(default)]
    pub evaluations: usize,
    /// Why the search stopped (`gradient`, `function_change`, …, `fixed`).
    #[serde(default)]
    pub stop: String,
    /// Newton iterations or EP sweeps, summed over all evaluations.
    #[serde(default)]
    pub inner_iterations: usize,
    #[serde(skip)]
    l: Option<Mat<f64>>,
}

impl GpcModel {
    pub fn from_fit(
        label: &str,
        method: Method,
        likelihood: Likelihood,
        features: Vec<String>,
        standardizer: Standardizer,
        x_train: Inputs,
        fit: &GpcFit,
    ) -> Self {
        GpcModel {
            label: label.to_string(),
            method: method.as_str().to_string(),
            likelihood,
            features,
            kernel: fit.kernel.clone(),
            standardizer,
            x_train,
            beta: fit.beta.clone(),
            sqrt_w: fit.sqrt_w.clone(),
            jitter: fit.jitter,
            lml: fit.lml,
            evaluations: fit.report.evaluations,
            stop: fit.report.stop.as_str().to_string(),
            inner_iterations: fit.inner_iterations,
            l: Some(fit.l.clone()),
        }
    }

    /// Reads the JSON written by `gpc_train` and refactors B.
    pub fn load(path: &Path) -> Result<GpcModel, GpError> {
        let io = |m: String| GpError::Io { path: path.to_path_buf(), message: m };
        let text = std::fs::read_to_string(path).map_err(|e| io(e.to_string()))?;
        let mut m: GpcModel = serde_json::from_str(&text).map_err(|e| io(format!("not a gpc model: {e}")))?;
        let n = m.x_train.n;
        if m.beta.len() != n
            || m.sqrt_w.len() != n
            || m.x_train.data.len() != n * m.x_train.d
            || m.features.len() != m.x_train.d
        {
            return Err(io("inconsistent model sizes (training inputs, weights and features disagree)".into()));
        }
        m.refactor().map_err(|e| io(e.to_string()))?;
        Ok(m)
    }

    pub fn save(&self, path: &Path) -> Result<(), GpError> {
        let text = serde_json::to_string(self)
            .map_err(|e| GpError::Io { path: path.to_path_buf(), message: e.to_string() })?;
        std::fs::write(path, text).map_err(|e| GpError::Io { path: path.to_path_buf(), message: e.to_string() })
    }

    fn refactor(&mut self) -> Result<(), GpError> {
        let k = fit_gram(&self.kernel, &self.x_train, &mut Scratch::default());
        let mut b = b_matrix(&k, &self.sqrt_w, self.jitter);
        chol_in_place(&mut b, "gpc model B")?;
        self.l = Some(b);
        Ok(())
    }

    fn factor(&self) -> std::borrow::Cow<'_, Mat<f64>> {
        match &self.l {
            Some(l) => std::borrow::Cow::Borrowed(l),
            None => {
                let mut c = self.clone();
                // A model built by deserialising without `load`: refactor on the fly.
                match c.refactor() {
                    Ok(()) => std::borrow::Cow::Owned(
                        c.l.take().unwrap_or_else(|| Mat::identity(self.x_train.n, self.x_train.n)),
                    ),
                    Err(_) => std::borrow::Cow::Owned(Mat::identity(self.x_train.n, self.x_train.n)),
                }
            }
        }
    }

    /// Latent predictive mean and variance for raw rows in `self.features` order.
    pub fn predict_latent(&self, x: &[Vec<f64>]) -> Vec<(f64, f64)> {
        let l = self.factor();
        let kss = self.kernel.prior_variance();
        // Fixed blocks of rows, one batched solve each: the values do not
        // depend on the blocking or the thread count.
        x.par_chunks(PREDICT_BLOCK)
            .flat_map_iter(|rows| {
                let ks: Vec<Vec<f64>> =
                    rows.iter().map(|row| self.kernel.cross(&self.x_train, &self.standardizer.apply(row))).collect();
                laplace_predict_latent_batch(&ks, kss, &self.beta, &self.sqrt_w, &l)
            })
            .collect()
    }

    /// P(label = +1) for raw (unstandardised) rows given in `self.features` order.
    pub fn predict_proba(&self, x: &[Vec<f64>]) -> Vec<f64> {
        self.predict_latent(x).into_iter().map(|(m, v)| self.likelihood.predictive_probability(m, v)).collect()
    }
}
