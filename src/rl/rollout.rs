//! Running a policy on the simulator: exploration rollouts (transition
//! tables for the GP) and deterministic evaluation (seed Fig. 13).
//!
//! Every rollout / evaluation seed has its own simulator seed and noise
//! stream, derived from (base seed, label) alone, and rollouts are collected
//! in order, so the output is identical whatever the rayon thread count.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::actor_critic::PolicyFile;
use super::task::{SimStep, Task};
use crate::seed::derive_seed;
use crate::sim::stepping::SteppingConfig;

/// How exploration actions are drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Noise {
    /// Uniform over the task's safe range without a policy, Gaussian around the policy mean with one.
    Auto,
    /// u ~ U(task explore range), policy or not.
    Uniform,
    /// u = μ(x) (0 without a policy) + N(0, noise_std²).
    Gaussian,
}

/// One section-to-section transition as recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub rollout: usize,
    pub k: usize,
    pub x: Vec<f64>,
    pub u: f64,
    pub step: SimStep,
}

/// R rollouts × K sections of `task`, in parallel, in (rollout, k) order.
/// A rollout stops after a fall (that transition is recorded with `fell`).
pub fn run_rollouts(
    task: Task,
    rollouts: usize,
    sections: usize,
    policy: Option<&PolicyFile>,
    noise: Noise,
    noise_std: f64,
    base_seed: u64,
    tick: &(dyn Fn() + Sync),
) -> Vec<Transition> {
    let per: Vec<Vec<Transition>> = (0..rollouts)
        .into_par_iter()
        .map(|r| {
            let mut sim = task.sim(derive_seed(base_seed, &format!("rollout/{r}/sim")));
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(base_seed, &format!("rollout/{r}/noise")));
            let (lo, hi) = task.explore_range();
            let mut out = Vec::with_capacity(sections);
            for k in 0..sections {
                if sim.done() {
                    break;
                }
                let x = sim.state();
                let uniform = matches!(noise, Noise::Uniform) || (matches!(noise, Noise::Auto) && policy.is_none());
                let u = if uniform {
                    lo + (hi - lo) * rng.random::<f64>()
                } else {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    policy.map_or(0.0, |p| p.mean_action(&x)) + noise_std * e
                };
                let step = sim.step(u);
                let fell = step.fell;
                out.push(Transition { rollout: r, k, x, u: step.u, step });
                if fell {
                    break;
                }
                tick();
            }
            out
        })
        .collect();
    per.into_iter().flatten().collect()
}

/// One evaluation run (one seed).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRun {
    pub seed: usize,
    /// Per section k = 1..: the stepping roll (deg) or the walking speed (m/s).
    pub values: Vec<f64>,
    pub fell: bool,
    pub missed: usize,
}

/// Runs the deterministic policy (clamped mean; u = 0 without a policy) for
/// `sections` sections from `seeds` perturbed starts.
pub fn evaluate(
    task: Task,
    policy: Option<&PolicyFile>,
    seeds: usize,
    sections: usize,
    base_seed: u64,
) -> Vec<EvalRun> {
    (0..seeds)
        .into_par_iter()
        .map(|s| {
            let mut sim = task.sim(derive_seed(base_seed, &format!("eval/{s}/sim")));
            let mut values = Vec::with_capacity(sections);
            let (mut fell, mut missed) = (false, 0);
            for _ in 0..sections {
                let x = sim.state();
                let u = policy.map_or(0.0, |p| p.mean_action(&x));
                let st = sim.step(u);
                if st.fell {
                    fell = true;
                    break;
                }
                missed += st.missed as usize;
                values.push(match task {
                    Task::Stepping => st.next[0].to_degrees(),
                    Task::Walking => st.speed,
                });
            }
            EvalRun { seed: s, values, fell, missed }
        })
        .collect()
}

/// Per run: mean over sections `from..=to` (1-based) of |roll − θ_d| (deg,
/// stepping) or of the speed (m/s, walking); `None` if the run has none.
pub fn run_metric(task: Task, run: &EvalRun, from: usize, to: usize) -> Option<f64> {
    let theta_d = SteppingConfig::default().theta_d.to_degrees();
    let vals: Vec<f64> = run
        .values
        .iter()
        .enumerate()
        .filter(|(i, _)| (from..=to).contains(&(i + 1)))
        .map(|(_, v)| match task {
            Task::Stepping => (v - theta_d).abs(),
            Task::Walking => *v,
        })
        .collect();
    (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64)
}
