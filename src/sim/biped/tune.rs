//! Gait tuning by a seeded (1+λ) random search (the method the spec's tuned
//! rows came from). The prototype's rows did not reproduce in this
//! implementation (spec: "they are sensitive"), so the shipped gait file was
//! re-tuned with [`tune`] from those rows; see `pipelines/gaits.toml`.

use std::sync::Arc;

use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use super::dataset::{
    descriptor, normal_touchdowns, normalised, run_with, stair_trial_pushed, start_episode, DatasetConfig, Reason,
    Reference, Stance, Touchdown, START_FSM_STATE,
};
use super::episode::Episode;
use super::gait::{Gait, GaitSet, StateParams};
use super::model::{BodyState, Coords, Side};
use super::supervisor::{random_course, run_course, CourseConfig, Policy};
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

/// The weights of a [`StairObjective`] score (see [`StairObjective::evaluate`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoreWeights {
    /// Points for climbing every stair of the set (× the success fraction).
    pub success: f64,
    /// Points for surviving the whole flat run (× the fraction survived when it falls).
    pub flat: f64,
    /// Points lost per m/s of flat speed outside the speed band.
    pub speed: f64,
}

impl Default for ScoreWeights {
    /// The weights `pipelines/gaits.toml`'s stair tuning used: 100, 30, 20.
    fn default() -> Self {
        ScoreWeights { success: 100.0, flat: 30.0, speed: 20.0 }
    }
}

/// A candidate's score and what it is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scored {
    pub score: f64,
    /// Fraction of the stair trials that succeeded (0 when the flat run failed).
    pub success_fraction: f64,
    /// Mean flat speed over the sampled touchdowns (NaN when it fell).
    pub speed_mps: f64,
    /// Simulated time of the flat run until its end or a fall.
    pub flat_survived_s: f64,
    /// Simulated time of the whole evaluation (flat run + stair trials).
    pub sim_seconds: f64,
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
    /// Each stair trial is run once per push (m/s added to every link's
    /// horizontal velocity at its start; 0 = the stance as it is): with
    /// several, a candidate scores only for successes that survive a small
    /// change of the state, not for ones that happen to come out right.
    pub pushes_mps: Vec<f64>,
    /// When set, the success fraction is over these random stair courses,
    /// run by the candidate alone, instead of over the stair set.
    pub courses: Option<CourseSet>,
    /// Flat-ground speed band (m/s) over `warmup_s`..`flat_s`; outside it costs score.
    pub speed_band: (f64, f64),
    pub weights: ScoreWeights,
    /// Length of the flat run from the SIMBICON start state (s).
    pub flat_s: f64,
    /// Trial settings (horizon, stable threshold, climb margin, warm-up and
    /// sampling window, physics step), as in `stairs_dataset`.
    pub cfg: DatasetConfig,
}

impl StairObjective {
    /// `per_gait` stances from each other gait's normal execution at 10–20 s.
    pub fn new(gaits: GaitSet, g: usize, per_gait: usize, distances: Vec<f64>, heights: Vec<f64>) -> StairObjective {
        let sources: Vec<usize> = (0..gaits.gaits.len()).filter(|&o| o != g).collect();
        StairObjective::with_stances(gaits, g, &sources, per_gait, 4, distances, heights, DatasetConfig::default())
    }

    /// `per_gait` right-touchdown stances, evenly spaced over the sampling
    /// window of each gait in `sources` (as the input gait file has them; a
    /// source may be `g` itself, then its starting version), plus
    /// `own_stances` from each candidate's own window.
    #[allow(clippy::too_many_arguments)]
    pub fn with_stances(
        gaits: GaitSet,
        g: usize,
        sources: &[usize],
        per_gait: usize,
        own_stances: usize,
        distances: Vec<f64>,
        heights: Vec<f64>,
        cfg: DatasetConfig,
    ) -> StairObjective {
        let set = Arc::new(gaits.clone());
        let mut fixed_stances = Vec::new();
        for &other in sources {
            let (tds, _) = normal_touchdowns(&set, other, cfg.warmup_s, cfg.warmup_s + cfg.sample_s, cfg.dt_s);
            let right: Vec<_> = tds.iter().filter(|t| t.side == Side::Right).collect();
            for k in 0..per_gait.min(right.len()) {
                let b = right[k * right.len() / per_gait].body;
                fixed_stances.push(normalised(&b));
            }
        }
        StairObjective {
            gaits,
            g,
            fixed_stances,
            own_stances,
            distances,
            heights,
            pushes_mps: vec![0.0],
            courses: None,
            speed_band: (1.35, 1.65),
            weights: ScoreWeights::default(),
            flat_s: 30.0,
            cfg,
        }
    }

    /// Score: `weights.success` × stair success fraction, plus
    /// `weights.flat` for `flat_s` of flat walking, minus `weights.speed`
    /// per m/s outside the speed band. A candidate that falls on flat ground
    /// scores `weights.flat` × the fraction of `flat_s` before its fall and
    /// is not tried on stairs (nor is one that makes fewer than 10
    /// touchdowns after the warm-up: it scores `weights.flat`).
    pub fn score(&self, cand: &Gait) -> f64 {
        self.evaluate(cand).score
    }

    /// [`StairObjective::score`] with its parts (courses, if any, of draw 0).
    pub fn evaluate(&self, cand: &Gait) -> Scored {
        self.evaluate_on(cand, 0)
    }

    /// [`StairObjective::evaluate`] on the courses of `draw` (see
    /// [`CourseSet::courses`]; the stair set does not depend on it).
    pub fn evaluate_on(&self, cand: &Gait, draw: usize) -> Scored {
        let mut set = self.gaits.clone();
        set.gaits[self.g] = cand.clone();
        let set = Arc::new(set);
        let cfg = &self.cfg;
        let w = self.weights;
        // The flat run (as `normal_touchdowns`, keeping the time of a fall).
        let mut ep = start_episode(&set, self.g, cfg.dt_s);
        let mut tds = Vec::new();
        let fall = run_with(&mut ep, self.flat_s, |_, td| {
            if td.time_s >= cfg.warmup_s {
                tds.push(*td);
            }
            None
        });
        if fall.is_some() || tds.len() < 10 {
            let survived = ep.time.min(self.flat_s);
            return Scored {
                score: w.flat * survived / self.flat_s,
                success_fraction: 0.0,
                speed_mps: f64::NAN,
                flat_survived_s: survived,
                sim_seconds: ep.time,
            };
        }
        let (first, last) = (tds.first().unwrap(), tds.last().unwrap());
        let v = (last.body.hip().0 .0 - first.body.hip().0 .0) / (last.time_s - first.time_s);
        let off = (self.speed_band.0 - v).max(v - self.speed_band.1).max(0.0);
        let (frac, sim) = match &self.courses {
            Some(cs) => self.course_success(&set, cs, draw),
            None => self.stair_set_success(&set, &tds),
        };
        Scored {
            score: w.success * frac + w.flat - w.speed * off,
            success_fraction: frac,
            speed_mps: v,
            flat_survived_s: self.flat_s,
            sim_seconds: sim,
        }
    }

    /// The stair set's success fraction for the candidate set `set`, whose
    /// flat run gave the touchdowns `tds` (its stable-gait states and own
    /// stances), and the simulated time, flat run included.
    fn stair_set_success(&self, set: &Arc<GaitSet>, tds: &[Touchdown]) -> (f64, f64) {
        let cfg = &self.cfg;
        let window: Vec<_> = tds.iter().filter(|t| t.time_s <= cfg.warmup_s + cfg.sample_s).collect();
        let mut reference = Reference { sets: vec![Vec::new(); set.gaits.len()] };
        reference.sets[self.g] = window.iter().map(|t| descriptor(&t.body, t.ground_y)).collect();
        let right: Vec<_> = window.iter().filter(|t| t.side == Side::Right).collect();
        let mut stances = self.fixed_stances.clone();
        for k in 0..self.own_stances.min(right.len()) {
            let b = right[k * right.len() / self.own_stances].body;
            stances.push(normalised(&b));
        }
        let trials: Vec<(usize, f64, f64, f64)> = (0..stances.len())
            .flat_map(|s| {
                self.distances.iter().flat_map(move |&d| {
                    self.heights.iter().flat_map(move |&h| self.pushes_mps.iter().map(move |&v| (s, d, h, v)))
                })
            })
            .collect();
        let mut ok = 0;
        let mut sim = self.flat_s;
        for &(s, d, h, v) in &trials {
            let r = stair_trial_pushed(set, &reference, cfg, &stances[s], d, h, self.g, v);
            sim += r.time_s;
            ok += (r.reason == Reason::Success) as usize;
        }
        (ok as f64 / trials.len().max(1) as f64, sim)
    }

    /// The share of the stairs of draw `draw`'s courses that the candidate
    /// climbs alone from the course start, and the simulated time, flat run
    /// included.
    fn course_success(&self, set: &Arc<GaitSet>, cs: &CourseSet, draw: usize) -> (f64, f64) {
        // The reference sets only serve the oracle.
        let none = Reference { sets: vec![Vec::new(); set.gaits.len()] };
        let (mut climbed, mut sim) = (0usize, self.flat_s);
        let courses = cs.courses(draw);
        for terrain in &courses {
            let r = run_course(set, &none, &self.cfg, &cs.cfg, terrain, &cs.start, &Policy::Single(self.g));
            climbed += r.stairs_climbed;
            sim += r.time_s;
        }
        (climbed as f64 / (courses.len() * cs.cfg.stairs).max(1) as f64, sim)
    }
}

/// Random stair courses for [`StairObjective`]: `count` courses of
/// `cfg.stairs` stairs each, from `start`, drawn anew for each `draw` (a
/// CMA-ES generation: its candidates share them), so that a search cannot
/// fit the outcomes of a fixed few courses.
#[derive(Debug, Clone)]
pub struct CourseSet {
    pub cfg: CourseConfig,
    pub start: Stance,
    pub count: usize,
    pub seed: u64,
}

impl CourseSet {
    /// The courses of one draw: course c of draw k from seed
    /// `derive_seed(seed, "draw{k}/course{c}")`.
    pub fn courses(&self, draw: usize) -> Vec<Terrain> {
        (0..self.count)
            .map(|c| random_course(&self.cfg, crate::seed::derive_seed(self.seed, &format!("draw{draw}/course{c}"))))
            .collect()
    }
}

/// The names of the 17 numbers of [`to_vec`], in its order: `dt`, then
/// `state0.<field>` and `state1.<field>` for the 8 fields of [`StateParams`].
pub const PARAM_NAMES: [&str; 17] = [
    "dt",
    "state0.cd",
    "state0.cv",
    "state0.torso",
    "state0.swing_hip",
    "state0.swing_knee",
    "state0.swing_ankle",
    "state0.stance_knee",
    "state0.stance_ankle",
    "state1.cd",
    "state1.cv",
    "state1.torso",
    "state1.swing_hip",
    "state1.swing_knee",
    "state1.swing_ankle",
    "state1.stance_knee",
    "state1.stance_ankle",
];

/// Index of a parameter name in [`PARAM_NAMES`].
pub fn param_index(name: &str) -> Option<usize> {
    PARAM_NAMES.iter().position(|n| *n == name)
}

/// What kind of number a parameter is (it decides its default range).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// `dt` (s).
    Duration,
    /// `cd` (rad/m), `cv` (rad s/m).
    Gain,
    /// Targets (rad).
    Angle,
}

pub fn param_kind(name: &str) -> ParamKind {
    if name == "dt" {
        ParamKind::Duration
    } else if name.ends_with(".cd") || name.ends_with(".cv") {
        ParamKind::Gain
    } else {
        ParamKind::Angle
    }
}

/// The parameters a search moves, each with its range; the search works in
/// unit-box coordinates u ∈ [0, 1] (u = (v − lo) / (hi − lo)).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSpace {
    /// Indices into [`PARAM_NAMES`], in the order given.
    pub index: Vec<usize>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

impl ParamSpace {
    pub fn names(&self) -> Vec<&'static str> {
        self.index.iter().map(|&i| PARAM_NAMES[i]).collect()
    }
    /// The start gait's values in unit coordinates (may lie outside [0, 1]).
    pub fn to_unit(&self, g: &Gait) -> Vec<f64> {
        let v = to_vec(g);
        self.index.iter().enumerate().map(|(k, &i)| (v[i] - self.lo[k]) / (self.hi[k] - self.lo[k])).collect()
    }
    /// `base` with the moved parameters set from unit coordinates `u`, each
    /// rounded to 0.001 (the gait file's precision, so the gait written is the
    /// gait scored).
    pub fn gait(&self, base: &Gait, u: &[f64]) -> Gait {
        let mut v = to_vec(base);
        for (k, &i) in self.index.iter().enumerate() {
            let x = self.lo[k] + u[k].clamp(0.0, 1.0) * (self.hi[k] - self.lo[k]);
            v[i] = (x * 1000.0).round() / 1000.0;
        }
        Gait { name: base.name.clone(), dt: v[0], state0: sp_from(&v[1..9]), state1: sp_from(&v[9..17]) }
    }
}

/// A gait file's text: a comment header, then every gait as `[[gait]]`
/// tables with each number in Rust's shortest round-trip form (so
/// [`GaitSet::parse`] reads back exactly these gaits).
pub fn gait_file_text(header: &str, set: &GaitSet) -> String {
    let sp = |p: &StateParams| {
        format!(
            "{{ cd = {:?}, cv = {:?}, torso = {:?}, swing_hip = {:?}, swing_knee = {:?}, swing_ankle = {:?}, stance_knee = {:?}, stance_ankle = {:?} }}",
            p.cd, p.cv, p.torso, p.swing_hip, p.swing_knee, p.swing_ankle, p.stance_knee, p.stance_ankle
        )
    };
    let mut s = String::new();
    for line in header.lines() {
        s.push_str(&format!("# {line}\n").replace("# \n", "#\n"));
    }
    for g in &set.gaits {
        s.push_str(&format!(
            "\n[[gait]]\nname = \"{}\"\ndt = {:?}\nstate0 = {}\nstate1 = {}\n",
            g.name,
            g.dt,
            sp(&g.state0),
            sp(&g.state1)
        ));
    }
    s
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
    fn gait_file_text_reads_back_exactly() {
        let mut gs = GaitSet::builtin();
        gs.gaits[1].state0.cd = 0.1 + 0.2; // not representable in 3 decimals
        gs.gaits[0].dt = 1.0;
        let text = gait_file_text("tuned\n\nby a test", &gs);
        assert!(text.starts_with("# tuned\n#\n# by a test\n"), "{text}");
        assert_eq!(GaitSet::parse(&text, "t").unwrap(), gs);
    }

    #[test]
    fn param_names_follow_the_vector_order() {
        let g = GaitSet::builtin().gaits[2].clone();
        let v = to_vec(&g);
        assert_eq!(v[param_index("dt").unwrap()], g.dt);
        assert_eq!(v[param_index("state0.swing_knee").unwrap()], g.state0.swing_knee);
        assert_eq!(v[param_index("state1.stance_ankle").unwrap()], g.state1.stance_ankle);
        assert_eq!(param_kind("state1.cv"), ParamKind::Gain);
        assert_eq!(param_kind("state1.torso"), ParamKind::Angle);
        let space = ParamSpace { index: vec![0, 4], lo: vec![0.2, 0.0], hi: vec![0.4, 2.0] };
        let u = space.to_unit(&g);
        assert_eq!(space.gait(&g, &u), g);
        let moved = space.gait(&g, &[1.0, 0.25]);
        assert_eq!((moved.dt, moved.state0.swing_hip), (0.4, 0.5));
        assert_eq!(moved.state0.cd, g.state0.cd);
    }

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
