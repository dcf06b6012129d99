//! Actor-critic reinforcement learning on a learned Poincaré-map model
//! (seed 000, section V): a normalised Gaussian network critic trained by
//! TD(0) (eqs. 16–18) and a Gaussian policy improved along the policy
//! gradient estimated with eligibility traces (eqs. 19–22, Kimura &
//! Kobayashi). The model is anything implementing [`model::TransitionModel`]
//! (in the pipeline, the GP of `gpr_train`); x(k+1) is *sampled* from its
//! predictive distribution (eqs. 12–13) so the policy sees model uncertainty.

pub mod actor_critic;
pub mod controller;
pub mod disturbance;
pub mod model;
pub mod ngnet;
pub mod policy;
pub mod rollout;
pub mod task;

/// Errors of the RL layer.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    #[error("model: feature `{feature}` is neither a state column nor `{action}` (state columns: {states})")]
    UnknownFeature { feature: String, action: String, states: String },
    #[error("model: no target `{target}` predicts state feature `{feature}` (targets: {targets})")]
    MissingTarget { feature: String, target: String, targets: String },
    #[error("model: action feature `{0}` is missing from the model's features")]
    MissingAction(String),
    #[error("policy: {0}")]
    Policy(String),
    #[error("start states: {0}")]
    Starts(String),
}
