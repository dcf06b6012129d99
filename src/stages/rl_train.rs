//! `rl_train`: the actor-critic of seed 000 section V run on the learned GP
//! model (loop step 3). Start states, the NGnet grid range and the action
//! range come from the transitions tables (`data`, every iteration's data so
//! far); x(k+1) is sampled from the GP's predictive distribution. With
//! `init` (the previous iteration's policy) actor and critic continue from
//! its weights, carried onto this iteration's grid. Writes the policy (JSON)
//! and the learning curve.
//!
//! Settings: the defaults are the spec's, with the walking changes in
//! [`AcParams::for_task`]. Seeds: the paper pipeline reports learner seeds
//! 0–9 on the `evaluation` episodes; settings may be compared only on other
//! learner seeds (100 and up) and the `tuning` episodes. `average_last` and
//! the walking grid were re-chosen that way in `pipelines/tune_learning.toml`
//! (learner seeds 100–104, disturbed, tuning episodes, iteration 3): stepping
//! keeps its defaults (average_last 0.5: 0.240° against 0.254° with 0);
//! walking uses grid 5 and average_last 0.5 in the paper pipeline (0.165 m/s
//! and 1 fall in 25 episodes; rerun with exact JSON floats 0.172 m/s and
//! none, against 0.132 m/s and 11, now 4, falls with the
//! defaults grid 4, average_last 0), set as parameters there; the defaults
//! here are unchanged, since the model-free learner shares them. `start`
//! was compared the same way (stepping: the model constant has the lower
//! mean at all three iterations; walking: it falls, so the paper keeps u = 0),
//! and so were `episodes` and `beta` (stepping: 3000 episodes with β = 0.04
//! give 0.208° at iteration 3 against 0.236° with the defaults, lower on each
//! seed, so the paper's stepping learner uses them; walking: no setting beat
//! its defaults without falls). For walking, the GP the actor learns on is
//! fitted without the transitions that ended in a fall (`filter_rows`; 0.189
//! against 0.172 m/s at iteration 3 on the tuning seeds, no falls either way).
//!
//! Two options are off in the paper pipeline, after trials on the tuning
//! seeds (`pipelines/tune_learning.toml`, families `*_lin`, `*_off`,
//! `*_offlin`; numbers in its report): `linear` (a linear term in the
//! actor's mean) and `episode_offsets` (persistent per-episode offsets on
//! the model). Neither lowered the stepping error at iteration 3 by more
//! than the seeds' spread, and on walking both lost speed or fell. The
//! reason shows in `examples/model_policy_ranking.rs`: the GP model ranks the
//! hand-made law's gains differently from the simulator (its best gain on
//! θ_roll is about −0.5, the simulator's −1), so a learner that finds the
//! model's optimum cannot reach the simulator's. A third, `uncertainty_exit`
//! (model episodes end where the GP's own variance exceeds its noise
//! variance), is off too (`pipelines/tune_uncertainty.toml`, c = 1, its
//! report): at iteration 3 walking 0.146 against 0.188 m/s (paired Δ
//! −0.042 [−0.072, −0.012] m/s), stepping 0.363° against 0.208° (paired Δ
//! 0.154 [−0.162, 0.470]°: not separated on 5 seeds, and one seed's error
//! grew), no falls either way.
//!
//! Stepping in the paper pipeline learns on a GP with a latent per episode
//! (`gpr_train` `episode_latent`), samples the model without its noise
//! (`model_noise = 0`: the per-episode disturbance is in the latent now),
//! explores less (`sigma_max = 0.01`) and starts from the best constant-plus-
//! integral law on the model (`start = "model_pi"`), all chosen on the tuning
//! seeds in `pipelines/tune_latent.toml`: 0.082 / 0.068 / 0.066° at
//! iterations 1–3 against 0.268 / 0.208 / 0.182° for the previous paper
//! learner, lower on each of the 5 seeds. With the white-noise GP the same
//! start picks gains near 0 and changes nothing (0.182°); with latents but
//! the model-constant start the seeds split (0.133° at iteration 3: 0.06–
//! 0.07° where the learned integral gain came out negative, 0.20–0.26°
//! elsewhere). The actor-critic is local, and on the model its landscape in
//! the integral gain is flat enough that it does not find the sign itself.

use anyhow::Context;

use super::stepping_rollouts::{read_policy, write_policy};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::rl::actor_critic::{state_box, train, AcParams, EpisodeStat, Integral, ModelStarts, PolicyFile};
use crate::rl::controller::{Controller, Policy};
use crate::rl::model::{episode_offset_variance, load_model, TransitionModel};
use crate::rl::ngnet::NgNet;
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
        /// Where the actor starts without `init` (with `init` it continues from that policy): `zero` (u = 0, the nominal pattern, as in the seed) `model_constant` (the constant action with the best mean return on the GP model, from a grid over the data's action range; no simulator transitions; u = 0 if no constant has a finite return) or `model_pi` (with `integral`: the best constant plus integral gain on the model, the gain from a grid of 0.05 … −0.2).
        start: ActorStart = ActorStart::Zero, unit "";
        /// Add a linear term in the state to the actor's mean (u = NGnet + gains · state scaled to [−1, 1] over the NGnet box; not in the seed): a feedback gain that holds beyond the data box, where the NGnet flattens out.
        linear: bool = false, unit "";
        /// Give the actor memory (stepping only; not in the seed): a learned gain on the running sum of the roll error over the episode, θ_roll − θ_d in units of `integral_unit_deg` × section, held within ±20° × section (an integral term; see `rl::actor_critic::Integral`).
        integral: bool = false, unit "";
        /// The unit of the integral feature: its scale, and so the step size of its gain (30 chosen on tuning seeds against 1, 3, 10 and 100: pipelines/tune_memory.toml).
        integral_unit_deg: f64 = 30.0, unit "deg·section";
        /// Give each model episode a persistent offset per GP target, drawn with the between-episode variance of the GP's residuals on `data` (rows grouped by table and `meta_rollout`; one-way random-effects estimate), the per-section noise shrunk to match (not in the seed): disturbances that last an episode (trunk mass, friction) then persist on the model too, instead of being white noise.
        episode_offsets: bool = false, unit "";
        /// End a model episode with the exit reward at a transition where, for some GP target, the model's own variance exceeds this many squared times its noise variance (not in the seed; none = never): keeps the actor where the model has data.
        uncertainty_exit: Option<f64> = None, unit "";
        /// Scale of the GP's noise standard deviation when sampling model transitions (not in the seed; 1 = the seed's sampling, 0 = the mean dynamics plus the model's own uncertainty; see `rl::task::ModelEnv::with_noise_scale`).
        model_noise: f64 = 1.0, unit "1";
        /// Seed of the learner's random streams (mixed with the pipeline seed).
        seed: u64 = 0, unit "";
        /// Learning iteration: each has its own random stream.
        iteration: u32 = 1, unit "";
    }
}

pub struct RlTrain;

/// The actor's starting point when there is no warm start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActorStart {
    Zero,
    ModelConstant,
    /// The best constant-plus-integral law on the model (needs `integral`).
    ModelPi,
}

/// Constants tried by [`best_model_start`], and model episodes per candidate.
const START_GRID: usize = 31;
const START_EPISODES: usize = 40;
/// Integral gains tried by `start = "model_pi"` (actor units: rad per
/// `integral_unit_deg` × section of summed roll error), 0 included so the
/// best constant stays a candidate.
const START_KI: [f64; 9] = [0.05, 0.025, 0.0, -0.025, -0.05, -0.075, -0.1, -0.15, -0.2];

/// The start with the highest mean return on the model, over an even grid
/// of constants in `u_range` and, with `integral`, each gain of `kis` on the
/// actor's integral feature (u = u₀ + k_i · feature, clamped). Every
/// candidate runs the same episodes (episode e draws its start state and
/// model noise from its own stream, so an episode that ends early does not
/// shift the others: common random numbers), so the comparison is between
/// laws, not draws. The actor-critic is a local method; started at u = 0 it
/// settles in the nearest basin of the model, which need not be the best
/// one. Returns (u₀, k_i); `None` when no candidate has a finite mean return.
pub(crate) fn best_model_start(
    env: &ModelEnv,
    starts: &[Vec<f64>],
    u_range: (f64, f64),
    sections: usize,
    seed: u64,
    integral: Option<(&Integral, &[f64])>,
) -> Option<(f64, f64)> {
    let law = integral.map(|(i, _)| i);
    let score = |u0: f64, ki: f64| model_return(env, starts, sections, seed, law, u0, ki);
    let kis: &[f64] = integral.map_or(&[0.0], |(_, k)| k);
    let candidates: Vec<(f64, f64)> = kis
        .iter()
        .flat_map(|&ki| {
            (0..START_GRID).map(move |i| (u_range.0 + (u_range.1 - u_range.0) * i as f64 / (START_GRID - 1) as f64, ki))
        })
        .collect();
    let scores: Vec<f64> = candidates.iter().map(|&(u, ki)| score(u, ki)).collect();
    // The first best among the finite scores, so ties resolve the same way every run.
    (0..candidates.len())
        .filter(|&i| scores[i].is_finite())
        .reduce(|b, i| if scores[i] > scores[b] { i } else { b })
        .map(|i| candidates[i])
}

/// Mean return over [`START_EPISODES`] model episodes of u = u₀ + k_i ·
/// (integral feature) (u = u₀ without `integral`). Episode e draws its start
/// and model noise from its own stream of `seed`, so every law scored with
/// one seed meets the same episodes.
fn model_return(
    env: &ModelEnv,
    starts: &[Vec<f64>],
    sections: usize,
    seed: u64,
    integral: Option<&Integral>,
    u0: f64,
    ki: f64,
) -> f64 {
    use rand::{Rng, SeedableRng};
    let mut total = 0.0;
    for e in 0..START_EPISODES {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(crate::seed::derive_seed(seed, &format!("episode/{e}")));
        let mut x = starts[rng.random_range(0..starts.len())].clone();
        let episode = env.draw_episode(&mut rng);
        let mut sum = 0.0;
        for _ in 0..sections {
            let u = integral.map_or(u0, |i| u0 + ki * i.feature(&mut sum, &x));
            let (xn, r, done) = env.step_in_episode(&x, u, &episode, &mut rng);
            total += r;
            if done {
                break;
            }
            x = xn;
        }
    }
    total / START_EPISODES as f64
}

/// The actor-critic settings from a stage's parameters (shared with
/// `model_free_train`): the task's defaults ([`AcParams::for_task`]) where a
/// parameter is unset; episodes, sections, seed and averaging are the caller's.
pub(crate) fn ac_params(
    task: Task,
    gamma: Option<f64>,
    alpha: f64,
    beta: Option<f64>,
    sigma_max: f64,
    grid: Option<usize>,
) -> AcParams {
    let d = AcParams::for_task(task);
    AcParams {
        gamma: gamma.unwrap_or(d.gamma),
        alpha,
        beta: beta.unwrap_or(d.beta),
        sigma_max,
        grid: grid.unwrap_or(d.grid),
        ..d
    }
}

/// An integral term only where the task has a state target (shared with `model_free_train`).
pub(crate) fn check_integral(task: Task, integral: bool, unit_deg: f64) -> Result<(), super::params::ParamError> {
    let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
    if integral && task == Task::Walking {
        return err("integral", "integral sums the roll error: stepping only (walking has no state target)".into());
    }
    if !(unit_deg.is_finite() && unit_deg > 0.0) {
        return err("integral_unit_deg", format!("the integral unit must be finite and > 0, got {unit_deg}"));
    }
    Ok(())
}

/// γ ∈ [0, 1); α, β, σ_max finite and > 0 (shared with `model_free_train`).
pub(crate) fn check_learning_rates(
    gamma: Option<f64>,
    alpha: f64,
    beta: Option<f64>,
    sigma_max: f64,
) -> Result<(), super::params::ParamError> {
    let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
    if let Some(g) = gamma {
        if !(0.0..1.0).contains(&g) {
            return err("gamma", format!("gamma must be in [0, 1), got {g}"));
        }
    }
    for (k, v) in [("alpha", alpha), ("beta", beta.unwrap_or(1.0)), ("sigma_max", sigma_max)] {
        if !(v > 0.0 && v.is_finite()) {
            return err(k, format!("{k} must be a finite number > 0, got {v}"));
        }
    }
    Ok(())
}

/// The transitions tables as training sees them: start states (rows without
/// a fall, policy-state order), the actions, and the number of rows.
pub struct TrainingData {
    pub starts: Vec<Vec<f64>>,
    pub actions: Vec<f64>,
    pub rows: usize,
}

/// A transitions table and its `fell` column as 0/1 (all 0 when it has none).
fn read_with_falls(path: &std::path::Path) -> anyhow::Result<(data::Frame, Vec<f64>)> {
    let df = data::read_table(path)?;
    let fell = match data::column_f64(&df, "fell", path) {
        Ok(f) => f,
        Err(data::DataError::MissingColumn { .. }) => vec![0.0; df.height()],
        Err(e) => return Err(e.into()),
    };
    Ok((df, fell))
}

/// Reads every table of `paths` (rows in file order).
pub fn training_data(paths: &[std::path::PathBuf], names: &[String]) -> anyhow::Result<TrainingData> {
    let mut d = TrainingData { starts: Vec::new(), actions: Vec::new(), rows: 0 };
    for path in paths {
        let (df, fell) = read_with_falls(path)?;
        let n = df.height();
        let cols: Vec<Vec<f64>> = names.iter().map(|c| data::column_f64(&df, c, path)).collect::<Result<_, _>>()?;
        d.starts.extend((0..n).filter(|&i| fell[i] == 0.0).map(|i| cols.iter().map(|c| c[i]).collect()));
        d.actions.extend(data::column_f64(&df, ACTION, path)?);
        d.rows += n;
    }
    if d.starts.is_empty() {
        let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
        anyhow::bail!("{}: no transitions without a fall to start episodes from", names.join(", "));
    }
    Ok(d)
}

/// Per model target, the standard deviation of a per-episode offset: the
/// GP's residuals y − μ(z) on the rows of `paths` without a fall, grouped by
/// table and `meta_rollout` (one group per simulator episode), through
/// [`episode_offset_variance`]. Each episode's residuals are predicted by
/// the GP without that episode's rows (same hyperparameters; see
/// [`TransitionModel::group_residuals`]): with them, a flexible GP explains
/// part of an episode's offset by the states that episode visited (stepping
/// at the paper's settings, tuning learner seed 100, iteration 3: 0.0018 rad
/// in sample, 0.0021 rad held out, for θ_roll).
pub fn episode_offset_sd(model: &dyn TransitionModel, paths: &[std::path::PathBuf]) -> anyhow::Result<Vec<f64>> {
    let targets = model.targets();
    let (mut z, mut y, mut group) = (Vec::new(), Vec::new(), Vec::new());
    let mut ids = data::EpisodeIds::default();
    for (t, path) in paths.iter().enumerate() {
        let (df, fell) = read_with_falls(path)?;
        let n = df.height();
        let rollout = data::column_f64(&df, "meta_rollout", path)
            .context("episode_offsets groups rows by episode: the transitions table needs `meta_rollout`")?;
        let read = |names: &[String]| -> anyhow::Result<Vec<Vec<f64>>> {
            Ok(names.iter().map(|c| data::column_f64(&df, c, path)).collect::<Result<_, _>>()?)
        };
        let (zc, yc) = (read(model.features())?, read(targets)?);
        for i in (0..n).filter(|&i| fell[i] == 0.0) {
            group.push(ids.id(t, rollout[i]));
            z.push(zc.iter().map(|c| c[i]).collect::<Vec<f64>>());
            y.push(yc.iter().map(|c| c[i]).collect::<Vec<f64>>());
        }
    }
    let res = model.group_residuals(&z, &y, &group);
    Ok((0..targets.len())
        .map(|t| {
            let mut groups = vec![Vec::new(); ids.count()];
            for (r, g) in res.iter().zip(&group) {
                groups[*g].push(r[t]);
            }
            episode_offset_variance(&groups).sqrt()
        })
        .collect())
}

/// What [`train_on`] returns.
pub(crate) struct Trained {
    pub policy: PolicyFile,
    pub curve: Vec<EpisodeStat>,
    /// Rows of the data tables: the simulator transitions the policy used.
    pub rows: usize,
    /// Per model target, the per-episode offset sd the model env used (empty = none).
    pub episode_sd: Vec<f64>,
}

/// The model environment `rl_train` trains on, with the data it is built
/// from: start states and the NGnet box from `data_paths` (rows without a
/// fall), the action range of the data within the task's, the exit reward,
/// and per-episode offsets if `p.episode_offsets`. `examples/model_policy_ranking.rs`
/// scores policies on exactly this environment.
pub fn model_env<'m>(
    model: &'m dyn TransitionModel,
    data_paths: &[std::path::PathBuf],
    p: &RlTrainParams,
) -> anyhow::Result<(ModelEnv<'m>, TrainingData)> {
    let (names, _) = ModelEnv::state_features(model, p.task)?;
    let data = training_data(data_paths, &names)?;
    let (lo, hi) = state_box(&data.starts);
    let (t_lo, t_hi) = p.task.u_range();
    let u_lo = data.actions.iter().cloned().fold(f64::INFINITY, f64::min).max(t_lo);
    let u_hi = data.actions.iter().cloned().fold(f64::NEG_INFINITY, f64::max).min(t_hi);
    if !(u_lo <= u_hi) {
        anyhow::bail!("column `{ACTION}` has no values inside the task's action range [{t_lo}, {t_hi}]");
    }
    let exit = p.exit_reward.unwrap_or(p.task.model_exit_reward());
    let mut env = ModelEnv::new(model, p.task, lo, hi, p.margin, (u_lo, u_hi), exit)?;
    if p.episode_offsets {
        if model.episode_count() > 0 {
            anyhow::bail!(
                "episode_offsets: the model already has per-episode latents (gpr_train episode_latent); use one or the other"
            );
        }
        env = env.with_episode_offsets(episode_offset_sd(model, data_paths)?);
    }
    if let Some(c) = p.uncertainty_exit {
        env = env.with_uncertainty_exit(c);
    }
    if p.model_noise != 1.0 {
        env = env.with_noise_scale(p.model_noise);
    }
    Ok((env, data))
}

pub(crate) fn train_on(
    model: &dyn TransitionModel,
    data_paths: &[std::path::PathBuf],
    init: Option<&PolicyFile>,
    p: &RlTrainParams,
    seed: u64,
    tick: impl FnMut(usize),
) -> anyhow::Result<Trained> {
    let (env, data) = model_env(model, data_paths, p)?;
    let start_seed = crate::seed::derive_seed(seed, "start");
    let (start_u, start_ki) = match (init, p.start) {
        (None, ActorStart::ModelConstant) => {
            (best_model_start(&env, &data.starts, env.u_range, p.sections, start_seed, None).map(|s| s.0), None)
        }
        (None, ActorStart::ModelPi) => {
            let integral = Integral::for_task(p.task, &env.state_names, p.integral_unit_deg)
                .context("start = \"model_pi\" needs a roll state to integrate")?;
            best_model_start(&env, &data.starts, env.u_range, p.sections, start_seed, Some((&integral, &START_KI)))
                .unzip()
        }
        _ => (None, None),
    };
    let ac = AcParams {
        episodes: p.episodes,
        sections: p.sections,
        seed,
        average_last: p.average_last.unwrap_or(p.task.default_average_last()),
        start_u,
        start_ki,
        linear: p.linear,
        integral: p.integral.then_some(p.integral_unit_deg),
        ..ac_params(p.task, p.gamma, p.alpha, p.beta, p.sigma_max, p.grid)
    };
    // The NGnet covers the data box itself (the env's box is widened by the margin).
    let (lo, hi) = state_box(&data.starts);
    let net = NgNet::new(lo, hi, ac.grid);
    let mut on = ModelStarts::new(&env, &data.starts);
    let (policy, curve) = train(&mut on, net, init, &ac, None, tick)?;
    Ok(Trained { policy, curve, rows: data.rows, episode_sd: env.episode_sd.clone() })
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
    // 4: episode_offsets estimated from held-out residuals (outputs without it unchanged)
    const VERSION: u32 = 4;
    const DOC: &'static str = "actor-critic (NGnet critic, TD(0), Gaussian policy, eligibility traces) on a GP transition model, warm-started from the previous iteration";
    type Params = RlTrainParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::one(
                "model",
                "GP JSON from gpr_train (features: state columns and u_rad; targets: next_<state>)",
            ),
            InputDecl::many(
                "data",
                "transitions tables (all data so far): start states, NGnet range, action range; their rows are the simulator transitions this policy used",
            ),
            InputDecl::optional("init", "the previous iteration's policy (rl_train): warm start"),
        ]
    }
    fn outputs(_: &RlTrainParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset(
                "policy",
                "policy.json",
                "the learned policy (NGnet, w_mu, w_sigma, critic, settings, sim_transitions)",
            ),
            OutputDecl::dataset(
                "curve",
                "curve.parquet",
                "learning curve: episode, return, discounted_return, sections, terminated, mean_abs_td",
            ),
        ]
    }
    fn check(p: &RlTrainParams) -> Result<(), super::params::ParamError> {
        let err = |k: &str, m: String| Err(super::params::ParamError { key: Some(k.into()), message: m });
        check_learning_rates(p.gamma, p.alpha, p.beta, p.sigma_max)?;
        check_integral(p.task, p.integral, p.integral_unit_deg)?;
        if p.episodes == 0 || p.sections == 0 || p.grid == Some(0) {
            return err("episodes", "episodes, sections and grid must be at least 1".into());
        }
        if let Some(c) = p.uncertainty_exit {
            if !(c.is_finite() && c > 0.0) {
                return err("uncertainty_exit", format!("expected a positive ratio, got {c}"));
            }
        }
        if p.start == ActorStart::ModelPi && !p.integral {
            return err("start", "start = \"model_pi\" picks an integral gain: it needs integral = true".into());
        }
        if !(p.model_noise.is_finite() && p.model_noise >= 0.0) {
            return err("model_noise", format!("model_noise must be a finite number ≥ 0, got {}", p.model_noise));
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
        let init = match ctx.input_opt("init") {
            Some(path) => {
                let prev = read_policy(path, p.task)?;
                Some(prev.actor_critic().cloned().with_context(|| {
                    format!("{}: warm start needs an actor-critic policy (from rl_train)", path.display())
                })?)
            }
            None => None,
        };
        let pb = ctx.progress(p.episodes as u64, "episodes");
        let seed = crate::seed::derive_seed(ctx.seed, &format!("rl_train/{}/{}", p.seed, p.iteration));
        let Trained { policy, curve, rows, episode_sd } =
            train_on(model.as_ref(), ctx.input_list("data"), init.as_ref(), p, seed, |_| pb.inc(1))?;
        pb.finish_and_clear();
        let basis_functions = policy.net.len();
        // Where the actor started (model_constant / model_pi) and the integral gain it ended with.
        let facts: Vec<(String, f64)> = [
            ("start_u_rad", policy.params.start_u),
            ("start_integral_gain", policy.params.start_ki),
            ("integral_gain", policy.integral.as_ref().and(policy.policy.w_lin.last().copied())),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k.to_string(), v)))
        .collect();
        write_policy(ctx, &Policy { sim_transitions: rows as u64, controller: Controller::ActorCritic(policy) })?;
        data::write_parquet(ctx.output("curve")?, &curve_table(&curve), &ctx.file_meta())
            .context("writing the learning curve")?;
        let tail = &curve[curve.len().saturating_sub(100)..];
        let head = &curve[..curve.len().min(100)];
        let mean = |c: &[EpisodeStat]| c.iter().map(|e| e.ret).sum::<f64>() / c.len().max(1) as f64;
        let mut metrics = Metrics::from([
            ("return_first100".into(), mean(head)),
            ("return_last100".into(), mean(tail)),
            ("terminated_episodes".into(), curve.iter().filter(|c| c.terminated).count() as f64),
            ("basis_functions".into(), basis_functions as f64),
            ("sim_transitions".into(), rows as f64),
        ]);
        for (t, sd) in model.targets().iter().zip(&episode_sd) {
            metrics.insert(format!("episode_offset_sd_{t}"), *sd);
        }
        metrics.extend(facts);
        Ok(metrics)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::model::LinearGaussian;
    use crate::sim::stepping::SteppingConfig;

    /// next_roll = 0.5 roll + `gain` u + N(0, `noise_var`).
    fn roll_model(gain: f64, noise_var: f64) -> LinearGaussian {
        LinearGaussian {
            features: vec!["roll_rad".into(), "u_rad".into()],
            targets: vec!["next_roll_rad".into()],
            a: vec![vec![0.5, gain]],
            c: vec![0.0],
            noise_var: vec![noise_var],
        }
    }

    #[test]
    fn episode_offset_sd_recovers_per_rollout_offsets_of_a_known_model() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        // next_roll = 0.5 roll + u + offset(rollout) + 0.01 ε, offsets with sd 0.02, in two
        // tables of 60 rollouts × 30 sections; the fall rows (huge residuals) are left out.
        let m = roll_model(1.0, 1e-4);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
        let dir = tempfile::tempdir().unwrap();
        let mut paths = Vec::new();
        for table in 0..2 {
            let (mut ro, mut x, mut u, mut y, mut fell) = (vec![], vec![], vec![], vec![], vec![]);
            for r in 0..60 {
                let off = 0.02 * n();
                for k in 0..30 {
                    let (xi, ui) = (0.1 * n(), 0.05 * n());
                    ro.push(r);
                    x.push(xi);
                    u.push(ui);
                    let f = k == 29 && r % 7 == 0;
                    y.push(if f { 1.0 } else { 0.5 * xi + ui + off + 0.01 * n() });
                    fell.push(f);
                }
            }
            let t = Table::new()
                .i64("meta_rollout", "", ro)
                .f64("roll_rad", "rad", x)
                .f64("u_rad", "rad", u)
                .f64("next_roll_rad", "rad", y)
                .bool("fell", fell);
            let path = dir.path().join(format!("t{table}.parquet"));
            data::write_parquet(&path, &t, &Default::default()).unwrap();
            paths.push(path);
        }
        let sd = episode_offset_sd(&m, &paths).unwrap();
        assert!((sd[0] - 0.02).abs() < 0.004, "sd {}, simulated 0.02", sd[0]);
        // A table without `meta_rollout` is an error naming the column.
        let t = Table::new().f64("roll_rad", "rad", vec![0.0]).f64("u_rad", "rad", vec![0.0]);
        let bad = dir.path().join("bad.parquet");
        data::write_parquet(&bad, &t, &Default::default()).unwrap();
        let err = format!("{:#}", episode_offset_sd(&m, &[bad]).unwrap_err());
        assert!(err.contains("meta_rollout"), "{err}");
    }

    #[test]
    fn the_model_constant_is_the_closed_form_fixed_point() {
        // next_roll = 0.5 roll + 2 u: under a constant u the roll settles at 4u, so
        // u* = θ_d/4 keeps an episode started at θ_d there with zero cost; any
        // other constant pays. The grid's point nearest θ_d/4 must win.
        let m = roll_model(2.0, 0.0);
        let range = (-0.15, 0.05);
        let env = ModelEnv::new(&m, Task::Stepping, vec![-1.0], vec![1.0], 0.0, range, -1.0).unwrap();
        let theta_d = SteppingConfig::default().theta_d;
        let u = best_model_start(&env, &[vec![theta_d]], range, 40, 3, None).unwrap().0;
        let step = (range.1 - range.0) / (START_GRID - 1) as f64;
        assert!((u - theta_d / 4.0).abs() <= 0.5 * step + 1e-12, "chose {u}, closed form {}", theta_d / 4.0);
        // Started elsewhere, the same constant wins: over 40 sections the steady state outweighs the transient.
        let u2 = best_model_start(&env, &[vec![0.0], vec![-0.2]], range, 40, 3, None).unwrap().0;
        assert_eq!(u2, u);
        // A model that predicts NaN gives no start (the actor then starts at u = 0).
        let broken = LinearGaussian { a: vec![vec![f64::NAN, 2.0]], ..m.clone() };
        let env = ModelEnv::new(&broken, Task::Stepping, vec![-1.0], vec![1.0], 0.0, range, -1.0).unwrap();
        assert_eq!(best_model_start(&env, &[vec![theta_d]], range, 40, 3, None), None);
    }

    #[test]
    fn the_model_pi_start_finds_an_integral_gain_where_episodes_have_persistent_offsets() {
        // next_roll = 0.5 roll + 2 u + o(episode), o ~ N(0, 0.02²) for a whole episode: no
        // constant cancels o, the integral term does, so the best start has a negative
        // gain and a higher mean return than the best constant on the same episodes.
        let m = roll_model(2.0, 0.02f64.powi(2) + 1e-8);
        let range = (-0.15, 0.05);
        let env = ModelEnv::new(&m, Task::Stepping, vec![-1.0], vec![1.0], 0.0, range, -1.0)
            .unwrap()
            .with_episode_offsets(vec![0.02]);
        let theta_d = SteppingConfig::default().theta_d;
        let integral = Integral::for_task(Task::Stepping, &["roll_rad".into()], 30.0).unwrap();
        let (u0, ki) = best_model_start(&env, &[vec![theta_d]], range, 40, 3, Some((&integral, &START_KI))).unwrap();
        assert!(ki < 0.0, "chose k_i = {ki}");
        let (uc, kc) = best_model_start(&env, &[vec![theta_d]], range, 40, 3, None).unwrap();
        assert_eq!(kc, 0.0);
        // Both laws on the episodes best_model_start scored (same seed, same streams).
        let cost = |u0: f64, ki: f64| -model_return(&env, &[vec![theta_d]], 40, 3, Some(&integral), u0, ki);
        let (pi, constant) = (cost(u0, ki), cost(uc, 0.0));
        assert!(pi < 0.5 * constant, "PI law cost {pi}, best constant {constant}");
    }
}
