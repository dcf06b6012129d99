//! `policy_eval`: a policy (or the nominal pattern) on the simulator (loop
//! step 4). The deterministic action clamp(μ(x)) from per-seed perturbed
//! starts; metrics over sections 10–40 as the seed reports them (Fig. 13:
//! θ_roll at the section; Fig. 11: walking speed).

use anyhow::Context;

use super::stepping_rollouts::read_policy;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::rl::rollout::{evaluate, run_metric};
use crate::rl::task::Task;

crate::stage_params! {
    pub struct PolicyEvalParams {
        /// Task: `stepping` or `walking`.
        task: Task, unit "";
        /// Learning iteration this evaluates (0 = nominal pattern); informational, copied to the metrics.
        iteration: u32 = 0, unit "";
        /// Evaluation seeds (start perturbations), at least 5.
        seeds: usize = 5, unit "seeds";
        /// Base seed of the start perturbations, mixed with the pipeline seed (a matrix
        /// over `seed` pairs each evaluation with the learner of the same seed).
        seed: u64 = 0, unit "";
        /// Sections per run.
        sections: usize = 40, unit "sections";
        /// First section of the metric window (1-based, inclusive).
        from: usize = 10, unit "section";
    }
}

pub struct PolicyEval;

impl Stage for PolicyEval {
    const KIND: &'static str = "policy_eval";
    const VERSION: u32 = 1;
    const DOC: &'static str = "runs the deterministic policy (or nominal pattern) on the simulator; stepping roll error or walking speed over sections 10–40";
    type Params = PolicyEvalParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::optional("policy", "policy JSON from rl_train (absent: nominal pattern, u = 0)")]
    }
    fn outputs(_: &PolicyEvalParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset(
            "sections",
            "sections.parquet",
            "seed, k (1-based section), roll_deg (stepping) or speed_m_s (walking)",
        )]
    }
    fn check(p: &PolicyEvalParams) -> Result<(), super::params::ParamError> {
        let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
        if p.seeds < 5 {
            return err("seeds", format!("seeds must be at least 5, got {}", p.seeds));
        }
        if p.sections < p.from || p.from == 0 {
            return err("from", format!("from must be in 1..=sections ({}), got {}", p.sections, p.from));
        }
        Ok(())
    }
    fn run(p: &PolicyEvalParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let policy = ctx.input_opt("policy").map(|path| read_policy(path, p.task)).transpose()?;
        let runs =
            evaluate(p.task, policy.as_ref(), p.seeds, p.sections, ctx.stream_seed(&format!("policy_eval/{}", p.seed)));
        let (mut seed, mut k, mut v) = (vec![], vec![], vec![]);
        for r in &runs {
            for (i, x) in r.values.iter().enumerate() {
                seed.push(r.seed as i64);
                k.push(i as i64 + 1);
                v.push(*x);
            }
        }
        let (col, unit) = match p.task {
            Task::Stepping => ("roll_deg", "deg"),
            Task::Walking => ("speed_m_s", "m/s"),
        };
        let t = Table::new().i64("seed", "", seed).i64("k", "", k).f64(col, unit, v);
        data::write_parquet(ctx.output("sections")?, &t, &ctx.file_meta()).context("writing the per-section table")?;
        let per: Vec<f64> = runs.iter().filter_map(|r| run_metric(p.task, r, p.from, p.sections)).collect();
        let (mean, std) = crate::report::stats::mean_std(&per);
        let name = match p.task {
            Task::Stepping => "mean_abs_roll_error_deg",
            Task::Walking => "mean_speed_mps",
        };
        Ok(Metrics::from([
            (name.to_string(), mean),
            (format!("{name}_std"), std),
            ("falls".into(), runs.iter().filter(|r| r.fell).count() as f64),
            ("missed_sways".into(), runs.iter().map(|r| r.missed).sum::<usize>() as f64),
            ("iteration".into(), p.iteration as f64),
        ]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::stepping_rollouts::tests::ctx;

    #[test]
    fn nominal_stepping_is_off_target_and_sections_table_is_complete() {
        let dir = tempfile::tempdir().unwrap();
        let p = PolicyEvalParams { task: Task::Stepping, iteration: 0, seeds: 5, seed: 0, sections: 12, from: 10 };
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
        let p = PolicyEvalParams { task: Task::Walking, iteration: 0, seeds: 3, seed: 0, sections: 40, from: 10 };
        let e = PolicyEval::check(&p).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("seeds"));
    }
}
