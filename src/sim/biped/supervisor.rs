//! The supervisor of seed §2.2: at every touchdown it picks the controller
//! for the next steps. It works with any number N ≥ 1 of controllers: those of
//! the gait set, in the gait file's order, which is the priority order.
//!
//! Policies:
//! - `Single(g)`: controller g throughout.
//! - `Classifiers`: one classifier per controller; at a queried touchdown the
//!   choice follows the [`ChoiceRule`]: `priority` (the seed's rule) takes the
//!   first controller in priority order whose classifier gives
//!   p > `threshold` (0.5 in the seed; with the seed's three controllers:
//!   walk > slow walk > high step), else the controller with the highest p;
//!   `most_probable` takes the controller with the highest p. Ties go to the
//!   higher priority. At touchdowns that are not queried (see
//!   [`course_state`]) the current controller carries on.
//! - `Oracle`: a greedy one-stair look-ahead, not an upper bound. At every
//!   touchdown it clones the episode, runs each controller in priority order
//!   with the dataset's trial (the next stair only, its horizon, its success
//!   test: the stair climbed, then a stable touchdown), and takes the first
//!   that succeeds, stopping there; when none succeeds, the one that stays up
//!   longest. It knows nothing about the stairs after the next one, so a
//!   choice that succeeds on this stair may leave the biped badly placed for
//!   the following one. The look-ahead of the controller already running
//!   is read off the log of its last simulated look-ahead (the one that
//!   chose it, or a later one of the same controller), where that log
//!   reaches far enough ([`TrialLog::replay`]): the same answer, bit for
//!   bit, without simulating the same run again.
//!
//! Left touchdowns are mirrored to right ones before asking a classifier
//! (seed §4: the gaits are symmetric). When no stair lies ahead, a far, low
//! stair (`no_stair_distance_m`, `no_stair_height_m`) stands in for it.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::dataset::{
    extended_state, trial, trial_logged, DatasetConfig, Reason, Reference, Stance, Touchdown, TrialLog, TrialResult,
    FEATURE_NAMES,
};
use super::episode::{Episode, StepEvent};
use super::gait::{Fsm, GaitSet};
use super::model::Side;
use super::terrain::{Stair, Terrain};
use super::BipedError;

/// A binary classifier of "this controller succeeds from this extended state".
/// Implemented by the GP classifiers (`crate::gp::GpcModel`, via `stages::supervisor_eval`)
/// and by hand-written rules in tests.
pub trait Classifier: Send + Sync {
    /// The label it predicts, e.g. `success_walk`.
    fn label(&self) -> &str;
    /// `ep` or `laplace` (or anything, for hand-written rules).
    fn method(&self) -> &str;
    /// Feature column names, in the order `p_success` expects them.
    fn features(&self) -> &[String];
    /// P(success) for raw feature values in `features()` order.
    fn p_success(&self, row: &[f64]) -> f64;
}

/// A classifier with its features looked up in the extended state.
pub struct Bound {
    pub classifier: Box<dyn Classifier>,
    columns: Vec<usize>,
}

impl Bound {
    pub fn new(classifier: Box<dyn Classifier>) -> Result<Bound, BipedError> {
        let columns = classifier
            .features()
            .iter()
            .map(|f| {
                FEATURE_NAMES.iter().position(|n| n == f).ok_or_else(|| BipedError::UnknownFeature {
                    label: classifier.label().to_string(),
                    feature: f.clone(),
                    known: FEATURE_NAMES.join(", "),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Bound { classifier, columns })
    }

    pub fn p(&self, x: &[f64]) -> f64 {
        let row: Vec<f64> = self.columns.iter().map(|&c| x[c]).collect();
        self.classifier.p_success(&row)
    }
}

/// How a supervisor turns its classifiers' probabilities into a choice.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChoiceRule {
    /// The seed's rule: the first controller (priority order) with
    /// p > threshold, else the most probable.
    Priority,
    /// The most probable controller.
    MostProbable,
}

impl ChoiceRule {
    pub const ALL: [ChoiceRule; 2] = [ChoiceRule::Priority, ChoiceRule::MostProbable];

    pub fn as_str(self) -> &'static str {
        match self {
            ChoiceRule::Priority => "priority",
            ChoiceRule::MostProbable => "most_probable",
        }
    }
}

/// The choice of `rule` given each controller's p (priority order); ties go
/// to the higher priority, and a NaN p counts as the lowest.
pub fn choose(p: &[f64], rule: ChoiceRule, threshold: f64) -> usize {
    if rule == ChoiceRule::Priority {
        if let Some(i) = p.iter().position(|&q| q > threshold) {
            return i;
        }
    }
    let key = |q: f64| if q.is_nan() { f64::NEG_INFINITY } else { q };
    let mut best = 0;
    for (i, &q) in p.iter().enumerate() {
        if key(q) > key(p[best]) {
            best = i;
        }
    }
    best
}

/// How the controller is chosen at each touchdown (see the module doc).
pub enum Policy {
    /// One controller (gait index) throughout.
    Single(usize),
    /// One bound classifier per gait, in gait (priority) order.
    Classifiers(Vec<Bound>),
    Oracle,
    /// The oracle simulating every look-ahead afresh (no [`TrialLog::replay`]):
    /// the same choices, slower; the reference the replay is tested and timed against.
    OracleWithoutReplay,
}

/// Course and run settings.
#[derive(Debug, Clone, Serialize)]
pub struct CourseConfig {
    pub stairs: usize,
    pub height_min_m: f64,
    pub height_max_m: f64,
    pub gap_min_m: f64,
    pub gap_max_m: f64,
    /// Simulated time limit of one course (s).
    pub horizon_s: f64,
    /// The course is complete when the hip is this far past the last edge (m).
    pub finish_margin_m: f64,
    pub no_stair_distance_m: f64,
    pub no_stair_height_m: f64,
    /// "Predicted to succeed" means p > threshold (the `priority` rule).
    pub threshold: f64,
    pub rule: ChoiceRule,
}

impl Default for CourseConfig {
    fn default() -> Self {
        CourseConfig {
            stairs: 8,
            height_min_m: 0.03,
            height_max_m: 0.30,
            gap_min_m: 1.0,
            gap_max_m: 3.0,
            horizon_s: 40.0,
            finish_margin_m: 1.0,
            no_stair_distance_m: 2.5,
            no_stair_height_m: 0.03,
            threshold: 0.5,
            rule: ChoiceRule::Priority,
        }
    }
}

/// A seeded random course: the first edge `gap` ahead of x = 0 (the start
/// stance's right toe), then one stair per gap.
pub fn random_course(cfg: &CourseConfig, seed: u64) -> Terrain {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut x = 0.0;
    let mut stairs = Vec::with_capacity(cfg.stairs);
    for _ in 0..cfg.stairs {
        x += rng.random_range(cfg.gap_min_m..=cfg.gap_max_m);
        let h = rng.random_range(cfg.height_min_m..=cfg.height_max_m);
        stairs.push(Stair { x, h });
    }
    Terrain::with_stairs(stairs)
}

/// Result of one course under one policy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CourseResult {
    /// Stairs whose edge the hip passed by the climb margin (at the end of the run).
    pub stairs_climbed: usize,
    /// Leading stairs k completed as a course of their own: the largest k such
    /// that at some touchdown before a fall the hip was `finish_margin_m` past
    /// the k-th edge (the course's first k stairs, with the rest of the course
    /// still ahead: an approximation of a k-stair course, since what lies
    /// beyond stair k can change the supervisor's choices before it).
    /// Equals `stairs` exactly when `completed`.
    pub stairs_completed: usize,
    pub completed: bool,
    pub fell: bool,
    pub time_s: f64,
    pub distance_m: f64,
    /// Touchdowns at which the controller changed.
    pub switches: usize,
    /// Touchdowns spent choosing each controller (one entry per gait, gait order).
    pub choices: Vec<usize>,
}

/// The extended state at a touchdown on a course (mirrored to the right
/// foot), or `None` when the touchdown lies outside the states the
/// classifiers were trained on, so the supervisor keeps its controller:
/// mid-climb (the stair not yet climbed by the dataset's rule, hip
/// `climb_margin_m` past the edge, has its edge behind the stance toe) or a
/// stair closer than `distance_min_m`. A stair beyond `distance_max_m` is
/// queried at `distance_max_m` (the edge of the training grid; the
/// classifiers' 5 s horizon reaches that far at walking speed).
pub fn course_state(td: &Touchdown, terrain: &Terrain, dc: &DatasetConfig, cc: &CourseConfig) -> Option<[f64; 19]> {
    // `td.body` is in the real x frame (mirroring swaps legs only).
    let toe = td.body.toe(Side::Right).0;
    let (delta, h) = match queried_stair(td, terrain, dc) {
        Some(s) if s.x - toe < dc.distance_min_m => return None,
        Some(s) => ((s.x - toe).min(dc.distance_max_m), s.h),
        None => (cc.no_stair_distance_m, cc.no_stair_height_m),
    };
    Some(extended_state(&td.body, td.ground_y, delta, h))
}

/// The dataset's trials from one touchdown, one per controller asked for
/// (the oracle's look-aheads, a course state's labels): each simulated from
/// a clone of the episode switched to that controller, except the running
/// controller's, which is read off `memo` (the log of a trial of this run
/// since it last changed controller) where that log covers it. Given a
/// memo, the simulated trials keep their logs, so that
/// [`LookAheads::update_memo`] can make the chosen controller's the new one.
struct LookAheads<'a> {
    ep: &'a Episode,
    edge: Option<f64>,
    reference: &'a Reference,
    dc: &'a DatasetConfig,
    replayed: Option<TrialResult>,
    /// Per controller, the log of its simulated trial (`None` without a memo).
    logs: Option<Vec<Option<TrialLog>>>,
}

impl<'a> LookAheads<'a> {
    fn new(
        ep: &'a Episode,
        edge: Option<f64>,
        reference: &'a Reference,
        dc: &'a DatasetConfig,
        memo: Option<&Option<TrialLog>>,
    ) -> Self {
        let replayed = memo
            .and_then(Option::as_ref)
            .filter(|log| log.gait == ep.fsm.gait && log.edge == edge)
            .and_then(|log| log.replay(ep.time, ep.hip().0, dc));
        let logs = memo.map(|_| vec![None; ep.gaits.gaits.len()]);
        LookAheads { ep, edge, reference, dc, replayed, logs }
    }

    /// Controller `g`'s trial.
    fn trial(&mut self, g: usize) -> TrialResult {
        if let Some(r) = self.replayed.filter(|_| g == self.ep.fsm.gait) {
            return r;
        }
        let mut ahead = self.ep.clone();
        ahead.switch_gait(g);
        match &mut self.logs {
            Some(logs) => {
                let (r, log) = trial_logged(&mut ahead, self.edge, self.reference, self.dc);
                logs[g] = Some(log);
                r
            }
            None => trial(&mut ahead, self.edge, self.reference, self.dc),
        }
    }

    /// After `chosen` takes over: its simulated trial's log becomes the memo;
    /// a replayed one (the running controller kept) leaves the memo as it is.
    fn update_memo(self, chosen: usize, memo: &mut Option<TrialLog>) {
        if let Some(log) = self.logs.and_then(|mut logs| logs.get_mut(chosen).and_then(Option::take)) {
            *memo = Some(log);
        }
    }
}

fn decide(
    ep: &Episode,
    td: &Touchdown,
    policy: &Policy,
    reference: &Reference,
    dc: &DatasetConfig,
    cc: &CourseConfig,
    memo: &mut Option<TrialLog>,
) -> usize {
    match policy {
        Policy::Single(g) => *g,
        Policy::Classifiers(bound) => match course_state(td, &ep.terrain, dc, cc) {
            Some(x) => choose(&bound.iter().map(|b| b.p(&x)).collect::<Vec<f64>>(), cc.rule, cc.threshold),
            None => ep.fsm.gait,
        },
        Policy::Oracle => oracle_choice(ep, td, reference, dc, Some(memo)),
        Policy::OracleWithoutReplay => oracle_choice(ep, td, reference, dc, None),
    }
}

/// The oracle's choice (module docs). `memo` is the log of the last
/// simulated look-ahead of the controller now running (the run since that
/// touchdown is that look-ahead's run); it is replaced whenever the choice
/// rests on a newly simulated look-ahead. Without `memo`, every look-ahead
/// is simulated (and no log kept).
fn oracle_choice(
    ep: &Episode,
    td: &Touchdown,
    reference: &Reference,
    dc: &DatasetConfig,
    memo: Option<&mut Option<TrialLog>>,
) -> usize {
    let toe = td.body.toe(Side::Right).0;
    let edge = ep.terrain.next_stair(toe).map(|i| ep.terrain.stairs[i].x);
    let mut look = LookAheads::new(ep, edge, reference, dc, memo.as_deref());
    let mut best = (0usize, f64::NEG_INFINITY);
    for g in 0..ep.gaits.gaits.len() {
        let TrialResult { reason, time_s, .. } = look.trial(g);
        if reason == Reason::Success {
            best = (g, f64::INFINITY);
            break;
        }
        // Fallback: the controller that stays up longest.
        let score = if reason == Reason::Timeout { f64::INFINITY } else { time_s };
        if score > best.1 {
            best = (g, score);
        }
    }
    if let Some(memo) = memo {
        look.update_memo(best.0, memo);
    }
    best.0
}

/// Runs one course from `start` (a right-touchdown stance with its toe at
/// x = 0) under `policy`.
pub fn run_course(
    gaits: &Arc<GaitSet>,
    reference: &Reference,
    dc: &DatasetConfig,
    cc: &CourseConfig,
    terrain: &Terrain,
    start: &Stance,
    policy: &Policy,
) -> CourseResult {
    let ctx = CourseCtx { gaits, reference, dc, cc, terrain, start };
    run_shared(&ctx, &[policy], &mut |_, _, _, _| {}).remove(0)
}

/// A touchdown of a course at which a supervisor queries its classifiers
/// ([`course_state`] is `Some`), labelled for every controller by simulation.
#[derive(Debug, Clone)]
pub struct QueryState {
    /// Touchdowns since the course started (0: the start stance).
    pub touchdown: usize,
    pub time_s: f64,
    /// The extended state the classifiers are asked about.
    pub x: [f64; 19],
    /// The controller the policy chose there.
    pub chosen: usize,
    /// Whether a stair lies ahead (else the state describes the stand-in
    /// stair `no_stair_distance_m`, `no_stair_height_m`).
    pub stair_ahead: bool,
    /// Per controller (gait order): the dataset's trial from a clone of the
    /// episode at this touchdown, switched to that controller, on the stair
    /// the state describes (or none, when no stair is ahead).
    pub outcomes: Vec<TrialResult>,
    /// Per perturbation asked of [`course_queries`], per controller: the same
    /// trial from the perturbed state. Empty when none were asked or no stair
    /// is ahead.
    pub perturbed: Vec<Vec<TrialResult>>,
}

/// A change to a course state far below what its features resolve, to see
/// whether a label survives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Perturbation {
    /// The stair ahead, and the course past it, moved by this many metres
    /// (the level the body stands on ends that much later).
    StairShift(f64),
    /// Every link's horizontal velocity changed by this many m/s ([`Episode::push`]).
    Push(f64),
}

/// Runs one course like [`run_course`] and labels every queried touchdown
/// (see [`QueryState`]): the states a supervisor meets on real courses, for
/// dataset aggregation. With `perturbations`, each state with a stair ahead
/// is labelled again after each of them: whether a label holds when the
/// state changes by less than any feature resolves. `replay`: the running
/// controller's label trial is read off the log of its previous one where
/// that covers it (as the oracle does); `false` simulates every label trial,
/// the reference the replay is tested against.
#[allow(clippy::too_many_arguments)]
pub fn course_queries(
    gaits: &Arc<GaitSet>,
    reference: &Reference,
    dc: &DatasetConfig,
    cc: &CourseConfig,
    terrain: &Terrain,
    start: &Stance,
    policy: &Policy,
    perturbations: &[Perturbation],
    replay: bool,
) -> (CourseResult, Vec<QueryState>) {
    let mut out = Vec::new();
    let mut n = 0usize;
    // The log of the running controller's label trial (see `LookAheads`).
    let mut memo: Option<TrialLog> = None;
    let ctx = CourseCtx { gaits, reference, dc, cc, terrain, start };
    let mut res = run_shared(&ctx, &[policy], &mut |_, ep, td, chosen| {
        let k = n;
        n += 1;
        let Some(x) = course_state(td, &ep.terrain, dc, cc) else {
            memo = memo.take().filter(|m| m.gait == chosen);
            return;
        };
        let edge = queried_stair(td, &ep.terrain, dc).map(|s| s.x);
        let ng = ep.gaits.gaits.len();
        let mut look = LookAheads::new(ep, edge, reference, dc, replay.then_some(&memo));
        let outcomes = (0..ng).map(|g| look.trial(g)).collect();
        look.update_memo(chosen, &mut memo);
        let perturbed = match edge {
            Some(e) => perturbations
                .iter()
                .map(|&pert| (0..ng).map(|g| perturbed_trial_from(ep, g, e, pert, reference, dc)).collect())
                .collect(),
            None => Vec::new(),
        };
        out.push(QueryState {
            touchdown: k,
            time_s: td.time_s,
            x,
            chosen,
            stair_ahead: edge.is_some(),
            outcomes,
            perturbed,
        });
    });
    (res.remove(0), out)
}

/// Controller `g`'s trial after `pert`; the stair to climb is the one at `edge`.
fn perturbed_trial_from(
    ep: &Episode,
    g: usize,
    edge: f64,
    pert: Perturbation,
    reference: &Reference,
    dc: &DatasetConfig,
) -> TrialResult {
    let mut ahead = ep.clone();
    let edge = match pert {
        Perturbation::StairShift(dx) => {
            let stairs = ep.terrain.stairs.iter().map(|s| if s.x >= edge { Stair { x: s.x + dx, h: s.h } } else { *s });
            ahead.move_terrain(Terrain::with_stairs(stairs.collect()));
            edge + dx
        }
        Perturbation::Push(dv) => {
            ahead.push(dv);
            edge
        }
    };
    ahead.switch_gait(g);
    trial(&mut ahead, Some(edge), reference, dc)
}

/// The stair a touchdown's extended state describes: the first not yet
/// climbed by the dataset's rule (hip `climb_margin_m` past its edge).
fn queried_stair<'a>(td: &Touchdown, terrain: &'a Terrain, dc: &DatasetConfig) -> Option<&'a Stair> {
    let hip = td.body.hip().0 .0;
    terrain.stairs.iter().find(|s| hip <= s.x + dc.climb_margin_m)
}

/// Runs one course under each of `policies`, as [`run_course`] does one by
/// one, but simulating each stretch of the course once for all the policies
/// that have made the same choices so far: a run is cloned only where their
/// choices part (bit for bit the separate runs, since a clone steps exactly
/// as its original). Supervisors with near-identical classifiers, or a
/// supervisor and the single controller it keeps choosing, share most of a
/// course.
pub fn run_course_shared(
    gaits: &Arc<GaitSet>,
    reference: &Reference,
    dc: &DatasetConfig,
    cc: &CourseConfig,
    terrain: &Terrain,
    start: &Stance,
    policies: &[&Policy],
) -> Vec<CourseResult> {
    let ctx = CourseCtx { gaits, reference, dc, cc, terrain, start };
    run_shared(&ctx, policies, &mut |_, _, _, _| {})
}

/// What every run of one course shares.
struct CourseCtx<'a> {
    gaits: &'a Arc<GaitSet>,
    reference: &'a Reference,
    dc: &'a DatasetConfig,
    cc: &'a CourseConfig,
    terrain: &'a Terrain,
    start: &'a Stance,
}

/// A stretch of a course run by the policies (`members`) that have chosen
/// alike so far, with its running totals.
#[derive(Clone)]
struct Branch {
    ep: Episode,
    /// Policy index and, for the oracle, its look-ahead log (see [`oracle_choice`]).
    members: Vec<(usize, Option<TrialLog>)>,
    choices: Vec<usize>,
    switches: usize,
    stairs_completed: usize,
}

/// The course loop of [`run_course_shared`]; `observe(policy, episode,
/// touchdown, choice)` at every decision of every policy, before the chosen
/// controller takes over (the episode as it is at that touchdown, still
/// under the previous controller).
fn run_shared(
    ctx: &CourseCtx,
    policies: &[&Policy],
    observe: &mut dyn FnMut(usize, &Episode, &Touchdown, usize),
) -> Vec<CourseResult> {
    if policies.is_empty() {
        return Vec::new();
    }
    let (gaits, terrain, cc) = (ctx.gaits, ctx.terrain, ctx.cc);
    let ep = Episode::new(gaits.clone(), terrain.clone(), &ctx.start.body, Fsm { gait: ctx.start.gait, state: 0 })
        .with_dt(ctx.dc.dt_s);
    let x0 = ep.hip().0;
    let root = Branch {
        ep,
        members: (0..policies.len()).map(|p| (p, None)).collect(),
        choices: vec![0; gaits.gaits.len()],
        switches: 0,
        stairs_completed: 0,
    };
    let td0 = Touchdown { time_s: 0.0, side: Side::Right, body: ctx.start.body, ground_y: 0.0 };
    let mut pending = split(ctx, policies, root, &td0, true, observe);
    let finish = terrain.stairs.last().map_or(0.0, |s| s.x) + cc.finish_margin_m;
    let mut results: Vec<Option<CourseResult>> = vec![None; policies.len()];
    while let Some(mut b) = pending.pop() {
        let (mut fell, mut completed) = (false, false);
        while b.ep.time < cc.horizon_s - 1e-9 {
            match b.ep.step() {
                StepEvent::Fall(_) => {
                    fell = true;
                    break;
                }
                StepEvent::Touchdown(side) => {
                    let hip_x = b.ep.hip().0;
                    while b.stairs_completed < terrain.stairs.len()
                        && hip_x > terrain.stairs[b.stairs_completed].x + cc.finish_margin_m
                    {
                        b.stairs_completed += 1;
                    }
                    if hip_x > finish {
                        completed = true;
                        break;
                    }
                    let body = if side == Side::Right { b.ep.body() } else { b.ep.body().swapped() };
                    let ground_y = b.ep.terrain.height_at(body.ankle(Side::Right).0);
                    let td = Touchdown { time_s: b.ep.time, side, body, ground_y };
                    let mut parts = split(ctx, policies, b, &td, false, observe);
                    b = parts.pop().expect("a branch has members");
                    pending.extend(parts);
                }
                StepEvent::None => {}
            }
        }
        let hip_x = b.ep.hip().0;
        let result = CourseResult {
            stairs_climbed: terrain.stairs.iter().filter(|s| hip_x > s.x + ctx.dc.climb_margin_m).count(),
            stairs_completed: b.stairs_completed,
            completed,
            fell,
            time_s: b.ep.time,
            distance_m: hip_x - x0,
            switches: b.switches,
            choices: b.choices.clone(),
        };
        for (p, _) in &b.members {
            results[*p] = Some(result.clone());
        }
    }
    results.into_iter().map(|r| r.expect("every policy finishes its course")).collect()
}

/// Every member of `b` decides at touchdown `td`; the members that chose
/// alike go on together, each group under its choice (the last group in `b`
/// itself, the others in clones). At the start stance (`first`) a choice is
/// not counted as a switch.
fn split(
    ctx: &CourseCtx,
    policies: &[&Policy],
    mut b: Branch,
    td: &Touchdown,
    first: bool,
    observe: &mut dyn FnMut(usize, &Episode, &Touchdown, usize),
) -> Vec<Branch> {
    let mut groups: Vec<(usize, Vec<(usize, Option<TrialLog>)>)> = Vec::new();
    for (p, mut memo) in std::mem::take(&mut b.members) {
        let g = decide(&b.ep, td, policies[p], ctx.reference, ctx.dc, ctx.cc, &mut memo);
        observe(p, &b.ep, td, g);
        match groups.iter_mut().find(|(h, _)| *h == g) {
            Some((_, members)) => members.push((p, memo)),
            None => groups.push((g, vec![(p, memo)])),
        }
    }
    let adopt = |part: &mut Branch, g: usize| {
        if !first && g != part.ep.fsm.gait {
            part.switches += 1;
        }
        part.ep.switch_gait(g);
        part.choices[g] += 1;
    };
    let n = groups.len();
    let mut groups = groups.into_iter();
    let mut out = Vec::with_capacity(n);
    for (g, members) in groups.by_ref().take(n - 1) {
        let mut part = Branch { members, ..b.clone() };
        adopt(&mut part, g);
        out.push(part);
    }
    let (g, members) = groups.next().expect("a branch has members");
    b.members = members;
    adopt(&mut b, g);
    out.push(b);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choice_follows_priority_then_probability() {
        use ChoiceRule::*;
        assert_eq!(choose(&[0.9, 0.9, 0.9], Priority, 0.5), 0);
        assert_eq!(choose(&[0.2, 0.6, 0.9], Priority, 0.5), 1);
        assert_eq!(choose(&[0.2, 0.4, 0.9], Priority, 0.5), 2);
        assert_eq!(choose(&[0.2, 0.4, 0.3], Priority, 0.5), 1);
        assert_eq!(choose(&[0.3, 0.3, 0.3], Priority, 0.5), 0);
        assert_eq!(choose(&[0.6, 0.8, 0.9], Priority, 0.7), 1);
        // most probable ignores the priority order, except on ties
        assert_eq!(choose(&[0.6, 0.8, 0.9], MostProbable, 0.5), 2);
        assert_eq!(choose(&[0.9, 0.6, 0.9], MostProbable, 0.5), 0);
        assert_eq!(choose(&[0.2, 0.6, 0.1, 0.5], MostProbable, 0.5), 1);
        assert_eq!(choose(&[f64::NAN, 0.3, 0.6], MostProbable, 0.5), 2, "a NaN first is not a maximum");
        assert_eq!(choose(&[0.2, f64::NAN, 0.1], Priority, 0.5), 0);
    }

    #[test]
    fn random_courses_respect_their_ranges_and_seed() {
        let cc = CourseConfig::default();
        let t = random_course(&cc, 7);
        assert_eq!(t, random_course(&cc, 7));
        assert_ne!(t, random_course(&cc, 8));
        assert_eq!(t.stairs.len(), 8);
        let mut prev = 0.0;
        for s in &t.stairs {
            assert!(s.x - prev >= 1.0 && s.x - prev <= 3.0);
            assert!(s.h >= 0.03 && s.h <= 0.30);
            prev = s.x;
        }
    }

    #[test]
    fn classifiers_are_asked_only_at_dataset_like_touchdowns() {
        use crate::sim::biped::model::Coords;
        let (dc, cc) = (DatasetConfig::default(), CourseConfig::default());
        let body = Coords::simbicon_start().to_body();
        let toe = body.toe(Side::Right).0;
        let hip = body.hip().0 .0;
        let td = Touchdown { time_s: 0.0, side: Side::Right, body, ground_y: 0.0 };
        let at = |x: f64| Terrain::with_stairs(vec![Stair { x, h: 0.2 }, Stair { x: x + 2.0, h: 0.1 }]);
        // A stair 1 m ahead is queried as it is; one 4 m ahead at the grid's edge.
        let x = course_state(&td, &at(toe + 1.0), &dc, &cc).unwrap();
        assert!((x[17] - 1.0).abs() < 1e-12 && x[18] == 0.2);
        assert_eq!(course_state(&td, &at(toe + 4.0), &dc, &cc).unwrap()[17], dc.distance_max_m);
        // Closer than the grid, or mid-climb (edge behind the toe, hip not yet past it by the margin): no query.
        assert!(course_state(&td, &at(toe + 0.05), &dc, &cc).is_none());
        assert!(course_state(&td, &at(hip - 0.1), &dc, &cc).is_none());
        // Climbed (hip past edge + margin): the next stair counts.
        let x = course_state(&td, &at(hip - dc.climb_margin_m - 0.01), &dc, &cc).unwrap();
        assert_eq!(x[18], 0.1);
    }

    struct Named(Vec<String>);
    impl Classifier for Named {
        fn label(&self) -> &str {
            "success_walk"
        }
        fn method(&self) -> &str {
            "rule"
        }
        fn features(&self) -> &[String] {
            &self.0
        }
        fn p_success(&self, row: &[f64]) -> f64 {
            row[0]
        }
    }

    #[test]
    fn binding_looks_features_up_by_name() {
        let b = Bound::new(Box::new(Named(vec!["stair_height_m".into(), "torso_angle_rad".into()]))).unwrap();
        let mut x = [0.0; 19];
        x[18] = 0.25;
        assert_eq!(b.p(&x), 0.25);
        let e = Bound::new(Box::new(Named(vec!["knee_rad".into()]))).err().unwrap().to_string();
        assert!(e.contains("knee_rad") && e.contains("success_walk"), "{e}");
    }
}
