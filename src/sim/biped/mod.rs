//! Bip7, the planar 7-link, 9-DOF biped of seed 001 (Coros, "Learning to
//! Climb"), on rapier2d 0.36, driven by SIMBICON controllers over stairs.
//!
//! One module per concept: [`model`] (the body and its state), [`gait`]
//! (controllers as data, the FSM and control law), [`terrain`] (ground and
//! stairs), [`episode`] (the rapier world, stepping, touchdowns, falls;
//! cloneable so an oracle can simulate ahead), [`dataset`] (the extended
//! states and their labels, seed §4), [`supervisor`] (choosing a
//! controller at every touchdown, seed §2.2) and [`tune`] (the random search
//! that produced the shipped gait file).
//!
//! The gaits are the spec's rows re-tuned in this implementation: the spec's
//! prototype values did not walk here (see `pipelines/gaits.toml`).
//!
//! Simulation settings follow the prototype the gaits were tuned in
//! (spec `biped.md`): 1 kHz, impulse joints, 4 solver iterations,
//! friction 1.0. Runs are deterministic on one machine (no
//! `enhanced-determinism`), which is what the dataset's thread-count
//! independence needs: each episode runs on one thread from its own state.

pub mod dataset;
pub mod episode;
pub mod gait;
pub mod model;
pub mod supervisor;
pub mod terrain;
pub mod tune;

pub use episode::{Episode, FallReason, StepEvent};
pub use gait::{Fsm, Gait, GaitSet};
pub use model::{BodyState, Coords, Side};
pub use terrain::{Stair, Terrain};

/// Errors of the biped simulator.
#[derive(Debug, thiserror::Error)]
pub enum BipedError {
    #[error("gait file {path}: {message}")]
    GaitFile { path: String, message: String },
    #[error("unknown gait `{name}` (known: {known})")]
    UnknownGait { name: String, known: String },
    #[error(
        "classifier for `{label}` needs feature `{feature}`, which the extended state does not have (it has: {known})"
    )]
    UnknownFeature { label: String, feature: String, known: String },
}
