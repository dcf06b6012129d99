//! The learned transition model the actor-critic runs on.
//!
//! In the pipeline this is the GP of `gpr_train` (`crate::gp::GprModel`,
//! another module); RL only needs its feature/target names and its
//! per-target predictive mean and variance (seed eqs. 12–13), so it sees
//! the model through [`TransitionModel`]. [`load_model`] is the single place
//! that knows the concrete type.

use std::path::Path;

/// x(k+1) | z(k) = (x(k), u(k)): per target, mean and variance (noise included).
pub trait TransitionModel: Send + Sync {
    /// Input names, in the order `predict` expects them.
    fn features(&self) -> &[String];
    /// Output names, in the order `predict` returns them.
    fn targets(&self) -> &[String];
    /// Per target (mean, variance incl. noise), original units.
    fn predict(&self, z: &[f64]) -> Vec<(f64, f64)>;
    /// Per target, the noise variance included in [`TransitionModel::predict`]'s
    /// (the rest is the model's own uncertainty); by default none.
    fn noise_variance(&self) -> Vec<f64> {
        vec![0.0; self.targets().len()]
    }
    /// Training episodes whose disturbance the model learned as a latent
    /// input (`gpr_train` with `episode_latent`); 0 = none.
    fn episode_count(&self) -> usize {
        0
    }
    /// [`TransitionModel::predict`] in training episode `episode` (< [`TransitionModel::episode_count`]).
    fn predict_in_episode(&self, z: &[f64], _episode: usize) -> Vec<(f64, f64)> {
        self.predict(z)
    }
    /// Per row of observed transitions (inputs z, targets y, a group per row):
    /// per target, y − μ(z), with μ predicted without the row's own group
    /// where the model can do that (a GP: see
    /// `GprModel::group_held_out_residuals`); by default from the whole model.
    fn group_residuals(&self, z: &[Vec<f64>], y: &[Vec<f64>], _group: &[usize]) -> Vec<Vec<f64>> {
        z.iter().zip(y).map(|(z, y)| self.predict(z).iter().zip(y).map(|(p, y)| y - p.0).collect()).collect()
    }
}

/// Loads the GP JSON written by `gpr_train`.
///
/// # Errors
/// If the file cannot be read or is not a `gpr_train` model.
pub fn load_model(path: &Path) -> anyhow::Result<Box<dyn TransitionModel>> {
    Ok(Box::new(crate::gp::GprModel::load(path)?))
}

impl TransitionModel for crate::gp::GprModel {
    fn features(&self) -> &[String] {
        &self.features
    }
    fn targets(&self) -> &[String] {
        &self.targets
    }
    fn predict(&self, z: &[f64]) -> Vec<(f64, f64)> {
        crate::gp::GprModel::predict(self, z)
    }
    fn episode_count(&self) -> usize {
        crate::gp::GprModel::episode_count(self)
    }
    fn predict_in_episode(&self, z: &[f64], episode: usize) -> Vec<(f64, f64)> {
        crate::gp::GprModel::predict_in_episode(self, z, episode)
    }
    fn noise_variance(&self) -> Vec<f64> {
        self.outputs.iter().map(|o| o.y_scale * o.y_scale * o.kernel.noise_variance()).collect()
    }
    fn group_residuals(&self, z: &[Vec<f64>], y: &[Vec<f64>], group: &[usize]) -> Vec<Vec<f64>> {
        self.group_held_out_residuals(z, y, group)
    }
}

/// x(k+1) = A z + c + N(0, diag(noise_var)): a known linear-Gaussian map, for
/// tests and for checking the learner before the GP is wired.
#[derive(Debug, Clone)]
pub struct LinearGaussian {
    pub features: Vec<String>,
    pub targets: Vec<String>,
    /// One row per target, one column per feature.
    pub a: Vec<Vec<f64>>,
    pub c: Vec<f64>,
    pub noise_var: Vec<f64>,
}

impl TransitionModel for LinearGaussian {
    fn features(&self) -> &[String] {
        &self.features
    }
    fn targets(&self) -> &[String] {
        &self.targets
    }
    fn predict(&self, z: &[f64]) -> Vec<(f64, f64)> {
        self.a
            .iter()
            .zip(&self.c)
            .zip(&self.noise_var)
            .map(|((row, c), v)| (row.iter().zip(z).map(|(a, x)| a * x).sum::<f64>() + c, *v))
            .collect()
    }
    fn noise_variance(&self) -> Vec<f64> {
        self.noise_var.clone()
    }
}

/// The variance τ² of a per-group offset from residuals grouped by episode:
/// the one-way random-effects ANOVA moment estimator (Searle, Casella &
/// McCulloch, *Variance Components*, §3.5),
/// τ² = max(0, (MSB − MSW) / n₀), n₀ = (N − Σ n_g² / N) / (G − 1).
/// Under white noise (no offset) MSB and MSW estimate the same variance and
/// τ² ≈ 0. Groups with no rows are ignored; fewer than two groups, or no
/// group with two rows, give 0.
pub fn episode_offset_variance(groups: &[Vec<f64>]) -> f64 {
    let groups: Vec<&Vec<f64>> = groups.iter().filter(|g| !g.is_empty()).collect();
    let g = groups.len();
    let n: usize = groups.iter().map(|v| v.len()).sum();
    if g < 2 || n <= g {
        return 0.0;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let grand = groups.iter().map(|v| v.iter().sum::<f64>()).sum::<f64>() / n as f64;
    let (mut ssw, mut ssb) = (0.0, 0.0);
    for v in &groups {
        let m = mean(v);
        ssw += v.iter().map(|e| (e - m).powi(2)).sum::<f64>();
        ssb += v.len() as f64 * (m - grand).powi(2);
    }
    let (msw, msb) = (ssw / (n - g) as f64, ssb / (g - 1) as f64);
    let n0 = (n as f64 - groups.iter().map(|v| (v.len() * v.len()) as f64).sum::<f64>() / n as f64) / (g - 1) as f64;
    ((msb - msw) / n0).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn episode_offset_variance_matches_the_closed_form() {
        // Means 2 and 6 (grand 4): MSW = 4/2 = 2, MSB = 16/1, n₀ = (4 − 8/4)/1 = 2, τ² = 7.
        assert_eq!(episode_offset_variance(&[vec![1.0, 3.0], vec![5.0, 7.0]]), 7.0);
        // Equal group means: no offset (clipped at 0, not negative).
        assert_eq!(episode_offset_variance(&[vec![1.0, 3.0], vec![3.0, 1.0]]), 0.0);
        assert_eq!(episode_offset_variance(&[vec![1.0, 3.0]]), 0.0);
        assert_eq!(episode_offset_variance(&[vec![1.0], vec![3.0], vec![]]), 0.0);
    }

    #[test]
    fn episode_offset_variance_recovers_a_simulated_offset_and_finds_none_in_white_noise() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut draw = |sd: f64| -> f64 {
            let e: f64 = StandardNormal.sample(&mut rng);
            sd * e
        };
        // 400 groups of unequal sizes 20–39, τ = 0.3, σ = 1.
        let groups: Vec<Vec<f64>> = (0..400)
            .map(|g| {
                let off = draw(0.3);
                (0..20 + g % 20).map(|_| off + draw(1.0)).collect()
            })
            .collect();
        let t2 = episode_offset_variance(&groups);
        assert!((t2 - 0.09).abs() < 0.02, "τ² = {t2}, simulated 0.09");
        let white: Vec<Vec<f64>> = (0..400).map(|g| (0..20 + g % 20).map(|_| draw(1.0)).collect()).collect();
        assert!(episode_offset_variance(&white) < 0.01);
    }
}
