//! Simulators, all on rapier2d with a fixed step and seeded noise:
//! - [`biped`]: the planar 7-link Bip7 with SIMBICON controllers on stairs (seed 001);
//! - [`stepping`] (frontal-plane rocking) and [`walking`] (sagittal gait): the
//!   small humanoid of seed 000, sampled at a Poincaré section. Each exposes a
//!   step function (state at section k, u(k)) → (state at section k+1, reward,
//!   fell), deterministic for a seed.

pub mod biped;
pub mod stepping;
pub mod walking;
