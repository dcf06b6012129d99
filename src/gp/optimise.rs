//! Bound-constrained minimisation for hyperparameters: projected L-BFGS.
//!
//! No well-kept crate in the dependency set fits (argmin is not in
//! Cargo.toml), and the problem is small (2 to ~25 log-hyperparameters, each
//! evaluation costing O(n³)), so a compact method suffices:
//!
//! 1. Project the gradient onto the box; variables at a bound whose
//!    gradient points outwards are *active* and held fixed.
//! 2. Direction: the L-BFGS two-loop recursion (Nocedal & Wright Alg. 7.4)
//!    on the free variables; fall back to steepest descent if it is not a
//!    descent direction.
//! 3. Backtracking (Armijo, c = 1e-4) along the projected path
//!    x(t) = P(x + t d); a non-finite objective counts as a failed step, so
//!    an evaluation that breaks down (e.g. EP on separable data far out)
//!    shrinks the step instead of crashing.
//! 4. Stop on a small projected gradient, a small relative change of f
//!    (made, or predicted by the quasi-Newton model for the next step), or
//!    the iteration / evaluation limits. The reason is reported.
//!
//! Bounds also make separable-data classification end cleanly: the signal
//! variance runs to its upper bound, becomes active, and the method stops.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// Projected gradient below `gtol`.
    Gradient,
    /// Relative decrease of f below `ftol`: made by the last step, or
    /// predicted by the quasi-Newton model for the next one.
    FunctionChange,
    MaxIterations,
    MaxEvaluations,
    /// No step along the search direction decreased f.
    LineSearch,
    /// Hyperparameters were held fixed (`optimize = false`).
    Fixed,
}

impl StopReason {
    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::Gradient => "gradient",
            StopReason::FunctionChange => "function_change",
            StopReason::MaxIterations => "max_iterations",
            StopReason::MaxEvaluations => "max_evaluations",
            StopReason::LineSearch => "line_search",
            StopReason::Fixed => "fixed",
        }
    }
}

#[derive(Debug, Clone)]
pub struct OptOptions {
    pub max_iterations: usize,
    pub max_evaluations: usize,
    /// Tolerance on the infinity norm of the projected gradient.
    pub gtol: f64,
    /// Tolerance on the relative decrease (f_old − f_new)/max(|f|, 1), made
    /// or predicted (−½gᵀd for the quasi-Newton step d).
    pub ftol: f64,
    /// L-BFGS memory.
    pub memory: usize,
}

impl Default for OptOptions {
    fn default() -> Self {
        OptOptions { max_iterations: 200, max_evaluations: 400, gtol: 1e-5, ftol: 1e-10, memory: 10 }
    }
}

#[derive(Debug, Clone)]
pub struct OptResult {
    pub x: Vec<f64>,
    pub f: f64,
    pub evaluations: usize,
    pub iterations: usize,
    pub stop: StopReason,
}

fn clamp(x: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    x.iter().zip(lo.iter().zip(hi)).map(|(v, (l, h))| v.clamp(*l, *h)).collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Minimises `f` (returning value and gradient) over the box [lo, hi].
///
/// # Panics
/// If `x0`, `lo` and `hi` differ in length or some lo > hi.
pub fn minimize<F>(mut f: F, x0: &[f64], lo: &[f64], hi: &[f64], opts: &OptOptions) -> OptResult
where
    F: FnMut(&[f64]) -> (f64, Vec<f64>),
{
    assert!(x0.len() == lo.len() && lo.len() == hi.len(), "bounds must match the parameter count");
    assert!(lo.iter().zip(hi).all(|(l, h)| l <= h), "lower bounds must not exceed upper bounds");
    let n = x0.len();
    let mut x = clamp(x0, lo, hi);
    let (mut fx, mut g) = f(&x);
    let mut evals = 1;
    let mut s_hist: Vec<Vec<f64>> = Vec::new();
    let mut y_hist: Vec<Vec<f64>> = Vec::new();
    let mut stop = StopReason::MaxIterations;
    let mut iters = 0;
    if !fx.is_finite() || g.iter().any(|v| !v.is_finite()) {
        return OptResult { x, f: fx, evaluations: evals, iterations: 0, stop: StopReason::LineSearch };
    }
    while iters < opts.max_iterations {
        let free: Vec<bool> =
            (0..n).map(|i| !((x[i] <= lo[i] && g[i] > 0.0) || (x[i] >= hi[i] && g[i] < 0.0))).collect();
        let pg: Vec<f64> = (0..n).map(|i| if free[i] { g[i] } else { 0.0 }).collect();
        let pg_norm = pg.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if pg_norm < opts.gtol {
            stop = StopReason::Gradient;
            break;
        }
        iters += 1;
        // Two-loop recursion on the free variables.
        let mask = |v: &[f64]| -> Vec<f64> { v.iter().zip(&free).map(|(a, f)| if *f { *a } else { 0.0 }).collect() };
        let mut q = pg.clone();
        let m = s_hist.len();
        let mut alphas = vec![0.0; m];
        let sm: Vec<Vec<f64>> = s_hist.iter().map(|s| mask(s)).collect();
        let ym: Vec<Vec<f64>> = y_hist.iter().map(|y| mask(y)).collect();
        for k in (0..m).rev() {
            let sy = dot(&sm[k], &ym[k]);
            if sy <= 0.0 {
                continue;
            }
            alphas[k] = dot(&sm[k], &q) / sy;
            for i in 0..n {
                q[i] -= alphas[k] * ym[k][i];
            }
        }
        if m > 0 {
            let sy = dot(&sm[m - 1], &ym[m - 1]);
            let yy = dot(&ym[m - 1], &ym[m - 1]);
            if sy > 0.0 && yy > 0.0 {
                let gamma = sy / yy;
                q.iter_mut().for_each(|v| *v *= gamma);
            }
        }
        for k in 0..m {
            let sy = dot(&sm[k], &ym[k]);
            if sy <= 0.0 {
                continue;
            }
            let beta = dot(&ym[k], &q) / sy;
            for i in 0..n {
                q[i] += sm[k][i] * (alphas[k] - beta);
            }
        }
        let mut d: Vec<f64> = mask(&q).iter().map(|v| -v).collect();
        if dot(&d, &g) >= 0.0 || d.iter().any(|v| !v.is_finite()) {
            d = pg.iter().map(|v| -v).collect();
            s_hist.clear();
            y_hist.clear();
        }
        // The quasi-Newton model predicts a decrease of about −gᵀd/2 for the
        // full step: below the function tolerance there is nothing left to
        // gain that the tolerance would count, and near the optimum the
        // objective's own rounding (an inner solve's last digits) would only
        // send the line search into a string of rejected steps.
        if !s_hist.is_empty() && -0.5 * dot(&g, &d) < opts.ftol * fx.abs().max(1.0) {
            stop = StopReason::FunctionChange;
            break;
        }
        let mut t = if s_hist.is_empty() { (1.0 / pg_norm).min(1.0) } else { 1.0 };
        let mut accepted = None;
        for _ in 0..40 {
            if evals >= opts.max_evaluations {
                break;
            }
            let trial: Vec<f64> = (0..n).map(|i| x[i] + t * d[i]).collect();
            let xn = clamp(&trial, lo, hi);
            let step: Vec<f64> = (0..n).map(|i| xn[i] - x[i]).collect();
            if step.iter().all(|v| *v == 0.0) {
                break;
            }
            let (fnew, gnew) = f(&xn);
            evals += 1;
            let finite = fnew.is_finite() && gnew.iter().all(|v| v.is_finite());
            if finite && fnew <= fx + 1e-4 * dot(&g, &step) {
                accepted = Some((xn, fnew, gnew));
                break;
            }
            t *= if finite { 0.5 } else { 0.1 };
        }
        let Some((xn, fnew, gnew)) = accepted else {
            stop = if evals >= opts.max_evaluations { StopReason::MaxEvaluations } else { StopReason::LineSearch };
            break;
        };
        let s: Vec<f64> = (0..n).map(|i| xn[i] - x[i]).collect();
        let yv: Vec<f64> = (0..n).map(|i| gnew[i] - g[i]).collect();
        let sy = dot(&s, &yv);
        if sy > 1e-12 * dot(&s, &s).sqrt() * dot(&yv, &yv).sqrt() {
            s_hist.push(s);
            y_hist.push(yv);
            if s_hist.len() > opts.memory {
                s_hist.remove(0);
                y_hist.remove(0);
            }
        }
        let rel = (fx - fnew) / fx.abs().max(fnew.abs()).max(1.0);
        x = xn;
        fx = fnew;
        g = gnew;
        if rel < opts.ftol {
            stop = StopReason::FunctionChange;
            break;
        }
        if evals >= opts.max_evaluations {
            stop = StopReason::MaxEvaluations;
            break;
        }
    }
    OptResult { x, f: fx, evaluations: evals, iterations: iters, stop }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rosenbrock(x: &[f64]) -> (f64, Vec<f64>) {
        let (a, b) = (x[0], x[1]);
        let f = (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2);
        let g = vec![-2.0 * (1.0 - a) - 400.0 * a * (b - a * a), 200.0 * (b - a * a)];
        (f, g)
    }

    #[test]
    fn finds_rosenbrock_minimum() {
        let r = minimize(rosenbrock, &[-1.2, 1.0], &[-5.0, -5.0], &[5.0, 5.0], &OptOptions::default());
        assert!((r.x[0] - 1.0).abs() < 1e-4 && (r.x[1] - 1.0).abs() < 1e-4, "{r:?}");
        assert!(r.evaluations < 200);
    }

    #[test]
    fn stops_at_an_active_bound() {
        // Minimum of (x−3)² + (y+1)² over [0,1]×[0,1] is (1, 0).
        let f = |x: &[f64]| ((x[0] - 3.0).powi(2) + (x[1] + 1.0).powi(2), vec![2.0 * (x[0] - 3.0), 2.0 * (x[1] + 1.0)]);
        let r = minimize(f, &[0.5, 0.5], &[0.0, 0.0], &[1.0, 1.0], &OptOptions::default());
        assert_eq!(r.x, vec![1.0, 0.0]);
        assert_eq!(r.stop, StopReason::Gradient);
    }

    #[test]
    fn unbounded_descent_ends_at_bound_without_nan() {
        // f decreases without limit as x grows and turns NaN beyond 50: the bound at 20 stops it.
        let f = |x: &[f64]| {
            if x[0] > 50.0 {
                (f64::NAN, vec![f64::NAN])
            } else {
                (-x[0].ln_1p(), vec![-1.0 / (1.0 + x[0])])
            }
        };
        let r = minimize(f, &[0.0], &[0.0], &[20.0], &OptOptions::default());
        assert_eq!(r.x, vec![20.0]);
        assert!(r.f.is_finite());
        let r = minimize(f, &[0.0], &[0.0], &[1e3], &OptOptions::default());
        assert!(r.f.is_finite() && r.x[0] <= 50.0, "{r:?}");
    }

    #[test]
    fn stops_when_the_model_predicts_less_than_the_tolerance_on_a_noisy_objective() {
        // A quadratic whose value and gradient carry last-digit noise, as a
        // GP objective computed through an inner solve does: near the optimum
        // no step passes Armijo's test by more than the noise, so without the
        // predicted-decrease stop the line search would burn its 40 trials
        // per iteration and end on `LineSearch`.
        let f = |x: &[f64]| {
            let wobble = (1e7 * (x[0] + 2.0 * x[1])).sin();
            let v = 100.0 * ((x[0] - 1.0).powi(2) + (x[1] - 2.0).powi(2)) + 1e-9 * wobble;
            let g = vec![200.0 * (x[0] - 1.0) + 3e-5 * wobble, 200.0 * (x[1] - 2.0) - 3e-5 * wobble];
            (v, g)
        };
        let r = minimize(f, &[0.0, 0.0], &[-5.0, -5.0], &[5.0, 5.0], &OptOptions::default());
        assert_ne!(r.stop, StopReason::LineSearch, "{r:?}");
        assert!(r.evaluations < 20, "{r:?}");
        assert!((r.x[0] - 1.0).abs() < 1e-5 && (r.x[1] - 2.0).abs() < 1e-5, "{r:?}");
    }

    #[test]
    fn predicted_decrease_stop_does_not_end_an_ill_conditioned_search_early() {
        // Curvatures 1e4 and 1e-2: the first quasi-Newton models are poor, and a
        // stop that trusted them too early would end far from (3, −4) along the
        // flat direction.
        let f = |x: &[f64]| {
            let (a, b) = (x[0] - 3.0, x[1] + 4.0);
            (5e3 * a * a + 5e-3 * b * b, vec![1e4 * a, 1e-2 * b])
        };
        let r = minimize(f, &[0.0, 0.0], &[-10.0, -10.0], &[10.0, 10.0], &OptOptions::default());
        assert!((r.x[0] - 3.0).abs() < 1e-4 && (r.x[1] + 4.0).abs() < 1e-2, "{r:?}");
        assert!(r.f < 1e-6, "{r:?}");
    }
}
