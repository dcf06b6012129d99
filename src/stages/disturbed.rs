//! Parameters shared by every stage that runs the stepping or walking
//! simulator (rollouts, evaluations, baselines, model-free learners): the
//! disturbances ([`crate::rl::disturbance`]) and the policy kinds of the
//! learning study.

use serde::{Deserialize, Serialize};

use super::params::ParamError;
use crate::rl::disturbance::Disturbance;
use crate::rl::task::Task;

crate::stage_params! {
    pub struct DisturbanceParams {
        /// Run under disturbances: pushes at random sections, noise on the measured state, trunk mass and friction drawn per episode; the task's default ranges (stepping: a lateral push of 0.04–0.08 m/s at 25 % of the sections, θ_roll noise 0.05°, phase noise 0.01 rad; walking: a fore-aft push of 0.03–0.06 m/s at 25 % of the sections, noise 0.005 rad, 0.02 rad/s, 0.005 m/s; both: trunk mass ×0.85–1.15, friction 0.6–1.2) unless overridden below.
        disturbed: bool = false, unit "";
        /// Probability that a section starts with a push (default: the task's).
        push_prob: Option<f64> = None, unit "1";
        /// Smallest push (default: the task's).
        push_min_m_s: Option<f64> = None, unit "m/s";
        /// Largest push (default: the task's).
        push_max_m_s: Option<f64> = None, unit "m/s";
        /// Multiplies the task's measurement-noise standard deviations.
        noise_scale: f64 = 1.0, unit "1";
        /// Trunk mass varies by ± this fraction (default 0.15).
        mass_spread: Option<f64> = None, unit "1";
        /// Lowest friction coefficient (default 0.6).
        friction_min: Option<f64> = None, unit "1";
        /// Highest friction coefficient (default 1.2).
        friction_max: Option<f64> = None, unit "1";
    }
}

impl DisturbanceParams {
    /// `disturbed = false` and nothing else set (the defaults).
    pub fn undisturbed() -> Self {
        <Self as super::params::Params>::from_raw(&Default::default()).expect("defaults bind")
    }

    /// [`Self::resolve`] for a stage's `run` (already checked by `check`).
    pub fn get(&self, task: Task) -> anyhow::Result<Disturbance> {
        self.resolve(task).map_err(|e| anyhow::anyhow!("{}", e.message))
    }

    /// The disturbance these parameters describe for `task` (none unless `disturbed`).
    pub fn resolve(&self, task: Task) -> Result<Disturbance, ParamError> {
        if !self.disturbed {
            let set = self.push_prob.is_some()
                || self.push_min_m_s.is_some()
                || self.push_max_m_s.is_some()
                || self.mass_spread.is_some()
                || self.friction_min.is_some()
                || self.friction_max.is_some()
                || self.noise_scale != 1.0;
            if set {
                return Err(ParamError {
                    key: Some("disturbed".into()),
                    message: "disturbance ranges are set but `disturbed` is false; add `disturbed = true`".into(),
                });
            }
            return Ok(Disturbance::none(task));
        }
        let base = Disturbance::for_task(task);
        let mass_scale = self.mass_spread.map_or(base.mass_scale, |s| (1.0 - s, 1.0 + s));
        let d = Disturbance {
            push_prob: self.push_prob.unwrap_or(base.push_prob),
            push_m_s: (self.push_min_m_s.unwrap_or(base.push_m_s.0), self.push_max_m_s.unwrap_or(base.push_m_s.1)),
            obs_noise: base.obs_noise.iter().map(|s| s * self.noise_scale).collect(),
            mass_scale,
            friction: (self.friction_min.unwrap_or(base.friction.0), self.friction_max.unwrap_or(base.friction.1)),
        };
        d.validate(task).map_err(|message| ParamError { key: Some("disturbed".into()), message })?;
        Ok(d)
    }
}

/// Which policy an evaluation runs (the study's names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyKind {
    /// The nominal pattern, u = 0 (no policy input).
    Nominal,
    /// The best constant action of a `policy_search` grid.
    BestConstant,
    /// A hand-designed linear feedback law (`policy_search`).
    Feedback,
    /// That law plus an integral term on the roll error (`policy_search`, stepping).
    PiFeedback,
    /// Actor-critic on the simulator with the GP learner's budget (`model_free_train`).
    ModelFree,
    /// Actor-critic on the simulator with 10× the GP learner's budget.
    #[serde(rename = "model_free_10x")]
    ModelFree10x,
    /// Actor-critic on the GP model (`rl_train`).
    GpModel,
}

impl PolicyKind {
    pub fn name(&self) -> &'static str {
        match self {
            PolicyKind::Nominal => "nominal",
            PolicyKind::BestConstant => "best_constant",
            PolicyKind::Feedback => "feedback",
            PolicyKind::PiFeedback => "pi_feedback",
            PolicyKind::ModelFree => "model_free",
            PolicyKind::ModelFree10x => "model_free_10x",
            PolicyKind::GpModel => "gp_model",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::params::Params;

    fn raw(pairs: &[(&str, toml::Value)]) -> crate::pipeline::params::RawParams {
        pairs.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
    }

    #[test]
    fn defaults_and_overrides_resolve_per_task() {
        let p = DisturbanceParams::from_raw(&raw(&[])).unwrap();
        assert_eq!(p.resolve(Task::Walking).unwrap(), Disturbance::none(Task::Walking));
        let p = DisturbanceParams::from_raw(&raw(&[("disturbed", true.into())])).unwrap();
        assert_eq!(p.resolve(Task::Stepping).unwrap(), Disturbance::for_task(Task::Stepping));
        let p = DisturbanceParams::from_raw(&raw(&[
            ("disturbed", true.into()),
            ("push_prob", 0.5.into()),
            ("mass_spread", 0.0.into()),
            ("noise_scale", 0.0.into()),
        ]))
        .unwrap();
        let d = p.resolve(Task::Walking).unwrap();
        assert_eq!((d.push_prob, d.mass_scale, d.obs_noise.clone()), (0.5, (1.0, 1.0), vec![0.0; 3]));
        let p = DisturbanceParams::from_raw(&raw(&[("push_prob", 0.5.into())])).unwrap();
        assert!(p.resolve(Task::Walking).unwrap_err().message.contains("`disturbed` is false"));
        let p = DisturbanceParams::from_raw(&raw(&[("disturbed", true.into()), ("friction_min", 2.0.into())])).unwrap();
        assert!(p.resolve(Task::Walking).unwrap_err().message.contains("friction"));
    }
}
