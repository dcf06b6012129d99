//! `rl_train`: the actor-critic of seed 000 section V run on the learned GP
//! model (loop step 3). Start states and the NGnet grid range come from the
//! transitions table; x(k+1) is sampled from the GP's predictive
//! distribution. Writes the policy (JSON) and the learning curve.

use anyhow::Context;

use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::rl::actor_critic::{train, AcParams, EpisodeStat, PolicyFile};
use crate::rl::model::{load_model, TransitionModel};
use crate::rl::task::{ModelEnv, Task, ACTION};

crate::stage_params! {
    pub struct RlTrainParams {
        /// Task: `stepping` or `walking`.
        task: Task, unit "";
        /// Discount factor γ (default 0.9 stepping, 0.95 walking); the trace decay η equals γ.
        gamma: Option<f64> = None, unit "1";
        /// Critic learning rate α (eq. 18).
        alpha: f64 = 0.2, unit "1";
        /// Actor learning rate β (eq. 20; default 0.02 stepping, 0.002 walking, whose rewards are ~100× larger).
        beta: Option<f64> = None, unit "1";
        /// Upper bound of the policy standard deviation σ.
        sigma_max: f64 = 0.03, unit "rad";
        /// Training episodes on the model.
        episodes: usize = 1000, unit "episodes";
        /// Sections per episode.
        sections: usize = 40, unit "sections";
        /// NGnet centres per state dimension, a grid over the data range (default 5 stepping, 4 walking).
        grid: Option<usize> = None, unit "centres";
        /// A sampled state beyond the data range by this fraction of its width ends the episode as a fall.
        margin: f64 = 0.25, unit "1";
        /// Reward for leaving the data box on the model (default: stepping −(5°)²/(1 − 0.9) ≈ −0.076 rad², walking −1).
        exit_reward: Option<f64> = None, unit "1";
        /// Return the actor weights averaged over this fraction of the last episodes (Polyak–Ruppert; 0 = the last iterate, as in the seed; default 0.5 stepping, 0 walking).
        average_last: Option<f64> = None, unit "1";
        /// Seed of the learner's random streams (mixed with the pipeline seed).
        seed: u64 = 0, unit "";
    }
}

pub struct RlTrain;

/// Start states (rows of the table, policy-state order) and their range.
pub(crate) fn start_states(path: &std::path::Path, names: &[String]) -> anyhow::Result<Vec<Vec<f64>>> {
    let df = data::read_table(path)?;
    let fell = if df.has_column("fell") { data::column_f64(&df, "fell", path)? } else { vec![0.0; df.height()] };
    let cols: Vec<Vec<f64>> = names.iter().map(|n| data::column_f64(&df, n, path)).collect::<Result<_, _>>()?;
    let rows: Vec<Vec<f64>> =
        (0..df.height()).filter(|&i| fell[i] == 0.0).map(|i| cols.iter().map(|c| c[i]).collect()).collect();
    if rows.is_empty() {
        anyhow::bail!("{}: no transitions without a fall to start episodes from", path.display());
    }
    Ok(rows)
}

pub(crate) fn train_on(
    model: &dyn TransitionModel,
    data_path: &std::path::Path,
    p: &RlTrainParams,
    seed: u64,
    tick: impl FnMut(usize),
) -> anyhow::Result<(PolicyFile, Vec<EpisodeStat>)> {
    let (names, _) = ModelEnv::state_features(model, p.task)?;
    let starts = start_states(data_path, &names)?;
    let dims = names.len();
    let lo: Vec<f64> = (0..dims).map(|d| starts.iter().map(|s| s[d]).fold(f64::INFINITY, f64::min)).collect();
    let hi: Vec<f64> = (0..dims).map(|d| starts.iter().map(|s| s[d]).fold(f64::NEG_INFINITY, f64::max)).collect();
    let df = data::read_table(data_path)?;
    let u = data::column_f64(&df, ACTION, data_path)?;
    let (t_lo, t_hi) = p.task.u_range();
    let u_lo = u.iter().cloned().fold(f64::INFINITY, f64::min).max(t_lo);
    let u_hi = u.iter().cloned().fold(f64::NEG_INFINITY, f64::max).min(t_hi);
    if !(u_lo <= u_hi) {
        anyhow::bail!(
            "{}: column `{ACTION}` has no values inside the task's action range [{t_lo}, {t_hi}]",
            data_path.display()
        );
    }
    let exit = p.exit_reward.unwrap_or(p.task.model_exit_reward());
    let env = ModelEnv::new(model, p.task, lo, hi, p.margin, (u_lo, u_hi), exit)?;
    let ac = AcParams {
        gamma: p.gamma.unwrap_or(p.task.default_gamma()),
        alpha: p.alpha,
        beta: p.beta.unwrap_or(p.task.default_beta()),
        sigma_max: p.sigma_max,
        episodes: p.episodes,
        sections: p.sections,
        grid: p.grid.unwrap_or(p.task.default_grid()),
        seed,
        average_last: p.average_last.unwrap_or(p.task.default_average_last()),
    };
    Ok(train(&env, &starts, &ac, tick)?)
}

pub(crate) fn curve_table(curve: &[EpisodeStat]) -> Table {
    Table::new()
        .i64("episode", "", curve.iter().map(|c| c.episode as i64).collect())
        .f64("return", "1", curve.iter().map(|c| c.ret).collect())
        .f64("discounted_return", "1", curve.iter().map(|c| c.discounted).collect())
        .i64("sections", "", curve.iter().map(|c| c.sections as i64).collect())
        .bool("terminated", curve.iter().map(|c| c.terminated).collect())
        .f64("mean_abs_td", "1", curve.iter().map(|c| c.mean_abs_td).collect())
}

impl Stage for RlTrain {
    const KIND: &'static str = "rl_train";
    const VERSION: u32 = 1;
    const DOC: &'static str =
        "actor-critic (NGnet critic, TD(0), Gaussian policy, eligibility traces) on a GP transition model";
    type Params = RlTrainParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::one(
                "model",
                "GP JSON from gpr_train (features: state columns and u_rad; targets: next_<state>)",
            ),
            InputDecl::one("data", "transitions table: start states and the NGnet range"),
        ]
    }
    fn outputs(_: &RlTrainParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset("policy", "policy.json", "the learned policy (NGnet, w_mu, w_sigma, critic, settings)"),
            OutputDecl::dataset(
                "curve",
                "curve.parquet",
                "learning curve: episode, return, discounted_return, sections, terminated, mean_abs_td",
            ),
        ]
    }
    fn check(p: &RlTrainParams) -> Result<(), super::params::ParamError> {
        let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
        if let Some(g) = p.gamma {
            if !(0.0..1.0).contains(&g) {
                return err("gamma", format!("gamma must be in [0, 1), got {g}"));
            }
        }
        for (k, v) in [("alpha", p.alpha), ("beta", p.beta.unwrap_or(1.0)), ("sigma_max", p.sigma_max)] {
            if !(v > 0.0 && v.is_finite()) {
                return err(k, format!("{k} must be a finite number > 0, got {v}"));
            }
        }
        if p.episodes == 0 || p.sections == 0 || p.grid == Some(0) {
            return err("episodes", "episodes, sections and grid must be at least 1".into());
        }
        if let Some(a) = p.average_last {
            if !(0.0..=1.0).contains(&a) {
                return err("average_last", format!("average_last must be in [0, 1], got {a}"));
            }
        }
        if !(p.margin >= 0.0) {
            return err("margin", format!("margin must be ≥ 0, got {}", p.margin));
        }
        Ok(())
    }
    fn run(p: &RlTrainParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let model = load_model(ctx.input("model")?)?;
        let pb = ctx.progress(p.episodes as u64, "episodes");
        let seed = crate::seed::derive_seed(ctx.seed, &format!("rl_train/{}", p.seed));
        let (policy, curve) = train_on(model.as_ref(), ctx.input("data")?, p, seed, |_| pb.inc(1))?;
        pb.finish_and_clear();
        let json = serde_json::to_string_pretty(&policy).context("serialising the policy")?;
        let out = ctx.output("policy")?;
        std::fs::write(out, json).with_context(|| format!("writing {}", out.display()))?;
        data::write_parquet(ctx.output("curve")?, &curve_table(&curve), &ctx.file_meta())
            .context("writing the learning curve")?;
        let tail = &curve[curve.len().saturating_sub(100)..];
        let head = &curve[..curve.len().min(100)];
        let mean = |c: &[EpisodeStat]| c.iter().map(|e| e.ret).sum::<f64>() / c.len().max(1) as f64;
        Ok(Metrics::from([
            ("return_first100".into(), mean(head)),
            ("return_last100".into(), mean(tail)),
            ("terminated_episodes".into(), curve.iter().filter(|c| c.terminated).count() as f64),
            ("basis_functions".into(), policy.net.len() as f64),
        ]))
    }
}
