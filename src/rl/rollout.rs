//! Running a policy on the simulator: exploration rollouts (transition
//! tables for the GP) and deterministic evaluation (seed Fig. 13).
//!
//! Every rollout / evaluation episode has its own seed, derived from (base
//! seed, label) alone: its start perturbation, its disturbances
//! ([`Episode`]) and its exploration noise. Episodes are collected in order,
//! so the output is identical whatever the rayon thread count, and every
//! policy evaluated on the same base seed meets the same episodes.

use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::controller::{Memory, Policy};
use super::disturbance::{Disturbance, Episode};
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
    policy: Option<&Policy>,
    noise: Noise,
    noise_std: f64,
    disturbance: &Disturbance,
    base_seed: u64,
    tick: &(dyn Fn() + Sync),
) -> Vec<Transition> {
    let per: Vec<Vec<Transition>> = (0..rollouts)
        .into_par_iter()
        .map(|r| {
            let mut sim = Episode::new(task, derive_seed(base_seed, &format!("rollout/{r}/sim")), disturbance);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(base_seed, &format!("rollout/{r}/noise")));
            let (lo, hi) = task.explore_range();
            let mut memory = Memory::default();
            let mut out = Vec::with_capacity(sections);
            for k in 0..sections {
                if sim.done() {
                    break;
                }
                let x = sim.observe().to_vec();
                let uniform = matches!(noise, Noise::Uniform) || (matches!(noise, Noise::Auto) && policy.is_none());
                let u = if uniform {
                    lo + (hi - lo) * rng.random::<f64>()
                } else {
                    let e: f64 = StandardNormal.sample(&mut rng);
                    policy.map_or(0.0, |p| p.act(&x, &mut memory)) + noise_std * e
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

/// One evaluation run (one episode).
#[derive(Debug, Clone, PartialEq)]
pub struct EvalRun {
    pub seed: usize,
    /// Per section k = 1..: the true stepping roll (deg) or the walking speed (m/s).
    pub values: Vec<f64>,
    /// Per section: the action applied.
    pub actions: Vec<f64>,
    pub fell: bool,
    pub missed: usize,
    pub pushes: usize,
}

/// Runs the deterministic policy (clamped mean; u = 0 without a policy) for
/// `sections` sections on `episodes` episodes of `base_seed`.
pub fn evaluate(
    task: Task,
    policy: Option<&Policy>,
    episodes: usize,
    sections: usize,
    disturbance: &Disturbance,
    base_seed: u64,
) -> Vec<EvalRun> {
    evaluate_with(
        task,
        &|x: &[f64], memory: &mut Memory| policy.map_or(0.0, |p| p.act(x, memory)),
        episodes,
        sections,
        disturbance,
        base_seed,
    )
}

/// [`evaluate`] for any deterministic action rule (grid searches use it);
/// the rule gets the measured state and the episode's memory.
pub fn evaluate_with(
    task: Task,
    action: &(dyn Fn(&[f64], &mut Memory) -> f64 + Sync),
    episodes: usize,
    sections: usize,
    disturbance: &Disturbance,
    base_seed: u64,
) -> Vec<EvalRun> {
    (0..episodes)
        .into_par_iter()
        .map(|s| {
            let mut sim = Episode::new(task, episode_seed(base_seed, s), disturbance);
            let mut values = Vec::with_capacity(sections);
            let mut actions = Vec::with_capacity(sections);
            let (mut fell, mut missed) = (false, 0);
            let mut memory = Memory::default();
            for _ in 0..sections {
                let u = action(sim.observe(), &mut memory);
                let st = sim.step(u);
                if st.fell {
                    fell = true;
                    break;
                }
                missed += st.missed as usize;
                actions.push(st.u);
                values.push(match task {
                    Task::Stepping => st.true_next[0].to_degrees(),
                    Task::Walking => st.speed,
                });
            }
            EvalRun { seed: s, values, actions, fell, missed, pushes: sim.pushes }
        })
        .collect()
}

/// The seed of evaluation episode `s` of a base seed.
pub fn episode_seed(base_seed: u64, s: usize) -> u64 {
    derive_seed(base_seed, &format!("eval/{s}/sim"))
}

/// Per run: mean over sections `from..=to` (1-based) of |roll − θ_d| (deg,
/// stepping) or of the speed (m/s, walking); `None` if the run has none.
/// A walking run that fell counts speed 0 for the sections after the fall,
/// so falling early never looks fast.
pub fn run_metric(task: Task, run: &EvalRun, from: usize, to: usize) -> Option<f64> {
    let theta_d = SteppingConfig::default().theta_d.to_degrees();
    let mut vals: Vec<f64> = run
        .values
        .iter()
        .enumerate()
        .filter(|(i, _)| (from..=to).contains(&(i + 1)))
        .map(|(_, v)| match task {
            Task::Stepping => (v - theta_d).abs(),
            Task::Walking => *v,
        })
        .collect();
    if task == Task::Walking && run.fell {
        vals.resize((to + 1).saturating_sub(from), 0.0);
    }
    (!vals.is_empty()).then(|| vals.iter().sum::<f64>() / vals.len() as f64)
}
