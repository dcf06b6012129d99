//! Every policy the study evaluates, learned or hand-made, as one file
//! format (`policy.json`): the actor-critic's Gaussian NGnet policy, a
//! constant action, or a linear feedback law on the section state. The
//! rollout and evaluation stages read any of them.

use serde::{Deserialize, Serialize};

use super::actor_critic::PolicyFile;
use super::task::Task;
use super::RlError;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Controller {
    /// The learned actor (its mean action is the deterministic policy).
    ActorCritic(PolicyFile),
    /// u(k) = u for every state.
    Constant { task: Task, u: f64 },
    /// u(k) = u0 + Σ_i gains_i (x_i(k) − x_ref_i) over the task's state
    /// columns, plus `ki` Σ_{j ≤ k} (x_1(j) − x_ref_1) (a PI law on the first
    /// state column when `ki` ≠ 0; no anti-windup).
    Linear {
        task: Task,
        u0: f64,
        x_ref: Vec<f64>,
        gains: Vec<f64>,
        #[serde(default, skip_serializing_if = "is_zero")]
        ki: f64,
    },
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// What a controller carries from one section of an episode to the next
/// (only controllers with an integral term use it); every episode starts
/// from `Memory::default()`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Memory {
    /// The running sum of the integrated state's error.
    pub error_sum: f64,
}

/// A policy file: the controller and what its making cost on the simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Policy {
    /// Simulator transitions the learning used (the GP learner: rows of its
    /// data; model-free: its own interaction; hand-made baselines: 0).
    pub sim_transitions: u64,
    pub controller: Controller,
}

impl Policy {
    pub fn task(&self) -> Task {
        match &self.controller {
            Controller::ActorCritic(p) => p.task,
            Controller::Constant { task, .. } | Controller::Linear { task, .. } => *task,
        }
    }

    /// The deterministic action at a full task state, clamped to the task's
    /// (or the actor's) range; `memory` carries the controller's memory from
    /// section to section of one episode.
    pub fn act(&self, x: &[f64], memory: &mut Memory) -> f64 {
        let (lo, hi) = self.task().u_range();
        match &self.controller {
            Controller::ActorCritic(p) => p.act(x, memory),
            Controller::Constant { u, .. } => u.clamp(lo, hi),
            Controller::Linear { u0, x_ref, gains, ki, .. } => {
                let du: f64 = gains.iter().zip(x_ref).zip(x).map(|((g, r), v)| g * (v - r)).sum();
                memory.error_sum += x[0] - x_ref[0];
                (u0 + du + ki * memory.error_sum).clamp(lo, hi)
            }
        }
    }

    /// The actor-critic inside, for warm starts.
    pub fn actor_critic(&self) -> Option<&PolicyFile> {
        match &self.controller {
            Controller::ActorCritic(p) => Some(p),
            _ => None,
        }
    }

    pub fn validate(&self) -> Result<(), RlError> {
        let dims = self.task().state_columns().len();
        match &self.controller {
            Controller::ActorCritic(p) => p.validate(),
            Controller::Constant { u, .. } if !u.is_finite() => Err(RlError::Policy(format!("constant u = {u}"))),
            Controller::Linear { x_ref, gains, u0, ki, .. } => {
                if x_ref.len() != dims || gains.len() != dims {
                    return Err(RlError::Policy(format!(
                        "linear law needs {dims} gains and reference values, has {} and {}",
                        gains.len(),
                        x_ref.len()
                    )));
                }
                if !u0.is_finite() || !ki.is_finite() || gains.iter().chain(x_ref).any(|v| !v.is_finite()) {
                    return Err(RlError::Policy("linear law has a non-finite coefficient".into()));
                }
                Ok(())
            }
            _ => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-made stepping law (θ_roll, phase).
    fn stepping_law(u0: f64, x_ref: [f64; 2], gains: [f64; 2], ki: f64) -> Policy {
        Policy {
            sim_transitions: 0,
            controller: Controller::Linear { task: Task::Stepping, u0, x_ref: x_ref.into(), gains: gains.into(), ki },
        }
    }

    #[test]
    fn linear_law_and_constant_are_clamped_to_the_task_range() {
        let lin = stepping_law(-0.09, [-0.096, 0.0], [-2.0, 0.0], 0.0);
        let act = |p: &Policy, x: &[f64]| p.act(x, &mut Memory::default());
        assert!((act(&lin, &[-0.096, 0.3]) + 0.09).abs() < 1e-15);
        assert!((act(&lin, &[-0.086, 0.0]) - (-0.09 - 0.02)).abs() < 1e-12);
        assert_eq!(act(&lin, &[1.0, 0.0]), Task::Stepping.u_range().0);
        let c = Policy { sim_transitions: 0, controller: Controller::Constant { task: Task::Walking, u: 9.0 } };
        assert_eq!(act(&c, &[0.0; 3]), Task::Walking.u_range().1);
        let json = serde_json::to_string(&lin).unwrap();
        assert!(json.contains(r#""kind":"linear""#) && !json.contains(r#""ki""#), "{json}");
        assert_eq!(serde_json::from_str::<Policy>(&json).unwrap(), lin);
        let bad = Policy {
            sim_transitions: 0,
            controller: Controller::Linear {
                task: Task::Walking,
                u0: 0.0,
                x_ref: vec![0.0],
                gains: vec![1.0],
                ki: 0.0,
            },
        };
        assert!(bad.validate().unwrap_err().to_string().contains("needs 3 gains"));
    }

    #[test]
    fn a_pi_law_adds_its_gain_times_the_running_error_sum() {
        let pi = stepping_law(-0.04, [-0.1, 0.0], [-1.0, 0.0], -0.5);
        let mut m = Memory::default();
        // Errors 0.01, then 0.02: the sum is 0.01, then 0.03.
        assert!((pi.act(&[-0.09, 0.0], &mut m) - (-0.04 - 0.01 - 0.005)).abs() < 1e-15);
        assert!((pi.act(&[-0.08, 0.0], &mut m) - (-0.04 - 0.02 - 0.015)).abs() < 1e-15);
        assert!((m.error_sum - 0.03).abs() < 1e-15);
        // A new episode starts from a zero sum.
        assert!((pi.act(&[-0.09, 0.0], &mut Memory::default()) - (-0.055)).abs() < 1e-15);
        let json = serde_json::to_string(&pi).unwrap();
        assert!(json.contains(r#""ki":-0.5"#), "{json}");
        assert_eq!(serde_json::from_str::<Policy>(&json).unwrap(), pi);
    }
}
