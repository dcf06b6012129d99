//! Binary likelihoods p(y | f) for labels y ∈ {−1, +1} and their first three
//! derivatives in f (GPML §3.4, Table 3.1), plus the predictive class
//! probability ∫ p(y = +1 | f) N(f | μ, v) df (GPML eq. 3.25).
//!
//! The probit predictive probability is exact, Φ(μ/√(1+v)) (GPML eq. 3.82).
//! The logistic one has no closed form; MacKay's probit approximation is off
//! by up to ~1e-2, so we integrate numerically with composite Gauss–Legendre
//! panels no wider than the smaller of the predictive standard deviation and
//! the logistic's own scale, which is accurate to ~1e-12.

use serde::{Deserialize, Serialize};

use super::special::{log1p_exp, log_norm_cdf, norm_cdf, norm_pdf_over_cdf, sigmoid};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Likelihood {
    /// Cumulative Gaussian, p(y|f) = Φ(yf).
    Probit,
    /// Logistic, p(y|f) = σ(yf).
    Logit,
}

/// log p(y|f) and its derivatives with respect to f.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LikDerivs {
    pub logp: f64,
    pub d1: f64,
    /// ∂² log p / ∂f²; W = −d2 ≥ 0 for both likelihoods (log-concave).
    pub d2: f64,
    pub d3: f64,
}

impl Likelihood {
    /// GPML Table 3.1 (and its derivative for d3).
    pub fn derivs(self, y: f64, f: f64) -> LikDerivs {
        match self {
            Likelihood::Probit => {
                let z = y * f;
                let r = norm_pdf_over_cdf(z);
                // dr/dz = −r(z + r)
                let dr = -r * (z + r);
                LikDerivs {
                    logp: log_norm_cdf(z),
                    d1: y * r,
                    d2: dr,
                    // r'' = −r'(z + r) − r(1 + r')
                    d3: y * (-dr * (z + r) - r * (1.0 + dr)),
                }
            }
            Likelihood::Logit => {
                let pi = sigmoid(f);
                let t = 0.5 * (y + 1.0);
                LikDerivs {
                    logp: -log1p_exp(-y * f),
                    d1: t - pi,
                    d2: -pi * (1.0 - pi),
                    d3: -pi * (1.0 - pi) * (1.0 - 2.0 * pi),
                }
            }
        }
    }

    /// p(y = +1) = ∫ p(+1|f) N(f | mean, var) df.
    pub fn predictive_probability(self, mean: f64, var: f64) -> f64 {
        match self {
            Likelihood::Probit => norm_cdf(mean / (1.0 + var.max(0.0)).sqrt()),
            Likelihood::Logit => logistic_gauss_integral(mean, var.max(0.0)),
        }
    }
}

/// Gauss–Legendre nodes and weights on [−1, 1], 8 points.
const GL8: [(f64, f64); 4] = [
    (0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_5),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_3),
];

/// ∫ σ(f) N(f | m, v) df by composite Gauss–Legendre over m ± 12√v.
fn logistic_gauss_integral(m: f64, v: f64) -> f64 {
    let s = v.sqrt();
    if s < 1e-10 {
        return sigmoid(m);
    }
    // Integrate σ(f) − ½ (odd about 0), then add ½: keeps precision for tiny tails.
    let half = 12.0 * s;
    let width = 0.5 * s.min(1.0);
    let panels = ((2.0 * half / width).ceil() as usize).clamp(8, 4000);
    let h = 2.0 * half / panels as f64;
    let mut acc = 0.0;
    for p in 0..panels {
        let a = m - half + p as f64 * h;
        let c = a + 0.5 * h;
        for &(x, w) in &GL8 {
            for sgn in [-1.0, 1.0] {
                let f = c + sgn * x * 0.5 * h;
                let u = (f - m) / s;
                let dens = (-0.5 * u * u).exp() / (s * (2.0 * std::f64::consts::PI).sqrt());
                acc += w * 0.5 * h * (sigmoid(f) - 0.5) * dens;
            }
        }
    }
    (0.5 + acc).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd(lik: Likelihood, y: f64, f: f64, which: usize) -> f64 {
        let h = 1e-5;
        let g = |f: f64| {
            let d = lik.derivs(y, f);
            [d.logp, d.d1, d.d2][which]
        };
        (g(f + h) - g(f - h)) / (2.0 * h)
    }

    #[test]
    fn derivatives_match_finite_differences() {
        for lik in [Likelihood::Probit, Likelihood::Logit] {
            for y in [-1.0, 1.0] {
                for f in [-6.0, -2.0, -0.3, 0.0, 0.7, 3.0, 8.0] {
                    let d = lik.derivs(y, f);
                    for (k, an) in [d.d1, d.d2, d.d3].into_iter().enumerate() {
                        let num = fd(lik, y, f, k);
                        let tol = 1e-6 * an.abs().max(1e-3);
                        assert!((an - num).abs() < tol.max(1e-9), "{lik:?} y={y} f={f} order {}: {an} vs {num}", k + 1);
                    }
                    assert!(d.d2 <= 0.0, "log-concave");
                }
            }
        }
    }

    #[test]
    fn probit_far_tail_is_finite() {
        let d = Likelihood::Probit.derivs(1.0, -1e4);
        assert!(d.logp.is_finite() && d.d1.is_finite() && d.d2.is_finite() && d.d3.is_finite());
        assert!((d.d1 - 1e4).abs() / 1e4 < 1e-6);
    }

    #[test]
    fn logistic_predictive_matches_fine_trapezoid() {
        for (m, v) in [(0.0, 1.0), (1.3, 0.2), (-2.0, 9.0), (4.0, 400.0), (0.5, 1e-6)] {
            let s: f64 = (v as f64).sqrt();
            let n = 400_000;
            let (lo, hi) = (m - 14.0 * s, m + 14.0 * s);
            let h = (hi - lo) / n as f64;
            let mut acc = 0.0;
            for i in 0..=n {
                let f = lo + i as f64 * h;
                let w = if i == 0 || i == n { 0.5 } else { 1.0 };
                let u = (f - m) / s;
                acc += w * h * sigmoid(f) * (-0.5 * u * u).exp() / (s * (2.0 * std::f64::consts::PI).sqrt());
            }
            let got = Likelihood::Logit.predictive_probability(m, v);
            assert!((got - acc).abs() < 1e-9, "m={m} v={v}: {got} vs {acc}");
        }
        // By symmetry p(m) + p(−m) = 1.
        let a = Likelihood::Logit.predictive_probability(0.8, 3.0);
        let b = Likelihood::Logit.predictive_probability(-0.8, 3.0);
        assert!((a + b - 1.0).abs() < 1e-13);
    }
}
