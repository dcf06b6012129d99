//! Gaussian policy π(u|x) = N(μ(x), σ(x)²) (seed eq. 22, one action
//! dimension: the amplitude offset u), with μ = w_μᵀ b(x) + w_linᵀ z(x) and
//! σ = σ_max / (1 + exp(−w_σᵀ b(x))) on the critic's NGnet basis b(x).
//! z(x) is the state scaled to [−1, 1] over the NGnet box
//! ([`NgNet::normalised`](super::ngnet::NgNet::normalised)); the linear term
//! is not in the seed and is off (`w_lin` empty) unless a stage asks for it:
//! a partition of unity flattens out beyond its box, so an NGnet alone
//! cannot keep a feedback gain past the states its data covered.
//!
//! Its score function, used by the eligibility trace (eq. 21):
//! ∂ln π/∂w_μ = (u − μ)/σ² · b,
//! ∂ln π/∂w_lin = (u − μ)/σ² · z,
//! ∂ln π/∂w_σ = ((u − μ)² − σ²)/σ² · (1 − σ/σ_max) · b.

use serde::{Deserialize, Serialize};

use super::ngnet::dot;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GaussianPolicy {
    pub w_mu: Vec<f64>,
    pub w_sigma: Vec<f64>,
    /// Gains on z(x), one per state dimension; empty = no linear term (the seed's actor).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub w_lin: Vec<f64>,
    /// Upper bound of σ (rad).
    pub sigma_max: f64,
}

impl GaussianPolicy {
    /// w_μ = 0 (the nominal pattern) and w_σ = 0 (σ = σ_max/2); with
    /// `linear_dims` > 0 a linear term with that many gains, all 0.
    pub fn new(n_basis: usize, linear_dims: usize, sigma_max: f64) -> Self {
        Self { w_mu: vec![0.0; n_basis], w_sigma: vec![0.0; n_basis], w_lin: vec![0.0; linear_dims], sigma_max }
    }

    /// μ given b = b(x) and z = z(x) (z is ignored without a linear term).
    pub fn mean(&self, b: &[f64], z: &[f64]) -> f64 {
        dot(&self.w_mu, b) + dot(&self.w_lin, z)
    }

    pub fn sigma(&self, b: &[f64]) -> f64 {
        self.sigma_max / (1.0 + (-dot(&self.w_sigma, b)).exp())
    }

    /// ln π(u | x) given b = b(x) and z = z(x).
    pub fn log_prob(&self, b: &[f64], z: &[f64], u: f64) -> f64 {
        let (mu, s) = (self.mean(b, z), self.sigma(b));
        -0.5 * ((u - mu) / s).powi(2) - s.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln()
    }

    /// The score at (x, u) given b = b(x) and z = z(x).
    pub fn score(&self, b: &[f64], z: &[f64], u: f64) -> Score {
        let (mu, s) = (self.mean(b, z), self.sigma(b));
        let gm = (u - mu) / (s * s);
        let gs = ((u - mu).powi(2) - s * s) / (s * s) * (1.0 - s / self.sigma_max);
        Score {
            mu: b.iter().map(|v| gm * v).collect(),
            sigma: b.iter().map(|v| gs * v).collect(),
            lin: self.w_lin.iter().zip(z).map(|(_, v)| gm * v).collect(),
        }
    }
}

/// ∂ln π/∂w for each weight vector of a [`GaussianPolicy`] (`lin` is empty without a linear term).
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    pub mu: Vec<f64>,
    pub sigma: Vec<f64>,
    pub lin: Vec<f64>,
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
        let mut p = GaussianPolicy::new(net.len(), 2, 0.03);
        for w in p.w_mu.iter_mut() {
            *w = 0.05 * (rng.random::<f64>() - 0.5);
        }
        for w in p.w_sigma.iter_mut() {
            *w = 2.0 * (rng.random::<f64>() - 0.5);
        }
        for w in p.w_lin.iter_mut() {
            *w = 0.05 * (rng.random::<f64>() - 0.5);
        }
        // Central differences of ln π in one weight.
        let fd = |p: &GaussianPolicy, b: &[f64], z: &[f64], u: f64, bump: &dyn Fn(&mut GaussianPolicy, f64)| {
            let h = 1e-6;
            let (mut q, mut r) = (p.clone(), p.clone());
            bump(&mut q, h);
            bump(&mut r, -h);
            (q.log_prob(b, z, u) - r.log_prob(b, z, u)) / (2.0 * h)
        };
        let close = |fd: f64, an: f64, what: String| {
            assert!((fd - an).abs() <= 1e-5 * (1.0 + fd.abs()), "{what}: fd {fd} vs {an}")
        };
        for _ in 0..5 {
            let x = [-0.1 * rng.random::<f64>(), rng.random::<f64>() - 0.5];
            let (b, z) = (net.basis(&x), net.normalised(&x));
            let u = p.mean(&b, &z) + 0.04 * (rng.random::<f64>() - 0.5);
            let g = p.score(&b, &z, u);
            for i in 0..net.len() {
                close(fd(&p, &b, &z, u, &|q, h| q.w_mu[i] += h), g.mu[i], format!("w_mu[{i}]"));
                close(fd(&p, &b, &z, u, &|q, h| q.w_sigma[i] += h), g.sigma[i], format!("w_sigma[{i}]"));
            }
            for d in 0..2 {
                close(fd(&p, &b, &z, u, &|q, h| q.w_lin[d] += h), g.lin[d], format!("w_lin[{d}]"));
            }
        }
        // Without a linear term the score has no such part and z plays no role.
        let p0 = GaussianPolicy { w_lin: vec![], ..p.clone() };
        let b = net.basis(&[-0.05, 0.1]);
        assert!(p0.score(&b, &[0.7, -0.2], -0.05).lin.is_empty());
        assert_eq!(p0.mean(&b, &[0.7, -0.2]), p0.mean(&b, &[]));
    }

    #[test]
    fn initial_policy_is_nominal_with_half_sigma_max() {
        let p = GaussianPolicy::new(4, 0, 0.03);
        let b = [0.25; 4];
        assert_eq!(p.mean(&b, &[]), 0.0);
        assert!((p.sigma(&b) - 0.015).abs() < 1e-15);
    }
}
