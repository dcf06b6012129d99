//! The two tasks (stepping, walking) as RL environments: on the simulator
//! ([`SimEnv`], for rollouts and evaluation) and on a learned model
//! ([`ModelEnv`], for training). Column names are shared with the
//! transitions table: state columns, the action `u_rad`, and `next_<state>`.

use rand::Rng;
#[cfg(test)]
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::model::TransitionModel;
use super::RlError;
use crate::sim::stepping::{SteppingConfig, SteppingSim};
use crate::sim::walking::{WalkingConfig, WalkingSim};

/// The action column.
pub const ACTION: &str = "u_rad";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    Stepping,
    Walking,
}

impl Task {
    pub fn name(&self) -> &'static str {
        match self {
            Task::Stepping => "stepping",
            Task::Walking => "walking",
        }
    }

    /// State columns at the section, with units.
    pub fn state_columns(&self) -> &'static [(&'static str, &'static str)] {
        match self {
            Task::Stepping => &[("roll_rad", "rad"), ("phase_rad", "rad")],
            Task::Walking => &[("pitch_rad", "rad"), ("pitch_rate_rad_s", "rad/s"), ("velocity_m_s", "m/s")],
        }
    }

    pub fn state_names(&self) -> Vec<String> {
        self.state_columns().iter().map(|(n, _)| n.to_string()).collect()
    }

    /// γ of the spec: 0.9 stepping, 0.95 walking.
    pub fn default_gamma(&self) -> f64 {
        match self {
            Task::Stepping => 0.9,
            Task::Walking => 0.95,
        }
    }

    /// Actor learning rate β (see [`crate::rl::actor_critic::AcParams::for_task`]).
    pub fn default_beta(&self) -> f64 {
        match self {
            Task::Stepping => 0.02,
            Task::Walking => 0.002,
        }
    }

    /// Fraction of the last training episodes the returned actor averages
    /// over. Stepping 0.5: with the `gpr_train` GP and learner seeds 0–3 the
    /// last iterate gave 0.075 / 0.208 / 0.124 / 0.045° (noise of the
    /// constant-β iterates), the average 0.112 / 0.103 / 0.115 / 0.118°.
    /// Walking 0: its policy is still improving at the end (averaging cost
    /// speed).
    pub fn default_average_last(&self) -> f64 {
        match self {
            Task::Stepping => 0.5,
            Task::Walking => 0.0,
        }
    }

    /// NGnet centres per state dimension.
    pub fn default_grid(&self) -> usize {
        match self {
            Task::Stepping => 5,
            Task::Walking => 4,
        }
    }

    /// Actions are clamped to this range on the simulator and on the model.
    pub fn u_range(&self) -> (f64, f64) {
        match self {
            Task::Stepping => {
                let c = SteppingConfig::default();
                (c.u_min, c.u_max)
            }
            Task::Walking => {
                let c = WalkingConfig::default();
                (c.u_min, c.u_max)
            }
        }
    }

    /// Safe exploration range for uniform random actions (spec (M)): stepping
    /// [−0.15, 0] (no falls or missed sways in 3 × 200 sections), walking
    /// [0, 0.20] (a constant 0.20 walks undisturbed, 0.22 falls; uniform
    /// draws over the whole range [0, 0.28] fell within a few sections).
    /// Beyond it the GP learner explores only through its policy's noise.
    pub fn explore_range(&self) -> (f64, f64) {
        match self {
            Task::Stepping => (-0.15, 0.0),
            Task::Walking => (0.0, 0.20),
        }
    }

    pub fn fall_reward(&self) -> f64 {
        match self {
            Task::Stepping => SteppingConfig::default().fall_reward,
            Task::Walking => WalkingConfig::default().fall_reward,
        }
    }

    /// Reward for leaving the data box on a model (ends the episode): on the
    /// simulator's scale of per-section rewards, not the −100 of a real fall,
    /// which would swamp the rad²-sized TD errors the default β is set for.
    /// Stepping: as if the roll stayed 5° off target forever at γ = 0.9,
    /// −(5°)²/(1 − 0.9) ≈ −0.076; walking: the simulator's fall reward −1.
    pub fn model_exit_reward(&self) -> f64 {
        match self {
            Task::Stepping => -(5f64.to_radians()).powi(2) / (1.0 - 0.9),
            Task::Walking => WalkingConfig::default().fall_reward,
        }
    }

    /// Duration of one section (s), for the walking reward on a model without
    /// a progress target.
    pub fn section_seconds(&self) -> f64 {
        match self {
            Task::Stepping => 0.5 / SteppingConfig::default().freq_hz,
            Task::Walking => 0.5 / WalkingConfig::default().freq_hz,
        }
    }

    /// The NGnet box of a learner without data (model-free on the
    /// simulator), per state column: rounded from the states the
    /// calibration (`calibrate_disturbances`) saw at the best constant action
    /// under the default disturbances, without the near-fall extremes (the
    /// network extrapolates by its nearest centres).
    pub fn default_state_box(&self) -> (Vec<f64>, Vec<f64>) {
        match self {
            Task::Stepping => (vec![(-8.0f64).to_radians(), -0.6], vec![(-4.0f64).to_radians(), 0.6]),
            Task::Walking => (vec![-0.1, 0.3, -0.1], vec![0.3, 1.5, 0.3]),
        }
    }
}

/// One simulator transition, task-agnostic.
#[derive(Debug, Clone, PartialEq)]
pub struct SimStep {
    /// The next state as measured (noisy under a disturbance; see [`super::disturbance::Episode`]).
    pub next: Vec<f64>,
    /// The true next state.
    pub true_next: Vec<f64>,
    pub reward: f64,
    pub fell: bool,
    /// Stepping only: no section within a cycle.
    pub missed: bool,
    /// Applied (clamped) action.
    pub u: f64,
    /// Walking: COM progress over the section (m); stepping: 0.
    pub progress: f64,
    /// Walking: mean speed over the section (m/s); stepping: 0.
    pub speed: f64,
}

pub trait SimEnv: Send {
    fn state(&self) -> Vec<f64>;
    fn step(&mut self, u: f64) -> SimStep;
    fn done(&self) -> bool;
    /// Adds `dv` (m/s) to every body's horizontal velocity.
    fn push(&mut self, dv: f64);
}

impl SimEnv for SteppingSim {
    fn state(&self) -> Vec<f64> {
        SteppingSim::state(self).to_vec()
    }
    fn step(&mut self, u: f64) -> SimStep {
        let s = SteppingSim::step(self, u);
        SimStep {
            next: s.next.to_vec(),
            true_next: s.next.to_vec(),
            reward: s.reward,
            fell: s.fell,
            missed: s.missed,
            u: s.u,
            progress: 0.0,
            speed: 0.0,
        }
    }
    fn done(&self) -> bool {
        self.is_done()
    }
    fn push(&mut self, dv: f64) {
        SteppingSim::push(self, dv)
    }
}

impl SimEnv for WalkingSim {
    fn state(&self) -> Vec<f64> {
        WalkingSim::state(self).to_vec()
    }
    fn step(&mut self, u: f64) -> SimStep {
        let s = WalkingSim::step(self, u);
        SimStep {
            next: s.next.to_vec(),
            true_next: s.next.to_vec(),
            reward: s.reward,
            fell: s.fell,
            missed: false,
            u: s.u,
            progress: s.progress,
            speed: s.speed,
        }
    }
    fn done(&self) -> bool {
        self.is_done()
    }
    fn push(&mut self, dv: f64) {
        WalkingSim::push(self, dv)
    }
}

/// What a model episode draws at its start ([`ModelEnv::draw_episode`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EpisodeDraw {
    /// Per model target, its persistent offset (empty = none).
    pub offsets: Vec<f64>,
    /// For a model with episode latents: the training episode whose latent this episode runs with.
    pub latent: Option<usize>,
}

/// A learned model as an environment: x(k+1) ~ N(μ(z), σ²(z)) per component
/// (seed eqs. 12–13), reward computed from the sampled x(k+1) as on the
/// simulator. A sampled state outside the data box widened by `margin` of
/// its width on each side ends the episode with `exit_reward` (see
/// [`Task::model_exit_reward`]): the model knows nothing there. Actions are
/// clamped to `u_range`, which should be the action range of the data the
/// model was fitted on (a GP does not extrapolate).
///
/// Optionally ([`ModelEnv::with_episode_offsets`], not in the seed) each
/// episode draws a persistent offset per target, added to the predictive
/// mean at every section of that episode, and the per-section noise
/// variance shrinks by the offset's variance. A GP of x(k+1) given
/// (x(k), u(k)) explains a disturbance that lasts a whole episode (trunk
/// mass, friction) as white noise, under which feedback looks worth
/// little; with the offsets the model episodes have the persistent part
/// too, which proportional feedback reduces and no constant action can.
pub struct ModelEnv<'a> {
    pub model: &'a dyn TransitionModel,
    pub task: Task,
    /// State dimensions the policy sees: the model's features minus the action, in feature order.
    pub state_names: Vec<String>,
    /// For each model feature: `Some(i)` = state i, `None` = the action.
    z_map: Vec<Option<usize>>,
    /// For each state: its target index.
    target_of: Vec<usize>,
    progress_target: Option<usize>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub u_range: (f64, f64),
    pub exit_reward: f64,
    /// Per model target: the standard deviation of its per-episode offset (empty = none).
    pub episode_sd: Vec<f64>,
    /// With [`ModelEnv::with_uncertainty_exit`]: the ratio c, and per target
    /// the model's noise variance.
    uncertainty_exit: Option<(f64, Vec<f64>)>,
    /// With [`ModelEnv::with_noise_scale`]: the factor s on the noise sd, and per target the model's noise variance.
    noise_scale: Option<(f64, Vec<f64>)>,
}

impl<'a> ModelEnv<'a> {
    /// `box_lo`/`box_hi` are the data range of the state features (same
    /// order as [`ModelEnv::state_features`] gives for this model).
    pub fn new(
        model: &'a dyn TransitionModel,
        task: Task,
        box_lo: Vec<f64>,
        box_hi: Vec<f64>,
        margin: f64,
        u_range: (f64, f64),
        exit_reward: f64,
    ) -> Result<Self, RlError> {
        let (state_names, z_map) = Self::state_features(model, task)?;
        let targets = model.targets();
        let mut target_of = Vec::new();
        for s in &state_names {
            let t = format!("next_{s}");
            match targets.iter().position(|x| *x == t) {
                Some(i) => target_of.push(i),
                None => {
                    return Err(RlError::MissingTarget { feature: s.clone(), target: t, targets: targets.join(", ") })
                }
            }
        }
        let progress_target = targets.iter().position(|x| x == "next_progress_m");
        let (lo, hi) = box_lo
            .iter()
            .zip(&box_hi)
            .map(|(&l, &h)| {
                let w = (h - l).max(1e-9);
                (l - margin * w, h + margin * w)
            })
            .unzip();
        Ok(Self {
            model,
            task,
            state_names,
            z_map,
            target_of,
            progress_target,
            lo,
            hi,
            u_range,
            exit_reward,
            episode_sd: Vec::new(),
            uncertainty_exit: None,
            noise_scale: None,
        })
    }

    /// Ends an episode with the exit reward at a transition whose model
    /// variance beyond the noise exceeds c² times the noise variance for some
    /// target (not in the seed): where the model's own uncertainty outgrows
    /// the noise it was fitted with, it is guessing, and a policy trained
    /// there learns the model's errors rather than the robot's dynamics.
    ///
    /// # Panics
    /// If `c` is not finite and positive.
    pub fn with_uncertainty_exit(mut self, c: f64) -> Self {
        assert!(c.is_finite() && c > 0.0, "uncertainty exit ratio {c}");
        self.uncertainty_exit = Some((c, self.model.noise_variance()));
        self
    }

    /// Samples transitions with the model's noise standard deviation scaled
    /// by `s` (not in the seed): variance = (predictive − noise) + s²·noise,
    /// so the model's own uncertainty stays and s = 0 leaves the GP's mean
    /// dynamics plus that uncertainty. A GP fitted to explored data puts
    /// everything its inputs do not explain into one white noise, of which
    /// on the stepping data most is the exploration's own scatter rather than
    /// anything a policy near its operating point meets; under it every
    /// reasonable policy scores alike on the model, and the actor-critic's
    /// signal drowns.
    ///
    /// # Panics
    /// If `s` is not finite and ≥ 0.
    pub fn with_noise_scale(mut self, s: f64) -> Self {
        assert!(s.is_finite() && s >= 0.0, "noise scale {s}");
        self.noise_scale = Some((s, self.model.noise_variance()));
        self
    }

    /// Whether the model's uncertainty at this prediction ends the episode (see [`ModelEnv::with_uncertainty_exit`]).
    fn too_uncertain(&self, pred: &[(f64, f64)]) -> bool {
        self.uncertainty_exit
            .as_ref()
            .is_some_and(|(c, noise)| pred.iter().zip(noise).any(|(p, nv)| p.1 - nv > c * c * nv))
    }

    /// Per-episode offsets with these standard deviations, one per model target in target order.
    ///
    /// # Panics
    /// If `sd` does not have one finite, non-negative entry per model target.
    pub fn with_episode_offsets(mut self, sd: Vec<f64>) -> Self {
        assert_eq!(sd.len(), self.model.targets().len(), "episode offsets: one per model target");
        assert!(sd.iter().all(|v| v.is_finite() && *v >= 0.0), "episode offsets: {sd:?}");
        self.episode_sd = sd;
        self
    }

    /// What one model episode runs with: its offsets, per model target (empty,
    /// drawing nothing, without offsets), then, for a model with episode
    /// latents, a training episode drawn uniformly (drawing nothing without).
    pub fn draw_episode<R: Rng>(&self, rng: &mut R) -> EpisodeDraw {
        let offsets = self
            .episode_sd
            .iter()
            .map(|sd| {
                let e: f64 = StandardNormal.sample(rng);
                sd * e
            })
            .collect();
        let episodes = self.model.episode_count();
        let latent = (episodes > 0).then(|| rng.random_range(0..episodes));
        EpisodeDraw { offsets, latent }
    }

    /// The model's state features (features minus `u_rad`), and the map from
    /// feature position to state index. Every non-action feature must be a
    /// state column of the task.
    pub fn state_features(
        model: &dyn TransitionModel,
        task: Task,
    ) -> Result<(Vec<String>, Vec<Option<usize>>), RlError> {
        let known = task.state_names();
        let mut names = Vec::new();
        let mut map = Vec::new();
        let mut has_action = false;
        for f in model.features() {
            if f == ACTION {
                has_action = true;
                map.push(None);
            } else if known.contains(f) {
                map.push(Some(names.len()));
                names.push(f.clone());
            } else {
                return Err(RlError::UnknownFeature {
                    feature: f.clone(),
                    action: ACTION.into(),
                    states: known.join(", "),
                });
            }
        }
        if !has_action {
            return Err(RlError::MissingAction(ACTION.into()));
        }
        Ok((names, map))
    }

    /// z = (x, u) in the model's feature order.
    pub fn z(&self, x: &[f64], u: f64) -> Vec<f64> {
        self.z_map.iter().map(|m| m.map_or(u, |i| x[i])).collect()
    }

    /// One sampled transition: (x(k+1), r(k+1), done), without episode offsets
    /// (and at latent 0 for a model with episode latents).
    pub fn step<R: Rng>(&self, x: &[f64], u: f64, rng: &mut R) -> (Vec<f64>, f64, bool) {
        self.step_in_episode(x, u, &EpisodeDraw::default(), rng)
    }

    /// One sampled transition in an episode drawn by [`ModelEnv::draw_episode`]:
    /// the prediction in its latent's training episode, if any; per target,
    /// mean + offset and variance − sd².
    pub fn step_in_episode<R: Rng>(
        &self,
        x: &[f64],
        u: f64,
        episode: &EpisodeDraw,
        rng: &mut R,
    ) -> (Vec<f64>, f64, bool) {
        let u = u.clamp(self.u_range.0, self.u_range.1);
        let z = self.z(x, u);
        let mut pred = match episode.latent {
            Some(g) => self.model.predict_in_episode(&z, g),
            None => self.model.predict(&z),
        };
        let offsets = &episode.offsets;
        if self.too_uncertain(&pred) {
            return (x.to_vec(), self.exit_reward, true);
        }
        if let Some((s, noise)) = &self.noise_scale {
            for (p, nv) in pred.iter_mut().zip(noise) {
                p.1 = (p.1 - nv).max(0.0) + s * s * nv;
            }
        }
        for ((p, o), sd) in pred.iter_mut().zip(offsets).zip(&self.episode_sd) {
            *p = (p.0 + o, p.1 - sd * sd);
        }
        let sample = |(m, v): (f64, f64), rng: &mut R| {
            let e: f64 = StandardNormal.sample(rng);
            m + v.max(0.0).sqrt() * e
        };
        let next: Vec<f64> = self.target_of.iter().map(|&t| sample(pred[t], rng)).collect();
        let outside = next.iter().enumerate().any(|(i, v)| *v < self.lo[i] || *v > self.hi[i]);
        if outside {
            return (next, self.exit_reward, true);
        }
        let get = |name: &str| self.state_names.iter().position(|s| s == name).map(|i| next[i]);
        let r = match self.task {
            Task::Stepping => {
                let theta = get("roll_rad").unwrap_or(0.0);
                let e = theta - SteppingConfig::default().theta_d;
                -e * e
            }
            Task::Walking => {
                let progress = match self.progress_target {
                    Some(t) => sample(pred[t], rng),
                    None => get("velocity_m_s").unwrap_or(0.0) * self.task.section_seconds(),
                };
                let pitch = get("pitch_rad").unwrap_or(0.0);
                progress - WalkingConfig::default().pitch_weight * pitch * pitch
            }
        };
        (next, r, false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::model::{LinearGaussian, TransitionModel};

    fn model(features: &[&str], targets: &[&str], a: Vec<Vec<f64>>, c: Vec<f64>, var: f64) -> LinearGaussian {
        LinearGaussian {
            features: features.iter().map(|s| s.to_string()).collect(),
            targets: targets.iter().map(|s| s.to_string()).collect(),
            c,
            noise_var: vec![var; a.len()],
            a,
        }
    }

    #[test]
    fn features_in_any_order_map_to_state_and_action() {
        // next_roll = 2 u + 0.5 roll, features listed action first.
        let m = model(&["u_rad", "roll_rad"], &["next_roll_rad"], vec![vec![2.0, 0.5]], vec![0.0], 0.0);
        let env = ModelEnv::new(&m, Task::Stepping, vec![-1.0], vec![1.0], 0.0, (-0.15, 0.05), -1.0).unwrap();
        assert_eq!(env.state_names, vec!["roll_rad".to_string()]);
        assert_eq!(env.z(&[0.3], -0.1), vec![-0.1, 0.3]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let (next, r, done) = env.step(&[0.2], -0.1, &mut rng);
        assert!((next[0] - (-0.2 + 0.1)).abs() < 1e-15);
        let e = next[0] - SteppingConfig::default().theta_d;
        assert!((r + e * e).abs() < 1e-15 && !done);
        // Actions are clamped to the data range before the model sees them.
        let (next, _, _) = env.step(&[0.0], -5.0, &mut rng);
        assert!((next[0] - 2.0 * -0.15).abs() < 1e-15);
    }

    #[test]
    fn episode_offsets_persist_within_an_episode_and_keep_the_total_variance() {
        // next_roll = 0 + N(0, 0.01): with an offset sd of 0.06 an episode's samples share
        // one offset (variance 0.0036) and scatter around it with variance 0.0064.
        let m = model(&["roll_rad", "u_rad"], &["next_roll_rad"], vec![vec![0.0, 0.0]], vec![0.0], 0.01);
        let env = ModelEnv::new(&m, Task::Stepping, vec![-10.0], vec![10.0], 0.0, (-0.1, 0.1), -1.0)
            .unwrap()
            .with_episode_offsets(vec![0.06]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (episodes, sections) = (2000, 20);
        let (mut means, mut within) = (Vec::new(), 0.0);
        for _ in 0..episodes {
            let off = env.draw_episode(&mut rng);
            let xs: Vec<f64> = (0..sections).map(|_| env.step_in_episode(&[0.0], 0.0, &off, &mut rng).0[0]).collect();
            let m = xs.iter().sum::<f64>() / sections as f64;
            within += xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (sections - 1) as f64 / episodes as f64;
            means.push(m);
        }
        let between = means.iter().map(|m| m * m).sum::<f64>() / episodes as f64;
        assert!((within - 0.0064).abs() < 0.0003, "within-episode variance {within}");
        // Var(episode mean) = 0.0036 + 0.0064 / 20.
        assert!((between - 0.00392).abs() < 0.0004, "variance of episode means {between}");
        // Without offsets the same model gives independent sections: Var(mean) = 0.01 / 20.
        let plain = ModelEnv::new(&m, Task::Stepping, vec![-10.0], vec![10.0], 0.0, (-0.1, 0.1), -1.0).unwrap();
        assert!(plain.draw_episode(&mut rng) == EpisodeDraw::default());
        let mut v = 0.0;
        for _ in 0..episodes {
            let m: f64 = (0..sections).map(|_| plain.step(&[0.0], 0.0, &mut rng).0[0]).sum::<f64>() / sections as f64;
            v += m * m / episodes as f64;
        }
        assert!((v - 0.0005).abs() < 0.0001, "{v}");
    }

    #[test]
    fn the_noise_scale_shrinks_the_sampled_noise_and_zero_leaves_the_mean() {
        // next_roll = 0.5 roll + N(0, 0.01), all of it noise.
        let m = model(&["roll_rad", "u_rad"], &["next_roll_rad"], vec![vec![0.5, 0.0]], vec![0.0], 0.01);
        let env = |s: Option<f64>| {
            let e = ModelEnv::new(&m, Task::Stepping, vec![-10.0], vec![10.0], 0.0, (-0.1, 0.1), -1.0).unwrap();
            match s {
                Some(s) => e.with_noise_scale(s),
                None => e,
            }
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        assert_eq!(env(Some(0.0)).step(&[0.2], 0.0, &mut rng).0, vec![0.1]);
        let var = |e: &ModelEnv, rng: &mut rand_chacha::ChaCha8Rng| {
            (0..20000).map(|_| (e.step(&[0.2], 0.0, rng).0[0] - 0.1).powi(2)).sum::<f64>() / 20000.0
        };
        let (half, plain) = (var(&env(Some(0.5)), &mut rng), var(&env(None), &mut rng));
        assert!((half - 0.0025).abs() < 0.0002, "{half}");
        assert!((plain - 0.01).abs() < 0.0006, "{plain}");
        // Scale 1 is the plain sampling, draw for draw.
        let (mut a, mut b) = (rand_chacha::ChaCha8Rng::seed_from_u64(4), rand_chacha::ChaCha8Rng::seed_from_u64(4));
        assert_eq!(env(Some(1.0)).step(&[0.2], 0.0, &mut a), env(None).step(&[0.2], 0.0, &mut b));
    }

    /// A model whose variance grows with |u| beyond its noise variance 0.01.
    struct Widening;
    impl TransitionModel for Widening {
        fn features(&self) -> &[String] {
            static F: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
            F.get_or_init(|| vec!["roll_rad".into(), "u_rad".into()])
        }
        fn targets(&self) -> &[String] {
            static T: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
            T.get_or_init(|| vec!["next_roll_rad".into()])
        }
        fn predict(&self, z: &[f64]) -> Vec<(f64, f64)> {
            vec![(0.0, 0.01 + z[1] * z[1])]
        }
        fn noise_variance(&self) -> Vec<f64> {
            vec![0.01]
        }
    }

    #[test]
    fn an_uncertain_model_ends_the_episode_where_its_variance_outgrows_the_noise() {
        let env = ModelEnv::new(&Widening, Task::Stepping, vec![-10.0], vec![10.0], 0.0, (-1.0, 1.0), -0.07)
            .unwrap()
            .with_uncertainty_exit(1.0);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        // Model variance beyond the noise: u² = 0.0081 < 0.01 goes on, 0.0121 > 0.01 exits.
        assert!(!env.step(&[0.0], 0.09, &mut rng).2);
        let (next, r, done) = env.step(&[0.3], -0.11, &mut rng);
        assert!(done && r == -0.07 && next == vec![0.3]);
        // Without the option the same step goes on.
        let plain = ModelEnv::new(&Widening, Task::Stepping, vec![-10.0], vec![10.0], 0.0, (-1.0, 1.0), -0.07).unwrap();
        assert!(!plain.step(&[0.3], -0.11, &mut rng).2);
    }

    #[test]
    fn leaving_the_data_box_ends_the_episode_with_the_exit_reward() {
        let m = model(&["roll_rad", "u_rad"], &["next_roll_rad"], vec![vec![1.0, 0.0]], vec![0.5], 0.0);
        let env = ModelEnv::new(&m, Task::Stepping, vec![-0.1], vec![0.1], 0.25, (-0.1, 0.0), -0.07).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let (_, r, done) = env.step(&[0.0], 0.0, &mut rng);
        assert!(done);
        assert_eq!(r, -0.07);
    }

    #[test]
    fn missing_target_or_unknown_feature_is_an_error_naming_it() {
        let m =
            model(&["roll_rad", "phase_rad", "u_rad"], &["next_roll_rad"], vec![vec![1.0, 0.0, 0.0]], vec![0.0], 0.0);
        let err = ModelEnv::new(&m, Task::Stepping, vec![0.0; 2], vec![1.0; 2], 0.0, (0.0, 0.0), -1.0)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("next_phase_rad"), "{err}");
        let m = model(&["roll_rad", "speed", "u_rad"], &["next_roll_rad"], vec![vec![1.0, 0.0, 0.0]], vec![0.0], 0.0);
        let err = ModelEnv::new(&m, Task::Stepping, vec![0.0; 2], vec![1.0; 2], 0.0, (0.0, 0.0), -1.0)
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("`speed`"), "{err}");
    }

    #[test]
    fn walking_reward_on_the_model_uses_the_progress_target() {
        let m = model(
            &["pitch_rad", "pitch_rate_rad_s", "velocity_m_s", "u_rad"],
            &["next_pitch_rad", "next_pitch_rate_rad_s", "next_velocity_m_s", "next_progress_m"],
            vec![vec![0.0, 0.0, 0.0, 0.0], vec![0.0; 4], vec![0.0; 4], vec![0.0, 0.0, 0.0, 0.5]],
            vec![0.2, 0.0, 0.1, 0.0],
            0.0,
        );
        let env = ModelEnv::new(&m, Task::Walking, vec![-1.0; 3], vec![1.0; 3], 0.0, (0.0, 0.18), -1.0).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let (_, r, done) = env.step(&[0.0, 0.0, 0.0], 0.1, &mut rng);
        assert!(!done);
        assert!((r - (0.05 - 0.1 * 0.04)).abs() < 1e-12, "{r}");
    }
}
