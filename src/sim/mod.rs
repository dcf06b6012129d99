//! Simulators. `stepping` (frontal-plane rocking) and `walking` (sagittal
//! gait) are the small humanoid of seed 000, sampled at a Poincaré section:
//! each exposes a step function (state at section k, u(k)) → (state at
//! section k+1, reward, fell), deterministic for a seed.

pub mod stepping;
pub mod walking;
