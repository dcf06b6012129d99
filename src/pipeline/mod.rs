//! The engine: pipeline files (spec), the stage graph (dag), fingerprints and
//! freshness (state), the executor, the run tracker and the workspace lock.
//! It knows nothing about bipeds or Gaussian processes.

pub mod clock;
pub mod context;
pub mod dag;
pub mod executor;
pub mod foreach;
pub mod gc;
pub mod lock;
pub mod params;
pub mod slurm;
pub mod spec;
pub mod stage;
pub mod state;
pub mod suggest;
pub mod tracker;
pub mod work;
