//! Gait tuning by a seeded (1+λ) random search (the method the spec's tuned
//! rows came from). The prototype's rows did not reproduce in this
//! implementation (spec: "they are sensitive"), so the shipped gait file was
//! re-tuned with [`tune`] from those rows; see `pipelines/gaits.toml`.

use std::sync::Arc;

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use super::dataset::{
    descriptor, normal_touchdowns, normalised, run_with, stair_trial, DatasetConfig, Reason, Reference, START_FSM_STATE,
};
use super::episode::Episode;
use super::gait::{Gait, GaitSet, StateParams};
use super::model::{BodyState, Coords, Side};
use super::terrain::{Stair, Terrain};
use super::Fsm;

fn sp_vec(p: &StateParams) -> [f64; 8] {
    [p.cd, p.cv, p.torso, p.swing_hip, p.swing_knee, p.swing_ankle, p.stance_knee, p.stance_ankle]
}

fn sp_from(v: &[f64]) -> StateParams {
    StateParams {
        cd: v[0],
        cv: v[1],
        torso: v[2],
        swing_hip: v[3],
        swing_knee: v[4],
        swing_ankle: v[5],
        stance_knee: v[6],
        stance_ankle: v[7],
    }
}

/// The 17 tunable numbers: dt, then state 0 and state 1 parameters.
pub fn to_vec(g: &Gait) -> Vec<f64> {
    let mut v = vec![g.dt];
    v.extend(sp_vec(&g.state0));
    v.extend(sp_vec(&g.state1));
    v
}

pub fn from_vec(name: &str, v: &[f64]) -> Gait {
    let r3 = |x: f64| (x * 1000.0).round() / 1000.0;
    let v: Vec<f64> = v.iter().map(|&x| r3(x)).collect();
    Gait { name: name.to_string(), dt: v[0].clamp(0.15, 0.5), state0: sp_from(&v[1..9]), state1: sp_from(&v[9..17]) }
}

/// What a candidate gait is scored on.
#[derive(Debug, Clone)]
pub struct Objective {
    pub target_speed: f64,
    pub seconds: f64,
    /// Stairs on the course (none for a flat run).
    pub stairs: Vec<Stair>,
}

/// Score: survival time, plus a speed term once it survives, plus 5 per stair climbed.
pub fn score(g: &Gait, obj: &Objective) -> f64 {
    let gaits = Arc::new(GaitSet { gaits: vec![g.clone()] });
    let terrain = Terrain::with_stairs(obj.stairs.clone());
    let mut ep = Episode::new(
        gaits,
        terrain.clone(),
        &Coords::simbicon_start().to_body(),
        Fsm { gait: 0, state: START_FSM_STATE },
    );
    let t_speed = obj.seconds * 0.4;
    let mut x0 = None;
    let fall = run_with(&mut ep, obj.seconds, |e, _| {
        if x0.is_none() && e.time >= t_speed {
            x0 = Some((e.time, e.hip().0));
        }
        None
    });
    let x = ep.hip().0;
    let climbed = terrain.stairs.iter().filter(|s| x > s.x + 0.3).count() as f64;
    let mut s = ep.time + 5.0 * climbed;
    if fall.is_none() {
        if let Some((t0, xa)) = x0 {
            let v = (x - xa) / (ep.time - t0);
            s += 10.0 - 10.0 * (v - obj.target_speed).abs();
        }
    }
    s
}

/// (1+λ) search from `start`: λ Gaussian mutants (σ = `sigma` on every number) per
/// iteration, the best replaces the parent when it scores at least as well.
pub fn tune(start: &Gait, obj: &Objective, iterations: usize, lambda: usize, sigma: f64, seed: u64) -> (Gait, f64) {
    search(start, iterations, lambda, sigma, seed, |g| score(g, obj))
}

/// The (1+λ) search itself, for any score (higher is better); dt is mutated
/// with σ/5. Prints the best score per iteration (it is a dev tool).
fn search<F: Fn(&Gait) -> f64 + Sync>(
    start: &Gait,
    iterations: usize,
    lambda: usize,
    sigma: f64,
    seed: u64,
    score: F,
) -> (Gait, f64) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, 1.0).expect("unit normal");
    let mut best = start.clone();
    let mut best_s = score(&best);
    eprintln!("start score {best_s:.2}");
    for it in 0..iterations {
        let base = to_vec(&best);
        let mutants: Vec<Gait> = (0..lambda)
            .map(|_| {
                let v: Vec<f64> = base
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| x + normal.sample(&mut rng) * if i == 0 { sigma * 0.2 } else { sigma })
                    .collect();
                from_vec(&start.name, &v)
            })
            .collect();
        let scores: Vec<f64> = mutants.par_iter().map(&score).collect();
        for (m, s) in mutants.into_iter().zip(scores) {
            if s >= best_s {
                best = m;
                best_s = s;
            }
        }
        eprintln!("iteration {it}: best {best_s:.2}");
    }
    (best, best_s)
}

/// A mini stair dataset to tune a gait's robustness on: the same trial and
/// success rule as `stairs_dataset`, on a few stances, distances and heights.
#[derive(Debug, Clone)]
pub struct StairObjective {
    /// Gait set the candidate replaces gait `g` in (the others give stances).
    pub gaits: GaitSet,
    pub g: usize,
    /// Stances from the other gaits' normal execution (fixed while tuning).
    pub fixed_stances: Vec<BodyState>,
    /// Right touchdowns of the candidate's own normal execution to use.
    pub own_stances: usize,
    pub distances: Vec<f64>,
    pub heights: Vec<f64>,
    /// Flat-ground speed band (m/s) over 10–30 s; outside it costs score.
    pub speed_band: (f64, f64),
}

impl StairObjective {
    /// `per_gait` stances from each other gait's normal execution at 10–20 s.
    pub fn new(gaits: GaitSet, g: usize, per_gait: usize, distances: Vec<f64>, heights: Vec<f64>) -> StairObjective {
        let set = Arc::new(gaits.clone());
        let cfg = DatasetConfig::default();
        let mut fixed_stances = Vec::new();
        for other in (0..gaits.gaits.len()).filter(|&o| o != g) {
            let (tds, _) = normal_touchdowns(&set, other, cfg.warmup_s, cfg.warmup_s + cfg.sample_s, cfg.dt_s);
            let right: Vec<_> = tds.iter().filter(|t| t.side == Side::Right).collect();
            for k in 0..per_gait.min(right.len()) {
                let b = right[k * right.len() / per_gait].body;
                fixed_stances.push(normalised(&b));
            }
        }
        StairObjective { gaits, g, fixed_stances, own_stances: 4, distances, heights, speed_band: (1.35, 1.65) }
    }

    /// Score: 100 × stair success fraction, plus up to 30 for 30 s of flat
    /// walking, minus 20 per m/s outside the speed band.
    pub fn score(&self, cand: &Gait) -> f64 {
        let mut set = self.gaits.clone();
        set.gaits[self.g] = cand.clone();
        let set = Arc::new(set);
        let cfg = DatasetConfig::default();
        let (tds, fall) = normal_touchdowns(&set, self.g, cfg.warmup_s, 30.0, cfg.dt_s);
        let survived = tds.last().map_or(0.0, |t| t.time_s);
        if fall.is_some() || tds.len() < 10 {
            return survived;
        }
        let (first, last) = (tds.first().unwrap(), tds.last().unwrap());
        let v = (last.body.hip().0 .0 - first.body.hip().0 .0) / (last.time_s - first.time_s);
        let off = (self.speed_band.0 - v).max(v - self.speed_band.1).max(0.0);
        let window: Vec<_> = tds.iter().filter(|t| t.time_s <= cfg.warmup_s + cfg.sample_s).collect();
        let mut reference = Reference { sets: vec![Vec::new(); set.gaits.len()] };
        reference.sets[self.g] = window.iter().map(|t| descriptor(&t.body, t.ground_y)).collect();
        let right: Vec<_> = window.iter().filter(|t| t.side == Side::Right).collect();
        let mut stances = self.fixed_stances.clone();
        for k in 0..self.own_stances.min(right.len()) {
            let b = right[k * right.len() / self.own_stances].body;
            stances.push(normalised(&b));
        }
        let trials: Vec<(usize, f64, f64)> = (0..stances.len())
            .flat_map(|s| self.distances.iter().flat_map(move |&d| self.heights.iter().map(move |&h| (s, d, h))))
            .collect();
        let ok = trials
            .iter()
            .filter(|&&(s, d, h)| {
                stair_trial(&set, &reference, &cfg, &stances[s], d, h, self.g).reason == Reason::Success
            })
            .count();
        100.0 * ok as f64 / trials.len() as f64 + 30.0 - 20.0 * off
    }
}

/// (1+λ) search on a [`StairObjective`] (the same search as [`tune`]).
pub fn tune_on_stairs(obj: &StairObjective, iterations: usize, lambda: usize, sigma: f64, seed: u64) -> (Gait, f64) {
    search(&obj.gaits.gaits[obj.g], iterations, lambda, sigma, seed, |g| obj.score(g))
}

/// TOML rows for a gait file.
pub fn to_toml(g: &Gait) -> String {
    let sp = |p: &StateParams| {
        format!(
            "{{ cd = {:.3}, cv = {:.3}, torso = {:.3}, swing_hip = {:.3}, swing_knee = {:.3}, swing_ankle = {:.3}, stance_knee = {:.3}, stance_ankle = {:.3} }}",
            p.cd, p.cv, p.torso, p.swing_hip, p.swing_knee, p.swing_ankle, p.stance_knee, p.stance_ankle
        )
    };
    format!(
        "[[gait]]\nname = \"{}\"\ndt = {:.3}\nstate0 = {}\nstate1 = {}\n",
        g.name,
        g.dt,
        sp(&g.state0),
        sp(&g.state1)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_round_trip() {
        let g = GaitSet::builtin().gaits[2].clone();
        assert_eq!(from_vec(&g.name, &to_vec(&g)), g);
        let t = to_toml(&g);
        let back = GaitSet::parse(&t, "t").unwrap();
        assert_eq!(back.gaits[0], g);
    }

    /// Runs the search that produced `pipelines/gaits.toml` (slow: run with
    /// `TUNE=walk|slow_walk|high_step cargo test --release --lib tune_gait -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn tune_gait() {
        let which = std::env::var("TUNE").unwrap_or_else(|_| "walk".into());
        let iters: usize = std::env::var("ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(150);
        let secs: f64 = std::env::var("SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(20.0);
        let gs = GaitSet::builtin();
        let g = &gs.gaits[gs.index(&which).unwrap()];
        let obj = match which.as_str() {
            "walk" => Objective { target_speed: 1.5, seconds: secs, stairs: vec![] },
            "slow_walk" => Objective { target_speed: 1.0, seconds: secs, stairs: vec![] },
            _ => Objective {
                target_speed: 0.9,
                seconds: 20.0,
                stairs: vec![Stair { x: 7.0, h: 0.15 }, Stair { x: 10.0, h: 0.2 }, Stair { x: 13.5, h: 0.25 }],
            },
        };
        let (best, s) = tune(g, &obj, iters, 4, 0.03, 2008);
        eprintln!("score {s:.3}\n{}", to_toml(&best));
    }

    /// Re-tunes a gait for stair robustness on a mini stair dataset (slow:
    /// `TUNE=walk ITERS=60 cargo test --release --lib tune_on_stair_set -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn tune_on_stair_set() {
        let which = std::env::var("TUNE").unwrap_or_else(|_| "walk".into());
        let iters: usize = std::env::var("ITERS").ok().and_then(|s| s.parse().ok()).unwrap_or(60);
        let gs = GaitSet::builtin();
        let g = gs.index(&which).unwrap();
        let mut obj = StairObjective::new(gs, g, 2, vec![0.2, 0.6, 1.0, 1.4, 1.8], vec![0.03, 0.06, 0.09, 0.12]);
        if which != "walk" {
            obj.speed_band = if which == "slow_walk" { (0.85, 1.15) } else { (0.6, 1.6) };
        }
        let (best, s) = tune_on_stairs(&obj, iters, 4, 0.02, 2026);
        eprintln!("score {s:.3}\n{}", to_toml(&best));
    }
}
