//! The stair dataset of seed §4: stances at right-foot touchdown, extended
//! with the next stair's distance δ and height h, each simulated with each
//! controller and labelled "success" when the biped climbs the stair and then
//! comes close to that controller's stable gait.
//!
//! Definitions (also in `datasets/README.md`):
//! - *Extended state* (19 numbers, [`FEATURE_NAMES`]): the 7 link world
//!   angles and their rates, COM height above the ground under the stance
//!   foot, COM velocity, δ = stair edge x − stance (right) toe x, h.
//! - *Gait descriptor* (17 numbers): the extended state without δ and h.
//! - *Stable-gait set* of a controller: descriptors at the touchdowns of its
//!   normal execution on flat ground from the start state, in the window
//!   [`DatasetConfig::warmup_s`], `warmup_s + sample_s`] (left touchdowns
//!   mirrored, seed §4: "the reversed stance").
//! - *Success* at a touchdown: the hip is `climb_margin_m` past the edge,
//!   the stance heel is on the upper level, and the descriptor's L2 distance
//!   to the nearest member of the controller's stable-gait set is at most
//!   `stable_threshold`. *Failure*: a fall, or no success within
//!   `horizon_s`. So the label is never decided before the stair is reached.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::episode::{Episode, FallReason, StepEvent};
use super::gait::{Fsm, GaitSet};
use super::model::{BodyState, Coords, Side, LINKS, LINK_NAMES};
use super::terrain::Terrain;

/// FSM state the SIMBICON start state is entered in. In the start pose the
/// right leg trails and rotates back at ≈ −v/L (a stance leg), while the left
/// leg swings back at 3 rad/s with its foot at the ground 4 cm ahead of the
/// hip (a swing leg landing): the end of a right stance, state 1.
pub const START_FSM_STATE: u8 = 1;

/// Length of the extended state.
pub const N_FEATURES: usize = 19;
/// Length of the gait descriptor.
pub const N_DESCRIPTOR: usize = 17;

/// Column names of the extended state, with units.
pub fn feature_names() -> Vec<String> {
    let mut v: Vec<String> = LINK_NAMES.iter().map(|l| format!("{l}_angle_rad")).collect();
    v.extend(LINK_NAMES.iter().map(|l| format!("{l}_omega_radps")));
    v.extend(["com_y_m", "com_vx_mps", "com_vy_mps", "stair_distance_m", "stair_height_m"].map(String::from));
    v
}

/// The names of [`feature_names`] as a constant list (for docs and tests).
pub const FEATURE_NAMES: [&str; N_FEATURES] = [
    "torso_angle_rad",
    "r_thigh_angle_rad",
    "r_shin_angle_rad",
    "r_foot_angle_rad",
    "l_thigh_angle_rad",
    "l_shin_angle_rad",
    "l_foot_angle_rad",
    "torso_omega_radps",
    "r_thigh_omega_radps",
    "r_shin_omega_radps",
    "r_foot_omega_radps",
    "l_thigh_omega_radps",
    "l_shin_omega_radps",
    "l_foot_omega_radps",
    "com_y_m",
    "com_vx_mps",
    "com_vy_mps",
    "stair_distance_m",
    "stair_height_m",
];

/// The 17-number gait descriptor of a body at a right-foot touchdown
/// (mirror a left touchdown with [`BodyState::swapped`] first).
pub fn descriptor(b: &BodyState, ground_y: f64) -> [f64; N_DESCRIPTOR] {
    let mut d = [0.0; N_DESCRIPTOR];
    for i in 0..LINKS {
        d[i] = b.links[i].angle;
        d[LINKS + i] = b.links[i].omega;
    }
    let (_, cy, vx, vy) = b.com();
    d[14] = cy - ground_y;
    d[15] = vx;
    d[16] = vy;
    d
}

/// The 19-number extended state (seed §4).
pub fn extended_state(b: &BodyState, ground_y: f64, delta: f64, h: f64) -> [f64; N_FEATURES] {
    let mut x = [0.0; N_FEATURES];
    x[..N_DESCRIPTOR].copy_from_slice(&descriptor(b, ground_y));
    x[17] = delta;
    x[18] = h;
    x
}

/// Sizes, ranges and thresholds of the dataset (the stage's params).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DatasetConfig {
    pub stances: usize,
    pub distances: usize,
    pub heights: usize,
    pub distance_min_m: f64,
    pub distance_max_m: f64,
    pub height_min_m: f64,
    pub height_max_m: f64,
    pub horizon_s: f64,
    pub warmup_s: f64,
    pub sample_s: f64,
    pub switch_steps: usize,
    pub climb_margin_m: f64,
    pub stable_threshold: f64,
    /// Physics step (s).
    pub dt_s: f64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            stances: 40,
            distances: 20,
            heights: 10,
            distance_min_m: 0.10,
            distance_max_m: 2.5,
            height_min_m: 0.03,
            height_max_m: 0.30,
            horizon_s: 5.0,
            warmup_s: 10.0,
            sample_s: 10.0,
            switch_steps: 3,
            climb_margin_m: 0.3,
            stable_threshold: 3.0,
            dt_s: super::episode::DT,
        }
    }
}

fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    if n <= 1 {
        return vec![a];
    }
    (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect()
}

impl DatasetConfig {
    pub fn distance_grid(&self) -> Vec<f64> {
        linspace(self.distance_min_m, self.distance_max_m, self.distances)
    }
    pub fn height_grid(&self) -> Vec<f64> {
        linspace(self.height_min_m, self.height_max_m, self.heights)
    }
    pub fn rows(&self) -> usize {
        self.stances * self.distances * self.heights
    }
}

/// A touchdown seen in a run: time, the body mirrored to a right touchdown
/// and the ground height under the stance foot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Touchdown {
    pub time_s: f64,
    pub side: Side,
    /// The body as a right-foot touchdown (left touchdowns mirrored).
    pub body: BodyState,
    pub ground_y: f64,
}

/// Runs `ep` until `until_s` of its time, calling `on_touchdown` at every
/// touchdown (with the gait switch it returns, if any). Stops at a fall.
pub fn run_with<F: FnMut(&Episode, &Touchdown) -> Option<usize>>(
    ep: &mut Episode,
    until_s: f64,
    mut on_touchdown: F,
) -> Option<FallReason> {
    while ep.time < until_s - 1e-9 {
        match ep.step() {
            StepEvent::Fall(r) => return Some(r),
            StepEvent::Touchdown(side) => {
                let td = touchdown(ep, side);
                if let Some(g) = on_touchdown(ep, &td) {
                    ep.switch_gait(g);
                }
            }
            StepEvent::None => {}
        }
    }
    None
}

/// The touchdown record of the episode's current state.
pub fn touchdown(ep: &Episode, side: Side) -> Touchdown {
    let b = ep.body();
    let body = if side == Side::Right { b } else { b.swapped() };
    let ground_y = ep.terrain.height_at(body.ankle(Side::Right).0);
    Touchdown { time_s: ep.time, side, body, ground_y }
}

/// A run of gait `g` on flat ground from the SIMBICON start state.
pub fn start_episode(gaits: &Arc<GaitSet>, g: usize, dt: f64) -> Episode {
    Episode::new(
        gaits.clone(),
        Terrain::flat(),
        &Coords::simbicon_start().to_body(),
        Fsm { gait: g, state: START_FSM_STATE },
    )
    .with_dt(dt)
}

/// Touchdowns of gait `g`'s normal execution in [t0, t1].
pub fn normal_touchdowns(
    gaits: &Arc<GaitSet>,
    g: usize,
    t0: f64,
    t1: f64,
    dt: f64,
) -> (Vec<Touchdown>, Option<FallReason>) {
    let mut ep = start_episode(gaits, g, dt);
    let mut out = Vec::new();
    let fall = run_with(&mut ep, t1, |_, td| {
        if td.time_s >= t0 {
            out.push(*td);
        }
        None
    });
    (out, fall)
}

/// Per controller, the stable-gait set (descriptors of normal execution).
#[derive(Debug, Clone)]
pub struct Reference {
    pub sets: Vec<Vec<[f64; N_DESCRIPTOR]>>,
}

impl Reference {
    pub fn build(gaits: &Arc<GaitSet>, cfg: &DatasetConfig) -> Reference {
        use rayon::prelude::*;
        let normal: Vec<Vec<Touchdown>> = (0..gaits.gaits.len())
            .into_par_iter()
            .map(|g| normal_touchdowns(gaits, g, cfg.warmup_s, cfg.warmup_s + cfg.sample_s, cfg.dt_s).0)
            .collect();
        Reference::from_normal(&normal)
    }

    /// From each gait's touchdowns in the sampling window (see [`sample_sources`]).
    pub fn from_normal(normal: &[Vec<Touchdown>]) -> Reference {
        Reference {
            sets: normal.iter().map(|tds| tds.iter().map(|t| descriptor(&t.body, t.ground_y)).collect()).collect(),
        }
    }

    /// L2 distance from `d` to the nearest member of gait `g`'s set (∞ if empty).
    pub fn distance(&self, g: usize, d: &[f64; N_DESCRIPTOR]) -> f64 {
        self.sets[g]
            .iter()
            .map(|r| r.iter().zip(d).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt())
            .fold(f64::INFINITY, f64::min)
    }
}

/// Where a stance came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Stance {
    /// A right-foot touchdown, shifted so the right toe is at x = 0.
    pub body: BodyState,
    /// `walk`, or `walk>high_step` for a stance after a switch.
    pub source: String,
    /// Gait the stance was produced by (the new one after a switch).
    pub gait: usize,
    /// Right touchdowns since the switch (0 for normal execution).
    pub steps_after_switch: usize,
}

/// `b` shifted so its right toe is at x = 0 (how stances are stored).
pub fn normalised(b: &BodyState) -> BodyState {
    b.shifted(-b.toe(Side::Right).0, 0.0)
}

/// What the stance sampler and the stable-gait sets are drawn from: each
/// gait's normal-execution touchdowns in [`DatasetConfig::warmup_s`],
/// `warmup_s + sample_s`] (one run per gait, shared by both), and per
/// ordered switch a→b made at a right touchdown after `warmup_s`, the first
/// `switch_steps` right touchdowns after it. All 3 + 6 runs go in one
/// parallel batch.
pub struct Sources {
    pub normal: Vec<Vec<Touchdown>>,
    /// Stance pools: the normal runs' right touchdowns, then the switches.
    pub pools: Vec<Vec<Stance>>,
}

pub fn sample_sources(gaits: &Arc<GaitSet>, cfg: &DatasetConfig) -> Sources {
    let n = gaits.gaits.len();
    let names: Vec<&str> = gaits.gaits.iter().map(|g| g.name.as_str()).collect();
    let mut sources: Vec<(usize, Option<usize>)> = (0..n).map(|g| (g, None)).collect();
    for a in 0..n {
        for b in 0..n {
            if a != b {
                sources.push((a, Some(b)));
            }
        }
    }
    use rayon::prelude::*;
    let runs: Vec<(Vec<Touchdown>, Vec<Stance>)> = sources
        .par_iter()
        .map(|&(a, to)| match to {
            None => {
                let (tds, _) = normal_touchdowns(gaits, a, cfg.warmup_s, cfg.warmup_s + cfg.sample_s, cfg.dt_s);
                let pool = tds
                    .iter()
                    .filter(|t| t.side == Side::Right)
                    .map(|t| Stance {
                        body: normalised(&t.body),
                        source: names[a].to_string(),
                        gait: a,
                        steps_after_switch: 0,
                    })
                    .collect();
                (tds, pool)
            }
            Some(b) => {
                let mut ep = start_episode(gaits, a, cfg.dt_s);
                let mut pool = Vec::new();
                let mut switched = false;
                let mut steps = 0;
                let _ = run_with(&mut ep, cfg.warmup_s + 8.0, |_, td| {
                    if td.side != Side::Right || td.time_s < cfg.warmup_s {
                        return None;
                    }
                    if !switched {
                        switched = true;
                        return Some(b);
                    }
                    steps += 1;
                    if steps <= cfg.switch_steps {
                        pool.push(Stance {
                            body: normalised(&td.body),
                            source: format!("{}>{}", names[a], names[b]),
                            gait: b,
                            steps_after_switch: steps,
                        });
                    }
                    None
                });
                (Vec::new(), pool)
            }
        })
        .collect();
    let (normal, pools): (Vec<_>, Vec<_>) = runs.into_iter().unzip();
    Sources { normal: normal.into_iter().take(n).collect(), pools }
}

/// The stance pool of [`sample_sources`]: `cfg.stances` stances picked
/// round-robin over the sources with a seeded generator. A function of
/// (gaits, cfg, seed) alone.
pub fn stances(gaits: &Arc<GaitSet>, cfg: &DatasetConfig, seed: u64) -> Vec<Stance> {
    pick_stances(sample_sources(gaits, cfg).pools, cfg, seed)
}

/// Round-robin over `pools`, a seeded random member of each in turn.
pub fn pick_stances(mut pools: Vec<Vec<Stance>>, cfg: &DatasetConfig, seed: u64) -> Vec<Stance> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(cfg.stances);
    let mut src = 0;
    let mut misses = 0;
    while out.len() < cfg.stances && misses < pools.len() {
        let np = pools.len();
        let p = &mut pools[src % np];
        src += 1;
        if p.is_empty() {
            misses += 1;
            continue;
        }
        misses = 0;
        let k = rng.random_range(0..p.len());
        out.push(p.remove(k));
    }
    out
}

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Reason {
    Success,
    Fall,
    Timeout,
}

impl Reason {
    pub fn as_str(&self) -> &'static str {
        match self {
            Reason::Success => "success",
            Reason::Fall => "fall",
            Reason::Timeout => "timeout",
        }
    }
}

/// The outcome of one trial.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrialResult {
    pub reason: Reason,
    /// Simulated time until success, fall or timeout (s).
    pub time_s: f64,
    /// Hip x travelled (m).
    pub distance_m: f64,
    /// The hip got `climb_margin_m` past the edge with the stance heel above it.
    pub climbed: bool,
    /// Smallest stable-gait distance at a touchdown after climbing (∞ if none).
    pub stable_distance: f64,
}

/// Runs `ep` with its current gait for up to `horizon_s` more seconds and
/// decides success (module docs): `edge` is the stair to climb, or `None` to
/// ask only for a stable gait (at any touchdown after the first).
pub fn trial(ep: &mut Episode, edge: Option<f64>, reference: &Reference, cfg: &DatasetConfig) -> TrialResult {
    let (t0, x0) = (ep.time, ep.hip().0);
    trial_from(ep, edge, reference, cfg, t0, x0, None)
}

/// The success rule of a trial (module docs), fed one touchdown at a time:
/// the one place that decides, for live trials and replayed logs alike.
struct Judge<'a> {
    edge: Option<f64>,
    cfg: &'a DatasetConfig,
    t0: f64,
    climbed: bool,
    best: f64,
}

impl<'a> Judge<'a> {
    fn new(edge: Option<f64>, cfg: &'a DatasetConfig, t0: f64) -> Self {
        Judge { edge, cfg, t0, climbed: edge.is_none(), best: f64::INFINITY }
    }

    /// Whether the trial succeeds at a touchdown at `time_s`; the stable-gait
    /// distance is asked for only where it can decide.
    fn touchdown(&mut self, time_s: f64, hip_x: f64, heel_x: f64, distance: impl FnOnce() -> f64) -> bool {
        if let Some(e) = self.edge {
            if hip_x > e + self.cfg.climb_margin_m && heel_x > e {
                self.climbed = true;
            }
        }
        if self.climbed && time_s > self.t0 + 0.05 {
            let d = distance();
            self.best = self.best.min(d);
            if d <= self.cfg.stable_threshold {
                return true;
            }
        }
        false
    }
}

/// One touchdown of a logged trial, as the success rule reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LoggedTouchdown {
    time_s: f64,
    hip_x: f64,
    heel_x: f64,
    /// Stable-gait distance for the trial's gait.
    distance: f64,
}

/// How a logged trial's simulation stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
enum LogEnd {
    /// At its last touchdown.
    Success,
    /// In the step that ended at `time_s`, the hip then at `hip_x`.
    Fall { time_s: f64, hip_x: f64 },
    /// Its horizon ran out: what comes after was not simulated.
    Horizon,
}

/// The touchdowns of one trial ([`trial_logged`]): enough to decide the
/// trial of the same run started at a later touchdown without simulating it
/// again ([`TrialLog::replay`]), as far as the log reaches (its horizon, or
/// its own success).
#[derive(Debug, Clone, PartialEq)]
pub struct TrialLog {
    /// The controller the run was under.
    pub gait: usize,
    /// The stair the trial was asked to climb.
    pub edge: Option<f64>,
    touchdowns: Vec<LoggedTouchdown>,
    end: LogEnd,
}

impl TrialLog {
    /// The trial of this same run (same gait, same stair, no change of
    /// controller since) started at its touchdown at time `t0` with the hip
    /// at `x0`, bit for bit what [`trial`] would give from there; `None`
    /// where that trial would need simulated time the log does not cover.
    /// Exact because stepping a clone repeats the run to the bit (same f64
    /// times, same contacts), and a later start only drops touchdowns and
    /// extends the horizon.
    pub fn replay(&self, t0: f64, x0: f64, cfg: &DatasetConfig) -> Option<TrialResult> {
        let mut judge = Judge::new(self.edge, cfg, t0);
        let result = |judge: &Judge, reason, t: f64, hip_x: f64| TrialResult {
            reason,
            time_s: t - t0,
            distance_m: hip_x - x0,
            climbed: judge.climbed && self.edge.is_some(),
            stable_distance: judge.best,
        };
        for td in self.touchdowns.iter().filter(|td| td.time_s > t0) {
            if judge.touchdown(td.time_s, td.hip_x, td.heel_x, || td.distance) {
                return Some(result(&judge, Reason::Success, td.time_s, td.hip_x));
            }
        }
        match self.end {
            LogEnd::Fall { time_s, hip_x } => Some(result(&judge, Reason::Fall, time_s, hip_x)),
            // The log's own success needed touchdowns before `t0` (the climb
            // or the 0.05 s guard): the later trial goes on past it.
            LogEnd::Success | LogEnd::Horizon => None,
        }
    }
}

/// [`trial`], also returning the log that [`TrialLog::replay`] reads.
pub fn trial_logged(
    ep: &mut Episode,
    edge: Option<f64>,
    reference: &Reference,
    cfg: &DatasetConfig,
) -> (TrialResult, TrialLog) {
    let (t0, x0) = (ep.time, ep.hip().0);
    let mut log = TrialLog { gait: ep.fsm.gait, edge, touchdowns: Vec::new(), end: LogEnd::Horizon };
    let r = trial_from(ep, edge, reference, cfg, t0, x0, Some(&mut log));
    (r, log)
}

/// [`trial`] of a run that started at time `t0` with its hip at `x0`, `ep`
/// being a state of it in which `climbed` is still false (the hip not past
/// the edge): steps `ep` under its gait until success, fall or the horizon,
/// judging every touchdown, and fills `log` if given.
fn trial_from(
    ep: &mut Episode,
    edge: Option<f64>,
    reference: &Reference,
    cfg: &DatasetConfig,
    t0: f64,
    x0: f64,
    mut log: Option<&mut TrialLog>,
) -> TrialResult {
    let g = ep.fsm.gait;
    let mut judge = Judge::new(edge, cfg, t0);
    let mut result = None;
    while ep.time < t0 + cfg.horizon_s - 1e-9 {
        match ep.step() {
            StepEvent::Fall(_) => {
                result = Some(Reason::Fall);
                if let Some(log) = log.as_deref_mut() {
                    log.end = LogEnd::Fall { time_s: ep.time, hip_x: ep.hip().0 };
                }
                break;
            }
            StepEvent::Touchdown(side) => {
                let td = touchdown(ep, side);
                let (hip_x, heel_x) = (td.body.hip().0 .0, td.body.heel(Side::Right).0);
                let distance = || reference.distance(g, &descriptor(&td.body, td.ground_y));
                let success = match log.as_deref_mut() {
                    Some(log) => {
                        let distance = distance();
                        log.touchdowns.push(LoggedTouchdown { time_s: ep.time, hip_x, heel_x, distance });
                        judge.touchdown(ep.time, hip_x, heel_x, || distance)
                    }
                    None => judge.touchdown(ep.time, hip_x, heel_x, distance),
                };
                if success {
                    result = Some(Reason::Success);
                    if let Some(log) = log.as_deref_mut() {
                        log.end = LogEnd::Success;
                    }
                    break;
                }
            }
            StepEvent::None => {}
        }
    }
    TrialResult {
        reason: result.unwrap_or(Reason::Timeout),
        time_s: ep.time - t0,
        distance_m: ep.hip().0 - x0,
        climbed: judge.climbed && edge.is_some(),
        stable_distance: judge.best,
    }
}

/// One dataset trial: stance `body` (right toe at x = 0), a stair δ ahead of
/// the right toe of height h, gait `g` entered in state 0.
pub fn stair_trial(
    gaits: &Arc<GaitSet>,
    reference: &Reference,
    cfg: &DatasetConfig,
    body: &BodyState,
    delta: f64,
    h: f64,
    g: usize,
) -> TrialResult {
    stair_trial_pushed(gaits, reference, cfg, body, delta, h, g, 0.0)
}

/// [`stair_trial`] with every link's horizontal velocity changed by `push`
/// m/s at the start ([`Episode::push`]; 0 is [`stair_trial`] bit for bit).
#[allow(clippy::too_many_arguments)]
pub fn stair_trial_pushed(
    gaits: &Arc<GaitSet>,
    reference: &Reference,
    cfg: &DatasetConfig,
    body: &BodyState,
    delta: f64,
    h: f64,
    g: usize,
    push: f64,
) -> TrialResult {
    let edge = body.toe(Side::Right).0 + delta;
    let mut ep =
        Episode::new(gaits.clone(), Terrain::single(edge, h), body, Fsm { gait: g, state: 0 }).with_dt(cfg.dt_s);
    if push != 0.0 {
        ep.push(push);
    }
    trial(&mut ep, Some(edge), reference, cfg)
}

/// How far (m) every link's bounding box must stay behind the stair edge
/// for the stair's height not to matter yet. rapier 0.36's broad phase
/// pairs two colliders when their tree leaves overlap: each leaf is the
/// collider's box grown by half the prediction distance (0.01 m) and a
/// 0.04 m skin, and a moving collider's leaf is refitted only when its box
/// leaves it, so it can reach twice the skin ahead. A link can be paired
/// with the stair only within 0.01 + 0.08 + 0.01 + 0.04 = 0.14 m of the
/// edge; 0.25 m keeps a margin over that.
pub const STAIR_CLEAR_M: f64 = 0.25;

/// [`stair_trial`] at each of `heights` (same stance, δ and gait), bit for
/// bit: the run is simulated once while every link is at least
/// [`STAIR_CLEAR_M`] before the edge (until then the stair's collider is
/// paired with nothing, so its height cannot enter the step; a fall or
/// timeout there is every height's outcome), then a copy of it per height
/// continues with that height's stair. Also returns the simulated seconds
/// actually stepped.
pub fn stair_trials(
    gaits: &Arc<GaitSet>,
    reference: &Reference,
    cfg: &DatasetConfig,
    body: &BodyState,
    delta: f64,
    heights: &[f64],
    g: usize,
) -> (Vec<TrialResult>, f64) {
    let Some(&h0) = heights.first() else { return (Vec::new(), 0.0) };
    let edge = body.toe(Side::Right).0 + delta;
    let mut ep =
        Episode::new(gaits.clone(), Terrain::single(edge, h0), body, Fsm { gait: g, state: 0 }).with_dt(cfg.dt_s);
    let (t0, x0) = (ep.time, ep.hip().0);
    // The common part: as `trial_from`'s loop, in which no touchdown can
    // count as climbed while the body is clear of the edge.
    let mut ended = None;
    while ep.time < t0 + cfg.horizon_s - 1e-9 {
        if !ep.clear_of(edge, STAIR_CLEAR_M) {
            break;
        }
        if let StepEvent::Fall(_) = ep.step() {
            ended = Some(Reason::Fall);
            break;
        }
    }
    if ended.is_none() && ep.time >= t0 + cfg.horizon_s - 1e-9 {
        ended = Some(Reason::Timeout);
    }
    let common = ep.time - t0;
    if let Some(reason) = ended {
        let r = TrialResult {
            reason,
            time_s: ep.time - t0,
            distance_m: ep.hip().0 - x0,
            climbed: false,
            stable_distance: f64::INFINITY,
        };
        return (vec![r; heights.len()], common);
    }
    let mut stepped = common;
    let out = heights
        .iter()
        .map(|&h| {
            let mut e = ep.clone();
            if h != h0 {
                e.move_terrain(Terrain::single(edge, h));
            }
            let r = trial_from(&mut e, Some(edge), reference, cfg, t0, x0, None);
            stepped += e.time - ep.time;
            r
        })
        .collect();
    (out, stepped)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default `stable_threshold` (3.0) lies between the spread of a
    /// controller's own later execution (touchdowns at 20–30 s against its
    /// 10–20 s set) and the distance between controllers, so "close to the
    /// stable gait" names one controller's gait. The slow walk wanders more
    /// (up to ≈7 at paper settings), so only walk and high step are held to
    /// the threshold (walk 90 %, high step 75 % of their 20–30 s touchdowns; the walk has rare
    /// excursions to ≈3.5); all three are held to the separation.
    #[test]
    fn stable_threshold_separates_the_gaits() {
        let gaits = Arc::new(GaitSet::builtin());
        let cfg = DatasetConfig::default();
        let reference = Reference::build(&gaits, &cfg);
        for g in 0..3 {
            assert!(reference.sets[g].len() >= 20, "gait {g}: {} touchdowns", reference.sets[g].len());
            for h in 0..3 {
                if h == g {
                    continue;
                }
                let mean = reference.sets[h].iter().map(|r| reference.distance(g, r)).sum::<f64>()
                    / reference.sets[h].len() as f64;
                assert!(mean > cfg.stable_threshold, "gait {h} is on average {mean} from gait {g}'s set");
            }
        }
        // Share of touchdowns at 20–30 s within the threshold, in tenths: walk 9; the high step
        // tuned for tall stairs (session 5) is less regular (22 of 27 measured), so 7.5.
        for (g, tenths) in [(0, 9.0), (2, 7.5)] {
            let (tds, fall) = normal_touchdowns(&gaits, g, 20.0, 30.0, cfg.dt_s);
            assert!(fall.is_none());
            let within = tds
                .iter()
                .filter(|t| reference.distance(g, &descriptor(&t.body, t.ground_y)) <= cfg.stable_threshold)
                .count();
            assert!(
                within as f64 * 10.0 >= tds.len() as f64 * tenths,
                "gait {g}: {within} of {} later touchdowns within",
                tds.len()
            );
        }
    }

    #[test]
    fn extended_state_layout_matches_the_names() {
        assert_eq!(feature_names(), FEATURE_NAMES.map(String::from).to_vec());
        let b = Coords::simbicon_start().to_body();
        let x = extended_state(&b, 0.1, 0.7, 0.2);
        assert_eq!(x[0], b.links[0].angle);
        assert_eq!(x[8], b.links[1].omega);
        assert!((x[14] - (b.com().1 - 0.1)).abs() < 1e-12);
        assert_eq!((x[17], x[18]), (0.7, 0.2));
        let c = DatasetConfig::default();
        assert_eq!(c.distance_grid().len(), 20);
        assert!((c.distance_grid()[19] - 2.5).abs() < 1e-12 && (c.height_grid()[0] - 0.03).abs() < 1e-12);
        assert_eq!(c.rows(), 8000);
    }
}
