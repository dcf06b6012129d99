//! Simulators: the planar Bip7 biped (seed 001) and, on another branch, the
//! small humanoid's stepping and walking models (seed 000).

pub mod biped;
