//! Expectation propagation for binary GP classification with the probit
//! likelihood (GPML Alg. 3.5 sites, Alg. 3.6 prediction, Alg. 5.2 gradient).
//!
//! **Schedule.** GPML's Alg. 3.5 updates one site at a time with a rank-one
//! update of Σ (O(n²) each, n³ memory-bound operations per sweep). Here all
//! sites are updated together from the current marginals ("parallel EP"),
//! then Σ and μ are recomputed from chol(B), B = I + S̃½KS̃½, as GPML
//! does after each sweep for stability. A sweep is therefore one Cholesky
//! and one triangular inverse (diag Σ = (1 − diag B⁻¹)/τ̃, with exact
//! column solves where that loses precision), both BLAS-3. The fixed points are the same
//! moment-matching equations, so converged sites and log Z agree with the
//! sequential schedule. Parallel updates can overshoot, so the step is
//! damped (τ̃ ← (1−η)τ̃ + ητ̃_new, same for ν̃) and η is halved whenever the
//! largest site change grows from one sweep to the next. The sweeps are
//! Anderson-accelerated ([`Anderson`]): the same fixed point in fewer sweeps.
//!
//! **Site update** (GPML eqs. 3.56–3.59): cavity τ₋ = 1/Σ_ii − τ̃_i,
//! ν₋ = μ_i/Σ_ii − ν̃_i; z = y μ₋/√(1+σ₋²), r = N(z)/Φ(z) (stable for very
//! negative z, see [`super::special`]); μ̂ = μ₋ + yσ₋²r/√(1+σ₋²),
//! σ̂² = σ₋² − σ₋⁴r(z + r)/(1+σ₋²); τ̃ = 1/σ̂² − τ₋ clamped at ≥ 0,
//! ν̃ = μ̂/σ̂² − ν₋. Sites whose cavity variance would be negative keep their
//! old values for that sweep.
//!
//! **log Z_EP** (GPML eqs. 3.65, 3.73–3.74, as in the toolbox's `infEP`),
//! from the sites and the cavities of the final Σ. **Gradient** (Alg. 5.2):
//! ½ tr((bbᵀ − S̃½B⁻¹S̃½) ∂K), b = ν̃ − S̃½Lᵀ\(L\S̃½Kν̃); it assumes converged
//! sites, which is why the tolerance is tight.
//!
//! Warm start: the sites of the previous hyperparameters are reused when
//! they give a higher log Z than fresh (zero) sites.

use faer::Mat;

use super::kernel::{Inputs, Kernel};
use super::laplace::posterior_variance_diag;
use super::linalg::{
    chol_b_in_place, dot, half_log_det, inverse_lower_from_chol_in, inverse_lower_from_chol_inverse_into, lower_buffer,
    mat_t_vec, par, scale_lower_rows_and_cols, solve_llt_vec, square_buffer, Scratch,
};
use super::special::{log_norm_cdf, norm_pdf_over_cdf};
use super::GpError;

#[derive(Debug, Clone, Copy)]
pub struct EpOptions {
    /// Stop when the largest site change, relative to 1 + |site|, and the
    /// distance to the fixed point it implies (from the convergence rate)
    /// are both below this.
    pub site_tol: f64,
    pub max_sweeps: usize,
    /// Initial damping η ∈ (0, 1].
    pub damping: f64,
    /// Differences kept by the Anderson acceleration of the sweeps (0: plain sweeps).
    pub anderson: usize,
}

impl Default for EpOptions {
    fn default() -> Self {
        EpOptions { site_tol: 1e-8, max_sweeps: 300, damping: 1.0, anderson: 2 }
    }
}

#[derive(Debug, Clone)]
pub struct EpPosterior {
    pub log_z: f64,
    pub tau: Vec<f64>,
    pub nu: Vec<f64>,
    pub sqrt_tau: Vec<f64>,
    /// b = ν̃ − S̃½Lᵀ\(L\S̃½Kν̃): predictive mean weights (f̄* = k*ᵀb) and gradient vector.
    pub b: Vec<f64>,
    /// chol(I + S̃½KS̃½) (+ jitter).
    pub l: Mat<f64>,
    pub jitter: f64,
    /// L⁻¹ of the final sweep, kept for [`ep_gradient`] (empty when all sites are zero).
    pub l_inv: Mat<f64>,
    pub sweeps: usize,
    pub converged: bool,
}

/// Σ's diagonal, μ, log Z and the factor for given sites.
struct Marginals {
    l: Mat<f64>,
    /// L⁻¹ (the gradient needs B⁻¹ = L⁻ᵀL⁻¹); empty for fresh sites.
    l_inv: Mat<f64>,
    jitter: f64,
    sigma_diag: Vec<f64>,
    mu: Vec<f64>,
    log_z: f64,
}

/// Buffers for L and L⁻¹ that a call may refill (any contents; either may be
/// missing): without them each sweep would allocate, and page-fault in, 2n²
/// fresh values.
type Spare = (Option<Mat<f64>>, Option<Mat<f64>>);

/// Marginals for sites (τ̃, ν̃), factoring into the `spare` buffers.
fn marginals(k: &Mat<f64>, y: &[f64], tau: &[f64], nu: &[f64], spare: Spare) -> Result<Marginals, GpError> {
    let n = y.len();
    let sw: Vec<f64> = tau.iter().map(|t| t.max(0.0).sqrt()).collect();
    let fresh = tau.iter().all(|t| *t == 0.0);
    let knu = mat_t_vec(k.as_ref(), nu);
    if fresh {
        // Fresh sites: B = I, Σ = K, μ = Kν̃; no factorisation needed. L = I
        // is left empty (log det I = 0 is the empty sum): [`ep_fit`] builds
        // it only if these sites are its result.
        let sigma_diag: Vec<f64> = (0..n).map(|j| k[(j, j)]).collect();
        return finish(y, tau, nu, Mat::new(), Mat::new(), 0.0, sigma_diag, knu);
    }
    let (mut l, mut l_inv) = (square_buffer(spare.0, n), lower_buffer(spare.1, n));
    let jitter = chol_b_in_place(&mut l, k, &sw, "ep B = I + S½KS½")?;
    // diag Σ from diag(B⁻¹) = squared column norms of L⁻¹ (one triangular
    // inverse, n³/3), with exact column solves where that is imprecise.
    faer::linalg::triangular_inverse::invert_lower_triangular(l_inv.as_mut(), l.as_ref(), par());
    let binv_diag: Vec<f64> = (0..n)
        .map(|i| {
            let c = &l_inv.col_as_slice(i)[i..];
            dot(c, c)
        })
        .collect();
    let sigma_diag = posterior_variance_diag(k, &sw, &l, &binv_diag);
    // μ = Σν̃ = Kν̃ − K S½ B⁻¹ S½ K ν̃.
    let mut c: Vec<f64> = (0..n).map(|i| sw[i] * knu[i]).collect();
    solve_llt_vec(&l, &mut c);
    let sc: Vec<f64> = (0..n).map(|i| sw[i] * c[i]).collect();
    let ksc = mat_t_vec(k.as_ref(), &sc);
    let mu = (0..n).map(|i| knu[i] - ksc[i]).collect();
    finish(y, tau, nu, l, l_inv, jitter, sigma_diag, mu)
}

/// log Z from the marginals, and the checks on the cavities.
#[allow(clippy::too_many_arguments)]
fn finish(
    y: &[f64],
    tau: &[f64],
    nu: &[f64],
    l: Mat<f64>,
    l_inv: Mat<f64>,
    jitter: f64,
    sigma_diag: Vec<f64>,
    mu: Vec<f64>,
) -> Result<Marginals, GpError> {
    let n = y.len();
    // −log Z as in GPML's infEP (zero prior mean).
    let mut nlz = half_log_det(&l) - 0.5 * dot(nu, &mu);
    for i in 0..n {
        let tc = 1.0 / sigma_diag[i] - tau[i];
        let nc = mu[i] / sigma_diag[i] - nu[i];
        if !(tc > 0.0) || !sigma_diag[i].is_finite() {
            return Err(GpError::NonFinite { what: format!("ep cavity variance at point {i}") });
        }
        let mc = nc / tc;
        let lz = log_norm_cdf(y[i] * mc / (1.0 + 1.0 / tc).sqrt());
        nlz -= lz;
        nlz -= 0.5 * nc * (tau[i] / tc * nc - 2.0 * nu[i]) / (tau[i] + tc);
        nlz += 0.5 * nu[i] * nu[i] / (tc + tau[i]);
        nlz -= 0.5 * (tau[i] / tc).ln_1p();
    }
    if !nlz.is_finite() {
        return Err(GpError::NonFinite { what: "ep log marginal likelihood".into() });
    }
    Ok(Marginals { l, l_inv, jitter, sigma_diag, mu, log_z: -nlz })
}

/// One damped parallel site update from the current marginals (GPML eqs.
/// 3.56–3.59): τ̃ ← (1−η)τ̃ + ητ̃_new, ν̃ likewise; sites whose cavity or
/// moments are unusable keep their values.
fn site_update(m: &Marginals, y: &[f64], tau: &[f64], nu: &[f64], eta: f64) -> (Vec<f64>, Vec<f64>) {
    let mut new_tau = tau.to_vec();
    let mut new_nu = nu.to_vec();
    for i in 0..y.len() {
        let tc = 1.0 / m.sigma_diag[i] - tau[i];
        let nc = m.mu[i] / m.sigma_diag[i] - nu[i];
        if !(tc > 0.0) {
            continue;
        }
        let vc = 1.0 / tc;
        let mc = nc * vc;
        let s = (1.0 + vc).sqrt();
        let z = y[i] * mc / s;
        let r = norm_pdf_over_cdf(z);
        let mu_hat = mc + y[i] * vc * r / s;
        let var_hat = vc - vc * vc * r * (z + r) / (1.0 + vc);
        if !(var_hat > 0.0) || !mu_hat.is_finite() {
            continue;
        }
        let t_new = (1.0 / var_hat - tc).max(0.0);
        let n_new = mu_hat / var_hat - nc;
        new_tau[i] = (1.0 - eta) * tau[i] + eta * t_new;
        new_nu[i] = (1.0 - eta) * nu[i] + eta * n_new;
    }
    (new_tau, new_nu)
}

/// Anderson acceleration (type II, Walker & Ni 2011) of the fixed-point
/// iteration x ← G(x) on the stacked sites (τ̃, ν̃): from the last few
/// iterates x_k, their images g_k = G(x_k) and residuals f_k = g_k − x_k,
/// the next sites are g_k − ΔG γ with γ minimising ‖f_k − ΔF γ‖ (weighted by
/// 1/(1 + |x|), the scale the convergence test uses). Parallel EP converges
/// linearly at a rate of about 0.3 per sweep on the Table 1 problems (an
/// oscillating mode); with two or three stored differences it needs about
/// half the sweeps. A fixed point of G is a fixed point of the accelerated
/// iteration, so the converged sites are the same.
struct Anderson {
    dim: usize,
    last: Option<(Vec<f64>, Vec<f64>)>,
    dg: Vec<Vec<f64>>,
    df: Vec<Vec<f64>>,
}

impl Anderson {
    fn new(dim: usize) -> Self {
        Anderson { dim, last: None, dg: Vec::new(), df: Vec::new() }
    }

    fn reset(&mut self) {
        self.last = None;
        self.dg.clear();
        self.df.clear();
    }

    fn is_empty(&self) -> bool {
        self.dg.is_empty()
    }

    /// Records (x, G(x)) and returns the accelerated next iterate, if there is a history.
    fn extrapolate(&mut self, x: &[f64], g: &[f64], memory: usize) -> Option<Vec<f64>> {
        let w: Vec<f64> = x.iter().map(|v| 1.0 / (1.0 + v.abs())).collect();
        let f: Vec<f64> = (0..self.dim).map(|i| (g[i] - x[i]) * w[i]).collect();
        if let Some((g0, f0)) = self.last.take() {
            self.dg.push((0..self.dim).map(|i| g[i] - g0[i]).collect());
            self.df.push((0..self.dim).map(|i| f[i] - f0[i]).collect());
            if self.dg.len() > memory {
                self.dg.remove(0);
                self.df.remove(0);
            }
        }
        self.last = Some((g.to_vec(), f.clone()));
        let m = self.df.len();
        if m == 0 {
            return None;
        }
        // Normal equations (ΔFᵀΔF + δI) γ = ΔFᵀ f, m ≤ 3, by Gaussian elimination.
        let mut a = vec![vec![0.0; m + 1]; m];
        for r in 0..m {
            for c in 0..m {
                a[r][c] = dot(&self.df[r], &self.df[c]);
            }
            a[r][m] = dot(&self.df[r], &f);
        }
        let scale = (0..m).map(|r| a[r][r]).fold(0.0f64, f64::max);
        if !(scale > 0.0) {
            return None;
        }
        for (r, row) in a.iter_mut().enumerate() {
            row[r] += 1e-10 * scale;
        }
        for p in 0..m {
            let piv = a[p][p];
            if !(piv.abs() > 0.0) {
                return None;
            }
            for r in p + 1..m {
                let fac = a[r][p] / piv;
                for c in p..=m {
                    a[r][c] -= fac * a[p][c];
                }
            }
        }
        let mut gamma = vec![0.0; m];
        for r in (0..m).rev() {
            let s: f64 = (r + 1..m).map(|c| a[r][c] * gamma[c]).sum();
            gamma[r] = (a[r][m] - s) / a[r][r];
        }
        let out: Vec<f64> =
            (0..self.dim).map(|i| g[i] - (0..m).map(|j| gamma[j] * self.dg[j][i]).sum::<f64>()).collect();
        (out.iter().all(|v| v.is_finite()) && gamma.iter().all(|v| v.is_finite())).then_some(out)
    }
}

/// Runs EP to convergence on the Gram matrix `k` (full storage).
pub fn ep_fit(
    k: &Mat<f64>,
    y: &[f64],
    warm: Option<(&[f64], &[f64])>,
    opts: EpOptions,
) -> Result<EpPosterior, GpError> {
    ep_fit_in(k, y, warm, opts, (None, None))
}

/// [`ep_fit`] with `spare` buffers for L and L⁻¹ (e.g. the previous
/// evaluation's `l` and `l_inv`), which the sweeps refill instead of
/// allocating their own (same bits).
pub fn ep_fit_in(
    k: &Mat<f64>,
    y: &[f64],
    warm: Option<(&[f64], &[f64])>,
    opts: EpOptions,
    mut spare: Spare,
) -> Result<EpPosterior, GpError> {
    let n = y.len();
    let mut tau = vec![0.0; n];
    let mut nu = vec![0.0; n];
    let mut m = marginals(k, y, &tau, &nu, (None, None))?;
    if let Some((wt, wn)) = warm {
        if let Ok(mw) = marginals(k, y, wt, wn, std::mem::take(&mut spare)) {
            if mw.log_z > m.log_z {
                tau = wt.to_vec();
                nu = wn.to_vec();
                m = mw;
            } else {
                spare = (Some(mw.l), Some(mw.l_inv));
            }
        }
    }
    let mut eta = opts.damping.clamp(1e-3, 1.0);
    let mut prev_change = f64::INFINITY;
    let mut sweeps = 0;
    let mut converged = false;
    let mut accel = Anderson::new(2 * n);
    while sweeps < opts.max_sweeps {
        sweeps += 1;
        let (new_tau, new_nu) = site_update(&m, y, &tau, &nu, eta);
        let change = (0..n)
            .map(|i| {
                ((new_tau[i] - tau[i]).abs() / (1.0 + tau[i].abs()))
                    .max((new_nu[i] - nu[i]).abs() / (1.0 + nu[i].abs()))
            })
            .fold(0.0f64, f64::max);
        // The accelerated sites first (when there is a history and they keep
        // τ̃ ≥ 0 and B positive definite), else the plain update.
        let x: Vec<f64> = tau.iter().chain(&nu).copied().collect();
        let g: Vec<f64> = new_tau.iter().chain(&new_nu).copied().collect();
        let mut next = None;
        let mut tried = false;
        if opts.anderson > 0 {
            if let Some(xa) = accel.extrapolate(&x, &g, opts.anderson) {
                tried = true;
                let (ta, na) = xa.split_at(n);
                // Extrapolation may push a site just below zero: such a site is clamped at zero.
                let ta: Vec<f64> = ta.iter().map(|t| t.max(0.0)).collect();
                if let Ok(mn) = marginals(k, y, &ta, na, std::mem::take(&mut spare)) {
                    next = Some((ta, na.to_vec(), mn));
                }
            }
        }
        if next.is_none() {
            if tried {
                accel.reset();
            }
            if let Ok(mn) = marginals(k, y, &new_tau, &new_nu, std::mem::take(&mut spare)) {
                next = Some((new_tau, new_nu, mn));
            }
        }
        let Some((t_next, n_next, mn)) = next else {
            // The joint step broke positivity: shrink it and retry from the same sites.
            eta *= 0.5;
            if eta < 1e-4 {
                break;
            }
            continue;
        };
        tau = t_next;
        nu = n_next;
        let old = std::mem::replace(&mut m, mn);
        spare = (Some(old.l), Some(old.l_inv));
        // Distance to the fixed point, not the last step: under linear
        // convergence at rate r the sites are ≈ change·r/(1−r) from it, which
        // is far more than `change` when EP crawls (r → 1, separable data).
        let rate = change / prev_change;
        let remaining = if rate < 0.99 { change * rate / (1.0 - rate) } else { f64::INFINITY };
        if change < opts.site_tol && remaining < opts.site_tol {
            converged = true;
            break;
        }
        if change > prev_change {
            // Overshooting: restart the acceleration, and damp if even the plain steps grow.
            if accel.is_empty() {
                eta = (eta * 0.5).max(0.05);
            }
            accel.reset();
        }
        prev_change = change;
    }
    if m.l.nrows() != n {
        // Still the fresh sites (no sweep was accepted): B = I.
        m.l = Mat::<f64>::identity(n, n);
    }
    let sqrt_tau: Vec<f64> = tau.iter().map(|t| t.max(0.0).sqrt()).collect();
    let knu = mat_t_vec(k.as_ref(), &nu);
    let mut c: Vec<f64> = (0..n).map(|i| sqrt_tau[i] * knu[i]).collect();
    solve_llt_vec(&m.l, &mut c);
    let b: Vec<f64> = (0..n).map(|i| nu[i] - sqrt_tau[i] * c[i]).collect();
    Ok(EpPosterior {
        log_z: m.log_z,
        tau,
        nu,
        sqrt_tau,
        b,
        l: m.l,
        l_inv: m.l_inv,
        jitter: m.jitter,
        sweeps,
        converged,
    })
}

/// ∂ log Z_EP/∂θ (Alg. 5.2) at converged sites; `k` is the Gram matrix the
/// sites were fitted with.
pub fn ep_gradient(kernel: &Kernel, x: &Inputs, k: &Mat<f64>, post: &EpPosterior) -> Vec<f64> {
    ep_gradient_in(kernel, x, k, post, &mut Scratch::default())
}

/// [`ep_gradient`] with its n × n buffer for R (and L⁻¹ when the posterior
/// has none) taken from and given back to `scratch` (same bits).
pub fn ep_gradient_in(
    kernel: &Kernel,
    x: &Inputs,
    k: &Mat<f64>,
    post: &EpPosterior,
    scratch: &mut Scratch,
) -> Vec<f64> {
    let n = x.n;
    let sw = &post.sqrt_tau;
    // The contraction reads R's lower triangle only.
    let mut r = if post.l_inv.nrows() == n {
        inverse_lower_from_chol_inverse_into(&post.l_inv, square_buffer(scratch.inverse.take(), n))
    } else {
        inverse_lower_from_chol_in(&post.l, scratch)
    };
    scale_lower_rows_and_cols(&mut r, sw);
    let d2 = scratch.sq_dist.as_ref().map(|m| m.as_ref());
    let con = kernel.contract_with_gram(x, Some(k.as_ref()), Some(r.as_ref()), &[&post.b], d2);
    scratch.inverse = Some(r);
    (0..kernel.theta.len()).map(|j| 0.5 * dot(&post.b, &con.products[j][0]) - 0.5 * con.trace[j]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::kernel::{tests::random_inputs, KernelKind};
    use crate::gp::laplace::{laplace_mode, NewtonOptions};
    use crate::gp::likelihood::Likelihood;

    #[test]
    fn one_point_prior_variance_two_gives_log_half() {
        let k = Mat::<f64>::from_fn(1, 1, |_, _| 2.0);
        for y in [1.0, -1.0] {
            let p = ep_fit(&k, &[y], None, EpOptions { site_tol: 1e-13, ..Default::default() }).unwrap();
            assert!(p.converged);
            assert!((p.log_z - 0.5f64.ln()).abs() < 1e-12, "{}", p.log_z);
        }
        // One point is exact for any prior mean-zero variance: Z = Φ(0) = ½; with a
        // second, independent point of variance 1, Z = ½·½.
        let k = Mat::<f64>::from_fn(2, 2, |i, j| if i == j { 1.0 + i as f64 } else { 0.0 });
        let p = ep_fit(&k, &[1.0, -1.0], None, EpOptions { site_tol: 1e-13, ..Default::default() }).unwrap();
        assert!((p.log_z - 0.25f64.ln()).abs() < 1e-12);
    }

    fn labels(x: &Inputs) -> Vec<f64> {
        (0..x.n).map(|i| if (2.5 * x.row(i)[0]).cos() + 0.7 * x.row(i)[1] > 0.2 { 1.0 } else { -1.0 }).collect()
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let x = random_inputs(30, 2, 7);
        let y = labels(&x);
        let opts = EpOptions { site_tol: 1e-13, max_sweeps: 3000, damping: 0.8, ..Default::default() };
        let mut ard = Kernel::new(KernelKind::SeArd, 2, 0.8, 2.5, 0.0);
        ard.theta[1] += 0.3;
        for kern in [Kernel::new(KernelKind::SeIso, 2, 0.6, 3.0, 0.0), ard] {
            let lz = |th: &[f64]| {
                let kk = Kernel { kind: kern.kind, theta: th.to_vec() };
                ep_fit(&kk.gram(&x), &y, None, opts).unwrap().log_z
            };
            let k = kern.gram(&x);
            let p = ep_fit(&k, &y, None, opts).unwrap();
            assert!(p.converged, "{} sweeps", p.sweeps);
            let g = ep_gradient(&kern, &x, &k, &p);
            for j in 0..kern.theta.len() {
                let h = 1e-5;
                let mut tp = kern.theta.clone();
                tp[j] += h;
                let mut tm = kern.theta.clone();
                tm[j] -= h;
                let num = (lz(&tp) - lz(&tm)) / (2.0 * h);
                assert!((g[j] - num).abs() < 1e-5 * num.abs().max(1e-2), "{:?} θ{j}: {} vs {num}", kern.kind, g[j]);
            }
        }
    }

    #[test]
    fn anderson_acceleration_reaches_the_same_sites_in_fewer_sweeps() {
        let x = random_inputs(120, 3, 11);
        let y = labels(&x);
        let mut total = [0usize; 2];
        for (ell, sf2) in [(0.5, 4.0), (0.8, 20.0), (1.5, 100.0)] {
            let k = Kernel::new(KernelKind::SeIso, 3, ell, sf2, 0.0).gram(&x);
            let opts = EpOptions { site_tol: 1e-10, ..Default::default() };
            let plain = ep_fit(&k, &y, None, EpOptions { anderson: 0, ..opts }).unwrap();
            let fast = ep_fit(&k, &y, None, opts).unwrap();
            assert!(plain.converged && fast.converged);
            assert!((plain.log_z - fast.log_z).abs() < 1e-9 * plain.log_z.abs(), "{} vs {}", plain.log_z, fast.log_z);
            for i in 0..x.n {
                assert!((plain.tau[i] - fast.tau[i]).abs() < 1e-7 * (1.0 + plain.tau[i]), "τ̃[{i}]");
                assert!((plain.nu[i] - fast.nu[i]).abs() < 1e-7 * (1.0 + plain.nu[i].abs()), "ν̃[{i}]");
            }
            total[0] += plain.sweeps;
            total[1] += fast.sweeps;
        }
        assert!(total[1] < total[0], "sweeps: plain {} accelerated {}", total[0], total[1]);
    }

    #[test]
    fn ep_above_laplace_and_warm_start_agrees() {
        let x = random_inputs(60, 2, 8);
        let y = labels(&x);
        let kern = Kernel::new(KernelKind::SeIso, 2, 0.5, 4.0, 0.0);
        let k = kern.gram(&x);
        let ep = ep_fit(&k, &y, None, EpOptions::default()).unwrap();
        let la = laplace_mode(&k, &y, Likelihood::Probit, None, NewtonOptions::default()).unwrap();
        assert!(ep.log_z > la.lml, "ep {} laplace {}", ep.log_z, la.lml);
        let warm = ep_fit(&k, &y, Some((&ep.tau, &ep.nu)), EpOptions::default()).unwrap();
        assert!(warm.sweeps <= 2);
        assert!((warm.log_z - ep.log_z).abs() < 1e-9);
    }
}
