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
    /// u(k) = u0 + Σ_i gains_i (x_i − x_ref_i) over the task's state columns.
    Linear { task: Task, u0: f64, x_ref: Vec<f64>, gains: Vec<f64> },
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

    /// The deterministic action at a full task state, clamped to the task's (or the actor's) range.
    pub fn mean_action(&self, x: &[f64]) -> f64 {
        let (lo, hi) = self.task().u_range();
        match &self.controller {
            Controller::ActorCritic(p) => p.mean_action(x),
            Controller::Constant { u, .. } => u.clamp(lo, hi),
            Controller::Linear { u0, x_ref, gains, .. } => {
                let du: f64 = gains.iter().zip(x_ref).zip(x).map(|((g, r), v)| g * (v - r)).sum();
                (u0 + du).clamp(lo, hi)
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
            Controller::Linear { x_ref, gains, u0, .. } => {
                if x_ref.len() != dims || gains.len() != dims {
                    return Err(RlError::Policy(format!(
                        "linear law needs {dims} gains and reference values, has {} and {}",
                        gains.len(),
                        x_ref.len()
                    )));
                }
                if !u0.is_finite() || gains.iter().chain(x_ref).any(|v| !v.is_finite()) {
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

    #[test]
    fn linear_law_and_constant_are_clamped_to_the_task_range() {
        let lin = Policy {
            sim_transitions: 0,
            controller: Controller::Linear {
                task: Task::Stepping,
                u0: -0.09,
                x_ref: vec![-0.096, 0.0],
                gains: vec![-2.0, 0.0],
            },
        };
        assert!((lin.mean_action(&[-0.096, 0.3]) + 0.09).abs() < 1e-15);
        assert!((lin.mean_action(&[-0.086, 0.0]) - (-0.09 - 0.02)).abs() < 1e-12);
        assert_eq!(lin.mean_action(&[1.0, 0.0]), Task::Stepping.u_range().0);
        let c = Policy { sim_transitions: 0, controller: Controller::Constant { task: Task::Walking, u: 9.0 } };
        assert_eq!(c.mean_action(&[0.0; 3]), Task::Walking.u_range().1);
        let json = serde_json::to_string(&lin).unwrap();
        assert!(json.contains(r#""kind":"linear""#), "{json}");
        assert_eq!(serde_json::from_str::<Policy>(&json).unwrap(), lin);
        let bad = Policy {
            sim_transitions: 0,
            controller: Controller::Linear { task: Task::Walking, u0: 0.0, x_ref: vec![0.0], gains: vec![1.0] },
        };
        assert!(bad.validate().unwrap_err().to_string().contains("needs 3 gains"));
    }
}
