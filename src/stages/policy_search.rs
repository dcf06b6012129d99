//! `policy_search`: the hand-made baselines of the learning study, found by
//! grid search on the simulator.
//!
//! - `best_constant`: u(k) = u for every state. A coarse grid over the
//!   task's action range (`u_step`), then a grid four times finer around
//!   the best coarse value. Stepping: the smallest mean |θ_roll − θ_d|
//!   among the actions that never fall; walking: the fastest action that
//!   never falls. Searched by default on the `evaluation` episodes (the
//!   first `episodes` of them; `policy_eval` reports 20), i.e. the best
//!   constant in hindsight on the episodes it is reported on: no constant
//!   action does better on the searched ones, to the grid's resolution
//!   (v2's 0.02 rad grid missed the better of stepping's two basins: on the
//!   10 searched episodes 0.327° at −0.09 rad against 0.215° at −0.0375 rad,
//!   on the 20 reported 0.338° against 0.304°; the GP model's fixed points
//!   showed the second basin) (the study's definition for
//!   walking: "the fastest constant action that never falls in the
//!   evaluation episodes").
//! - `feedback`: a hand-designed linear law on the section state,
//!   u = u0 + Σ_i k_i (x_i − x_ref,i). Stepping: x_ref = (θ_d, 0), so the
//!   law pushes θ_roll back to its target (k_roll < 0: a roll further out
//!   than θ_d gets a smaller hip amplitude); walking: x_ref = the mean
//!   measured state under the best constant, and the law trades speed for
//!   stability (slow down when pitching or moving faster than usual). u0 is
//!   the best constant (input `constant` — in the paper pipeline the one
//!   chosen on the evaluation episodes, which favours this baseline — or
//!   searched again on this stage's episodes) plus `u0_offsets`; gains
//!   from the small grids `gains_<state>`. Searched by default on the
//!   `tuning` episodes, disjoint from the evaluation.
//! - `pi_feedback` (stepping): the same law plus an integral term,
//!   u += k_I Σ_{j ≤ k} (θ_roll(j) − θ_d), gains from the grids `gains_1`
//!   and `gains_integral`. It is the hand-made baseline for learners with
//!   memory (`rl_train` with `integral`): a law on the section state
//!   alone can only partly cancel disturbances that last a whole episode
//!   (trunk mass, friction), the sum of the error cancels them.
//!
//! Both write a policy JSON (sim_transitions 0: hand-made) and the table of
//! every candidate's score; the metric `search_transitions` counts the
//! simulator transitions the search ran to find the policy.

use anyhow::Context;

use super::disturbed::{DisturbanceParams, PolicyKind};
use super::policy_eval::{check_episode_set, episode_set_seed, per_episode};
use super::stepping_rollouts::write_policy;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::rl::controller::{Controller, Memory, Policy};
use crate::rl::disturbance::Disturbance;
use crate::rl::rollout::evaluate_with;
use crate::rl::task::Task;
use crate::sim::stepping::SteppingConfig;

crate::stage_params! {
    pub struct PolicySearchParams {
        ..disturbance: DisturbanceParams;
        /// Task: `stepping` or `walking`.
        task: Task, unit "";
        /// `best_constant` or `feedback`.
        policy_kind: PolicyKind, unit "";
        /// Episodes each candidate runs.
        episodes: usize = 10, unit "episodes";
        /// `evaluation` or `tuning` (default: evaluation for best_constant, tuning for feedback).
        episode_set: Option<String> = None, unit "";
        /// Sections per episode.
        sections: usize = 40, unit "sections";
        /// First section of the score window (1-based).
        from: usize = 10, unit "section";
        /// Coarse step of the constant-action grid. The stepping landscape has two basins
        /// (on 10 evaluation episodes: 0.327° at −0.09 rad, 0.215° at −0.0375 rad),
        /// the better one only ~0.015 rad wide: a 0.02 step stepped over it.
        u_step: f64 = 0.005, unit "rad";
        /// feedback: offsets added to the best constant for u0.
        u0_offsets: Option<Vec<f64>> = None, unit "rad";
        /// feedback gains on the first state column (stepping θ_roll, walking pitch); default per task.
        gains_1: Option<Vec<f64>> = None, unit "rad/unit";
        /// feedback gains on the second state column (stepping phase, walking pitch rate).
        gains_2: Option<Vec<f64>> = None, unit "rad/unit";
        /// feedback gains on the third state column (walking velocity).
        gains_3: Option<Vec<f64>> = None, unit "rad/unit";
        /// pi_feedback: gains on the running sum of the first state column's error (default −0.05, −0.1, −0.2, −0.4).
        gains_integral: Option<Vec<f64>> = None, unit "rad/(unit·section)";
    }
}

/// Default feedback grids per task: (u0 offsets, gains per state column).
fn default_grids(task: Task) -> (Vec<f64>, Vec<Vec<f64>>) {
    match task {
        // Both signs: the first grid had only the "intuitive" signs (k_roll < 0,
        // k_velocity < 0), and every non-zero gain was worse than none on the
        // tuning episodes (k_roll = −1: 0.76° against 0.31°; k_velocity = −0.5: 10 of
        // 10 episodes fell), so the one-section response has the other sign.
        Task::Stepping => (vec![0.0], vec![vec![-1.0, -0.5, 0.0, 0.5, 1.0, 2.0], vec![0.0]]),
        Task::Walking => (vec![0.0, 0.02], vec![vec![-0.5, 0.0], vec![0.0], vec![-0.5, 0.0, 0.5]]),
    }
}

/// Default integral-gain grid of `pi_feedback` (stepping); a P law has only 0.
/// Chosen before any PI result was seen, around the probe of a PI law on
/// 20 episodes of another seed (k_roll −0.5, k_I −0.2: 0.063° against
/// 0.169° for the best P law).
fn default_integral_gains(kind: PolicyKind) -> Vec<f64> {
    if kind == PolicyKind::PiFeedback {
        vec![-0.05, -0.1, -0.2, -0.4]
    } else {
        vec![0.0]
    }
}

/// A candidate's score: the metric, and whether any episode fell.
#[derive(Debug, Clone, Copy)]
struct Score {
    metric: f64,
    falls: usize,
}

/// Better = no falls first, then the task's direction (stepping smaller, walking larger).
fn better(task: Task, a: Score, b: Score) -> bool {
    if (a.falls == 0) != (b.falls == 0) {
        return a.falls == 0;
    }
    if a.falls > 0 && a.falls != b.falls {
        return a.falls < b.falls;
    }
    match task {
        Task::Stepping => a.metric < b.metric,
        Task::Walking => a.metric > b.metric,
    }
}

/// The episode set a search runs on when `episode_set` is unset: the best
/// constant in hindsight on the evaluation episodes, the feedback gains on
/// the tuning episodes (the report names it beside the search's cost).
pub(crate) fn default_episode_set(kind: PolicyKind) -> &'static str {
    if kind == PolicyKind::BestConstant {
        "evaluation"
    } else {
        "tuning"
    }
}

struct Search<'a> {
    task: Task,
    p: &'a PolicySearchParams,
    d: Disturbance,
    base_seed: u64,
    /// (u0, gains, integral gain, score) of every candidate, in the order tried.
    tried: Vec<(f64, Vec<f64>, f64, Score)>,
    /// Simulator transitions the search has run (a fall ends an episode).
    transitions: u64,
}

impl Search<'_> {
    fn score(&mut self, u0: f64, x_ref: &[f64], gains: &[f64], ki: f64) -> Score {
        let law = Policy {
            sim_transitions: 0,
            controller: Controller::Linear { task: self.task, u0, x_ref: x_ref.to_vec(), gains: gains.to_vec(), ki },
        };
        let rule = |x: &[f64], memory: &mut Memory| law.act(x, memory);
        let runs = evaluate_with(self.task, &rule, self.p.episodes, self.p.sections, &self.d, self.base_seed);
        self.transitions += runs.iter().map(|r| r.actions.len() as u64 + u64::from(r.fell)).sum::<u64>();
        let per = per_episode(self.task, &runs, self.p.from, self.p.sections);
        let s = Score { metric: crate::report::stats::mean_std(&per).0, falls: runs.iter().filter(|r| r.fell).count() };
        self.tried.push((u0, gains.to_vec(), ki, s));
        s
    }

    /// Coarse grid over the action range, then a 4× finer grid around the best.
    fn best_constant(&mut self) -> (f64, Score) {
        let (lo, hi) = self.task.u_range();
        let dims = self.task.state_columns().len();
        let zero = vec![0.0; dims];
        let grid = |a: f64, b: f64, step: f64| {
            let n = ((b - a) / step).round() as usize;
            (0..=n).map(|i| (a + i as f64 * step).min(b)).collect::<Vec<f64>>()
        };
        let mut best: Option<(f64, Score)> = None;
        for u in grid(lo, hi, self.p.u_step) {
            let s = self.score(u, &zero, &zero, 0.0);
            if best.is_none_or(|(_, b)| better(self.task, s, b)) {
                best = Some((u, s));
            }
        }
        let (u_c, _) = best.expect("the grid has at least one value");
        let fine = self.p.u_step / 4.0;
        for u in grid((u_c - self.p.u_step).max(lo), (u_c + self.p.u_step).min(hi), fine) {
            if self.tried.iter().any(|(v, ..)| (v - u).abs() < 1e-12) {
                continue;
            }
            let s = self.score(u, &zero, &zero, 0.0);
            if better(self.task, s, best.unwrap().1) {
                best = Some((u, s));
            }
        }
        best.unwrap()
    }
}

pub struct PolicySearch;

impl Stage for PolicySearch {
    const KIND: &'static str = "policy_search";
    const VERSION: u32 = 5;
    const DOC: &'static str = "hand-made baselines by grid search on the simulator: the best constant action, a linear feedback law on the section state, or that law with an integral term";
    type Params = PolicySearchParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::optional(
            "constant",
            "feedback: a best_constant policy from policy_search to take u0 from, instead of searching it again",
        )]
    }
    fn outputs(_: &PolicySearchParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset("policy", "policy.json", "the chosen constant action or linear law"),
            OutputDecl::dataset(
                "grid",
                "grid.parquet",
                "every candidate: u0_rad, gain_1..gain_d, gain_integral, metric, falls (in the order tried)",
            ),
        ]
    }
    fn check(p: &PolicySearchParams) -> Result<(), super::params::ParamError> {
        let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
        p.disturbance.resolve(p.task)?;
        if let Some(set) = &p.episode_set {
            check_episode_set(set)?;
        }
        if !matches!(p.policy_kind, PolicyKind::BestConstant | PolicyKind::Feedback | PolicyKind::PiFeedback) {
            return err(
                "policy_kind",
                format!(
                    "policy_search makes `best_constant`, `feedback` or `pi_feedback`, not `{}`",
                    p.policy_kind.name()
                ),
            );
        }
        if p.policy_kind == PolicyKind::PiFeedback && p.task == Task::Walking {
            return err("policy_kind", "pi_feedback integrates the roll error: stepping only".into());
        }
        if p.gains_integral.is_some() && p.policy_kind != PolicyKind::PiFeedback {
            return err("gains_integral", "gains_integral is for policy_kind = `pi_feedback`".into());
        }
        if p.episodes == 0 || p.from == 0 || p.from > p.sections {
            return err("episodes", "episodes ≥ 1 and 1 ≤ from ≤ sections".into());
        }
        if !(p.u_step > 0.0 && p.u_step.is_finite()) {
            return err("u_step", format!("u_step must be > 0, got {}", p.u_step));
        }
        if p.task == Task::Stepping && p.gains_3.is_some() {
            return err("gains_3", "stepping has two state columns (roll, phase): no gains_3".into());
        }
        Ok(())
    }
    fn run(p: &PolicySearchParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let task = p.task;
        let set = p.episode_set.clone().unwrap_or_else(|| default_episode_set(p.policy_kind).to_string());
        let mut search = Search {
            task,
            p,
            d: p.disturbance.get(task)?,
            base_seed: episode_set_seed(ctx, &set),
            tried: vec![],
            transitions: 0,
        };
        let dims = task.state_columns().len();
        let given = match ctx.input_opt("constant") {
            Some(path) => match super::stepping_rollouts::read_policy(path, task)?.controller {
                Controller::Constant { u, .. } => Some(u),
                _ => anyhow::bail!("{}: input `constant` must be a best_constant policy", path.display()),
            },
            None => None,
        };
        if given.is_some() && p.policy_kind == PolicyKind::BestConstant {
            anyhow::bail!("input `constant` is for policy_kind = `feedback` or `pi_feedback`");
        }
        let (u_best, s_best) = match given {
            // scored once on this search's episodes, for the reference state and the metrics
            Some(u) => (u, search.score(u, &vec![0.0; dims], &vec![0.0; dims], 0.0)),
            None => search.best_constant(),
        };
        let mut metrics = Metrics::from([
            ("best_constant_u_rad".into(), u_best),
            ("best_constant_metric".into(), s_best.metric),
            ("best_constant_falls".into(), s_best.falls as f64),
        ]);
        let controller = if p.policy_kind == PolicyKind::BestConstant {
            Controller::Constant { task, u: u_best }
        } else {
            let (offsets, default_gains) = default_grids(task);
            let offsets = p.u0_offsets.clone().unwrap_or(offsets);
            let kis = p.gains_integral.clone().unwrap_or_else(|| default_integral_gains(p.policy_kind));
            let gains: Vec<Vec<f64>> = [&p.gains_1, &p.gains_2, &p.gains_3]
                .iter()
                .take(dims)
                .enumerate()
                .map(|(i, g)| (*g).clone().unwrap_or_else(|| default_gains[i].clone()))
                .collect();
            let x_ref = match task {
                Task::Stepping => vec![SteppingConfig::default().theta_d, 0.0],
                Task::Walking => {
                    // the mean measured state under the best constant, on the same episodes
                    let runs = crate::rl::rollout::run_rollouts(
                        task,
                        p.episodes,
                        p.sections,
                        Some(&Policy { sim_transitions: 0, controller: Controller::Constant { task, u: u_best } }),
                        crate::rl::rollout::Noise::Gaussian,
                        0.0,
                        &search.d,
                        search.base_seed,
                        &|| {},
                    );
                    search.transitions += runs.len() as u64;
                    (0..dims).map(|i| runs.iter().map(|t| t.x[i]).sum::<f64>() / runs.len().max(1) as f64).collect()
                }
            };
            let mut combos: Vec<Vec<f64>> = vec![vec![]];
            for g in &gains {
                combos = combos.iter().flat_map(|c| g.iter().map(move |v| [c.clone(), vec![*v]].concat())).collect();
            }
            let pb = ctx.progress((offsets.len() * combos.len() * kis.len()) as u64, "candidates");
            let mut best: Option<(f64, Vec<f64>, f64, Score)> = None;
            for off in &offsets {
                for k in &combos {
                    for &ki in &kis {
                        let u0 = u_best + off;
                        let s = search.score(u0, &x_ref, k, ki);
                        if best.as_ref().is_none_or(|b| better(task, s, b.3)) {
                            best = Some((u0, k.clone(), ki, s));
                        }
                        pb.inc(1);
                    }
                }
            }
            pb.finish_and_clear();
            let (u0, k, ki, s) = best.context("the feedback grid is empty")?;
            metrics.insert("feedback_u0_rad".into(), u0);
            for (i, g) in k.iter().enumerate() {
                metrics.insert(format!("feedback_gain_{}", i + 1), *g);
            }
            if p.policy_kind == PolicyKind::PiFeedback {
                metrics.insert("feedback_gain_integral".into(), ki);
            }
            metrics.insert("feedback_metric".into(), s.metric);
            metrics.insert("feedback_falls".into(), s.falls as f64);
            Controller::Linear { task, u0, x_ref, gains: k, ki }
        };
        write_policy(ctx, &Policy { sim_transitions: 0, controller })?;
        let mut t = Table::new().f64("u0_rad", "rad", search.tried.iter().map(|c| c.0).collect());
        for i in 0..dims {
            t = t.f64(&format!("gain_{}", i + 1), "rad/unit", search.tried.iter().map(|c| c.1[i]).collect());
        }
        let t = t
            .f64("gain_integral", "rad/(unit·section)", search.tried.iter().map(|c| c.2).collect())
            .f64(super::policy_eval::metric_name(task), "", search.tried.iter().map(|c| c.3.metric).collect())
            .i64("falls", "", search.tried.iter().map(|c| c.3.falls as i64).collect());
        data::write_parquet(ctx.output("grid")?, &t, &ctx.file_meta()).context("writing the search grid")?;
        metrics.insert("candidates".into(), search.tried.len() as f64);
        // The policy itself records 0 (hand-made), but finding it ran the simulator this much.
        metrics.insert("search_transitions".into(), search.transitions as f64);
        Ok(metrics)
    }
}
