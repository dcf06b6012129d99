//! Gaussian processes for the two studies: exact regression for the
//! Poincaré-map dynamics (seed 000) and binary classification by Laplace and
//! EP for the controller-switch success labels (seed 001).
//!
//! Why our own: the GPML algorithms are short, and owning them lets us work
//! on faer views (Cholesky, triangular solves, matrix products), build K in
//! parallel deterministically, warm-start the inner loops between
//! hyperparameter steps, and test every piece against closed forms, finite
//! differences and scikit-learn (`tools/sklearn_reference.py`).
//!
//! Layout: [`kernel`] (covariances and their log-space derivatives),
//! [`likelihood`] and [`special`] (probit/logit, stable log Φ), [`linalg`]
//! (jittered Cholesky, solves), [`regression`] (Alg. 2.1, eq. 5.9),
//! [`laplace`] (Alg. 3.1, 3.2, 5.1), [`ep`] (Alg. 3.5, 3.6, 5.2),
//! [`optimise`] (projected L-BFGS), [`classifier`] (fitting with
//! hyperparameter search and the saved [`GpcModel`]).

pub mod classifier;
pub mod ep;
pub mod kernel;
pub mod laplace;
pub mod likelihood;
pub mod linalg;
pub mod optimise;
pub mod regression;
pub mod special;

use std::path::PathBuf;

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

pub use classifier::{fit_gpc, GpcConfig, GpcFit, GpcModel, Method};
pub use kernel::{Inputs, Kernel, KernelKind};
pub use likelihood::Likelihood;
pub use optimise::StopReason;
pub use regression::{GprModel, GprTargetModel};

#[derive(Debug, thiserror::Error)]
pub enum GpError {
    #[error("{what} is not positive definite even with jitter {jitter:e} added to the diagonal")]
    NotPositiveDefinite { what: &'static str, jitter: f64 },
    #[error("{what} is not finite")]
    NonFinite { what: String },
    #[error("{0}")]
    Invalid(String),
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
}

/// Box bounds on the natural-scale hyperparameters (the optimiser works on
/// their logarithms). Defaults suit standardised inputs and outputs.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct HyperBounds {
    /// ℓ for isotropic kernels.
    pub length_scale: (f64, f64),
    /// sf² (v0 in seed 000 eq. 10). The upper bound is what stops EP's
    /// signal variance from running off on separable data.
    pub signal_variance: (f64, f64),
    /// α_d = 1/ℓ_d² for ARD kernels.
    pub alpha: (f64, f64),
    /// σn² (v1).
    pub noise_variance: (f64, f64),
}

impl Default for HyperBounds {
    fn default() -> Self {
        HyperBounds {
            length_scale: (1e-2, 1e3),
            signal_variance: (1e-4, 1e4),
            alpha: (1e-6, 1e4),
            noise_variance: (1e-8, 1e2),
        }
    }
}

impl HyperBounds {
    /// (lower, upper) on θ (logs) for `kernel`'s layout, widened to contain the start.
    pub fn for_kernel(&self, kernel: &Kernel, d: usize) -> (Vec<f64>, Vec<f64>) {
        let mut b: Vec<(f64, f64)> = Vec::new();
        if kernel.kind.is_ard() {
            b.push(self.signal_variance);
            b.extend(std::iter::repeat_n(self.alpha, d));
        } else {
            b.push(self.length_scale);
            b.push(self.signal_variance);
        }
        if kernel.kind.has_noise() {
            b.push(self.noise_variance);
        }
        let lo = b.iter().zip(&kernel.theta).map(|((l, _), t)| l.ln().min(*t)).collect();
        let hi = b.iter().zip(&kernel.theta).map(|((_, h), t)| h.ln().max(*t)).collect();
        (lo, hi)
    }
}

/// The default start of an isotropic length-scale search on standardised
/// inputs of dimension `d`: √d. Two standardised points are typically
/// √(2d) apart, so with ℓ = √d a typical pair has r²/ℓ² ≈ 2, the middle of
/// the kernel's range. With ℓ = 1 in, say, d = 19 every pair is ≈ e⁻¹⁹
/// apart, the Gram matrix is nearly diagonal, and the search crawls through
/// a flat region first: on `benches/gp.rs` (n = 1000, d = 19) Laplace needs
/// 12 evaluations from √d against 19 from 1, EP 16 against 19, to the same
/// optima (`GP_BENCH_REPORT=1`, with and without `GP_BENCH_L0=1`).
pub fn default_length_scale(d: usize) -> f64 {
    (d.max(1) as f64).sqrt()
}

/// The given start plus `restarts` seeded random starts, each coordinate
/// uniform within ±2 (a factor e² ≈ 7.4) of the given start, inside the bounds.
pub fn restart_starts(theta0: &[f64], lo: &[f64], hi: &[f64], restarts: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut out = vec![theta0.to_vec()];
    for r in 0..restarts {
        let mut rng =
            rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ (0x9E37_79B9_7F4A_7C15u64.wrapping_mul(r as u64 + 1)));
        out.push(
            theta0
                .iter()
                .zip(lo.iter().zip(hi))
                .map(|(t, (l, h))| {
                    let (a, b) = ((t - 2.0).max(*l), (t + 2.0).min(*h));
                    a + (b - a) * rng.random::<f64>()
                })
                .collect(),
        );
    }
    out
}

/// Per-column mean and scale for input standardisation (scale 1 for a
/// constant column, so it passes through unchanged).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardizer {
    pub mean: Vec<f64>,
    pub scale: Vec<f64>,
}

impl Standardizer {
    pub fn identity(d: usize) -> Self {
        Standardizer { mean: vec![0.0; d], scale: vec![1.0; d] }
    }
    pub fn fit(rows: &[Vec<f64>]) -> Self {
        let n = rows.len().max(1) as f64;
        let d = rows.first().map(|r| r.len()).unwrap_or(0);
        let mean: Vec<f64> = (0..d).map(|j| rows.iter().map(|r| r[j]).sum::<f64>() / n).collect();
        let scale = (0..d)
            .map(|j| {
                let v = rows.iter().map(|r| (r[j] - mean[j]).powi(2)).sum::<f64>() / n;
                if v > 0.0 && v.is_finite() {
                    v.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        Standardizer { mean, scale }
    }
    pub fn apply(&self, row: &[f64]) -> Vec<f64> {
        row.iter().zip(self.mean.iter().zip(&self.scale)).map(|(x, (m, s))| (x - m) / s).collect()
    }
    pub fn apply_all(&self, rows: &[Vec<f64>]) -> Inputs {
        let scaled: Vec<Vec<f64>> = rows.iter().map(|r| self.apply(r)).collect();
        let mut x = Inputs::from_rows(&scaled);
        x.d = self.mean.len();
        x
    }
}

#[cfg(test)]
mod tests;
