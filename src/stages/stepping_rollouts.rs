//! `stepping_rollouts`: exploration data for the stepping GP (seed 000 loop
//! step 1). R rollouts × K Poincaré sections of the frontal-plane simulator
//! under the nominal pattern plus seeded exploration noise, or under a
//! learned policy plus noise; one row per transition (x(k), u(k)) → x(k+1).

use anyhow::Context;

use super::disturbed::DisturbanceParams;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::rl::controller::Policy;
use crate::rl::rollout::{run_rollouts, Noise, Transition};
use crate::rl::task::{Task, ACTION};

crate::stage_params! {
    pub struct RolloutParams {
        ..disturbance: DisturbanceParams;
        /// Number of independent rollouts (each its own start perturbation and noise stream).
        rollouts: usize = 5, unit "rollouts";
        /// Poincaré sections per rollout.
        sections: usize = 40, unit "sections";
        /// `auto` (uniform over the task's safe range without a policy, policy mean + Gaussian with one), `uniform` or `gaussian`.
        noise: Noise = Noise::Auto, unit "";
        /// Standard deviation of Gaussian exploration noise on u.
        noise_std: f64 = 0.03, unit "rad";
        /// Seed of the start perturbations, disturbances and noise, mixed with the pipeline
        /// seed (a matrix over `seed` repeats a learning chain per learner seed).
        seed: u64 = 0, unit "";
        /// Learning iteration whose data these are: each iteration has its own episodes and noise stream.
        iteration: u32 = 1, unit "";
    }
}

pub(crate) fn check_rollout_params(task: Task, p: &RolloutParams) -> Result<(), super::params::ParamError> {
    p.disturbance.resolve(task)?;
    let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
    if p.rollouts == 0 {
        return err("rollouts", "rollouts must be at least 1".into());
    }
    if p.sections == 0 {
        return err("sections", "sections must be at least 1".into());
    }
    if !(p.noise_std >= 0.0 && p.noise_std.is_finite()) {
        return err("noise_std", format!("noise_std must be a finite number ≥ 0, got {}", p.noise_std));
    }
    Ok(())
}

/// Reads a policy JSON (from `rl_train`, `model_free_train` or `policy_search`) and checks it is for `task`.
pub(crate) fn read_policy(path: &std::path::Path, task: Task) -> anyhow::Result<Policy> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading policy {}", path.display()))?;
    let p: Policy = serde_json::from_str(&text).with_context(|| {
        format!("{}: not a policy JSON from rl_train, model_free_train or policy_search", path.display())
    })?;
    p.validate().with_context(|| format!("{}: invalid policy", path.display()))?;
    if p.task() != task {
        anyhow::bail!("{}: policy is for task `{}`, expected `{}`", path.display(), p.task().name(), task.name());
    }
    Ok(p)
}

/// Writes a policy JSON to output `policy`.
pub(crate) fn write_policy(ctx: &StageCtx, policy: &Policy) -> anyhow::Result<()> {
    let json = serde_json::to_string_pretty(policy).context("serialising the policy")?;
    let out = ctx.output("policy")?;
    std::fs::write(out, json).with_context(|| format!("writing {}", out.display()))
}

/// The transitions table: `meta_rollout`, `meta_k`, state columns, `u_rad`,
/// `next_<state>`, (walking: `next_progress_m`, `meta_speed_m_s`), `reward`,
/// `fell`, `meta_missed`.
pub(crate) fn transitions_table(task: Task, rows: &[Transition]) -> Table {
    let mut t = Table::new().i64("meta_rollout", "", rows.iter().map(|r| r.rollout as i64).collect()).i64(
        "meta_k",
        "",
        rows.iter().map(|r| r.k as i64).collect(),
    );
    for (i, (name, unit)) in task.state_columns().iter().enumerate() {
        t = t.f64(name, unit, rows.iter().map(|r| r.x[i]).collect());
    }
    t = t.f64(ACTION, "rad", rows.iter().map(|r| r.u).collect());
    for (i, (name, unit)) in task.state_columns().iter().enumerate() {
        t = t.f64(&format!("next_{name}"), unit, rows.iter().map(|r| r.step.next[i]).collect());
    }
    if task == Task::Walking {
        t = t.f64("next_progress_m", "m", rows.iter().map(|r| r.step.progress).collect());
        t = t.f64("meta_speed_m_s", "m/s", rows.iter().map(|r| r.step.speed).collect());
    }
    t.f64("reward", "1", rows.iter().map(|r| r.step.reward).collect())
        .bool("fell", rows.iter().map(|r| r.step.fell).collect())
        .bool("meta_missed", rows.iter().map(|r| r.step.missed).collect())
}

pub(crate) fn run_task(task: Task, p: &RolloutParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
    let policy = ctx.input_opt("policy").map(|path| read_policy(path, task)).transpose()?;
    let disturbance = p.disturbance.get(task)?;
    let pb = ctx.progress((p.rollouts * p.sections) as u64, "sections");
    let tick = || pb.inc(1);
    let rows = run_rollouts(
        task,
        p.rollouts,
        p.sections,
        policy.as_ref(),
        p.noise,
        p.noise_std,
        &disturbance,
        ctx.stream_seed(&format!("rollouts/{}/{}", p.seed, p.iteration)),
        &tick,
    );
    pb.finish_and_clear();
    let t = transitions_table(task, &rows);
    data::write_parquet(ctx.output("data")?, &t, &ctx.file_meta()).context("writing the transitions table")?;
    let falls = rows.iter().filter(|r| r.step.fell).count();
    let missed = rows.iter().filter(|r| r.step.missed).count();
    let mean_reward = rows.iter().map(|r| r.step.reward).sum::<f64>() / rows.len().max(1) as f64;
    Ok(Metrics::from([
        ("transitions".into(), rows.len() as f64),
        ("falls".into(), falls as f64),
        ("missed_sways".into(), missed as f64),
        ("mean_reward".into(), mean_reward),
    ]))
}

pub struct SteppingRollouts;

impl Stage for SteppingRollouts {
    const KIND: &'static str = "stepping_rollouts";
    const VERSION: u32 = 2;
    const DOC: &'static str = "frontal-plane stepping transitions at the Poincaré section θ̇_roll = 0 (nominal pattern or a policy, plus exploration noise)";
    type Params = RolloutParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::optional("policy", "policy JSON (absent: nominal pattern)")]
    }
    fn outputs(_: &RolloutParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset(
            "data",
            "transitions.parquet",
            "one row per transition (states as measured): meta_rollout, meta_k, roll_rad, phase_rad, u_rad, next_roll_rad, next_phase_rad, reward, fell, meta_missed",
        )]
    }
    fn check(p: &RolloutParams) -> Result<(), super::params::ParamError> {
        check_rollout_params(Task::Stepping, p)
    }
    fn run(p: &RolloutParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        run_task(Task::Stepping, p, ctx)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::path::PathBuf;

    pub(crate) fn ctx(
        dir: &std::path::Path,
        kind: &'static str,
        inputs: &[(&str, PathBuf)],
        outputs: &[&str],
    ) -> StageCtx {
        StageCtx {
            stage: kind.to_string(),
            kind,
            version: 1,
            seed: 2007,
            pipeline: "test".into(),
            workspace: dir.to_path_buf(),
            fingerprint: "f".into(),
            params_json: serde_json::json!({}),
            inputs: inputs.iter().map(|(k, p)| (k.to_string(), vec![p.clone()])).collect::<BTreeMap<_, _>>(),
            input_stages: inputs.iter().map(|(k, _)| (k.to_string(), vec![format!("upstream_{k}")])).collect(),
            outputs: outputs.iter().map(|o| (o.to_string(), dir.join(format!("{o}.out")))).collect(),
            show_progress: false,
        }
    }

    #[test]
    fn stepping_rollouts_write_the_documented_columns() {
        let dir = tempfile::tempdir().unwrap();
        let p = RolloutParams {
            disturbance: DisturbanceParams::undisturbed(),
            rollouts: 2,
            sections: 4,
            noise: Noise::Auto,
            noise_std: 0.03,
            seed: 0,
            iteration: 1,
        };
        let c = ctx(dir.path(), "stepping_rollouts", &[], &["data"]);
        let m = SteppingRollouts::run(&p, &c).unwrap();
        assert_eq!(m["transitions"], 8.0);
        let path = c.output("data").unwrap();
        let df = data::read_table(path).unwrap();
        let names: Vec<String> = df.column_names().iter().map(|s| s.to_string()).collect();
        for col in [
            "meta_rollout",
            "meta_k",
            "roll_rad",
            "phase_rad",
            "u_rad",
            "next_roll_rad",
            "next_phase_rad",
            "reward",
            "fell",
            "meta_missed",
        ] {
            assert!(names.contains(&col.to_string()), "missing {col} in {names:?}");
        }
        let u = data::column_f64(&df, "u_rad", path).unwrap();
        assert!(u.iter().all(|u| (-0.15..=0.0).contains(u)), "uniform exploration stays in the safe range: {u:?}");
        // next state of row k is the state of row k + 1 within a rollout.
        let r = data::column_f64(&df, "roll_rad", path).unwrap();
        let nr = data::column_f64(&df, "next_roll_rad", path).unwrap();
        assert_eq!(nr[0], r[1]);
    }

    #[test]
    fn policy_file_for_the_wrong_task_is_rejected() {
        use crate::rl::actor_critic::AcParams;
        use crate::rl::ngnet::NgNet;
        use crate::rl::policy::GaussianPolicy;
        let net = NgNet::new(vec![0.0], vec![1.0], 3);
        let pf = Policy {
            sim_transitions: 200,
            controller: crate::rl::controller::Controller::ActorCritic(crate::rl::actor_critic::PolicyFile {
                task: Task::Walking,
                state_names: vec!["velocity_m_s".into()],
                policy: GaussianPolicy::new(net.len(), 0, 0.03),
                critic: vec![0.0; 3],
                net,
                u_range: (0.0, 0.18),
                params: AcParams::for_task(Task::Walking),
                integral: None,
            }),
        };
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.json");
        std::fs::write(&path, serde_json::to_string(&pf).unwrap()).unwrap();
        assert!(read_policy(&path, Task::Walking).is_ok());
        let err = format!("{:#}", read_policy(&path, Task::Stepping).unwrap_err());
        assert!(err.contains("for task `walking`, expected `stepping`"), "{err}");
    }
}
