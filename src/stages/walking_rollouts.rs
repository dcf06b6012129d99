//! `walking_rollouts`: exploration data for the walking GP. R rollouts × K
//! steps (section φ = kπ) of the sagittal-plane simulator; same table layout
//! as `stepping_rollouts` with the walking state, plus `next_progress_m`
//! (a GP target for the reward) and `meta_speed_m_s`.

use super::stepping_rollouts::{check_rollout_params, run_task, RolloutParams};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::rl::task::Task;

pub struct WalkingRollouts;

impl Stage for WalkingRollouts {
    const KIND: &'static str = "walking_rollouts";
    const VERSION: u32 = 2;
    const DOC: &'static str = "sagittal-plane walking transitions once per step (nominal pattern A0w = 0.02 rad, or a policy, plus exploration noise)";
    type Params = RolloutParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::optional("policy", "policy JSON (absent: nominal pattern)")]
    }
    fn outputs(_: &RolloutParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset(
            "data",
            "transitions.parquet",
            "one row per transition: meta_rollout, meta_k, pitch_rad, pitch_rate_rad_s, velocity_m_s, u_rad, next_*, next_progress_m, meta_speed_m_s, reward, fell, meta_missed",
        )]
    }
    fn check(p: &RolloutParams) -> Result<(), super::params::ParamError> {
        check_rollout_params(Task::Walking, p)
    }
    fn run(p: &RolloutParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        run_task(Task::Walking, p, ctx)
    }
}
