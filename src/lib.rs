//! gaitlab: a declarative, incremental pipeline and experiment tracker for
//! learning biped locomotion with Gaussian processes.
//!
//! Layers: [`pipeline`] (the engine, generic), [`stages`] (stage kinds),
//! [`gp`] (Gaussian processes), [`opt`] (black-box optimisers), [`sim`] (simulators), [`rl`] (actor-critic),
//! [`data`] (Parquet), [`report`] (tables and plots), [`seed`] (named random
//! streams).

pub mod data;
pub mod gp;
pub mod opt;
pub mod pipeline;
pub mod report;
pub mod rl;
pub mod seed;
pub mod sim;
pub mod stages;
