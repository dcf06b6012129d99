//! Disturbances of a simulator episode (issue: learning that beats its
//! baselines): pushes at random sections, noise on the measured state, and
//! model variation (trunk mass, ground friction). Everything is drawn from
//! the episode seed alone, so every policy run on the same episode seed
//! meets exactly the same disturbances, and an undisturbed episode is the
//! simulator as it always was.
//!
//! Default ranges ([`Disturbance::for_task`]) were fixed by their effect on
//! the *nominal* pattern and on constant actions only, before any learned
//! result under disturbances was looked at; the calibration numbers are in
//! the README (`calibrate_disturbances` below prints them).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::task::{SimEnv, SimStep, Task};
use crate::seed::derive_seed;
use crate::sim::stepping::{SteppingConfig, SteppingSim};
use crate::sim::walking::{WalkingConfig, WalkingSim};

/// What disturbs an episode. `Disturbance::none()` disturbs nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    /// Probability that a section starts with a push.
    pub push_prob: f64,
    /// Push magnitude range (m/s added to every body's horizontal velocity),
    /// drawn uniformly, with a random sign: lateral (stepping) or fore-aft (walking).
    pub push_m_s: (f64, f64),
    /// Standard deviation of the noise on each measured state component
    /// (task state order); the policy and the recorded data see the noisy state.
    pub obs_noise: Vec<f64>,
    /// Trunk mass multiplier, drawn uniformly per episode.
    pub mass_scale: (f64, f64),
    /// Friction coefficient (ground and feet), drawn uniformly per episode.
    pub friction: (f64, f64),
}

impl Disturbance {
    pub fn none(task: Task) -> Self {
        Self {
            push_prob: 0.0,
            push_m_s: (0.0, 0.0),
            obs_noise: vec![0.0; task.state_columns().len()],
            mass_scale: (1.0, 1.0),
            friction: (1.0, 1.0),
        }
    }

    /// The task's default disturbances (calibration in the `policy_eval` docs).
    /// Stepping: a lateral push of 0.04–0.08 m/s at a quarter of the
    /// sections, θ_roll measured with 0.05° noise, trunk mass ±15 %,
    /// friction 0.6–1.2. Walking: a fore-aft push of 0.03–0.06 m/s at a
    /// quarter of the sections, noise 0.005 rad / 0.02 rad/s / 0.005 m/s on
    /// pitch / pitch rate / velocity, the same mass and friction ranges.
    pub fn for_task(task: Task) -> Self {
        match task {
            Task::Stepping => Self {
                push_prob: 0.25,
                push_m_s: (0.04, 0.08),
                obs_noise: vec![0.05f64.to_radians(), 0.01],
                mass_scale: (0.85, 1.15),
                friction: (0.6, 1.2),
            },
            Task::Walking => Self {
                push_prob: 0.25,
                push_m_s: (0.03, 0.06),
                obs_noise: vec![0.005, 0.02, 0.005],
                mass_scale: (0.85, 1.15),
                friction: (0.6, 1.2),
            },
        }
    }

    /// Checks ranges; the message names the field.
    pub fn validate(&self, task: Task) -> Result<(), String> {
        let range = |name: &str, (lo, hi): (f64, f64), min: f64| {
            if lo.is_finite() && hi.is_finite() && lo <= hi && lo >= min {
                Ok(())
            } else {
                Err(format!("{name} must be a range lo ≤ hi with lo ≥ {min}, got ({lo}, {hi})"))
            }
        };
        if !(0.0..=1.0).contains(&self.push_prob) {
            return Err(format!("push_prob must be in [0, 1], got {}", self.push_prob));
        }
        range("push_m_s", self.push_m_s, 0.0)?;
        range("mass_scale", self.mass_scale, 0.1)?;
        range("friction", self.friction, 0.0)?;
        if self.obs_noise.len() != task.state_columns().len() || self.obs_noise.iter().any(|s| !(*s >= 0.0)) {
            return Err(format!(
                "obs_noise needs {} standard deviations ≥ 0 ({}), got {:?}",
                task.state_columns().len(),
                task.state_names().join(", "),
                self.obs_noise
            ));
        }
        Ok(())
    }
}

fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo {
        lo + (hi - lo) * rng.random::<f64>()
    } else {
        lo
    }
}

/// One simulator episode under a disturbance: the policy sees
/// [`Episode::observe`] (the measured state), the metrics use the true
/// state in [`SimStep::true_next`].
pub struct Episode {
    sim: Box<dyn SimEnv>,
    d: Disturbance,
    push_rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
    measured: Vec<f64>,
    /// Pushes applied so far.
    pub pushes: usize,
    /// The episode's drawn trunk mass multiplier and friction.
    pub mass_scale: f64,
    pub friction: f64,
}

impl Episode {
    /// The episode of `seed`: the simulator's start perturbation is seeded
    /// with `seed` itself (as without disturbances); model variation, pushes
    /// and noise each come from their own stream derived from it.
    pub fn new(task: Task, seed: u64, d: &Disturbance) -> Self {
        let mut model_rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, "disturbance/model"));
        let mass_scale = uniform(&mut model_rng, d.mass_scale);
        let friction = uniform(&mut model_rng, d.friction);
        let sim: Box<dyn SimEnv> = match task {
            Task::Stepping => {
                let mut c = SteppingConfig::default();
                c.trunk_mass_kg *= mass_scale;
                c.friction = friction;
                Box::new(SteppingSim::new(c, seed))
            }
            Task::Walking => {
                let mut c = WalkingConfig::default();
                c.trunk_mass_kg *= mass_scale;
                c.friction = friction;
                Box::new(WalkingSim::new(c, seed))
            }
        };
        let mut e = Self {
            sim,
            d: d.clone(),
            push_rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, "disturbance/push")),
            noise_rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, "disturbance/noise")),
            measured: Vec::new(),
            pushes: 0,
            mass_scale,
            friction,
        };
        e.measured = e.measure(&e.sim.state());
        e
    }

    fn measure(&mut self, x: &[f64]) -> Vec<f64> {
        x.iter()
            .zip(&self.d.obs_noise)
            .map(|(v, s)| {
                if *s > 0.0 {
                    let e: f64 = StandardNormal.sample(&mut self.noise_rng);
                    v + s * e
                } else {
                    *v
                }
            })
            .collect()
    }

    /// The measured state at the current section (what a policy sees).
    pub fn observe(&self) -> &[f64] {
        &self.measured
    }

    pub fn true_state(&self) -> Vec<f64> {
        self.sim.state()
    }

    pub fn done(&self) -> bool {
        self.sim.done()
    }

    /// Applies `u` until the next section; a push, if this section draws
    /// one, comes first (right after the state was measured). `next` of the
    /// result is the measured next state.
    pub fn step(&mut self, u: f64) -> SimStep {
        // Both draws every section, so the push sequence does not depend on the actions.
        let (p, m, sign) =
            (self.push_rng.random::<f64>(), self.push_rng.random::<f64>(), self.push_rng.random::<bool>());
        if p < self.d.push_prob && !self.sim.done() {
            let (lo, hi) = self.d.push_m_s;
            let dv = (lo + (hi - lo) * m) * if sign { 1.0 } else { -1.0 };
            self.sim.push(dv);
            self.pushes += 1;
        }
        let mut st = self.sim.step(u);
        st.true_next = st.next.clone();
        st.next = self.measure(&st.true_next);
        self.measured = st.next.clone();
        st
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::controller::Memory;

    #[test]
    fn undisturbed_episode_is_the_plain_simulator() {
        let mut e = Episode::new(Task::Stepping, 3, &Disturbance::none(Task::Stepping));
        let mut s = SteppingSim::new(SteppingConfig::default(), 3);
        assert_eq!(e.observe(), s.state().to_vec().as_slice());
        for u in [-0.05, -0.08, 0.0] {
            let a = e.step(u);
            let b = s.step(u);
            assert_eq!(a.next, b.next.to_vec());
            assert_eq!(a.true_next, a.next);
        }
        assert_eq!(e.pushes, 0);
    }

    #[test]
    fn same_seed_same_disturbances_whatever_the_actions() {
        let d = Disturbance { push_prob: 0.5, ..Disturbance::for_task(Task::Stepping) };
        let run = |us: &[f64]| {
            let mut e = Episode::new(Task::Stepping, 7, &d);
            let steps: Vec<SimStep> = us.iter().map(|&u| e.step(u)).collect();
            (e.pushes, e.mass_scale, e.friction, steps)
        };
        let a = run(&[-0.09; 8]);
        let b = run(&[-0.09; 8]);
        assert_eq!(a.3, b.3, "deterministic");
        let c = run(&[-0.05; 8]);
        assert_eq!((a.0, a.1, a.2), (c.0, c.1, c.2), "pushes and model do not depend on the actions");
        assert!(a.0 > 0, "p = 0.5 over 8 sections pushed nothing");
        assert!((0.85..=1.15).contains(&a.1) && (0.6..=1.2).contains(&a.2));
        // measured ≠ true under noise, by about the noise level
        let err: Vec<f64> = a.3.iter().map(|s| (s.next[0] - s.true_next[0]).abs()).collect();
        assert!(err.iter().all(|e| *e < 5.0 * 0.05f64.to_radians()) && err.iter().any(|e| *e > 0.0), "{err:?}");
    }

    /// The calibration the default ranges were fixed by (nominal pattern and
    /// constant actions only): `cargo test --release -- --ignored
    /// calibrate_disturbances --nocapture`.
    #[test]
    #[ignore]
    fn calibrate_disturbances() {
        use crate::rl::rollout::{evaluate_with, run_metric};
        for task in [Task::Stepping, Task::Walking] {
            let consts: &[f64] = match task {
                Task::Stepping => &[0.0, -0.08, -0.09, -0.10],
                Task::Walking => &[0.0, 0.14, 0.18, 0.20, 0.22, 0.24],
            };
            for (label, d) in [("undisturbed", Disturbance::none(task)), ("disturbed", Disturbance::for_task(task))] {
                for &u in consts {
                    let t0 = std::time::Instant::now();
                    let runs = evaluate_with(task, &|_: &[f64], _: &mut Memory| u, 20, 40, &d, 11);
                    let secs = t0.elapsed().as_secs_f64();
                    let per: Vec<f64> = runs.iter().filter_map(|r| run_metric(task, r, 10, 40)).collect();
                    let (m, sd) = crate::report::stats::mean_std(&per);
                    let falls = runs.iter().filter(|r| r.fell).count();
                    let vals: Vec<f64> = runs.iter().flat_map(|r| r.values.clone()).collect();
                    let lo = vals.iter().cloned().fold(f64::INFINITY, f64::min);
                    let hi = vals.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    println!(
                        "{} {label} u={u:+.3}: metric {m:.4} ± {sd:.4} (sd over 20 episodes), falls {falls}, value range [{lo:.3}, {hi:.3}], {:.1} ms/section",
                        task.name(),
                        1e3 * secs / vals.len().max(1) as f64
                    );
                }
            }
            // Each component alone, at the constant actions next to the undisturbed fall point.
            let full = Disturbance::for_task(task);
            let none = Disturbance::none(task);
            let parts = [
                ("pushes only", Disturbance { push_prob: full.push_prob, push_m_s: full.push_m_s, ..none.clone() }),
                ("noise only", Disturbance { obs_noise: full.obs_noise.clone(), ..none.clone() }),
                ("mass only", Disturbance { mass_scale: full.mass_scale, ..none.clone() }),
                ("friction only", Disturbance { friction: full.friction, ..none.clone() }),
            ];
            let probe: &[f64] = if task == Task::Stepping { &[-0.09] } else { &[0.14, 0.18, 0.20] };
            for (label, d) in &parts {
                for &u in probe {
                    let runs = evaluate_with(task, &|_: &[f64], _: &mut Memory| u, 20, 40, d, 11);
                    let per: Vec<f64> = runs.iter().filter_map(|r| run_metric(task, r, 10, 40)).collect();
                    let (m, sd) = crate::report::stats::mean_std(&per);
                    let falls = runs.iter().filter(|r| r.fell).count();
                    println!("{} {label} u={u:+.3}: metric {m:.4} ± {sd:.4}, falls {falls}", task.name());
                }
            }
            // One push at section 10 under a constant action, nothing else disturbed.
            let u = if task == Task::Stepping { -0.09 } else { 0.18 };
            let value = |st: &SimStep| if task == Task::Stepping { st.true_next[0].to_degrees() } else { st.speed };
            let run = |dv: f64| {
                let mut e = Episode::new(task, 11, &Disturbance::none(task));
                let mut out = Vec::new();
                for k in 0..16 {
                    if k == 10 {
                        e.sim.push(dv);
                    }
                    out.push(value(&e.step(u)));
                }
                out
            };
            let base = run(0.0);
            for dv in [0.04, 0.08, -0.08, 0.05, 0.10, -0.10] {
                let r = run(dv);
                let dev: Vec<String> = (10..16).map(|k| format!("{:+.3}", r[k] - base[k])).collect();
                println!(
                    "{} push {dv:+.2} m/s at section 10: change at sections 11..16: {}",
                    task.name(),
                    dev.join(" ")
                );
            }
            // state ranges under disturbance at the constant action
            let d = Disturbance::for_task(task);
            let mut lo = vec![f64::INFINITY; task.state_columns().len()];
            let mut hi = vec![f64::NEG_INFINITY; lo.len()];
            for s in 0..10u64 {
                let mut e = Episode::new(task, 100 + s, &d);
                for _ in 0..40 {
                    let st = e.step(u);
                    if st.fell {
                        break;
                    }
                    for (i, v) in st.next.iter().enumerate() {
                        lo[i] = lo[i].min(*v);
                        hi[i] = hi[i].max(*v);
                    }
                }
            }
            println!("{} state range under disturbance at u = {u}: lo {lo:?} hi {hi:?}", task.name());
        }
    }
}
