//! Gaussian policy π(u|x) = N(μ(x), σ(x)²) (seed eq. 22, one action
//! dimension: the amplitude offset u), with μ = w_μᵀ b(x) and
//! σ = σ_max / (1 + exp(−w_σᵀ b(x))) on the critic's NGnet basis b(x).
//!
//! Its score function, used by the eligibility trace (eq. 21):
//! ∂ln π/∂w_μ = (u − μ)/σ² · b,
//! ∂ln π/∂w_σ = ((u − μ)² − σ²)/σ² · (1 − σ/σ_max) · b.

use serde::{Deserialize, Serialize};

use super::ngnet::dot;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussianPolicy {
    pub w_mu: Vec<f64>,
    pub w_sigma: Vec<f64>,
    /// Upper bound of σ (rad).
    pub sigma_max: f64,
}

impl GaussianPolicy {
    /// w_μ = 0 (the nominal pattern) and w_σ = 0 (σ = σ_max/2).
    pub fn new(n_basis: usize, sigma_max: f64) -> Self {
        Self { w_mu: vec![0.0; n_basis], w_sigma: vec![0.0; n_basis], sigma_max }
    }

    pub fn mean(&self, b: &[f64]) -> f64 {
        dot(&self.w_mu, b)
    }

    pub fn sigma(&self, b: &[f64]) -> f64 {
        self.sigma_max / (1.0 + (-dot(&self.w_sigma, b)).exp())
    }

    /// ln π(u | x) given b = b(x).
    pub fn log_prob(&self, b: &[f64], u: f64) -> f64 {
        let (mu, s) = (self.mean(b), self.sigma(b));
        -0.5 * ((u - mu) / s).powi(2) - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
    }

    /// (∂ln π/∂w_μ, ∂ln π/∂w_σ) at (x, u), given b = b(x).
    pub fn score(&self, b: &[f64], u: f64) -> (Vec<f64>, Vec<f64>) {
        let (mu, s) = (self.mean(b), self.sigma(b));
        let gm = (u - mu) / (s * s);
        let gs = ((u - mu).powi(2) - s * s) / (s * s) * (1.0 - s / self.sigma_max);
        (b.iter().map(|v| gm * v).collect(), b.iter().map(|v| gs * v).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::ngnet::NgNet;
    use rand::{Rng, SeedableRng};

    #[test]
    fn score_matches_finite_differences_of_log_pi() {
        let net = NgNet::new(vec![-0.1, -0.5], vec![0.0, 0.5], 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut p = GaussianPolicy::new(net.len(), 0.03);
        for w in p.w_mu.iter_mut() {
            *w = 0.05 * (rng.random::<f64>() - 0.5);
        }
        for w in p.w_sigma.iter_mut() {
            *w = 2.0 * (rng.random::<f64>() - 0.5);
        }
        for _ in 0..5 {
            let x = [-0.1 * rng.random::<f64>(), rng.random::<f64>() - 0.5];
            let b = net.basis(&x);
            let u = p.mean(&b) + 0.04 * (rng.random::<f64>() - 0.5);
            let (gm, gs) = p.score(&b, u);
            let h = 1e-6;
            for i in 0..net.len() {
                let mut q = p.clone();
                q.w_mu[i] += h;
                let up = q.log_prob(&b, u);
                q.w_mu[i] -= 2.0 * h;
                let fd = (up - q.log_prob(&b, u)) / (2.0 * h);
                assert!((fd - gm[i]).abs() <= 1e-5 * (1.0 + fd.abs()), "w_mu[{i}]: fd {fd} vs {}", gm[i]);
                let mut q = p.clone();
                q.w_sigma[i] += h;
                let up = q.log_prob(&b, u);
                q.w_sigma[i] -= 2.0 * h;
                let fd = (up - q.log_prob(&b, u)) / (2.0 * h);
                assert!((fd - gs[i]).abs() <= 1e-5 * (1.0 + fd.abs()), "w_sigma[{i}]: fd {fd} vs {}", gs[i]);
            }
        }
    }

    #[test]
    fn initial_policy_is_nominal_with_half_sigma_max() {
        let p = GaussianPolicy::new(4, 0.03);
        let b = [0.25; 4];
        assert_eq!(p.mean(&b), 0.0);
        assert!((p.sigma(&b) - 0.015).abs() < 1e-15);
    }
}
