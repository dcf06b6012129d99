//! The actor-critic of seed 000 section V, run on a [`ModelEnv`].
//!
//! Per section k of an episode, with b = b(x(k)) the NGnet basis (eq. 16):
//! 1. u(k) ~ π(·|x(k)) = N(μ, σ²) (eq. 22); the model env clamps it to the
//!    task's action range and samples x(k+1) (eqs. 12–13) and r(k+1).
//! 2. TD error δ = r + γ V(x(k+1)) − V(x(k)) (eq. 17), V(terminal) = 0.
//! 3. Critic TD(0): v += α δ b(x(k)) (eq. 18).
//! 4. Trace e ← η e + ∂ln π/∂w (eq. 21, η = γ so that eq. 19 holds), then
//!    actor w += β δ e (eq. 20); the trace is reset at each episode start.
//!    Each w_μ is then projected onto [u_min − σ_max, u_max + σ_max] (not in
//!    the seed: without it a walking run drifted below u_min = 0, where every
//!    sample is clamped, the gradient vanishes, and it stayed at 0.02 m/s).
//! 5. Optionally (`average_last`, not in the seed) the returned actor is the
//!    Polyak–Ruppert average of the weights over the last episodes.
//! 6. Optionally (`linear`, not in the seed) the actor's mean has a linear
//!    term w_linᵀz(x) beside the NGnet ([`GaussianPolicy`]), learned by the
//!    same rule (its own trace), each gain projected onto ±half the width
//!    of the action range (a larger gain saturates the action inside the
//!    box; without the bound two stepping runs on tuning seeds drove gains
//!    to ±3–7 and diverged).
//! 7. Optionally (`integral`, not in the seed; stepping only) the actor has
//!    memory: one more linear feature, the running sum of the roll error
//!    over the episode so far ([`Integral`]), with its own learned gain. A
//!    law on the section state alone can only partly cancel a disturbance
//!    that lasts a whole episode (trunk mass, friction); a gain on the sum
//!    of the error cancels it, as the integral term of a PI law does.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::controller::Memory;
use super::ngnet::{dot, NgNet};
use super::policy::GaussianPolicy;
use super::task::{EpisodeDraw, ModelEnv, Task};
use super::RlError;

/// Learning settings (spec defaults in [`AcParams::for_task`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcParams {
    pub gamma: f64,
    /// Critic learning rate α.
    pub alpha: f64,
    /// Actor learning rate β.
    pub beta: f64,
    pub sigma_max: f64,
    pub episodes: usize,
    pub sections: usize,
    /// NGnet centres per state dimension.
    pub grid: usize,
    pub seed: u64,
    /// Fraction of the last episodes over which the actor weights are
    /// averaged (Polyak–Ruppert) for the returned policy; 0 = last iterate.
    #[serde(default)]
    pub average_last: f64,
    /// The actor's starting mean action when there is no warm start (w_μ all
    /// equal to it: a constant policy); `None` = 0, the nominal pattern.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_u: Option<f64>,
    /// The actor's mean gets a linear term in the state (see [`GaussianPolicy`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub linear: bool,
    /// The actor's mean gets a gain on the running error sum ([`Integral`]),
    /// in units of this many degrees × section.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral: Option<f64>,
    /// The integral gain's start when there is no warm start (with `integral`); `None` = 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_ki: Option<f64>,
}

impl AcParams {
    /// The spec's defaults (γ, α = 0.2, β = 0.02, σ_max = 0.03 rad, 1000 × 40,
    /// 5 centres per dimension) with two walking changes, both measured with a
    /// local GP on 5 × 40 uniform-exploration transitions: β = 0.002, because
    /// walking rewards (metres of progress per step) give TD errors ~100×
    /// the stepping ones (rad²) and β = 0.02 made μ random-walk below the
    /// action range, where its gradient vanishes (learned 0.018 m/s); and 4
    /// centres per dimension (64 for the 3-D state instead of 125), because
    /// with 5 the rarely visited high-speed corner kept μ ≈ 0.08 rad and the
    /// gait settled into a period-2 cycle (0.140 m/s instead of 0.190).
    pub fn for_task(task: Task) -> Self {
        Self {
            gamma: task.default_gamma(),
            alpha: 0.2,
            beta: task.default_beta(),
            sigma_max: 0.03,
            episodes: 1000,
            sections: 40,
            grid: task.default_grid(),
            seed: 0,
            average_last: task.default_average_last(),
            start_u: None,
            linear: false,
            integral: None,
            start_ki: None,
        }
    }
}

/// The actor's memory: the sum over the episode's sections so far of one
/// state's error from a reference, as a linear feature (sum / `unit`). The
/// sum is held within ±`limit` × `unit` (anti-windup: a sum that grew
/// while the action sat at its clamp would otherwise take as long to
/// unwind).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Integral {
    /// Index of the state in the policy's state.
    pub state: usize,
    pub reference: f64,
    pub unit: f64,
    pub limit: f64,
}

impl Integral {
    /// Stepping: θ_roll − θ_d in units of `unit_deg` degrees × section,
    /// the sum held within ±20° × section (a steady 0.5° error for 40
    /// sections). The unit sets the feature's scale and so the step size of
    /// its gain. Walking has no state target to integrate: `None`.
    pub fn for_task(task: Task, state_names: &[String], unit_deg: f64) -> Option<Self> {
        match task {
            Task::Stepping => state_names.iter().position(|s| s == "roll_rad").map(|state| Self {
                state,
                reference: crate::sim::stepping::SteppingConfig::default().theta_d,
                unit: unit_deg.to_radians(),
                limit: 20.0 / unit_deg,
            }),
            Task::Walking => None,
        }
    }

    /// Adds x's error to the running sum and returns the feature.
    pub fn feature(&self, sum: &mut f64, x: &[f64]) -> f64 {
        let bound = self.limit * self.unit;
        *sum = (*sum + x[self.state] - self.reference).clamp(-bound, bound);
        *sum / self.unit
    }
}

/// A learned policy, as `rl_train` writes it and the rollout and evaluation stages read it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyFile {
    pub task: Task,
    /// State columns the policy reads, in order.
    pub state_names: Vec<String>,
    pub net: NgNet,
    pub policy: GaussianPolicy,
    /// Critic weights v.
    pub critic: Vec<f64>,
    /// Action clamp (rad).
    pub u_range: (f64, f64),
    pub params: AcParams,
    /// The actor's memory; with it the last gain of `policy.w_lin` is on its feature.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integral: Option<Integral>,
}

impl PolicyFile {
    /// Picks this policy's state components out of a full task state.
    pub fn select(&self, task_state: &[f64]) -> Vec<f64> {
        let all = self.task.state_names();
        self.state_names.iter().map(|n| all.iter().position(|a| a == n).map_or(0.0, |i| task_state[i])).collect()
    }

    /// Whether the actor has a linear term in the state.
    fn has_linear(&self) -> bool {
        self.policy.w_lin.len() > self.integral.is_some() as usize
    }

    /// The deterministic action at section k: clamp(μ(x)), x a full task
    /// state; `memory` carries the actor's memory from section to section of
    /// one episode (start each episode with `Memory::default()`).
    pub fn act(&self, task_state: &[f64], memory: &mut Memory) -> f64 {
        let x = self.select(task_state);
        let i = self.integral.as_ref().map(|i| i.feature(&mut memory.error_sum, &x));
        let z = linear_features(&self.net, &x, self.has_linear(), i);
        self.policy.mean(&self.net.basis(&x), &z).clamp(self.u_range.0, self.u_range.1)
    }

    pub fn sigma(&self, task_state: &[f64]) -> f64 {
        self.policy.sigma(&self.net.basis(&self.select(task_state)))
    }

    /// Checks names and sizes after deserialising a file.
    pub fn validate(&self) -> Result<(), RlError> {
        let n = self.net.len();
        if self.net.dims() != self.state_names.len() || self.net.hi.len() != self.net.lo.len() {
            return Err(RlError::Policy(format!(
                "ngnet has {} dimensions, state_names {}",
                self.net.dims(),
                self.state_names.len()
            )));
        }
        if self.policy.w_mu.len() != n || self.policy.w_sigma.len() != n || self.critic.len() != n {
            return Err(RlError::Policy(format!(
                "weights have lengths {}/{}/{}, expected {n}",
                self.policy.w_mu.len(),
                self.policy.w_sigma.len(),
                self.critic.len()
            )));
        }
        let (lin, int) = (self.policy.w_lin.len(), self.integral.is_some() as usize);
        if lin != int && lin != self.net.dims() + int {
            return Err(RlError::Policy(format!(
                "w_lin has {lin} gains, expected {int} or one per state dimension ({}) plus {int}",
                self.net.dims()
            )));
        }
        if let Some(i) = &self.integral {
            if i.state >= self.net.dims() || !(i.unit > 0.0 && i.limit > 0.0 && i.reference.is_finite()) {
                return Err(RlError::Policy(format!("integral term {i:?} does not fit the policy state")));
            }
        }
        let known = self.task.state_names();
        if let Some(bad) = self.state_names.iter().find(|s| !known.contains(s)) {
            return Err(RlError::Policy(format!(
                "state `{bad}` is not a {} state column ({})",
                self.task.name(),
                known.join(", ")
            )));
        }
        Ok(())
    }
}

/// The features of the actor's linear term: z(x) if `linear`, then the
/// integral feature if there is one; an empty vector (no allocation, no
/// work) when the actor has neither: it is computed at every training step.
fn linear_features(net: &NgNet, x: &[f64], linear: bool, integral: Option<f64>) -> Vec<f64> {
    let mut z = if linear { net.normalised(x) } else { Vec::new() };
    z.extend(integral);
    z
}

/// One episode of the learning curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeStat {
    pub episode: usize,
    /// Σ r over the episode.
    pub ret: f64,
    /// Σ γ^k r.
    pub discounted: f64,
    pub sections: usize,
    pub terminated: bool,
    /// Mean |δ| over the episode.
    pub mean_abs_td: f64,
}

/// TD(0) critic update (eq. 18) for one transition; returns δ (eq. 17).
pub fn td0_update(v: &mut [f64], b: &[f64], r: f64, b_next: Option<&[f64]>, gamma: f64, alpha: f64) -> f64 {
    let v_next = b_next.map_or(0.0, |bn| dot(v, bn));
    let delta = r + gamma * v_next - dot(v, b);
    for (vi, bi) in v.iter_mut().zip(b) {
        *vi += alpha * delta * bi;
    }
    delta
}

/// What the actor-critic learns on: a learned model (from data start
/// states) or the simulator itself (model-free).
pub trait TrainEnv {
    fn task(&self) -> Task;
    /// State components the policy sees, in order.
    fn state_names(&self) -> Vec<String>;
    /// Actions are clamped to this range.
    fn u_range(&self) -> (f64, f64);
    /// Starts episode `episode`, returns x(0).
    fn reset(&mut self, episode: usize, rng: &mut ChaCha8Rng) -> Vec<f64>;
    /// One transition from x(k): (x(k+1), r(k+1), done).
    fn step(&mut self, x: &[f64], u: f64, rng: &mut ChaCha8Rng) -> (Vec<f64>, f64, bool);
}

/// A model environment with episodes starting from rows of `starts` (policy-state order), drawn
/// uniformly; each episode draws its own offsets and latent when the env has them ([`ModelEnv::draw_episode`]).
pub struct ModelStarts<'a, 'm> {
    pub env: &'a ModelEnv<'m>,
    pub starts: &'a [Vec<f64>],
    /// What the current episode drew (offsets, latent).
    pub episode: EpisodeDraw,
}

impl<'a, 'm> ModelStarts<'a, 'm> {
    pub fn new(env: &'a ModelEnv<'m>, starts: &'a [Vec<f64>]) -> Self {
        Self { env, starts, episode: EpisodeDraw::default() }
    }
}

impl TrainEnv for ModelStarts<'_, '_> {
    fn task(&self) -> Task {
        self.env.task
    }
    fn state_names(&self) -> Vec<String> {
        self.env.state_names.clone()
    }
    fn u_range(&self) -> (f64, f64) {
        self.env.u_range
    }
    fn reset(&mut self, _: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let x = self.starts[rng.random_range(0..self.starts.len())].clone();
        self.episode = self.env.draw_episode(rng);
        x
    }
    fn step(&mut self, x: &[f64], u: f64, rng: &mut ChaCha8Rng) -> (Vec<f64>, f64, bool) {
        self.env.step_in_episode(x, u, &self.episode, rng)
    }
}

/// The NGnet box of a set of start states: per dimension (min, max).
pub fn state_box(starts: &[Vec<f64>]) -> (Vec<f64>, Vec<f64>) {
    let dims = starts.first().map_or(0, |s| s.len());
    (0..dims)
        .map(|d| starts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), s| (l.min(s[d]), h.max(s[d]))))
        .unzip()
}

/// Trains on `env` with the NGnet `net`. With `init` (a previous policy of
/// the same task and state columns) actor and critic start from its
/// weights, carried onto `net` by least squares ([`NgNet::fit`]; exact when
/// the nets are equal), so learning continues where it stopped. Stops after
/// `p.episodes` episodes or, with `max_transitions`, once that many
/// transitions were made (the episode in progress is cut there). Calls
/// `tick` once per episode.
pub fn train(
    env: &mut dyn TrainEnv,
    net: NgNet,
    init: Option<&PolicyFile>,
    p: &AcParams,
    max_transitions: Option<u64>,
    mut tick: impl FnMut(usize),
) -> Result<(PolicyFile, Vec<EpisodeStat>), RlError> {
    let names = env.state_names();
    if net.dims() != names.len() {
        return Err(RlError::Starts(format!("ngnet has {} dimensions, the state {}", net.dims(), names.len())));
    }
    let n = net.len();
    let integral = match p.integral {
        None => None,
        Some(unit_deg) => Some(Integral::for_task(env.task(), &names, unit_deg).ok_or_else(|| {
            RlError::Policy(format!("an integral term needs a state target; {} has none", env.task().name()))
        })?),
    };
    let state_dims = if p.linear { net.dims() } else { 0 };
    let dims = state_dims + integral.is_some() as usize;
    let (mut v, mut pol) = match init {
        None => {
            let mut pol = GaussianPolicy::new(n, dims, p.sigma_max);
            if let Some(u) = p.start_u {
                pol.w_mu.fill(u);
            }
            if let (Some(ki), Some(_)) = (p.start_ki, &integral) {
                *pol.w_lin.last_mut().expect("the integral gain is the last linear weight") = ki;
            }
            (vec![0.0; n], pol)
        }
        Some(prev) => {
            if prev.task != env.task() || prev.state_names != names {
                return Err(RlError::Policy(format!(
                    "warm start: the previous policy is for {} ({}), this learner for {} ({})",
                    prev.task.name(),
                    prev.state_names.join(", "),
                    env.task().name(),
                    names.join(", ")
                )));
            }
            let carry = |w: &[f64]| if prev.net == net { w.to_vec() } else { net.fit(|x| prev.net.eval(w, x)) };
            // Linear gains keep their value in state units (z is rescaled to the new box);
            // the integral gain keeps its value (its unit is fixed); the NGnet takes up
            // whatever of the previous mean (at a zero error sum) they do not give.
            let mut w_lin: Vec<f64> = match (state_dims, prev.has_linear()) {
                (0, _) => Vec::new(),
                (_, false) => vec![0.0; state_dims],
                _ => (0..state_dims)
                    .map(|d| prev.policy.w_lin[d] * (net.hi[d] - net.lo[d]) / (prev.net.hi[d] - prev.net.lo[d]))
                    .collect(),
            };
            if integral.is_some() {
                w_lin.push(if prev.integral.is_some() { *prev.policy.w_lin.last().unwrap_or(&0.0) } else { 0.0 });
            }
            let w_mu = if prev.net == net && w_lin == prev.policy.w_lin {
                prev.policy.w_mu.clone()
            } else {
                let prev_z =
                    |x: &[f64]| linear_features(&prev.net, x, prev.has_linear(), prev.integral.as_ref().map(|_| 0.0));
                let z = |x: &[f64]| linear_features(&net, x, state_dims > 0, integral.as_ref().map(|_| 0.0));
                net.fit(|x| prev.policy.mean(&prev.net.basis(x), &prev_z(x)) - dot(&w_lin, &z(x)))
            };
            let pol = GaussianPolicy { w_mu, w_sigma: carry(&prev.policy.w_sigma), w_lin, sigma_max: p.sigma_max };
            (carry(&prev.critic), pol)
        }
    };
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let u_range = env.u_range();
    let (mu_lo, mu_hi) = (u_range.0 - p.sigma_max, u_range.1 + p.sigma_max);
    let lin_max = 0.5 * (u_range.1 - u_range.0);
    let mut curve = Vec::with_capacity(p.episodes);
    let avg_from = p.episodes - ((p.average_last.clamp(0.0, 1.0) * p.episodes as f64).round() as usize).min(p.episodes);
    let (mut avg_mu, mut avg_sigma, mut avg_lin, mut n_avg) = (vec![0.0; n], vec![0.0; n], vec![0.0; dims], 0usize);
    let mut transitions = 0u64;
    for ep in 0..p.episodes {
        if max_transitions.is_some_and(|m| transitions >= m) {
            break;
        }
        let mut x = env.reset(ep, &mut rng);
        let mut e_mu = vec![0.0; n];
        let mut e_sigma = vec![0.0; n];
        let mut e_lin = vec![0.0; dims];
        let mut memory = Memory::default();
        let (mut ret, mut disc, mut g, mut td_sum) = (0.0, 0.0, 1.0, 0.0);
        let mut k = 0;
        let mut terminated = false;
        while k < p.sections && !max_transitions.is_some_and(|m| transitions >= m) {
            let i = integral.as_ref().map(|i| i.feature(&mut memory.error_sum, &x));
            let (b, z) = (net.basis(&x), linear_features(&net, &x, state_dims > 0, i));
            let (mu, sigma) = (pol.mean(&b, &z), pol.sigma(&b));
            let eps: f64 = StandardNormal.sample(&mut rng);
            let u = mu + sigma * eps;
            let (x_next, r, done) = env.step(&x, u, &mut rng);
            transitions += 1;
            let b_next = if done { None } else { Some(net.basis(&x_next)) };
            let score = pol.score(&b, &z, u);
            for i in 0..n {
                e_mu[i] = p.gamma * e_mu[i] + score.mu[i];
                e_sigma[i] = p.gamma * e_sigma[i] + score.sigma[i];
            }
            for d in 0..dims {
                e_lin[d] = p.gamma * e_lin[d] + score.lin[d];
            }
            let delta = td0_update(&mut v, &b, r, b_next.as_deref(), p.gamma, p.alpha);
            for i in 0..n {
                // Projected step: w_μ stays within σ_max of the action range, so
                // μ = Σ w_μ b (a convex combination) cannot drift so far past a
                // clamp that no sample reaches the range and the gradient vanishes.
                pol.w_mu[i] = (pol.w_mu[i] + p.beta * delta * e_mu[i]).clamp(mu_lo, mu_hi);
                pol.w_sigma[i] += p.beta * delta * e_sigma[i];
            }
            for d in 0..dims {
                pol.w_lin[d] = (pol.w_lin[d] + p.beta * delta * e_lin[d]).clamp(-lin_max, lin_max);
            }
            ret += r;
            disc += g * r;
            g *= p.gamma;
            td_sum += delta.abs();
            k += 1;
            if done {
                terminated = true;
                break;
            }
            x = x_next;
        }
        curve.push(EpisodeStat {
            episode: ep,
            ret,
            discounted: disc,
            sections: k,
            terminated,
            mean_abs_td: td_sum / k.max(1) as f64,
        });
        if ep >= avg_from {
            n_avg += 1;
            let w = 1.0 / n_avg as f64;
            for i in 0..n {
                avg_mu[i] += w * (pol.w_mu[i] - avg_mu[i]);
                avg_sigma[i] += w * (pol.w_sigma[i] - avg_sigma[i]);
            }
            for d in 0..dims {
                avg_lin[d] += w * (pol.w_lin[d] - avg_lin[d]);
            }
        }
        tick(ep);
    }
    if n_avg > 0 {
        pol.w_mu = avg_mu;
        pol.w_sigma = avg_sigma;
        pol.w_lin = avg_lin;
    }
    let file = PolicyFile {
        task: env.task(),
        state_names: names,
        net,
        policy: pol,
        critic: v,
        u_range,
        params: p.clone(),
        integral,
    };
    Ok((file, curve))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Solves a small dense system by Gaussian elimination with partial pivoting.
    fn solve(mut a: Vec<Vec<f64>>, mut c: Vec<f64>) -> Vec<f64> {
        let n = c.len();
        for col in 0..n {
            let piv = (col..n).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs())).unwrap();
            a.swap(col, piv);
            c.swap(col, piv);
            for r in col + 1..n {
                let f = a[r][col] / a[col][col];
                for k in col..n {
                    a[r][k] -= f * a[col][k];
                }
                c[r] -= f * c[col];
            }
        }
        let mut x = vec![0.0; n];
        for r in (0..n).rev() {
            x[r] = (c[r] - (r + 1..n).map(|k| a[r][k] * x[k]).sum::<f64>()) / a[r][r];
        }
        x
    }

    /// x(k+1) = 0.8 x(k) + u + 0.05 ε, r = −x(k+1)², starts uniform on [−1, 1]:
    /// the best policy is the dead-beat gain u = −0.8 x, which no constant matches.
    struct Scalar;
    impl TrainEnv for Scalar {
        fn task(&self) -> Task {
            Task::Stepping
        }
        fn state_names(&self) -> Vec<String> {
            vec!["roll_rad".into()]
        }
        fn u_range(&self) -> (f64, f64) {
            (-1.0, 1.0)
        }
        fn reset(&mut self, _: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
            vec![rng.random_range(-1.0..1.0)]
        }
        fn step(&mut self, x: &[f64], u: f64, rng: &mut ChaCha8Rng) -> (Vec<f64>, f64, bool) {
            let eps: f64 = StandardNormal.sample(rng);
            let next = 0.8 * x[0] + u.clamp(-1.0, 1.0) + 0.05 * eps;
            (vec![next], -next * next, false)
        }
    }

    #[test]
    fn the_linear_term_learns_a_feedback_gain() {
        let p = AcParams {
            gamma: 0.5,
            alpha: 0.2,
            beta: 0.002,
            sigma_max: 0.2,
            episodes: 3000,
            sections: 10,
            grid: 1,
            seed: 4,
            average_last: 0.2,
            start_u: None,
            linear: true,
            integral: None,
            start_ki: None,
        };
        // One NGnet centre: the NGnet alone is a constant, so any feedback is the linear term's.
        let (pol, curve) = train(&mut Scalar, NgNet::new(vec![-1.0], vec![1.0], 1), None, &p, None, |_| {}).unwrap();
        let gain = pol.policy.w_lin[0];
        assert!((gain + 0.8).abs() < 0.1, "gain {gain}, dead-beat −0.8");
        let ret = |c: &[EpisodeStat]| c.iter().map(|e| e.ret).sum::<f64>() / c.len() as f64;
        assert!(ret(&curve[2900..]) > 0.5 * ret(&curve[..50]), "{} vs {}", ret(&curve[2900..]), ret(&curve[..50]));
        // Without the term the same learner stays a constant.
        let (flat, _) = train(
            &mut Scalar,
            NgNet::new(vec![-1.0], vec![1.0], 1),
            None,
            &AcParams { linear: false, ..p },
            None,
            |_| {},
        )
        .unwrap();
        assert!(flat.policy.w_lin.is_empty());
        let act = |x: &[f64]| flat.act(x, &mut crate::rl::controller::Memory::default());
        assert_eq!(act(&[-0.5, 0.0]), act(&[0.5, 0.0]));
    }

    /// θ(k+1) = θ_d + d + u(k) + 0.002 ε with a persistent offset d ~ U(±2°)
    /// per episode, r = −(θ − θ_d)², starting at θ_d: a law on θ alone can
    /// only halve the offset's error, the running error sum learns it.
    struct Offset {
        d: f64,
    }
    impl TrainEnv for Offset {
        fn task(&self) -> Task {
            Task::Stepping
        }
        fn state_names(&self) -> Vec<String> {
            vec!["roll_rad".into()]
        }
        fn u_range(&self) -> (f64, f64) {
            (-0.2, 0.2)
        }
        fn reset(&mut self, _: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
            self.d = rng.random_range(-2.0..2.0f64).to_radians();
            vec![crate::sim::stepping::SteppingConfig::default().theta_d]
        }
        fn step(&mut self, _: &[f64], u: f64, rng: &mut ChaCha8Rng) -> (Vec<f64>, f64, bool) {
            let eps: f64 = StandardNormal.sample(rng);
            let e = self.d + u.clamp(-0.2, 0.2) + 0.002 * eps;
            (vec![crate::sim::stepping::SteppingConfig::default().theta_d + e], -e * e, false)
        }
    }

    #[test]
    fn the_integral_term_learns_to_cancel_a_persistent_offset() {
        let p = AcParams {
            gamma: 0.5,
            alpha: 0.2,
            beta: 0.002,
            sigma_max: 0.01,
            episodes: 3000,
            sections: 20,
            grid: 1,
            seed: 3,
            average_last: 0.2,
            start_u: None,
            linear: false,
            integral: Some(1.0),
            start_ki: None,
        };
        let theta_d = crate::sim::stepping::SteppingConfig::default().theta_d;
        let net = || NgNet::new(vec![theta_d - 0.05], vec![theta_d + 0.05], 1);
        let (pol, curve) = train(&mut Offset { d: 0.0 }, net(), None, &p, None, |_| {}).unwrap();
        let i = pol.integral.clone().expect("an integral term");
        assert_eq!((i.state, i.reference), (0, theta_d));
        // Dead-beat: u(0) = −e(0) is a gain of −1 rad per rad, −1° per unit of the feature.
        let gain = pol.policy.w_lin[0] / 1f64.to_radians();
        assert!((-1.3..=-0.6).contains(&gain), "integral gain {gain} rad/rad, dead-beat −1");
        // The same learner without memory keeps most of the offsets' error.
        let ret = |c: &[EpisodeStat]| c.iter().map(|e| e.ret).sum::<f64>() / c.len() as f64;
        let (_, flat) =
            train(&mut Offset { d: 0.0 }, net(), None, &AcParams { integral: None, ..p.clone() }, None, |_| {})
                .unwrap();
        let (with, without) = (ret(&curve[2900..]), ret(&flat[2900..]));
        assert!(with > 0.3 * without, "return with the integral {with}, without {without}");
        // On the simulator side the same policy cancels an offset: fed θ_d + 1° for ever,
        // its action walks to about −1°.
        let mut m = crate::rl::controller::Memory::default();
        let mut u = 0.0;
        let mut theta = theta_d + 1f64.to_radians();
        for _ in 0..20 {
            u = pol.act(&[theta, 0.0], &mut m);
            theta = theta_d + 1f64.to_radians() + u;
        }
        assert!((theta - theta_d).abs() < 0.2f64.to_radians(), "error left {}°", (theta - theta_d).to_degrees());
        assert!(u < -0.8f64.to_radians(), "{u}");
        // Walking has no state target to integrate.
        struct Walk;
        impl TrainEnv for Walk {
            fn task(&self) -> Task {
                Task::Walking
            }
            fn state_names(&self) -> Vec<String> {
                vec!["velocity_m_s".into()]
            }
            fn u_range(&self) -> (f64, f64) {
                (0.0, 0.2)
            }
            fn reset(&mut self, _: usize, _: &mut ChaCha8Rng) -> Vec<f64> {
                vec![0.0]
            }
            fn step(&mut self, x: &[f64], _: f64, _: &mut ChaCha8Rng) -> (Vec<f64>, f64, bool) {
                (x.to_vec(), 0.0, false)
            }
        }
        let err = train(&mut Walk, NgNet::new(vec![0.0], vec![1.0], 1), None, &p, None, |_| {}).unwrap_err();
        assert!(err.to_string().contains("walking has none"), "{err}");
    }

    #[test]
    fn a_warm_start_keeps_linear_gains_in_state_units_and_the_mean_on_the_new_box() {
        let prev_net = NgNet::new(vec![-0.2, -1.0], vec![0.0, 1.0], 3);
        let mut prev = PolicyFile {
            task: Task::Stepping,
            state_names: vec!["roll_rad".into(), "phase_rad".into()],
            net: prev_net.clone(),
            policy: GaussianPolicy::new(prev_net.len(), 2, 0.03),
            critic: vec![0.0; prev_net.len()],
            u_range: (-0.15, 0.05),
            params: AcParams { linear: true, ..AcParams::for_task(Task::Stepping) },
            integral: None,
        };
        prev.policy.w_mu.iter_mut().enumerate().for_each(|(i, w)| *w = -0.09 + 0.002 * i as f64);
        prev.policy.w_lin = vec![0.02, -0.01];
        // Zero episodes: train returns the carried policy as it starts.
        let p = AcParams { episodes: 0, average_last: 0.0, ..prev.params.clone() };
        let net = NgNet::new(vec![-0.25, -1.5], vec![0.05, 1.5], 3);
        let mut env = Scalar2;
        let (carried, _) = train(&mut env, net.clone(), Some(&prev), &p, None, |_| {}).unwrap();
        // Gain per unit of state: w / half-width.
        for d in 0..2 {
            let per_unit = |w: &[f64], n: &NgNet| w[d] * 2.0 / (n.hi[d] - n.lo[d]);
            let (a, b) = (per_unit(&prev.policy.w_lin, &prev_net), per_unit(&carried.policy.w_lin, &net));
            assert!((a - b).abs() < 1e-12, "dim {d}: {a} vs {b}");
        }
        let unclamped = |f: &PolicyFile, x: &[f64]| f.policy.mean(&f.net.basis(x), &f.net.normalised(x));
        for x in [[-0.1, 0.0], [-0.15, 0.5], [-0.05, -0.7]] {
            let (a, b) = (unclamped(&prev, &x), unclamped(&carried, &x));
            assert!((a - b).abs() < 2e-3, "at {x:?}: {a} vs carried {b}");
        }
        // The same box carries exactly.
        let (same, _) = train(&mut env, prev_net, Some(&prev), &p, None, |_| {}).unwrap();
        assert_eq!(same.policy.w_mu, prev.policy.w_mu);
        assert_eq!(same.policy.w_lin, prev.policy.w_lin);
    }

    #[test]
    fn a_warm_start_keeps_the_integral_gain_and_the_mean_at_a_zero_sum() {
        let prev_net = NgNet::new(vec![-0.2, -1.0], vec![0.0, 1.0], 3);
        let names: Vec<String> = vec!["roll_rad".into(), "phase_rad".into()];
        let p = AcParams { integral: Some(30.0), episodes: 0, average_last: 0.0, ..AcParams::for_task(Task::Stepping) };
        let mut prev = PolicyFile {
            task: Task::Stepping,
            state_names: names.clone(),
            net: prev_net.clone(),
            policy: GaussianPolicy::new(prev_net.len(), 1, 0.03),
            critic: vec![0.0; prev_net.len()],
            u_range: (-0.15, 0.05),
            params: p.clone(),
            integral: Integral::for_task(Task::Stepping, &names, 30.0),
        };
        prev.policy.w_mu.iter_mut().enumerate().for_each(|(i, w)| *w = -0.09 + 0.002 * i as f64);
        prev.policy.w_lin = vec![-0.3];
        // Zero episodes on a new box: the integral gain is carried as it is (its unit is fixed),
        // the NGnet takes up the mean at a zero error sum.
        let net = NgNet::new(vec![-0.25, -1.5], vec![0.05, 1.5], 3);
        let (carried, _) = train(&mut Scalar2, net, Some(&prev), &p, None, |_| {}).unwrap();
        assert_eq!(carried.policy.w_lin, vec![-0.3]);
        assert_eq!(carried.integral, prev.integral);
        let mean0 = |f: &PolicyFile, x: &[f64]| f.policy.mean(&f.net.basis(x), &[0.0]);
        for x in [[-0.1, 0.0], [-0.15, 0.5], [-0.05, -0.7]] {
            let (a, b) = (mean0(&prev, &x), mean0(&carried, &x));
            assert!((a - b).abs() < 2e-3, "at {x:?}: {a} vs carried {b}");
        }
    }

    /// A two-state stepping-shaped env for warm-start checks (never stepped).
    struct Scalar2;
    impl TrainEnv for Scalar2 {
        fn task(&self) -> Task {
            Task::Stepping
        }
        fn state_names(&self) -> Vec<String> {
            vec!["roll_rad".into(), "phase_rad".into()]
        }
        fn u_range(&self) -> (f64, f64) {
            (-0.15, 0.05)
        }
        fn reset(&mut self, _: usize, _: &mut ChaCha8Rng) -> Vec<f64> {
            vec![0.0, 0.0]
        }
        fn step(&mut self, x: &[f64], _: f64, _: &mut ChaCha8Rng) -> (Vec<f64>, f64, bool) {
            (x.to_vec(), 0.0, false)
        }
    }

    #[test]
    fn start_u_is_optional_in_policy_files() {
        // Files written before `start_u` existed still load, and an unset one is not written.
        let p = AcParams::for_task(Task::Stepping);
        let json = serde_json::to_value(&p).unwrap();
        assert!(json.get("start_u").is_none(), "{json}");
        let back: AcParams = serde_json::from_value(json).unwrap();
        assert_eq!(back, p);
        let set = AcParams { start_u: Some(-0.0375), ..p };
        let json = serde_json::to_value(&set).unwrap();
        assert_eq!(json["start_u"], -0.0375);
        assert_eq!(serde_json::from_value::<AcParams>(json).unwrap(), set);
    }

    #[test]
    fn td0_constant_reward_cycle_converges_to_closed_form() {
        // A cycle over 5 states with r = 1 everywhere: V = 1/(1 − γ) exactly,
        // which an NGnet represents with all v_i equal (partition of unity).
        let net = NgNet::new(vec![0.0], vec![4.0], 5);
        let gamma = 0.9;
        let mut v = vec![0.0; 5];
        for step in 0..20000 {
            let s = step % 5;
            let b = net.basis(&[s as f64]);
            let bn = net.basis(&[((s + 1) % 5) as f64]);
            td0_update(&mut v, &b, 1.0, Some(&bn), gamma, 0.2);
        }
        for s in 0..5 {
            let val = net.eval(&v, &[s as f64 + 0.3]);
            assert!((val - 10.0).abs() < 1e-6, "V({s}) = {val}, expected 10");
        }
    }

    #[test]
    fn td0_chain_converges_to_the_td_fixed_point_and_near_the_true_value() {
        // Chain 0 → 1 → … → 4 → terminal, rewards r_i, episodes from state 0.
        // TD(0) with linear features converges to the fixed point
        // Σ_i b_i (r_i + γ vᵀb_{i+1} − vᵀb_i) = 0 (Sutton & Barto eq. 9.12).
        let net = NgNet::new(vec![0.0], vec![4.0], 5);
        let (gamma, r) = (0.8, [0.0, 1.0, -0.5, 2.0, 1.0]);
        let bs: Vec<Vec<f64>> = (0..5).map(|s| net.basis(&[s as f64])).collect();
        let mut a = vec![vec![0.0; 5]; 5];
        let mut c = vec![0.0; 5];
        for s in 0..5 {
            for i in 0..5 {
                c[i] += r[s] * bs[s][i];
                for j in 0..5 {
                    let next = if s + 1 < 5 { bs[s + 1][j] } else { 0.0 };
                    a[i][j] += bs[s][i] * (bs[s][j] - gamma * next);
                }
            }
        }
        let fixed = solve(a, c);
        let mut v = vec![0.0; 5];
        for ep in 0..40000 {
            let alpha = 0.5 / (1.0 + ep as f64 / 200.0);
            for s in 0..5 {
                let bn = if s + 1 < 5 { Some(bs[s + 1].as_slice()) } else { None };
                td0_update(&mut v, &bs[s], r[s], bn, gamma, alpha);
            }
        }
        for i in 0..5 {
            assert!((v[i] - fixed[i]).abs() < 1e-3, "v[{i}] = {}, fixed point {}", v[i], fixed[i]);
        }
        // And the fitted values track the true discounted returns.
        for s in 0..5 {
            let truth: f64 = (s..5).map(|j| gamma.powi((j - s) as i32) * r[j]).sum();
            let fit = dot(&v, &bs[s]);
            assert!((fit - truth).abs() < 0.35, "V({s}) = {fit}, true {truth}");
        }
    }
}
