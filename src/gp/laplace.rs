//! Laplace approximation for binary GP classification (GPML Alg. 3.1 mode
//! finding, Alg. 3.2 prediction, Alg. 5.1 marginal-likelihood gradient).
//!
//! Mode: Newton from f = K a₀ (a warm start from the previous hyperparameters,
//! kept only if it beats f = 0, as the GPML toolbox does; the best of several
//! candidate starts by Ψ, see [`laplace_mode_in`]), with W = −∇∇ log p,
//! B = I + W½KW½, L = chol(B), b = Wf + ∇ log p, a = b − W½Lᵀ\(L\(W½Kb)),
//! f = Ka. The step on a is halved while Ψ = −½aᵀf + Σ log p(y_i|f_i)
//! decreases (a simple line search in the spirit of GPML v4). Stop when Ψ
//! changes by less than 1e-10 (scikit-learn's tolerance), at most 100 steps.
//!
//! Approximate log marginal likelihood (GPML eq. 3.32):
//! log q(y|X) = −½aᵀf + Σ log p(y|f) − Σ ln L_ii, all at the mode.
//!
//! Gradient (Alg. 5.1): R = W½Lᵀ\(L\W½), C = L\(W½K),
//! s2 = +½ diag(K − CᵀC) ∇³ log p (the diagonal from B⁻¹, see
//! [`posterior_variance_diag`]) (this sign is the one that matches finite
//! differences with W = −∇∇ log p, see the tests), and per hyperparameter
//! s1 = ½aᵀ∂K a − ½tr(R ∂K), b = ∂K ∇log p, s3 = b − KRb,
//! ∂ log q/∂θ_j = s1 + s2ᵀs3.

use faer::Mat;

use super::kernel::{Inputs, Kernel};
use super::likelihood::Likelihood;
use super::linalg::{
    chol_b_in_place, dot, half_log_det, inverse_lower_from_chol_in, mat_t_vec, par, scale_lower_rows_and_cols,
    solve_llt_vec, solve_lower, solve_lower_rows, solve_lower_t, sym_lower_mul, Scratch,
};
use super::GpError;

/// Mode-finding controls.
#[derive(Debug, Clone, Copy)]
pub struct NewtonOptions {
    pub tol: f64,
    pub max_iter: usize,
    /// From this n on, a Newton step first tries to solve B c = W½Kb by
    /// conjugate gradients preconditioned with the factor B was last
    /// factored with (O(n²) per iteration, against n³/3 for a new Cholesky);
    /// B is refactored only when that does not converge within
    /// [`PCG_MAX_ITER`] iterations. The factor at the mode, which the
    /// likelihood and gradient use, is always exact. Measured (one thread):
    /// at n = 7000 the search's Laplace fit takes 37 s instead of 48 s; at
    /// n = 1000 (sf² ≈ 300, B badly conditioned) most attempts fail and cost
    /// more than they save, hence the default of 5000.
    pub inexact_min_n: usize,
}

/// Conjugate-gradient iterations a preconditioned Newton step may take
/// before B is refactored instead (each costs about three n² passes).
pub const PCG_MAX_ITER: usize = 12;

impl Default for NewtonOptions {
    fn default() -> Self {
        NewtonOptions { tol: 1e-10, max_iter: 100, inexact_min_n: 5000 }
    }
}

/// Solves (I + S K S) c = rhs (S = diag `s`) by conjugate gradients
/// preconditioned with (L Lᵀ)⁻¹, L a Cholesky factor of a nearby B; `None`
/// if the relative residual is not below 1e-12 within `max_iter` iterations.
fn pcg_b(k: &Mat<f64>, s: &[f64], l: &Mat<f64>, rhs: &[f64], max_iter: usize) -> Option<Vec<f64>> {
    let n = s.len();
    let b_times = |v: &[f64]| -> Vec<f64> {
        let sv: Vec<f64> = (0..n).map(|i| s[i] * v[i]).collect();
        let ksv = mat_t_vec(k.as_ref(), &sv);
        (0..n).map(|i| v[i] + s[i] * ksv[i]).collect()
    };
    let precond = |v: &[f64]| -> Vec<f64> {
        let mut z = v.to_vec();
        solve_lower(l, &mut z);
        solve_lower_t(l, &mut z);
        z
    };
    let norm_rhs = dot(rhs, rhs).sqrt();
    if !(norm_rhs > 0.0) {
        return norm_rhs.is_finite().then(|| vec![0.0; n]);
    }
    let mut x = precond(rhs);
    let bx = b_times(&x);
    let mut r: Vec<f64> = (0..n).map(|i| rhs[i] - bx[i]).collect();
    let mut z = precond(&r);
    let mut p = z.clone();
    let mut rz = dot(&r, &z);
    for _ in 0..max_iter {
        if dot(&r, &r).sqrt() <= 1e-12 * norm_rhs {
            return Some(x);
        }
        let bp = b_times(&p);
        let pbp = dot(&p, &bp);
        if !(pbp > 0.0) || !rz.is_finite() {
            return None;
        }
        let alpha = rz / pbp;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * bp[i];
        }
        z = precond(&r);
        let rz_new = dot(&r, &z);
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    (dot(&r, &r).sqrt() <= 1e-12 * norm_rhs).then_some(x)
}

/// The Laplace posterior at the mode.
#[derive(Debug, Clone)]
pub struct LaplacePosterior {
    pub lml: f64,
    pub f: Vec<f64>,
    pub a: Vec<f64>,
    /// ∇ log p(y|f) at the mode: the predictive mean weights (Alg. 3.2: f̄* = k*ᵀ∇log p).
    pub dlogp: Vec<f64>,
    pub d3logp: Vec<f64>,
    pub sqrt_w: Vec<f64>,
    /// chol(B), B = I + W½KW½ (+ jitter).
    pub l: Mat<f64>,
    pub jitter: f64,
    pub newton_iterations: usize,
    /// Cholesky factorisations of B made (Newton steps solved by preconditioned
    /// conjugate gradients need none; the one at the mode is counted).
    pub factorisations: usize,
}

fn psi(a: &[f64], f: &[f64], y: &[f64], lik: Likelihood) -> f64 {
    -0.5 * dot(a, f) + y.iter().zip(f).map(|(y, f)| lik.derivs(*y, *f).logp).sum::<f64>()
}

/// B = I + W½ K W½ factored in place into `l` (every Newton step reuses the
/// same n × n buffer); returns the jitter.
fn factor_b(l: &mut Mat<f64>, k: &Mat<f64>, sqrt_w: &[f64]) -> Result<f64, GpError> {
    chol_b_in_place(l, k, sqrt_w, "laplace B = I + W½KW½")
}

/// Finds the posterior mode (Alg. 3.1) for the Gram matrix `k` (full storage).
pub fn laplace_mode(
    k: &Mat<f64>,
    y: &[f64],
    lik: Likelihood,
    warm_a: Option<&[f64]>,
    opts: NewtonOptions,
) -> Result<LaplacePosterior, GpError> {
    laplace_mode_in(k, y, lik, warm_a.as_slice(), opts, None)
}

/// [`laplace_mode`] starting from the best of a = 0 and the candidates `warm`
/// (by Ψ, one matrix–vector product each), and factoring B into `spare`
/// when it is an n × n matrix (e.g. the factor of the previous evaluation)
/// instead of a fresh one.
pub fn laplace_mode_in(
    k: &Mat<f64>,
    y: &[f64],
    lik: Likelihood,
    warm: &[&[f64]],
    opts: NewtonOptions,
    spare: Option<Mat<f64>>,
) -> Result<LaplacePosterior, GpError> {
    let n = y.len();
    let inexact = n >= opts.inexact_min_n;
    // With inexact steps, a spare factor (the previous evaluation's) is the first preconditioner.
    let mut have_factor = inexact && spare.as_ref().is_some_and(|m| m.nrows() == n && m.ncols() == n);
    let mut l = match spare {
        Some(m) if m.nrows() == n && m.ncols() == n => m,
        _ => Mat::<f64>::zeros(n, n),
    };
    let zero = vec![0.0; n];
    let mut a = zero.clone();
    let mut f = zero.clone();
    let mut obj = psi(&a, &f, y, lik);
    for w in warm.iter().filter(|w| w.len() == n) {
        let fw = mat_t_vec(k.as_ref(), w);
        let pw = psi(w, &fw, y, lik);
        if pw > obj {
            a = w.to_vec();
            f = fw;
            obj = pw;
        }
    }
    let mut iters = 0;
    let mut factorisations = 1;
    loop {
        let d: Vec<_> = y.iter().zip(&f).map(|(y, f)| lik.derivs(*y, *f)).collect();
        let sqrt_w: Vec<f64> = d.iter().map(|d| (-d.d2).max(0.0).sqrt()).collect();
        if iters >= opts.max_iter {
            break;
        }
        let b: Vec<f64> = (0..n).map(|i| sqrt_w[i] * sqrt_w[i] * f[i] + d[i].d1).collect();
        let kb = mat_t_vec(k.as_ref(), &b);
        let rhs: Vec<f64> = (0..n).map(|i| sqrt_w[i] * kb[i]).collect();
        let pcg = if inexact && have_factor { pcg_b(k, &sqrt_w, &l, &rhs, PCG_MAX_ITER) } else { None };
        let c = match pcg {
            Some(c) => c,
            None => {
                factor_b(&mut l, k, &sqrt_w)?;
                have_factor = true;
                factorisations += 1;
                let mut c = rhs;
                solve_llt_vec(&l, &mut c);
                c
            }
        };
        let a_new: Vec<f64> = (0..n).map(|i| b[i] - sqrt_w[i] * c[i]).collect();
        let da: Vec<f64> = (0..n).map(|i| a_new[i] - a[i]).collect();
        let kda = mat_t_vec(k.as_ref(), &da);
        // Line search on the step: halve while Ψ does not increase.
        let mut t = 1.0;
        let mut accepted = None;
        for _ in 0..30 {
            let at: Vec<f64> = (0..n).map(|i| a[i] + t * da[i]).collect();
            let ft: Vec<f64> = (0..n).map(|i| f[i] + t * kda[i]).collect();
            let pt = psi(&at, &ft, y, lik);
            if pt.is_finite() && pt >= obj {
                accepted = Some((at, ft, pt));
                break;
            }
            t *= 0.5;
        }
        iters += 1;
        let Some((at, ft, pt)) = accepted else { break };
        let change = pt - obj;
        a = at;
        f = ft;
        obj = pt;
        if change < opts.tol {
            break;
        }
    }
    let d: Vec<_> = y.iter().zip(&f).map(|(y, f)| lik.derivs(*y, *f)).collect();
    let sqrt_w: Vec<f64> = d.iter().map(|d| (-d.d2).max(0.0).sqrt()).collect();
    let jitter = factor_b(&mut l, k, &sqrt_w)?;
    let lml = obj - half_log_det(&l);
    if !lml.is_finite() {
        return Err(GpError::NonFinite { what: "laplace log marginal likelihood".into() });
    }
    Ok(LaplacePosterior {
        lml,
        f,
        a,
        dlogp: d.iter().map(|d| d.d1).collect(),
        d3logp: d.iter().map(|d| d.d3).collect(),
        sqrt_w,
        l,
        jitter,
        newton_iterations: iters,
        factorisations,
    })
}

/// ∂ log q(y|X, θ)/∂θ at the mode (Alg. 5.1).
pub fn laplace_gradient(kernel: &Kernel, x: &Inputs, k: &Mat<f64>, post: &LaplacePosterior) -> Vec<f64> {
    laplace_gradient_and_sensitivity(kernel, x, k, post).0
}

/// [`laplace_gradient`] and, per hyperparameter j, ∂a/∂θ_j of the mode's
/// a = ∇log p(f̂): Alg. 5.1's s3 is ∂f̂/∂θ_j = (I + KW)⁻¹ ∂K_j ∇log p (GPML
/// eq. 5.24), so ∂a/∂θ_j = −W s3. With these, a + Σ_j ∂a/∂θ_j Δθ_j is a
/// first-order prediction of the mode at nearby hyperparameters (the warm
/// start of the next evaluation; f = K a is then second-order accurate).
pub fn laplace_gradient_and_sensitivity(
    kernel: &Kernel,
    x: &Inputs,
    k: &Mat<f64>,
    post: &LaplacePosterior,
) -> (Vec<f64>, Vec<Vec<f64>>) {
    laplace_gradient_and_sensitivity_in(kernel, x, k, post, &mut Scratch::default())
}

/// [`laplace_gradient_and_sensitivity`] with its n × n buffers (L⁻¹ and R)
/// taken from and given back to `scratch` (same bits).
pub fn laplace_gradient_and_sensitivity_in(
    kernel: &Kernel,
    x: &Inputs,
    k: &Mat<f64>,
    post: &LaplacePosterior,
    scratch: &mut Scratch,
) -> (Vec<f64>, Vec<Vec<f64>>) {
    let n = x.n;
    let sw = &post.sqrt_w;
    // R = W½ B⁻¹ W½ (B⁻¹'s diagonal first gives diag(K − CᵀC), see below).
    // Only R's lower triangle is filled: the contraction reads no more, and
    // R ∂K_j ∇log p is a symmetric product from it.
    let mut r = inverse_lower_from_chol_in(&post.l, scratch);
    let binv_diag: Vec<f64> = (0..n).map(|i| r[(i, i)]).collect();
    let post_var = posterior_variance_diag(k, sw, &post.l, &binv_diag);
    scale_lower_rows_and_cols(&mut r, sw);
    let s2: Vec<f64> = (0..n).map(|j| 0.5 * post_var[j] * post.d3logp[j]).collect();
    let d2 = scratch.sq_dist.as_ref().map(|m| m.as_ref());
    let con = kernel.contract_with_gram(x, Some(k.as_ref()), Some(r.as_ref()), &[&post.a, &post.dlogp], d2);
    // s3_j = b_j − K R b_j with b_j = ∂K_j ∇log p, for every j at once.
    let np = kernel.theta.len();
    let bs = Mat::<f64>::from_fn(n, np, |i, j| con.products[j][1][i]);
    let rb = sym_lower_mul(r.as_ref(), bs.as_ref());
    let mut krb = Mat::<f64>::zeros(n, np);
    faer::linalg::matmul::matmul(krb.as_mut(), faer::Accum::Replace, k.as_ref(), rb.as_ref(), 1.0, par());
    let out = (0..np)
        .map(|j| {
            let s1 = 0.5 * dot(&post.a, &con.products[j][0]) - 0.5 * con.trace[j];
            let (b, krb) = (&con.products[j][1], krb.col_as_slice(j));
            let s3: Vec<f64> = (0..n).map(|i| b[i] - krb[i]).collect();
            let da: Vec<f64> = (0..n).map(|i| -sw[i] * sw[i] * s3[i]).collect();
            (s1 + dot(&s2, &s3), da)
        })
        .unzip();
    scratch.inverse = Some(r);
    out
}

/// diag(K − CᵀC) = diag((K⁻¹ + W)⁻¹), C = L\(W½K), without the n³ solve:
/// (K⁻¹ + W)⁻¹ = W^−½(I − B⁻¹)W^−½, so entry i is (1 − [B⁻¹]_ii)/W_i. Where
/// that loses precision (W_i = 0, or 1 − [B⁻¹]_ii below 1e-7, where the
/// relative rounding error would exceed ~1e-9) the column
/// C[:, i] = L\(W½K[:, i]) is solved exactly instead (O(n²) each, in parallel).
/// The exact columns are solved together, 256 at a time, with faer's blocked
/// triangular solve.
pub(crate) fn posterior_variance_diag(k: &Mat<f64>, sqrt_w: &[f64], l: &Mat<f64>, binv_diag: &[f64]) -> Vec<f64> {
    let n = sqrt_w.len();
    let mut out = vec![0.0; n];
    let mut exact = Vec::new();
    for i in 0..n {
        let w = sqrt_w[i] * sqrt_w[i];
        let om = 1.0 - binv_diag[i];
        if w > 0.0 && om > 1e-7 {
            out[i] = om / w;
        } else {
            exact.push(i);
        }
    }
    for chunk in exact.chunks(256) {
        let mut c = Mat::<f64>::from_fn(n, chunk.len(), |r, j| sqrt_w[r] * k[(r, chunk[j])]);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), c.as_mut(), par());
        for (j, &i) in chunk.iter().enumerate() {
            let col = c.col_as_slice(j);
            out[i] = k[(i, i)] - dot(col, col);
        }
    }
    out
}

/// Latent predictive mean and variance at one point (Alg. 3.2):
/// f̄* = k*ᵀ∇log p, V = k** − vᵀv, v = L\(W½k*).
pub fn laplace_predict_latent(ks: &[f64], kss: f64, beta: &[f64], sqrt_w: &[f64], l: &Mat<f64>) -> (f64, f64) {
    let mean = dot(ks, beta);
    let mut v: Vec<f64> = ks.iter().zip(sqrt_w).map(|(k, s)| k * s).collect();
    solve_lower(l, &mut v);
    (mean, (kss - dot(&v, &v)).max(0.0))
}

/// [`laplace_predict_latent`] at several points (their k* in `ks`) with one
/// batched solve ([`solve_lower_rows`]): bit for bit the same values.
pub fn laplace_predict_latent_batch(
    ks: &[Vec<f64>],
    kss: f64,
    beta: &[f64],
    sqrt_w: &[f64],
    l: &Mat<f64>,
) -> Vec<(f64, f64)> {
    let (n, m) = (l.nrows(), ks.len());
    let mut rows = vec![0.0; n * m];
    for (k, kv) in ks.iter().enumerate() {
        for i in 0..n {
            rows[i * m + k] = kv[i] * sqrt_w[i];
        }
    }
    solve_lower_rows(l, &mut rows, m);
    let mut v = vec![0.0; n];
    ks.iter()
        .enumerate()
        .map(|(k, kv)| {
            for (i, vi) in v.iter_mut().enumerate() {
                *vi = rows[i * m + k];
            }
            (dot(kv, beta), (kss - dot(&v, &v)).max(0.0))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gp::kernel::{tests::random_inputs, KernelKind};

    fn labels(x: &Inputs) -> Vec<f64> {
        (0..x.n).map(|i| if (2.0 * x.row(i)[0]).sin() + 0.5 * x.row(i)[1] > 0.1 { 1.0 } else { -1.0 }).collect()
    }

    #[test]
    fn mode_is_a_stationary_point() {
        let x = random_inputs(30, 2, 1);
        let y = labels(&x);
        let kern = Kernel::new(KernelKind::SeIso, 2, 0.8, 2.0, 0.0);
        let k = kern.gram(&x);
        for lik in [Likelihood::Logit, Likelihood::Probit] {
            let p = laplace_mode(&k, &y, lik, None, NewtonOptions::default()).unwrap();
            // At the mode f = K ∇log p.
            let kd = mat_t_vec(k.as_ref(), &p.dlogp);
            for i in 0..30 {
                assert!((kd[i] - p.f[i]).abs() < 1e-7, "{lik:?}");
            }
            // A warm start from the mode converges at once to the same value.
            let q = laplace_mode(&k, &y, lik, Some(&p.a), NewtonOptions::default()).unwrap();
            // Newton stops on a change of Ψ below 1e-10; Ψ is stationary at the
            // mode but log|B| is not, so the likelihood is good to ~1e-8, not 1e-10.
            assert!((q.lml - p.lml).abs() < 1e-8, "{} vs {}", q.lml, p.lml);
            assert!(q.newton_iterations <= 2);
        }
    }

    #[test]
    fn preconditioned_newton_steps_reach_the_same_mode() {
        // Force the inexact path on a small problem: same mode, same likelihood.
        let x = random_inputs(80, 3, 6);
        let y = labels(&x);
        let kern = Kernel::new(KernelKind::SeIso, 3, 0.8, 6.0, 0.0);
        let k = kern.gram(&x);
        let exact = NewtonOptions::default();
        let inexact = NewtonOptions { inexact_min_n: 1, ..Default::default() };
        for lik in [Likelihood::Logit, Likelihood::Probit] {
            let p = laplace_mode(&k, &y, lik, None, exact).unwrap();
            let q = laplace_mode(&k, &y, lik, None, inexact).unwrap();
            assert!((p.lml - q.lml).abs() < 1e-9, "{lik:?}: {} vs {}", p.lml, q.lml);
            assert!(q.factorisations < p.factorisations, "{lik:?}: {} vs {}", q.factorisations, p.factorisations);
            assert_eq!(p.factorisations, p.newton_iterations + 1);
            for i in 0..x.n {
                assert!((p.f[i] - q.f[i]).abs() < 1e-6, "{lik:?} f[{i}]");
            }
            // From a neighbouring θ's factor and mode (as between evaluations).
            let mut k2t = kern.clone();
            k2t.theta[0] += 0.05;
            let k2 = k2t.gram(&x);
            let p2 = laplace_mode(&k2, &y, lik, None, exact).unwrap();
            let q2 = laplace_mode_in(&k, &y, lik, &[&p2.a], inexact, Some(p2.l.clone())).unwrap();
            assert!((p.lml - q2.lml).abs() < 1e-9, "{lik:?} warm: {} vs {}", p.lml, q2.lml);
            assert_eq!(q2.factorisations, 1, "{lik:?}: every warm step by conjugate gradients");
        }
        // The solver itself: (I + SKS) c = r to 1e-12 with an exact preconditioner in one step.
        let s = vec![0.4; x.n];
        let mut l = Mat::<f64>::zeros(x.n, x.n);
        factor_b(&mut l, &k, &s).unwrap();
        let r: Vec<f64> = (0..x.n).map(|i| (i as f64).sin()).collect();
        let c = pcg_b(&k, &s, &l, &r, 3).unwrap();
        let sc: Vec<f64> = (0..x.n).map(|i| s[i] * c[i]).collect();
        let ksc = mat_t_vec(k.as_ref(), &sc);
        for i in 0..x.n {
            assert!((c[i] + s[i] * ksc[i] - r[i]).abs() < 1e-9);
        }
    }

    #[test]
    fn mode_sensitivity_predicts_the_mode_at_nearby_hyperparameters() {
        let x = random_inputs(40, 3, 5);
        let y = labels(&x);
        let opts = NewtonOptions { tol: 1e-14, max_iter: 200, ..Default::default() };
        let mut ard = Kernel::new(KernelKind::SeArd, 3, 0.9, 3.0, 0.0);
        ard.theta[2] += 0.4;
        for lik in [Likelihood::Logit, Likelihood::Probit] {
            for kern in [Kernel::new(KernelKind::SeIso, 3, 0.7, 4.0, 0.0), ard.clone()] {
                let k = kern.gram(&x);
                let p = laplace_mode(&k, &y, lik, None, opts).unwrap();
                let (_, da) = laplace_gradient_and_sensitivity(&kern, &x, &k, &p);
                let step: Vec<f64> =
                    (0..kern.theta.len()).map(|j| 1e-3 * (1.0 + j as f64) * (-1f64).powi(j as i32)).collect();
                let kern2 =
                    Kernel { kind: kern.kind, theta: kern.theta.iter().zip(&step).map(|(t, s)| t + s).collect() };
                let q = laplace_mode(&kern2.gram(&x), &y, lik, None, opts).unwrap();
                let pred: Vec<f64> =
                    (0..x.n).map(|i| p.a[i] + (0..step.len()).map(|j| da[j][i] * step[j]).sum::<f64>()).collect();
                let err = |v: &[f64]| v.iter().zip(&q.a).map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
                // First order: the error of the prediction is O(|Δθ|²), far below the step's effect.
                let (e0, e1) = (err(&p.a), err(&pred));
                assert!(e1 < 1e-2 * e0, "{lik:?} {:?}: predicted {e1:e} vs unmoved {e0:e}", kern.kind);
            }
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let x = random_inputs(35, 3, 4);
        let y = labels(&x);
        let mut ard = Kernel::new(KernelKind::SeArd, 3, 0.9, 3.0, 0.0);
        ard.theta[3] -= 0.5;
        let opts = NewtonOptions { tol: 1e-14, max_iter: 200, ..Default::default() };
        for lik in [Likelihood::Logit, Likelihood::Probit] {
            for kern in [Kernel::new(KernelKind::SeIso, 3, 0.7, 4.0, 0.0), ard.clone()] {
                let lml = |th: &[f64]| {
                    let kk = Kernel { kind: kern.kind, theta: th.to_vec() };
                    laplace_mode(&kk.gram(&x), &y, lik, None, opts).unwrap().lml
                };
                let k = kern.gram(&x);
                let p = laplace_mode(&k, &y, lik, None, opts).unwrap();
                let g = laplace_gradient(&kern, &x, &k, &p);
                for j in 0..kern.theta.len() {
                    let h = 1e-5;
                    let mut tp = kern.theta.clone();
                    tp[j] += h;
                    let mut tm = kern.theta.clone();
                    tm[j] -= h;
                    let num = (lml(&tp) - lml(&tm)) / (2.0 * h);
                    assert!(
                        (g[j] - num).abs() < 1e-5 * num.abs().max(1e-2),
                        "{lik:?} {:?} θ{j}: {} vs {num}",
                        kern.kind,
                        g[j]
                    );
                }
            }
        }
    }
}
