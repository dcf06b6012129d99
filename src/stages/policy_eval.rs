//! `policy_eval`: a policy (learned or a baseline) or the nominal pattern on
//! the simulator (loop step 4). The deterministic action clamp(μ(x)) on
//! evaluation episodes; metrics over sections 10–40 as the seed reports
//! them (Fig. 13: θ_roll at the section; Fig. 11: walking speed).
//!
//! **Same episodes for every policy.** The episodes (start perturbation,
//! pushes, model variation, measurement noise) are drawn from the pipeline
//! seed and `episode_set` alone, never from the learner seed, so every
//! policy, learned or baseline, of a pipeline faces exactly the same
//! episodes. `tuning` is a disjoint set for choosing settings
//! (`policy_search` uses it for the feedback gains).
//!
//! **Disturbances** (`disturbed = true`, defaults in the parameter docs).
//! Fixed before any learned result under disturbances was looked at, from
//! the nominal pattern and constant actions only (`cargo test --release --lib
//! calibrate_disturbances -- --ignored --nocapture` prints the calibration):
//! under them the nominal pattern does not fall, and a single push moves
//! θ_roll (stepping) or the speed (walking) at the next section by several
//! times the undisturbed error of the best constant action.

use anyhow::Context;

use super::disturbed::{DisturbanceParams, PolicyKind};
use super::stepping_rollouts::read_policy;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::rl::rollout::{evaluate, run_metric, EvalRun};
use crate::rl::task::Task;

crate::stage_params! {
    pub struct PolicyEvalParams {
        ..disturbance: DisturbanceParams;
        /// Task: `stepping` or `walking`.
        task: Task, unit "";
        /// What is evaluated: `nominal` (no policy input), `best_constant`, `feedback`, `pi_feedback` (from policy_search), `model_free`, `model_free_10x` (model_free_train) or `gp_model` (rl_train).
        policy_kind: PolicyKind = PolicyKind::Nominal, unit "";
        /// Learning iteration this evaluates (0 for baselines); copied to the metrics.
        iteration: u32 = 0, unit "";
        /// Evaluation episodes, at least 5.
        episodes: usize = 20, unit "episodes";
        /// `evaluation` (reported) or `tuning` (a disjoint set for choosing settings).
        episode_set: String = "evaluation".to_string(), unit "";
        /// Learner seed of the evaluated policy: a label for the matrix; the episodes do not depend on it.
        seed: u64 = 0, unit "";
        /// Sections per episode.
        sections: usize = 40, unit "sections";
        /// First section of the metric window (1-based, inclusive).
        from: usize = 10, unit "section";
    }
}

/// The base seed of an episode set (`evaluation`, `tuning`): the pipeline seed and the set's name only.
pub(crate) fn episode_set_seed(ctx: &StageCtx, set: &str) -> u64 {
    ctx.stream_seed(&format!("episodes/{set}"))
}

pub(crate) fn check_episode_set(set: &str) -> Result<(), super::params::ParamError> {
    if set == "evaluation" || set == "tuning" {
        Ok(())
    } else {
        Err(super::params::ParamError {
            key: Some("episode_set".into()),
            message: format!("episode_set must be `evaluation` or `tuning`, got `{set}`"),
        })
    }
}

/// The task's metric name.
pub fn metric_name(task: Task) -> &'static str {
    match task {
        Task::Stepping => "mean_abs_roll_error_deg",
        Task::Walking => "mean_speed_mps",
    }
}

/// Per-episode metrics of `runs` over sections `from..=to`.
pub(crate) fn per_episode(task: Task, runs: &[EvalRun], from: usize, to: usize) -> Vec<f64> {
    runs.iter().filter_map(|r| run_metric(task, r, from, to)).collect()
}

pub struct PolicyEval;

impl Stage for PolicyEval {
    const KIND: &'static str = "policy_eval";
    const VERSION: u32 = 2;
    const DOC: &'static str = "runs a policy or baseline (or the nominal pattern) on the simulator, disturbed or not, on episodes shared by every policy; stepping roll error or walking speed over sections 10–40";
    type Params = PolicyEvalParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::optional("policy", "policy JSON (absent: nominal pattern, u = 0)")]
    }
    fn outputs(_: &PolicyEvalParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset(
            "sections",
            "sections.parquet",
            "seed (episode), k (1-based section), roll_deg (stepping, true roll) or speed_m_s (walking), u_rad (applied action)",
        )]
    }
    fn check(p: &PolicyEvalParams) -> Result<(), super::params::ParamError> {
        let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
        p.disturbance.resolve(p.task)?;
        check_episode_set(&p.episode_set)?;
        if p.episodes < 5 {
            return err("episodes", format!("episodes must be at least 5, got {}", p.episodes));
        }
        if p.sections < p.from || p.from == 0 {
            return err("from", format!("from must be in 1..=sections ({}), got {}", p.sections, p.from));
        }
        Ok(())
    }
    fn run(p: &PolicyEvalParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let policy = ctx.input_opt("policy").map(|path| read_policy(path, p.task)).transpose()?;
        match (&policy, p.policy_kind) {
            (None, k) if k != PolicyKind::Nominal => {
                anyhow::bail!("policy_kind = `{}` needs a `policy` input", k.name())
            }
            (Some(_), PolicyKind::Nominal) => {
                anyhow::bail!("policy_kind = `nominal` runs u = 0: remove the `policy` input or name its kind")
            }
            _ => {}
        }
        let disturbance = p.disturbance.get(p.task)?;
        let runs = evaluate(
            p.task,
            policy.as_ref(),
            p.episodes,
            p.sections,
            &disturbance,
            episode_set_seed(ctx, &p.episode_set),
        );
        let (mut seed, mut k, mut v, mut u) = (vec![], vec![], vec![], vec![]);
        for r in &runs {
            for (i, (x, a)) in r.values.iter().zip(&r.actions).enumerate() {
                seed.push(r.seed as i64);
                k.push(i as i64 + 1);
                v.push(*x);
                u.push(*a);
            }
        }
        let (col, unit) = match p.task {
            Task::Stepping => ("roll_deg", "deg"),
            Task::Walking => ("speed_m_s", "m/s"),
        };
        let t = Table::new().i64("seed", "", seed).i64("k", "", k).f64(col, unit, v).f64("u_rad", "rad", u);
        data::write_parquet(ctx.output("sections")?, &t, &ctx.file_meta()).context("writing the per-section table")?;
        let per = per_episode(p.task, &runs, p.from, p.sections);
        let (mean, std) = crate::report::stats::mean_std(&per);
        let name = metric_name(p.task);
        Ok(Metrics::from([
            (name.to_string(), mean),
            (format!("{name}_std"), std),
            (format!("{name}_ci95"), crate::report::stats::t_half_width(&per)),
            ("falls".into(), runs.iter().filter(|r| r.fell).count() as f64),
            ("missed_sways".into(), runs.iter().map(|r| r.missed).sum::<usize>() as f64),
            ("pushes".into(), runs.iter().map(|r| r.pushes).sum::<usize>() as f64),
            ("episodes".into(), runs.len() as f64),
            ("iteration".into(), p.iteration as f64),
            ("disturbed".into(), p.disturbance.disturbed as u8 as f64),
            ("sim_transitions".into(), policy.as_ref().map_or(0, |p| p.sim_transitions) as f64),
        ]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::stepping_rollouts::tests::ctx;

    fn params(task: Task, episodes: usize, sections: usize) -> PolicyEvalParams {
        PolicyEvalParams {
            disturbance: DisturbanceParams::undisturbed(),
            task,
            policy_kind: PolicyKind::Nominal,
            iteration: 0,
            episodes,
            episode_set: "evaluation".into(),
            seed: 0,
            sections,
            from: 10,
        }
    }

    #[test]
    fn nominal_stepping_is_off_target_and_sections_table_is_complete() {
        let dir = tempfile::tempdir().unwrap();
        let p = params(Task::Stepping, 5, 12);
        let c = ctx(dir.path(), "policy_eval", &[], &["sections"]);
        let m = PolicyEval::run(&p, &c).unwrap();
        assert!(m["mean_abs_roll_error_deg"] >= 1.0, "{m:?}");
        assert_eq!(m["falls"], 0.0);
        let path = c.output("sections").unwrap();
        let df = data::read_table(path).unwrap();
        assert_eq!(df.height(), 5 * 12);
        let roll = data::column_f64(&df, "roll_deg", path).unwrap();
        assert!(roll.iter().all(|r| (-8.0..-2.0).contains(r)), "{roll:?}");
    }

    #[test]
    fn fewer_than_five_seeds_is_rejected() {
        let p = params(Task::Walking, 3, 40);
        let e = PolicyEval::check(&p).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("episodes"));
    }
}
