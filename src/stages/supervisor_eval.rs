//! Stage `supervisor_eval`: seeded random stair courses run under each
//! single controller, the supervisor with the EP classifiers, the supervisor
//! with the Laplace classifiers, and the oracle (seed §2.2 and §5: "the
//! biped was able to climb over stairs as planned").
//!
//! The controllers are those of the gait file (input `gaits`, the same file
//! `stairs_dataset` labels with), any number of them, in the file's order,
//! which is the supervisor's priority order. The classifiers come from
//! `gpc_train` model files (input `models`, a list): one per controller and
//! method, their label `success_<controller>`; [`load_classifier`] is the one
//! place that reads them. Decision rule, oracle and the touchdowns at which a
//! supervisor asks: [`crate::sim::biped::supervisor`].
//!
//! Metrics, per policy `<p>` (each controller by name, each classifier
//! method, `oracle`), with 95 % intervals as `ci95_lo_<metric>` and
//! `ci95_hi_<metric>`:
//! - `completion_rate_<p>`: courses completed (the hip `finish_margin_m`
//!   past the last edge), Wilson score interval;
//! - `prefix_completion_k<k>_<p>` for k in 1, 2, 4, 8 (those ≤ `stairs`):
//!   the course's first k stairs completed (the hip `finish_margin_m` past
//!   the k-th edge at a touchdown; the later stairs are still on the course,
//!   so this approximates a k-stair course), Wilson;
//! - `stair_success_rate_<p>`: stairs climbed / stairs attempted, pooled over
//!   courses (a course that ends before its last stair attempted one more
//!   than it climbed); Wilson, which treats stairs as independent trials
//!   (they are not quite: stairs of one course share its state);
//! - `mean_stairs_<p>`: stairs climbed per course, Student t interval
//!   mean ± t(0.975, n−1)·s/√n, clipped to [0, `stairs`];
//! - `falls_<p>`: courses that ended in a fall; `courses_<p>`: courses run.
//!
//! For every pair of classifier methods `<a>`, `<b>` (e.g. `ep`, `laplace`),
//! compared course by course: `paired_<a>_<b>_courses_differ` (stairs
//! climbed or completion differ), `paired_<a>_<b>_completed_only_<a>` and
//! `…_only_<b>` with `paired_<a>_<b>_mcnemar_p` (exact McNemar test on
//! completion), and `paired_<a>_<b>_more_stairs_<a>`, `…_<b>` with
//! `paired_<a>_<b>_sign_p` (exact sign test on stairs climbed).
//!
//! Cost: every course is run once for all policies together
//! ([`run_course_shared`]), simulating a stretch of course once for the
//! policies whose choices have agreed so far (the EP and Laplace
//! supervisors, or a supervisor and the controller it keeps choosing), and
//! the oracle reads the look-ahead of the controller it is running off the
//! log of its last simulated look-ahead; both are exact (tests in
//! `tests/biped_supervisor.rs`).

use std::path::Path;
use std::sync::Arc;

use anyhow::{bail, Context};
use rayon::prelude::*;

use super::params::ParamError;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::report::stats::{mcnemar_exact, mean_ci95, wilson, Z95};
use crate::seed::derive_seed;
use crate::sim::biped::dataset::{self as ds, DatasetConfig, Reference, Stance};
use crate::sim::biped::supervisor::{
    random_course, run_course_shared, Bound, ChoiceRule, Classifier, CourseConfig, CourseResult, Policy,
};
use crate::sim::biped::{GaitSet, Side};

crate::stage_params! {
    pub struct SupervisorParams {
        /// Random stair courses.
        courses: usize = 200, unit "courses";
        /// Stairs per course.
        stairs: usize = 8, unit "stairs";
        /// Lowest stair.
        height_min_m: f64 = 0.03, unit "m";
        /// Highest stair.
        height_max_m: f64 = 0.30, unit "m";
        /// Shortest flat run before a stair.
        gap_min_m: f64 = 1.0, unit "m";
        /// Longest flat run before a stair.
        gap_max_m: f64 = 3.0, unit "m";
        /// Simulated time limit per course.
        horizon_s: f64 = 40.0, unit "s";
        /// The course is complete when the hip is this far past the last stair edge.
        finish_margin_m: f64 = 1.0, unit "m";
        /// Oracle look-ahead per controller (the dataset's trial horizon).
        lookahead_s: f64 = 5.0, unit "s";
        /// Physics step.
        dt_s: f64 = 0.001, unit "s";
        /// Normal execution before the start stance and the stable-gait states are sampled (as in stairs_dataset).
        warmup_s: f64 = 10.0, unit "s";
        /// Window of normal execution sampled for the stable-gait states.
        sample_s: f64 = 10.0, unit "s";
        /// Climb margin past a stair edge (as in stairs_dataset).
        climb_margin_m: f64 = 0.3, unit "m";
        /// Stable-gait distance threshold used by the oracle (as in stairs_dataset).
        stable_threshold: f64 = 3.0, unit "mixed";
        /// A classifier predicts success when its probability exceeds this (the seed's rule: 0.5).
        threshold: f64 = 0.5, unit "probability";
        /// How the probabilities make a choice: `priority` (the seed's: the first controller in the gait file's order with p > threshold, else the most probable) or `most_probable`.
        rule: ChoiceRule = ChoiceRule::Priority, unit "";
        /// Nearest stair distance of the classifiers' training grid (stairs_dataset); closer stairs are not queried.
        distance_min_m: f64 = 0.10, unit "m";
        /// Farthest stair distance of that grid; farther stairs are queried at this distance.
        distance_max_m: f64 = 2.5, unit "m";
        /// Appended to each classifier policy's name (`ep` → `ep<suffix>`), to tell supervisors apart in one report (e.g. `_agg`).
        policy_suffix: String = String::new(), unit "";
        /// Also run each single controller and the oracle (off: the classifier policies only).
        baselines: bool = true, unit "";
    }
}

/// Reads one classifier model file. Wired to `crate::gp::GpcModel::load` at merge.
pub fn load_classifier(path: &Path) -> anyhow::Result<Box<dyn Classifier>> {
    Ok(Box::new(GpClassifier(crate::gp::GpcModel::load(path)?)))
}

/// A trained GP classifier (the `model` output of `gpc_train`) as the supervisor sees it.
struct GpClassifier(crate::gp::GpcModel);

impl Classifier for GpClassifier {
    fn label(&self) -> &str {
        &self.0.label
    }
    fn method(&self) -> &str {
        &self.0.method
    }
    fn features(&self) -> &[String] {
        &self.0.features
    }
    fn p_success(&self, row: &[f64]) -> f64 {
        self.0.predict_proba(&[row.to_vec()])[0]
    }
}

pub struct SupervisorEval;

/// Course lengths whose completion is reported (the first k stairs of each course).
pub const PREFIXES: [usize; 4] = [1, 2, 4, 8];

/// Inserts `name` with its 95 % interval as `ci95_lo_<name>`, `ci95_hi_<name>`.
fn with_ci(m: &mut Metrics, name: String, (v, lo, hi): (f64, f64, f64)) {
    m.insert(format!("ci95_lo_{name}"), lo);
    m.insert(format!("ci95_hi_{name}"), hi);
    m.insert(name, v);
}

fn rate(k: usize, n: usize) -> (f64, f64, f64) {
    let (lo, hi) = wilson(k, n, Z95);
    (k as f64 / n.max(1) as f64, lo, hi)
}

/// One policy's metrics over its courses (see the module doc); `stairs` per course.
pub fn policy_metrics(name: &str, res: &[CourseResult], stairs: usize) -> Metrics {
    let mut m = Metrics::new();
    let n = res.len();
    with_ci(&mut m, format!("completion_rate_{name}"), rate(res.iter().filter(|r| r.completed).count(), n));
    for k in PREFIXES.iter().copied().filter(|&k| k <= stairs) {
        let done = res.iter().filter(|r| r.stairs_completed >= k).count();
        with_ci(&mut m, format!("prefix_completion_k{k}_{name}"), rate(done, n));
    }
    let climbed: usize = res.iter().map(|r| r.stairs_climbed.min(stairs)).sum();
    let attempted: usize = res.iter().map(|r| (r.stairs_climbed + 1).min(stairs)).sum();
    with_ci(&mut m, format!("stair_success_rate_{name}"), rate(climbed, attempted));
    let per: Vec<f64> = res.iter().map(|r| r.stairs_climbed as f64).collect();
    let (mean, lo, hi) = mean_ci95(&per);
    with_ci(&mut m, format!("mean_stairs_{name}"), (mean, lo.max(0.0), hi.min(stairs as f64)));
    m.insert(format!("falls_{name}"), res.iter().filter(|r| r.fell).count() as f64);
    m.insert(format!("courses_{name}"), n as f64);
    m
}

/// Policies `a` and `b` compared course by course (same courses, same order).
pub fn paired_metrics(a: &str, b: &str, ra: &[CourseResult], rb: &[CourseResult]) -> Metrics {
    let mut m = Metrics::new();
    let pre = format!("paired_{a}_{b}");
    let pairs = || ra.iter().zip(rb);
    let differ = pairs().filter(|(x, y)| x.stairs_climbed != y.stairs_climbed || x.completed != y.completed).count();
    let only_a = pairs().filter(|(x, y)| x.completed && !y.completed).count();
    let only_b = pairs().filter(|(x, y)| !x.completed && y.completed).count();
    let more_a = pairs().filter(|(x, y)| x.stairs_climbed > y.stairs_climbed).count();
    let more_b = pairs().filter(|(x, y)| x.stairs_climbed < y.stairs_climbed).count();
    m.insert(format!("{pre}_courses"), ra.len().min(rb.len()) as f64);
    m.insert(format!("{pre}_courses_differ"), differ as f64);
    m.insert(format!("{pre}_completed_only_{a}"), only_a as f64);
    m.insert(format!("{pre}_completed_only_{b}"), only_b as f64);
    m.insert(format!("{pre}_mcnemar_p"), mcnemar_exact(only_a, only_b));
    m.insert(format!("{pre}_more_stairs_{a}"), more_a as f64);
    m.insert(format!("{pre}_more_stairs_{b}"), more_b as f64);
    m.insert(format!("{pre}_sign_p"), mcnemar_exact(more_a, more_b));
    m
}

/// Groups loaded classifiers by method into one bound set per method, in gait order.
pub fn classifier_policies(
    models: Vec<(String, Box<dyn Classifier>)>,
    gaits: &GaitSet,
) -> anyhow::Result<Vec<(String, Policy)>> {
    let mut by_method: Vec<(String, Vec<Option<Bound>>)> = Vec::new();
    for (path, c) in models {
        let method = c.method().to_string();
        let label = c.label().to_string();
        let name = label
            .strip_prefix("success_")
            .with_context(|| format!("{path}: classifier label `{label}` should be `success_<controller>`"))?;
        let g = gaits.index(name).with_context(|| format!("{path}: classifier label `{label}`"))?;
        let slot = match by_method.iter().position(|(m, _)| *m == method) {
            Some(i) => i,
            None => {
                by_method.push((method.clone(), (0..gaits.gaits.len()).map(|_| None).collect()));
                by_method.len() - 1
            }
        };
        if by_method[slot].1[g].is_some() {
            bail!("{path}: a second `{method}` classifier for `{label}`");
        }
        by_method[slot].1[g] = Some(Bound::new(c).with_context(|| format!("{path}"))?);
    }
    by_method
        .into_iter()
        .map(|(m, set)| {
            let missing: Vec<String> = set
                .iter()
                .enumerate()
                .filter(|(_, b)| b.is_none())
                .map(|(g, _)| format!("success_{}", gaits.gaits[g].name))
                .collect();
            if !missing.is_empty() {
                bail!("models: the `{m}` classifiers lack {}", missing.join(", "));
            }
            Ok((m, Policy::Classifiers(set.into_iter().flatten().collect())))
        })
        .collect()
}

/// Runs every course under every policy (in parallel, collected in order).
pub fn evaluate(
    gaits: &Arc<GaitSet>,
    reference: &Reference,
    dc: &DatasetConfig,
    cc: &CourseConfig,
    start: &Stance,
    courses: &[crate::sim::biped::Terrain],
    policies: &[(String, Policy)],
    on_done: &(dyn Fn() + Sync),
) -> Vec<Vec<CourseResult>> {
    // One job per course, every policy in it (run_course_shared simulates
    // what policies share once); results per policy, course order.
    let refs: Vec<&Policy> = policies.iter().map(|(_, p)| p).collect();
    let per_course: Vec<Vec<CourseResult>> = courses
        .par_iter()
        .map(|course| {
            let r = run_course_shared(gaits, reference, dc, cc, course, start, &refs);
            for _ in 0..refs.len() {
                on_done();
            }
            r
        })
        .collect();
    (0..policies.len()).map(|p| per_course.iter().map(|r| r[p].clone()).collect()).collect()
}

impl SupervisorParams {
    pub(crate) fn configs(&self) -> (DatasetConfig, CourseConfig) {
        let dc = DatasetConfig {
            horizon_s: self.lookahead_s,
            warmup_s: self.warmup_s,
            sample_s: self.sample_s,
            climb_margin_m: self.climb_margin_m,
            stable_threshold: self.stable_threshold,
            dt_s: self.dt_s,
            distance_min_m: self.distance_min_m,
            distance_max_m: self.distance_max_m,
            ..DatasetConfig::default()
        };
        let cc = CourseConfig {
            stairs: self.stairs,
            height_min_m: self.height_min_m,
            height_max_m: self.height_max_m,
            gap_min_m: self.gap_min_m,
            gap_max_m: self.gap_max_m,
            horizon_s: self.horizon_s,
            finish_margin_m: self.finish_margin_m,
            threshold: self.threshold,
            rule: self.rule,
            ..CourseConfig::default()
        };
        (dc, cc)
    }
}

/// The start stance of every course: walk's first right touchdown after the warm-up.
pub fn start_stance(gaits: &Arc<GaitSet>, dc: &DatasetConfig) -> anyhow::Result<Stance> {
    let (tds, _) = ds::normal_touchdowns(gaits, 0, dc.warmup_s, dc.warmup_s + dc.sample_s, dc.dt_s);
    let td = tds
        .iter()
        .find(|t| t.side == Side::Right)
        .context("supervisor_eval: the walk produced no right touchdown after the warm-up")?;
    Ok(Stance { body: ds::normalised(&td.body), source: "walk".into(), gait: 0, steps_after_switch: 0 })
}

impl Stage for SupervisorEval {
    const KIND: &'static str = "supervisor_eval";
    const VERSION: u32 = 4;
    const DOC: &'static str =
        "random stair courses under each controller of the gait file, a supervisor per classifier method and an \
         oracle (seed §2.2). Supervisor rule, at touchdowns like the dataset's stances (stair ahead within the \
         training grid, not mid-climb; elsewhere it keeps the current controller): param `rule`, `priority` (the \
         seed's: the first controller in the gait file's order with p > threshold, else the most probable) or \
         `most_probable`. Oracle: a greedy one-stair look-ahead (each \
         controller in order simulated through the next stair with the dataset's trial; the first that succeeds, \
         else the one that stays up longest), not an upper bound. Reports completion (8 stairs and the first 1, 2, \
         4 stairs), per-stair success and mean stairs with 95 % intervals, and paired EP/Laplace tests";
    type Params = SupervisorParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::one("gaits", "the gait file (TOML, e.g. pipelines/gaits.toml through a `source` stage)"),
            InputDecl::many("models", "gpc_train model files (JSON), one per controller label and method"),
        ]
    }
    fn outputs(_: &SupervisorParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("courses", "courses.parquet", "one row per course and policy")]
    }
    fn check(p: &SupervisorParams) -> Result<(), ParamError> {
        let bad = |key: &str, message: String| Err(ParamError { key: Some(key.to_string()), message });
        if p.courses == 0 || p.stairs == 0 {
            return bad("courses", "courses and stairs must be at least 1".into());
        }
        if !(p.gap_min_m > 0.0 && p.gap_min_m <= p.gap_max_m) {
            return bad(
                "gap_min_m",
                format!("expected 0 < gap_min_m <= gap_max_m, got {} and {}", p.gap_min_m, p.gap_max_m),
            );
        }
        if !(p.height_min_m >= 0.0 && p.height_min_m <= p.height_max_m) {
            return bad(
                "height_min_m",
                format!("expected 0 <= height_min_m <= height_max_m, got {} and {}", p.height_min_m, p.height_max_m),
            );
        }
        if !(p.distance_min_m >= 0.0 && p.distance_min_m < p.distance_max_m) {
            return bad(
                "distance_min_m",
                format!(
                    "expected 0 <= distance_min_m < distance_max_m, got {} and {}",
                    p.distance_min_m, p.distance_max_m
                ),
            );
        }
        if !(p.threshold > 0.0 && p.threshold < 1.0) {
            return bad("threshold", format!("expected a probability in (0, 1), got {}", p.threshold));
        }
        if !(p.dt_s > 0.0 && p.dt_s <= 0.002) {
            return bad("dt_s", format!("expected 0 < dt_s <= 0.002 s, got {}", p.dt_s));
        }
        Ok(())
    }
    fn run(p: &SupervisorParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let gaits = Arc::new(GaitSet::load(ctx.input("gaits")?)?);
        let (dc, cc) = p.configs();
        let mut models = Vec::new();
        for path in ctx.input_list("models") {
            models.push((path.display().to_string(), load_classifier(path)?));
        }
        let mut policies: Vec<(String, Policy)> = Vec::new();
        if p.baselines {
            policies.extend((0..gaits.gaits.len()).map(|g| (gaits.gaits[g].name.clone(), Policy::Single(g))));
        }
        let first_classifier = policies.len();
        policies.extend(
            classifier_policies(models, &gaits)?.into_iter().map(|(m, pol)| (format!("{m}{}", p.policy_suffix), pol)),
        );
        let methods = first_classifier..policies.len();
        if p.baselines {
            policies.push(("oracle".into(), Policy::Oracle));
        }

        let reference = Reference::build(&gaits, &dc);
        let start = start_stance(&gaits, &dc)?;
        let courses: Vec<_> = (0..p.courses)
            .map(|c| random_course(&cc, derive_seed(ctx.seed, &format!("supervisor_eval/course{c}"))))
            .collect();
        let pb = ctx.progress((courses.len() * policies.len()) as u64, "courses");
        let inc = || pb.inc(1);
        let results = evaluate(&gaits, &reference, &dc, &cc, &start, &courses, &policies, &inc);
        pb.finish_and_clear();

        let mut m = Metrics::new();
        let mut table = CourseTable::default();
        for ((name, _), res) in policies.iter().zip(&results) {
            m.extend(policy_metrics(name, res, p.stairs));
            for (c, r) in res.iter().enumerate() {
                table.push(c, name, &courses[c], r);
            }
        }
        for i in methods.clone() {
            for j in (i + 1)..methods.end {
                m.extend(paired_metrics(&policies[i].0, &policies[j].0, &results[i], &results[j]));
            }
        }
        let table = table.into_table(&gaits);
        data::write_parquet(ctx.output("courses")?, &table, &ctx.file_meta()).context("writing the course results")?;
        Ok(m)
    }
}

/// Per-course results, one row per (course, policy).
#[derive(Default)]
struct CourseTable {
    course: Vec<i64>,
    policy: Vec<String>,
    stairs: Vec<String>,
    climbed: Vec<i64>,
    stairs_completed: Vec<i64>,
    completed: Vec<bool>,
    fell: Vec<bool>,
    time_s: Vec<f64>,
    distance_m: Vec<f64>,
    switches: Vec<i64>,
    /// Per gait, gait order.
    choices: Vec<Vec<i64>>,
}

impl CourseTable {
    fn push(&mut self, c: usize, policy: &str, course: &crate::sim::biped::Terrain, r: &CourseResult) {
        self.course.push(c as i64);
        self.policy.push(policy.to_string());
        self.stairs.push(course.stairs.iter().map(|s| format!("{:.3}@{:.3}", s.h, s.x)).collect::<Vec<_>>().join(" "));
        self.climbed.push(r.stairs_climbed as i64);
        self.stairs_completed.push(r.stairs_completed as i64);
        self.completed.push(r.completed);
        self.fell.push(r.fell);
        self.time_s.push(r.time_s);
        self.distance_m.push(r.distance_m);
        self.switches.push(r.switches as i64);
        self.choices.resize(self.choices.len().max(r.choices.len()), Vec::new());
        for (g, &n) in r.choices.iter().enumerate() {
            self.choices[g].push(n as i64);
        }
    }

    fn into_table(self, gaits: &GaitSet) -> Table {
        let mut choices = self.choices;
        choices.resize(gaits.gaits.len(), Vec::new());
        let mut t = Table::new()
            .i64("meta_course", "", self.course)
            .str("policy", self.policy)
            .str("meta_stairs", self.stairs)
            .i64("stairs_climbed", "stairs", self.climbed)
            .i64("stairs_completed", "stairs", self.stairs_completed)
            .bool("completed", self.completed)
            .bool("fell", self.fell)
            .f64("time_s", "s", self.time_s)
            .f64("distance_m", "m", self.distance_m)
            .i64("switches", "touchdowns", self.switches);
        for (g, c) in gaits.gaits.iter().zip(choices) {
            t = t.i64(&format!("touchdowns_{}", g.name), "touchdowns", c);
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_is_read_from_the_pipeline_file_and_reaches_the_course_config() {
        use crate::stages::params::{Params, RawParams};
        let parse = |text: &str| {
            let t: toml::Table = toml::from_str(text).unwrap();
            SupervisorParams::from_raw(&t.into_iter().collect::<RawParams>())
        };
        assert_eq!(parse("").unwrap().configs().1.rule, ChoiceRule::Priority, "the seed's rule by default");
        assert_eq!(parse("rule = \"most_probable\"").unwrap().configs().1.rule, ChoiceRule::MostProbable);
        let e = parse("rule = \"best\"").err().expect("an unknown rule is refused");
        assert!(e.message.contains("best"), "{}", e.message);
    }

    #[test]
    fn a_missing_model_file_is_named_in_the_error() {
        let e = load_classifier(Path::new("models/gpc_walk_ep.json")).err().unwrap().to_string();
        assert!(e.contains("models/gpc_walk_ep.json"), "{e}");
    }

    fn course(climbed: usize, completed_stairs: usize, completed: bool, fell: bool) -> CourseResult {
        CourseResult {
            stairs_climbed: climbed,
            stairs_completed: completed_stairs,
            completed,
            fell,
            time_s: 1.0,
            distance_m: 1.0,
            switches: 0,
            choices: vec![1, 0, 0, 0],
        }
    }

    #[test]
    fn policy_metrics_count_attempts_prefixes_and_intervals() {
        // Four 4-stair courses: all 4 (completed), 2 then a fall, 0 (fell at the first), 4 climbed but fell before the finish.
        let res = [
            course(4, 4, true, false),
            course(2, 2, false, true),
            course(0, 0, false, true),
            course(4, 3, false, true),
        ];
        let m = policy_metrics("tall_step", &res, 4);
        assert_eq!(m["completion_rate_tall_step"], 0.25);
        assert_eq!((m["ci95_lo_completion_rate_tall_step"], m["ci95_hi_completion_rate_tall_step"]), {
            let (lo, hi) = wilson(1, 4, Z95);
            (lo, hi)
        });
        // Attempts: 4 + 3 + 1 + 4 = 12, climbed 10.
        assert!((m["stair_success_rate_tall_step"] - 10.0 / 12.0).abs() < 1e-12);
        assert_eq!(m["mean_stairs_tall_step"], 2.5);
        assert!(m["ci95_lo_mean_stairs_tall_step"] < 2.5 && m["ci95_hi_mean_stairs_tall_step"] > 2.5);
        assert_eq!(m["prefix_completion_k1_tall_step"], 0.75);
        assert_eq!(m["prefix_completion_k2_tall_step"], 0.75);
        assert_eq!(m["prefix_completion_k4_tall_step"], 0.25);
        assert!(!m.contains_key("prefix_completion_k8_tall_step"));
        assert_eq!(m["falls_tall_step"], 3.0);
    }

    #[test]
    fn paired_metrics_compare_course_by_course() {
        let a = [
            course(4, 4, true, false),
            course(1, 1, false, true),
            course(2, 2, false, true),
            course(3, 3, false, true),
        ];
        let b = [
            course(4, 4, true, false),
            course(1, 1, false, true),
            course(4, 4, true, false),
            course(0, 0, false, true),
        ];
        let m = paired_metrics("ep", "laplace", &a, &b);
        assert_eq!(m["paired_ep_laplace_courses_differ"], 2.0);
        assert_eq!(
            (m["paired_ep_laplace_completed_only_ep"], m["paired_ep_laplace_completed_only_laplace"]),
            (0.0, 1.0)
        );
        assert_eq!(m["paired_ep_laplace_mcnemar_p"], 1.0);
        assert_eq!((m["paired_ep_laplace_more_stairs_ep"], m["paired_ep_laplace_more_stairs_laplace"]), (1.0, 1.0));
        assert_eq!(m["paired_ep_laplace_sign_p"], 1.0);
    }
}
