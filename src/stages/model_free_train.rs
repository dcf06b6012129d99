//! `model_free_train`: the baseline learner. The same actor-critic as
//! `rl_train` (NGnet critic, TD(0), Gaussian policy, eligibility traces, the
//! same defaults), but learning directly on the simulator, under the same
//! disturbances as the evaluation, with a budget of `transitions` simulator
//! transitions. With `init` it continues from an earlier
//! `model_free_train` policy, so a chain of stages traces its learning
//! curve against the simulator transitions used (`sim_transitions` of the
//! policy counts the whole chain).
//!
//! The NGnet box is the task's declared state box
//! ([`crate::rl::task::Task::default_state_box`]): a learner without a model
//! has no data range to put its grid on. Training episodes are drawn from
//! the learner seed and iteration (`model_free/<seed>/<iteration>`), never
//! from the evaluation episodes.

use anyhow::Context;

use super::disturbed::DisturbanceParams;
use super::rl_train::curve_table;
use super::stepping_rollouts::{read_policy, write_policy};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data;
use crate::rl::actor_critic::{train, AcParams, TrainEnv};
use crate::rl::controller::{Controller, Policy};
use crate::rl::disturbance::{Disturbance, Episode};
use crate::rl::ngnet::NgNet;
use crate::rl::task::Task;
use crate::seed::derive_seed;

crate::stage_params! {
    pub struct ModelFreeParams {
        ..disturbance: DisturbanceParams;
        /// Task: `stepping` or `walking`.
        task: Task, unit "";
        /// Simulator transitions this stage may use (added to `init`'s).
        transitions: usize = 200, unit "transitions";
        /// Sections per training episode.
        sections: usize = 40, unit "sections";
        /// Discount factor γ (default: as rl_train).
        gamma: Option<f64> = None, unit "1";
        /// Critic learning rate α.
        alpha: f64 = 0.2, unit "1";
        /// Actor learning rate β (default: as rl_train).
        beta: Option<f64> = None, unit "1";
        /// Upper bound of the policy standard deviation σ.
        sigma_max: f64 = 0.03, unit "rad";
        /// NGnet centres per state dimension (default: as rl_train).
        grid: Option<usize> = None, unit "centres";
        /// Add a linear term in the state to the actor's mean (as rl_train's `linear`).
        linear: bool = false, unit "";
        /// Give the actor memory, a learned gain on the running roll-error sum (as rl_train's `integral`; stepping only).
        integral: bool = false, unit "";
        /// The unit of the integral feature (as rl_train's `integral_unit_deg`).
        integral_unit_deg: f64 = 30.0, unit "deg·section";
        /// Learner seed (mixed with the pipeline seed).
        seed: u64 = 0, unit "";
        /// Position in the chain: each iteration has its own training episodes.
        iteration: u32 = 1, unit "";
    }
}

/// The simulator as an actor-critic environment: episode `e` is a fresh
/// disturbed episode of its own seed; the policy sees the measured state.
struct SimTrain {
    task: Task,
    disturbance: Disturbance,
    base_seed: u64,
    episode: Option<Episode>,
}

impl TrainEnv for SimTrain {
    fn task(&self) -> Task {
        self.task
    }
    fn state_names(&self) -> Vec<String> {
        self.task.state_names()
    }
    fn u_range(&self) -> (f64, f64) {
        self.task.u_range()
    }
    fn reset(&mut self, episode: usize, _: &mut rand_chacha::ChaCha8Rng) -> Vec<f64> {
        let e = Episode::new(self.task, derive_seed(self.base_seed, &format!("train/{episode}")), &self.disturbance);
        let x = e.observe().to_vec();
        self.episode = Some(e);
        x
    }
    fn step(&mut self, _: &[f64], u: f64, _: &mut rand_chacha::ChaCha8Rng) -> (Vec<f64>, f64, bool) {
        let e = self.episode.as_mut().expect("reset before step");
        let st = e.step(u);
        let done = st.fell || e.done();
        (st.next, st.reward, done)
    }
}

pub struct ModelFreeTrain;

impl Stage for ModelFreeTrain {
    const KIND: &'static str = "model_free_train";
    const VERSION: u32 = 1;
    const DOC: &'static str =
        "baseline: the same actor-critic learning directly on the (disturbed) simulator with a budget of simulator transitions; chainable through `init`";
    type Params = ModelFreeParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::optional("init", "an earlier model_free_train policy to continue from")]
    }
    fn outputs(_: &ModelFreeParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset("policy", "policy.json", "the learned policy; sim_transitions counts the whole chain"),
            OutputDecl::dataset(
                "curve",
                "curve.parquet",
                "training episodes: episode, return, discounted_return, sections, terminated, mean_abs_td",
            ),
        ]
    }
    fn check(p: &ModelFreeParams) -> Result<(), super::params::ParamError> {
        p.disturbance.resolve(p.task)?;
        let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
        if p.transitions == 0 || p.sections == 0 || p.grid == Some(0) {
            return err("transitions", "transitions, sections and grid must be at least 1".into());
        }
        super::rl_train::check_integral(p.task, p.integral, p.integral_unit_deg)?;
        super::rl_train::check_learning_rates(p.gamma, p.alpha, p.beta, p.sigma_max)
    }
    fn run(p: &ModelFreeParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let init = ctx.input_opt("init").map(|path| read_policy(path, p.task)).transpose()?;
        let prev = match &init {
            Some(pol) => Some(pol.actor_critic().context("init: warm start needs an actor-critic policy")?),
            None => None,
        };
        let used_before = init.as_ref().map_or(0, |p| p.sim_transitions);
        let ac = AcParams {
            // enough episodes for the budget even if every one is cut short by a fall
            episodes: p.transitions,
            sections: p.sections,
            seed: ctx.stream_seed(&format!("model_free/{}/{}/actor", p.seed, p.iteration)),
            average_last: 0.0,
            linear: p.linear,
            integral: p.integral.then_some(p.integral_unit_deg),
            ..super::rl_train::ac_params(p.task, p.gamma, p.alpha, p.beta, p.sigma_max, p.grid)
        };
        let (lo, hi) = p.task.default_state_box();
        let net = NgNet::new(lo, hi, ac.grid);
        let mut env = SimTrain {
            task: p.task,
            disturbance: p.disturbance.get(p.task)?,
            base_seed: ctx.stream_seed(&format!("model_free/{}/{}", p.seed, p.iteration)),
            episode: None,
        };
        let pb = ctx.progress(p.transitions.div_ceil(p.sections) as u64, "episodes");
        let (policy, curve) = train(&mut env, net, prev, &ac, Some(p.transitions as u64), |_| pb.inc(1))?;
        let used: usize = curve.iter().map(|c| c.sections).sum();
        pb.finish_and_clear();
        let total = used_before + used as u64;
        write_policy(ctx, &Policy { sim_transitions: total, controller: Controller::ActorCritic(policy) })?;
        data::write_parquet(ctx.output("curve")?, &curve_table(&curve), &ctx.file_meta())
            .context("writing the learning curve")?;
        let mean =
            |c: &[crate::rl::actor_critic::EpisodeStat]| c.iter().map(|e| e.ret).sum::<f64>() / c.len().max(1) as f64;
        Ok(Metrics::from([
            ("episodes".into(), curve.len() as f64),
            ("transitions".into(), used as f64),
            ("sim_transitions".into(), total as f64),
            ("falls".into(), curve.iter().filter(|c| c.terminated).count() as f64),
            ("return_first10".into(), mean(&curve[..curve.len().min(10)])),
            ("return_last10".into(), mean(&curve[curve.len().saturating_sub(10)..])),
        ]))
    }
}
