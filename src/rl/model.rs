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
}
