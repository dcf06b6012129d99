//! The (μ/μ_w, λ)-CMA-ES of Hansen, "The CMA Evolution Strategy: A
//! Tutorial" (arXiv:1604.00772, 2016; equations cited as "tutorial (n)"),
//! minimising a function of `n` numbers in the unit box [0, 1]ⁿ.
//!
//! Why CMA-ES: the gait objective is noisy in the sense that matters
//! (success counts on a stair set jump when a parameter crosses a
//! threshold), has no gradient, and its 17 parameters are strongly coupled
//! (a longer swing needs a different balance gain). CMA-ES learns those
//! couplings in its covariance and is invariant to rank-preserving changes
//! of the score, so the score's weights only matter through the order they
//! give. The (1+λ) random search it replaces has a fixed isotropic step.
//!
//! What is implemented, with the tutorial's default constants (Table 1):
//! positive recombination weights w_i ∝ ln((λ+1)/2) − ln i over the best
//! μ = ⌊λ/2⌋, cumulative step-size adaptation (CSA, eqs. 43–44), the
//! rank-one update through the evolution path p_c with the h_σ stall
//! (eqs. 45–47) and the rank-μ update (eq. 47); C = B D² Bᵀ is
//! re-decomposed every generation (cyclic Jacobi, [`sym_eigen`]), which is
//! cheap for the n ≤ 30 used here.
//!
//! **Box constraints** (the search space is the unit box: callers map each
//! parameter's range onto [0, 1]): a sample x is *repaired* by clipping each
//! coordinate into [0, 1], the objective is evaluated at the repaired point,
//! and the fitness CMA-ES ranks is f(clip(x)) + `penalty` · ‖x − clip(x)‖².
//! So only in-box points are ever evaluated, and samples far outside rank
//! below their repaired twin, which keeps the mean from drifting away.
//!
//! **Determinism**: samples come from one seeded ChaCha8 stream, drawn in a
//! fixed order on the calling thread; [`Cmaes::run`] may evaluate a
//! generation in parallel (rayon) but collects fitness in sample order, so
//! the result does not depend on the thread count. Ties in fitness are
//! broken by sample index.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

/// Settings of one search.
#[derive(Debug, Clone, PartialEq)]
pub struct CmaesConfig {
    /// Population size λ (≥ 2); the tutorial's default is 4 + ⌊3 ln n⌋.
    pub lambda: usize,
    /// Initial step size σ₀ in unit-box coordinates (≈ ¼ of the box is a usual start).
    pub sigma0: f64,
    /// Weight of the squared distance outside the box added to the fitness (module docs).
    pub penalty: f64,
    /// Seed of the sampling stream.
    pub seed: u64,
}

impl CmaesConfig {
    /// The tutorial's default population size for `n` dimensions: 4 + ⌊3 ln n⌋.
    pub fn default_lambda(n: usize) -> usize {
        4 + (3.0 * (n.max(1) as f64).ln()).floor() as usize
    }
}

/// One evaluated sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Generation (0-based) and index within it.
    pub generation: usize,
    pub index: usize,
    /// The evaluated (repaired, in-box) point.
    pub x: Vec<f64>,
    /// The objective at `x` (without the box penalty).
    pub f: f64,
    /// What CMA-ES ranked: `f` + box penalty.
    pub fitness: f64,
    /// Step size σ the generation was sampled with.
    pub sigma: f64,
}

/// The state of a search.
#[derive(Debug, Clone)]
pub struct Cmaes {
    n: usize,
    lambda: usize,
    mu: usize,
    weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    chi_n: f64,
    penalty: f64,
    mean: Vec<f64>,
    sigma: f64,
    /// Covariance C (row-major n × n), its eigenvectors B (columns) and √eigenvalues D.
    c: Vec<f64>,
    b: Vec<f64>,
    d: Vec<f64>,
    p_sigma: Vec<f64>,
    p_c: Vec<f64>,
    generation: usize,
    rng: ChaCha8Rng,
}

/// Why a search could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CmaesError {
    #[error("cma-es: population size λ = {0} is too small (at least 2)")]
    Lambda(usize),
    #[error("cma-es: σ₀ = {0} must be a positive number")]
    Sigma(f64),
    #[error("cma-es: the start point is empty or not finite")]
    Start,
}

impl Cmaes {
    /// A search started at `x0` (unit-box coordinates; clipped into the box)
    /// with C = I and σ = `sigma0`.
    pub fn new(x0: &[f64], cfg: &CmaesConfig) -> Result<Cmaes, CmaesError> {
        let n = x0.len();
        if n == 0 || x0.iter().any(|x| !x.is_finite()) {
            return Err(CmaesError::Start);
        }
        if cfg.lambda < 2 {
            return Err(CmaesError::Lambda(cfg.lambda));
        }
        if !(cfg.sigma0 > 0.0 && cfg.sigma0.is_finite()) {
            return Err(CmaesError::Sigma(cfg.sigma0));
        }
        let lambda = cfg.lambda;
        let mu = lambda / 2;
        // Tutorial eq. 49 (positive part) normalised to sum 1.
        let raw: Vec<f64> = (1..=mu).map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln()).collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / sum).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let nf = n as f64;
        // Tutorial Table 1 (eqs. 53–58).
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu = (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        let mut eye = vec![0.0; n * n];
        for i in 0..n {
            eye[i * n + i] = 1.0;
        }
        Ok(Cmaes {
            n,
            lambda,
            mu,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            penalty: cfg.penalty,
            mean: x0.iter().map(|x| x.clamp(0.0, 1.0)).collect(),
            sigma: cfg.sigma0,
            c: eye.clone(),
            b: eye,
            d: vec![1.0; n],
            p_sigma: vec![0.0; n],
            p_c: vec![0.0; n],
            generation: 0,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
        })
    }

    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    pub fn sigma(&self) -> f64 {
        self.sigma
    }
    pub fn generation(&self) -> usize {
        self.generation
    }
    pub fn lambda(&self) -> usize {
        self.lambda
    }
    /// The covariance matrix C (row-major n × n).
    pub fn covariance(&self) -> &[f64] {
        &self.c
    }

    /// λ new samples x_k = m + σ B D z_k, z_k ~ N(0, I) (tutorial eqs. 38–40),
    /// unrepaired.
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        let n = self.n;
        (0..self.lambda)
            .map(|_| {
                let z: Vec<f64> = (0..n).map(|_| StandardNormal.sample(&mut self.rng)).collect();
                (0..n)
                    .map(|i| {
                        let y: f64 = (0..n).map(|j| self.b[i * n + j] * self.d[j] * z[j]).sum();
                        self.mean[i] + self.sigma * y
                    })
                    .collect()
            })
            .collect()
    }

    /// The in-box point a sample is evaluated at, and the penalty it carries.
    pub fn repair(&self, x: &[f64]) -> (Vec<f64>, f64) {
        let r: Vec<f64> = x.iter().map(|v| v.clamp(0.0, 1.0)).collect();
        let d2: f64 = x.iter().zip(&r).map(|(a, b)| (a - b) * (a - b)).sum();
        (r, self.penalty * d2)
    }

    /// Updates mean, paths, C and σ from the samples of [`Cmaes::ask`] and
    /// their fitness (lower is better; ties by sample order).
    ///
    /// # Panics
    /// If `xs` and `fitness` do not have λ entries each.
    pub fn tell(&mut self, xs: &[Vec<f64>], fitness: &[f64]) {
        assert!(xs.len() == self.lambda && fitness.len() == self.lambda, "tell needs λ samples and fitnesses");
        let n = self.n;
        let mut order: Vec<usize> = (0..self.lambda).collect();
        order.sort_by(|&a, &b| fitness[a].total_cmp(&fitness[b]).then(a.cmp(&b)));
        // y_i = (x_i − m) / σ for the μ best.
        let ys: Vec<Vec<f64>> = order[..self.mu]
            .iter()
            .map(|&k| xs[k].iter().zip(&self.mean).map(|(x, m)| (x - m) / self.sigma).collect())
            .collect();
        let mut y_w = vec![0.0; n];
        for (w, y) in self.weights.iter().zip(&ys) {
            for i in 0..n {
                y_w[i] += w * y[i];
            }
        }
        // Mean (eq. 41, c_m = 1).
        for i in 0..n {
            self.mean[i] += self.sigma * y_w[i];
        }
        // C^{-1/2} y_w = B D⁻¹ Bᵀ y_w.
        let bt_y: Vec<f64> = (0..n).map(|j| (0..n).map(|i| self.b[i * n + j] * y_w[i]).sum::<f64>()).collect();
        let c_inv_half_y: Vec<f64> =
            (0..n).map(|i| (0..n).map(|j| self.b[i * n + j] * bt_y[j] / self.d[j]).sum::<f64>()).collect();
        let cs = (self.c_sigma * (2.0 - self.c_sigma) * self.mu_eff).sqrt();
        for i in 0..n {
            self.p_sigma[i] = (1.0 - self.c_sigma) * self.p_sigma[i] + cs * c_inv_half_y[i];
        }
        let ps_norm = self.p_sigma.iter().map(|v| v * v).sum::<f64>().sqrt();
        let g1 = (self.generation + 1) as f64;
        let h_sigma =
            ps_norm / (1.0 - (1.0 - self.c_sigma).powf(2.0 * g1)).sqrt() < (1.4 + 2.0 / (n as f64 + 1.0)) * self.chi_n;
        let h = if h_sigma { 1.0 } else { 0.0 };
        let cc = (self.c_c * (2.0 - self.c_c) * self.mu_eff).sqrt();
        for i in 0..n {
            self.p_c[i] = (1.0 - self.c_c) * self.p_c[i] + h * cc * y_w[i];
        }
        // Covariance (eq. 47 with the h_σ correction δ(h_σ), Σw = 1).
        let delta = (1.0 - h) * self.c_c * (2.0 - self.c_c);
        let keep = 1.0 + self.c_1 * delta - self.c_1 - self.c_mu;
        for i in 0..n {
            for j in 0..=i {
                let rank_mu: f64 = self.weights.iter().zip(&ys).map(|(w, y)| w * y[i] * y[j]).sum();
                let v = keep * self.c[i * n + j] + self.c_1 * self.p_c[i] * self.p_c[j] + self.c_mu * rank_mu;
                self.c[i * n + j] = v;
                self.c[j * n + i] = v;
            }
        }
        // Step size (eq. 44).
        self.sigma *= ((self.c_sigma / self.d_sigma) * (ps_norm / self.chi_n - 1.0)).exp();
        let (vals, vecs) = sym_eigen(&self.c, n);
        self.d = vals.iter().map(|v| v.max(1e-20).sqrt()).collect();
        self.b = vecs;
        self.generation += 1;
    }

    /// Runs `generations` generations on `f` (minimised, called on in-box
    /// points only), in parallel with rayon when `parallel`; `on_generation`
    /// sees each generation's evaluations in sample order. Returns every
    /// evaluation, in order.
    pub fn run<F, G>(&mut self, generations: usize, parallel: bool, f: F, mut on_generation: G) -> Vec<Evaluation>
    where
        F: Fn(&[f64]) -> f64 + Sync,
        G: FnMut(&[Evaluation]),
    {
        let mut all = Vec::new();
        for _ in 0..generations {
            let xs = self.ask();
            let repaired: Vec<(Vec<f64>, f64)> = xs.iter().map(|x| self.repair(x)).collect();
            let fs: Vec<f64> = if parallel {
                repaired.par_iter().map(|(r, _)| f(r)).collect()
            } else {
                repaired.iter().map(|(r, _)| f(r)).collect()
            };
            let gen: Vec<Evaluation> = repaired
                .into_iter()
                .zip(&fs)
                .enumerate()
                .map(|(k, ((x, pen), &fv))| Evaluation {
                    generation: self.generation,
                    index: k,
                    x,
                    f: fv,
                    fitness: if fv.is_nan() { f64::INFINITY } else { fv + pen },
                    sigma: self.sigma,
                })
                .collect();
            let fitness: Vec<f64> = gen.iter().map(|e| e.fitness).collect();
            self.tell(&xs, &fitness);
            on_generation(&gen);
            all.extend(gen);
        }
        all
    }
}

/// Eigen-decomposition of a symmetric n × n matrix (row-major) by cyclic
/// Jacobi rotations (Golub & Van Loan, Algorithm 8.5.3): eigenvalues and the
/// eigenvectors as the columns of a row-major matrix. Deterministic; sweeps
/// until the off-diagonal mass is below 1e-15 of the total (at most 50).
pub fn sym_eigen(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let mut m = a.to_vec();
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    let total: f64 = m.iter().map(|x| x * x).sum::<f64>().max(1e-300);
    for _sweep in 0..50 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i * n + j].powi(2))
            .sum();
        if off <= 1e-30 * total {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[p * n + q];
                if apq.abs() < 1e-300 {
                    continue;
                }
                let theta = (m[q * n + q] - m[p * n + p]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (m[k * n + p], m[k * n + q]);
                    m[k * n + p] = c * akp - s * akq;
                    m[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (m[p * n + k], m[q * n + k]);
                    m[p * n + k] = c * apk - s * aqk;
                    m[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ((0..n).map(|i| m[i * n + i]).collect(), v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(lambda: usize, sigma0: f64, seed: u64) -> CmaesConfig {
        CmaesConfig { lambda, sigma0, penalty: 1e4, seed }
    }

    /// The best evaluation of a run.
    fn best(evals: &[Evaluation]) -> &Evaluation {
        evals.iter().min_by(|a, b| a.f.total_cmp(&b.f)).unwrap()
    }

    #[test]
    fn jacobi_reconstructs_a_symmetric_matrix() {
        let n = 5;
        let mut a = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..=i {
                let v = ((i * 7 + j * 3) % 11) as f64 / 5.0 - 1.0 + if i == j { 3.0 } else { 0.0 };
                a[i * n + j] = v;
                a[j * n + i] = v;
            }
        }
        let (vals, vecs) = sym_eigen(&a, n);
        for i in 0..n {
            for j in 0..n {
                let r: f64 = (0..n).map(|k| vecs[i * n + k] * vals[k] * vecs[j * n + k]).sum();
                assert!((r - a[i * n + j]).abs() < 1e-10, "({i},{j}): {r} vs {}", a[i * n + j]);
                let o: f64 = (0..n).map(|k| vecs[k * n + i] * vecs[k * n + j]).sum();
                assert!((o - if i == j { 1.0 } else { 0.0 }).abs() < 1e-10);
            }
        }
    }

    /// A shifted, rotated-free ellipsoid with condition number 10⁴ in 5
    /// dimensions, optimum at 0.3 + 0.1 i: within 1e-8 in f within 150
    /// generations of λ = 8 (1200 evaluations), which needs the covariance to
    /// learn the scales (σ alone stalls on the steep axis).
    #[test]
    fn converges_on_a_shifted_ellipsoid() {
        let n = 5;
        let opt: Vec<f64> = (0..n).map(|i| 0.3 + 0.1 * i as f64).collect();
        let f = |x: &[f64]| {
            x.iter()
                .zip(&opt)
                .enumerate()
                .map(|(i, (a, o))| 1e4f64.powf(i as f64 / (n - 1) as f64) * (a - o).powi(2))
                .sum()
        };
        let mut es = Cmaes::new(&vec![0.5; n], &cfg(8, 0.2, 1)).unwrap();
        let evals = es.run(150, false, f, |_| {});
        let b = best(&evals);
        assert!(b.f < 1e-8, "best {} at {:?}", b.f, b.x);
        for (x, o) in es.mean().iter().zip(&opt) {
            assert!((x - o).abs() < 1e-3, "mean {:?}", es.mean());
        }
        // the learnt covariance is ill-conditioned along the axes as f is
        let c = es.covariance();
        assert!(c[0] > 100.0 * c[(n - 1) * n + n - 1], "C diagonal {} vs {}", c[0], c[n * n - 1]);
    }

    /// Rosenbrock in 4 dimensions, rescaled into the box (u = 4x − 2, optimum
    /// at x = 0.75): f < 1e-6 within 400 generations of λ = 8 from the centre.
    #[test]
    fn converges_on_rosenbrock() {
        let f = |x: &[f64]| {
            let u: Vec<f64> = x.iter().map(|v| 4.0 * v - 2.0).collect();
            (0..u.len() - 1).map(|i| 100.0 * (u[i + 1] - u[i] * u[i]).powi(2) + (1.0 - u[i]).powi(2)).sum::<f64>()
        };
        let mut es = Cmaes::new(&[0.5; 4], &cfg(8, 0.1, 3)).unwrap();
        let evals = es.run(400, false, f, |_| {});
        let b = best(&evals);
        assert!(b.f < 1e-6, "best {} at {:?}", b.f, b.x);
        assert!(b.x.iter().all(|x| (x - 0.75).abs() < 1e-2), "{:?}", b.x);
    }

    /// An optimum outside the box: the search ends on the box's face, every
    /// evaluated point is inside.
    #[test]
    fn box_constraint_holds_and_finds_the_face() {
        let f = |x: &[f64]| (x[0] - 1.5).powi(2) + (x[1] - 0.4).powi(2);
        let mut es = Cmaes::new(&[0.2, 0.2], &cfg(6, 0.3, 5)).unwrap();
        let evals = es.run(80, false, f, |_| {});
        assert!(evals.iter().all(|e| e.x.iter().all(|v| (0.0..=1.0).contains(v))));
        let b = best(&evals);
        assert!((b.x[0] - 1.0).abs() < 1e-6 && (b.x[1] - 0.4).abs() < 1e-3, "{:?}", b.x);
    }

    #[test]
    fn same_seed_same_run_and_parallel_equals_sequential() {
        let f = |x: &[f64]| x.iter().map(|v| (v - 0.6).powi(2)).sum::<f64>() + (7.0 * x[0]).sin() * 0.01;
        let run = |seed: u64, parallel: bool, threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut es = Cmaes::new(&[0.1, 0.9, 0.5], &cfg(7, 0.25, seed)).unwrap();
                es.run(20, parallel, f, |_| {})
            })
        };
        let a = run(11, false, 1);
        assert_eq!(a, run(11, false, 1));
        assert_eq!(a, run(11, true, 2));
        assert_eq!(a, run(11, true, 1));
        assert_ne!(a, run(12, false, 1));
    }

    #[test]
    fn bad_settings_are_refused() {
        assert_eq!(Cmaes::new(&[0.5], &cfg(1, 0.2, 0)).unwrap_err(), CmaesError::Lambda(1));
        assert!(matches!(Cmaes::new(&[0.5], &cfg(4, 0.0, 0)).unwrap_err(), CmaesError::Sigma(_)));
        assert_eq!(Cmaes::new(&[], &cfg(4, 0.2, 0)).unwrap_err(), CmaesError::Start);
        assert_eq!(CmaesConfig::default_lambda(17), 12);
    }
}
