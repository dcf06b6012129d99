//! Stage `gait_tune`: tunes one controller of a gait file by CMA-ES on a
//! declared stair set, and writes the gait file back with that controller
//! replaced (or appended, when `start_from` adds it), so tuning several
//! controllers is a chain of stages (each one's
//! `gaits` output is the next one's `gaits` input, and the last feeds
//! `stairs_dataset` and `supervisor_eval`).
//!
//! **Objective** ([`StairObjective::evaluate`], higher is better): a
//! candidate replaces `controller` in the input gait set and first walks
//! `flat_s` on flat ground from the SIMBICON start state. If it falls (or
//! makes fewer than 10 touchdowns after `warmup_s`) it scores
//! `weight_flat` × the fraction of `flat_s` it lasted before the fall and
//! nothing else.
//! Otherwise it scores `weight_success` × the fraction of stair trials that
//! succeed + `weight_flat` − `weight_speed` × (m/s of flat speed outside
//! [`speed_min_mps`, `speed_max_mps`]). The stair trials are those of
//! `stairs_dataset` (same trial, same success rule: the stair climbed and
//! then a touchdown within `stable_threshold` of the candidate's own
//! stable-gait set, sampled from its flat run in [`warmup_s`,
//! `warmup_s + sample_s`]) over every (stance, `distances_m`, `heights_m`)
//! triple, each once per `pushes_mps` entry (the start state's horizontal
//! velocities changed by that much; the default, 0 alone, is the stance as
//! it is). Stances: `stances_per_gait` right touchdowns, evenly spaced in
//! that window, of each controller in `stance_gaits` as the input file has
//! it (fixed during the search), plus `own_stances` from each candidate's
//! own window.
//!
//! **Courses instead of the stair set** (`courses` > 0): the success
//! fraction is the share of stairs a candidate climbs alone on `courses`
//! random courses (`course_stairs` stairs of `course_height_min_m` …
//! `course_height_max_m`, gaps as `supervisor_eval`'s) from
//! `supervisor_eval`'s start stance; each generation draws new courses,
//! which all its candidates share (evaluation 0 has draw 0). A best score
//! over generations is then partly a lucky draw, so the gait written is the
//! best on `validation_courses` fresh courses of the start, the best-scoring
//! candidate and the search's final mean (metrics `validation_score_*`,
//! `validation_success_fraction_*`, `validation_chosen` 0/1/2; then
//! `initial_score`/`final_score` and the success fractions are the
//! validation ones, and `best_evaluation` of the mean is `evaluations`).
//!
//! A controller not yet in the file can be added: with `start_from` it is
//! appended (lowest priority) as a copy of that controller and tuned from
//! there.
//!
//! **Search** ([`crate::opt::cmaes`]): (μ/μ_w, λ)-CMA-ES with the tutorial's
//! defaults, λ = `population`, σ₀ = `sigma0`, started at the input
//! controller, for `generations` generations; the start itself is
//! evaluated first (evaluation 0). The stream seed is
//! `derive_seed(pipeline seed, "gait_tune/<controller>/<seed>")`.
//! Each generation's λ candidates are scored in parallel (rayon), each on
//! one thread, and collected in sample order, so the outputs do not depend
//! on the thread count.
//!
//! **Constraints**: each tuned parameter has a range [lo, hi] (`ranges`, or
//! by default the start value ± `span_dt_s` for `dt`, ± `span_gain` for the
//! balance gains `cd`, `cv`, ± `span_angle_rad` for the targets; `dt` is
//! also kept in [0.05, 1] s). The search runs in the unit box (each range
//! mapped onto [0, 1]); a sample outside it is clipped into it for
//! evaluation and ranked with a penalty of `penalty` × its squared distance
//! to the box (in unit coordinates). Every evaluated value is rounded to
//! 0.001, the gait file's precision, so the gait written is exactly a gait
//! that was scored.
//!
//! **Outputs**: `gaits` (`gaits.toml`: the input's controllers in order, the
//! tuned one replaced by the best evaluated candidate, the start if none
//! beat it; a controller added by `start_from` comes last) and `history` (`history.parquet`: one row per evaluation, schema
//! in `datasets/README.md`). Metrics: `initial_score`, `final_score`
//! (best), `improvement`, `evaluations`, `best_evaluation`,
//! `initial_success_fraction`, `final_success_fraction`,
//! `final_speed_mps`, `final_sigma`, `sim_seconds`, `wall_seconds`.

use std::collections::BTreeMap;
use std::sync::Arc;

use anyhow::Context;
use rayon::prelude::*;

use super::params::ParamError;
use super::{InputDecl, Metrics, OutputDecl, Resources, Stage, StageCtx};
use crate::data::{self, Table};
use crate::opt::cmaes::{Cmaes, CmaesConfig};
use crate::seed::derive_seed;
use crate::sim::biped::dataset::DatasetConfig;
use crate::sim::biped::supervisor::CourseConfig;
use crate::sim::biped::tune::{
    gait_file_text, param_index, param_kind, to_vec, CourseSet, ParamKind, ParamSpace, ScoreWeights, Scored,
    StairObjective, PARAM_NAMES,
};
use crate::sim::biped::GaitSet;

crate::stage_params! {
    pub struct GaitTuneParams {
        /// The controller to tune, by its name in the gait file.
        controller: String, unit "";
        /// When `controller` is not in the gait file: add it at the end (lowest priority) as a copy of this controller, then tune it (e.g. a tall step from the high step); empty = `controller` must exist.
        start_from: String = String::new(), unit "";
        /// Parameters to tune (`dt`, `state0.cd` … `state1.stance_ankle`); empty = all 17 FSM parameters.
        parameters: Vec<String> = Vec::new(), unit "";
        /// Explicit ranges, parameter → [lo, hi], e.g. { "state0.swing_hip" = [0.8, 1.6] }; others get the default spans.
        ranges: BTreeMap<String, Vec<f64>> = BTreeMap::new(), unit "parameter units";
        /// Default range of `dt`: start ± this.
        span_dt_s: f64 = 0.05, unit "s";
        /// Default range of the balance gains `cd`, `cv`: start ± this.
        span_gain: f64 = 0.5, unit "rad/m, rad s/m";
        /// Default range of the target angles: start ± this.
        span_angle_rad: f64 = 0.3, unit "rad";
        /// Stair heights of the objective's stair set.
        heights_m: Vec<f64> = vec![0.15, 0.2, 0.25, 0.3], unit "m";
        /// Stair distances δ (stance toe to edge) of the stair set.
        distances_m: Vec<f64> = vec![0.2, 0.6, 1.0, 1.4, 1.8], unit "m";
        /// Each stair trial is run once per push: m/s added to every link's horizontal velocity at the trial's start (0 = the stance as it is). Several make the score count only successes that survive a small change of the state (the course-state labels flip under changes of 1e-6: `course_states`).
        pushes_mps: Vec<f64> = vec![0.0], unit "m/s";
        /// Random stair courses per candidate (0: score on the stair set). With courses, the success fraction is the share of course stairs the candidate climbs alone from the supervisor's start stance, on courses drawn anew every generation (a generation's candidates share them), and the gait written is chosen on `validation_courses` fresh courses among the start, the best-scoring candidate and the search's final mean.
        courses: usize = 0, unit "courses";
        /// Stairs per course (with `courses`).
        course_stairs: usize = 4, unit "stairs";
        /// Lowest course stair.
        course_height_min_m: f64 = 0.03, unit "m";
        /// Highest course stair.
        course_height_max_m: f64 = 0.30, unit "m";
        /// Fresh courses that choose the gait written (with `courses`).
        validation_courses: usize = 100, unit "courses";
        /// Controllers whose normal execution gives the fixed start stances; empty = every other controller.
        stance_gaits: Vec<String> = Vec::new(), unit "";
        /// Stances from each of `stance_gaits`.
        stances_per_gait: usize = 2, unit "stances";
        /// Stances from each candidate's own normal execution.
        own_stances: usize = 4, unit "stances";
        /// Points for a stair set climbed entirely (× the success fraction).
        weight_success: f64 = 100.0, unit "points";
        /// Points for surviving the flat run (× the fraction survived on a fall).
        weight_flat: f64 = 30.0, unit "points";
        /// Points lost per m/s of flat speed outside [speed_min_mps, speed_max_mps].
        weight_speed: f64 = 20.0, unit "points per m/s";
        /// Lower end of the flat speed band.
        speed_min_mps: f64 = 0.6, unit "m/s";
        /// Upper end of the flat speed band.
        speed_max_mps: f64 = 1.6, unit "m/s";
        /// Flat run from the SIMBICON start state.
        flat_s: f64 = 30.0, unit "s";
        /// CMA-ES generations (evaluations = 1 + generations × population).
        generations: usize = 20, unit "generations";
        /// CMA-ES population λ per generation (evaluated in parallel).
        population: usize = 12, unit "candidates";
        /// CMA-ES initial step size, in units of each parameter's range.
        sigma0: f64 = 0.05, unit "range";
        /// Fitness penalty per squared unit-box distance of a sample outside the ranges.
        penalty: f64 = 1000.0, unit "points";
        /// Stream label of the search (mixed with the pipeline seed and the controller).
        seed: u64 = 0, unit "";
        /// Simulated time per stair trial before it counts as a failure (as stairs_dataset).
        horizon_s: f64 = 5.0, unit "s";
        /// Normal execution before stances and stable-gait states are sampled.
        warmup_s: f64 = 10.0, unit "s";
        /// Window of normal execution sampled after the warm-up.
        sample_s: f64 = 10.0, unit "s";
        /// The hip must pass the stair edge by this much to count as climbed.
        climb_margin_m: f64 = 0.3, unit "m";
        /// Largest gait-descriptor distance to the stable-gait set that counts as stable.
        stable_threshold: f64 = 3.0, unit "mixed";
        /// Physics step.
        dt_s: f64 = 0.001, unit "s";
    }
}

impl GaitTuneParams {
    /// The objective that scores candidates for controller `g` of `gaits`,
    /// with fixed start stances from the controllers `sources`.
    pub fn objective(&self, gaits: &GaitSet, g: usize, sources: &[usize]) -> StairObjective {
        let mut obj = StairObjective::with_stances(
            gaits.clone(),
            g,
            sources,
            self.stances_per_gait,
            self.own_stances,
            self.distances_m.clone(),
            self.heights_m.clone(),
            self.config(),
        );
        obj.speed_band = (self.speed_min_mps, self.speed_max_mps);
        obj.weights = ScoreWeights { success: self.weight_success, flat: self.weight_flat, speed: self.weight_speed };
        obj.flat_s = self.flat_s;
        obj.pushes_mps = self.pushes_mps.clone();
        obj
    }

    fn config(&self) -> DatasetConfig {
        DatasetConfig {
            horizon_s: self.horizon_s,
            warmup_s: self.warmup_s,
            sample_s: self.sample_s,
            climb_margin_m: self.climb_margin_m,
            stable_threshold: self.stable_threshold,
            dt_s: self.dt_s,
            ..DatasetConfig::default()
        }
    }

    /// The tuned parameters, in order (all 17 when `parameters` is empty).
    fn names(&self) -> Vec<String> {
        if self.parameters.is_empty() {
            PARAM_NAMES.iter().map(|s| s.to_string()).collect()
        } else {
            self.parameters.clone()
        }
    }

    /// The search space around the start gait `g`.
    fn space(&self, start: &crate::sim::biped::Gait) -> ParamSpace {
        let v = to_vec(start);
        let mut space = ParamSpace { index: Vec::new(), lo: Vec::new(), hi: Vec::new() };
        for name in self.names() {
            let i = param_index(&name).expect("checked");
            let (lo, hi) = match self.ranges.get(&name) {
                Some(r) => (r[0], r[1]),
                None => {
                    let span = match param_kind(&name) {
                        ParamKind::Duration => self.span_dt_s,
                        ParamKind::Gain => self.span_gain,
                        ParamKind::Angle => self.span_angle_rad,
                    };
                    let (lo, hi) = (v[i] - span, v[i] + span);
                    if i == 0 {
                        (lo.max(0.05), hi.min(1.0))
                    } else {
                        (lo, hi)
                    }
                }
            };
            space.index.push(i);
            space.lo.push(lo);
            space.hi.push(hi);
        }
        space
    }
}

pub struct GaitTune;

/// The history column of a parameter: `p_` + its name with `.` → `_`.
pub fn param_column(name: &str) -> String {
    format!("p_{}", name.replace('.', "_"))
}

impl Stage for GaitTune {
    const KIND: &'static str = "gait_tune";
    const VERSION: u32 = 1;
    const DOC: &'static str = "tunes one controller of a gait file by CMA-ES on a stair set (the dataset's trial and success rule); writes the gait file back and the score history";
    type Params = GaitTuneParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::one(
            "gaits",
            "the gait file (TOML: pipelines/gaits.toml through `source`, or an upstream gait_tune's `gaits`)",
        )]
    }
    fn outputs(_: &GaitTuneParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset(
                "gaits",
                "gaits.toml",
                "the input gait file with `controller` replaced by the best candidate (appended, when `start_from` added it)",
            ),
            OutputDecl::dataset(
                "history",
                "history.parquet",
                "one row per evaluation: generation, evaluation, score, best_so_far, sigma, its parts, p_<parameter>",
            ),
        ]
    }
    fn check(p: &GaitTuneParams) -> Result<(), ParamError> {
        let bad = |key: &str, message: String| Err(ParamError { key: Some(key.to_string()), message });
        if p.controller.is_empty() {
            return bad("controller", "expected the name of a controller in the gait file".into());
        }
        if !crate::sim::biped::gait::valid_name(&p.controller) {
            return bad(
                "controller",
                format!("`{}`: expected letters, digits and `_` (it names columns)", p.controller),
            );
        }
        let names = p.names();
        for (k, name) in names.iter().enumerate() {
            if param_index(name).is_none() {
                let hint = crate::pipeline::suggest::did_you_mean(name, &PARAM_NAMES);
                return bad(
                    "parameters",
                    format!("unknown gait parameter `{name}`{hint} (known: {})", PARAM_NAMES.join(", ")),
                );
            }
            if names[..k].contains(name) {
                return bad("parameters", format!("parameter `{name}` is listed twice"));
            }
        }
        for (name, r) in &p.ranges {
            if !names.contains(name) {
                let known: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
                let hint = crate::pipeline::suggest::did_you_mean(name, &known);
                return bad("ranges", format!("range for `{name}`, which is not a tuned parameter{hint}"));
            }
            if r.len() != 2 || !(r[0] < r[1]) || !r.iter().all(|x| x.is_finite()) {
                return bad("ranges", format!("range of `{name}` must be [lo, hi] with lo < hi, got {r:?}"));
            }
            if name == "dt" && r[0] <= 0.0 {
                return bad("ranges", format!("range of `dt` must be positive seconds, got {r:?}"));
            }
        }
        for (key, v) in [("span_dt_s", p.span_dt_s), ("span_gain", p.span_gain), ("span_angle_rad", p.span_angle_rad)] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(key, format!("expected a positive span, got {v}"));
            }
        }
        if p.heights_m.is_empty() || p.heights_m.iter().any(|h| !(*h >= 0.0 && *h <= 1.0)) {
            return bad("heights_m", format!("expected one or more heights in [0, 1] m, got {:?}", p.heights_m));
        }
        if p.distances_m.is_empty() || p.distances_m.iter().any(|d| !(*d > 0.0 && *d <= 10.0)) {
            return bad("distances_m", format!("expected one or more distances in (0, 10] m, got {:?}", p.distances_m));
        }
        if p.pushes_mps.is_empty() || p.pushes_mps.iter().any(|v| !(v.abs() <= 1.0)) {
            return bad("pushes_mps", format!("expected one or more pushes in [-1, 1] m/s, got {:?}", p.pushes_mps));
        }
        if p.courses > 0 {
            if p.course_stairs == 0 || p.validation_courses == 0 {
                return bad("courses", "with courses, course_stairs and validation_courses must be at least 1".into());
            }
            if !(p.course_height_min_m >= 0.0
                && p.course_height_min_m <= p.course_height_max_m
                && p.course_height_max_m <= 1.0)
            {
                return bad(
                    "course_height_min_m",
                    format!(
                        "expected 0 <= course_height_min_m <= course_height_max_m <= 1, got {} and {}",
                        p.course_height_min_m, p.course_height_max_m
                    ),
                );
            }
        }
        if p.stances_per_gait + p.own_stances == 0 {
            return bad(
                "own_stances",
                "stances_per_gait and own_stances are both 0: no stance to try stairs from".into(),
            );
        }
        if !(p.speed_min_mps <= p.speed_max_mps) {
            return bad(
                "speed_min_mps",
                format!("expected speed_min_mps <= speed_max_mps, got {} and {}", p.speed_min_mps, p.speed_max_mps),
            );
        }
        if !(p.flat_s > p.warmup_s + p.sample_s - 1e-9) || !(p.warmup_s >= 0.0) || !(p.sample_s > 0.0) {
            return bad(
                "flat_s",
                format!(
                    "expected flat_s >= warmup_s + sample_s (the stable-gait window lies in the flat run), got {} < {} + {}",
                    p.flat_s, p.warmup_s, p.sample_s
                ),
            );
        }
        if p.population < 2 {
            return bad("population", format!("expected a population of at least 2, got {}", p.population));
        }
        if !(p.sigma0 > 0.0 && p.sigma0 <= 1.0) {
            return bad("sigma0", format!("expected 0 < sigma0 <= 1 (a fraction of each range), got {}", p.sigma0));
        }
        if !(p.penalty >= 0.0) {
            return bad("penalty", format!("expected a non-negative penalty, got {}", p.penalty));
        }
        if !(p.horizon_s > 0.0) {
            return bad("horizon_s", format!("expected a positive horizon, got {}", p.horizon_s));
        }
        if !(p.dt_s > 0.0 && p.dt_s <= 0.002) {
            return bad(
                "dt_s",
                format!("expected 0 < dt_s <= 0.002 s (the PD loop is unstable beyond), got {}", p.dt_s),
            );
        }
        Ok(())
    }
    fn resources(_: &GaitTuneParams) -> Resources {
        Resources { cpus: 2, mem_gb: 2.0, time_min: None }
    }
    fn run(p: &GaitTuneParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let wall = std::time::Instant::now();
        let input = ctx.input("gaits")?;
        let mut gaits = GaitSet::load(input)?;
        let stage_err = |key: &str, msg: String| anyhow::anyhow!("stage `{}`: parameter `{key}`: {msg}", ctx.stage);
        let mut added_from = None;
        if !p.start_from.is_empty() {
            // checked even when `controller` exists (then it is tuned on from there), so a misspelling shows
            let from = gaits.index(&p.start_from).map_err(|e| stage_err("start_from", e.to_string()))?;
            if gaits.index(&p.controller).is_err() {
                let mut added = gaits.gaits[from].clone();
                added.name = p.controller.clone();
                gaits.gaits.push(added);
                added_from = Some(p.start_from.clone());
            }
        }
        let g = gaits.index(&p.controller).map_err(|e| stage_err("controller", e.to_string()))?;
        let mut sources = Vec::new();
        if p.stance_gaits.is_empty() {
            sources.extend((0..gaits.gaits.len()).filter(|&o| o != g));
        } else {
            for name in &p.stance_gaits {
                sources.push(gaits.index(name).map_err(|e| stage_err("stance_gaits", e.to_string()))?);
            }
        }
        let start = gaits.gaits[g].clone();
        let space = p.space(&start);
        for (k, name) in space.names().iter().enumerate() {
            if space.lo[k] >= space.hi[k] {
                return Err(stage_err(
                    "ranges",
                    format!("range of `{name}` is empty ([{}, {}])", space.lo[k], space.hi[k]),
                ));
            }
        }
        let obj = p.objective(&gaits, g, &sources);
        if obj.fixed_stances.is_empty() && p.own_stances == 0 {
            anyhow::bail!(
                "stage `{}`: no fixed stance could be sampled from {:?} and own_stances = 0",
                ctx.stage,
                p.stance_gaits
            );
        }
        let seed = derive_seed(ctx.seed, &format!("gait_tune/{}/{}", p.controller, p.seed));
        let mut obj = obj;
        if p.courses > 0 {
            let set = Arc::new(gaits.clone());
            let cfg = CourseConfig {
                stairs: p.course_stairs,
                height_min_m: p.course_height_min_m,
                height_max_m: p.course_height_max_m,
                ..CourseConfig::default()
            };
            let start = super::supervisor_eval::start_stance(&set, &obj.cfg)?;
            obj.courses = Some(CourseSet { cfg, start, count: p.courses, seed: derive_seed(seed, "courses") });
        }
        let obj = Arc::new(obj);

        let cfg = CmaesConfig { lambda: p.population, sigma0: p.sigma0, penalty: p.penalty, seed };
        let mut es =
            Cmaes::new(&space.to_unit(&start), &cfg).map_err(|e| anyhow::anyhow!("stage `{}`: {e}", ctx.stage))?;

        let mut rows = History::default();
        let first = obj.evaluate(&start);
        rows.push(0, 0, &first, first.score, p.sigma0, &to_vec(&start), &space, 0.0);
        let mut best = (first.score, start.clone(), first, 0usize);
        let mut evaluation = 1usize;
        for gen in 1..=p.generations {
            let pb = ctx.progress(p.population as u64, &format!("generation {gen}/{}", p.generations));
            pb.set_message(format!("best {:.2}", best.0));
            let xs = es.ask();
            let cands: Vec<(crate::sim::biped::Gait, f64)> = xs
                .iter()
                .map(|x| {
                    let (r, pen) = es.repair(x);
                    (space.gait(&start, &r), pen)
                })
                .collect();
            let scored: Vec<_> = cands
                .par_iter()
                .map(|(c, _)| {
                    let s = obj.evaluate_on(c, gen);
                    pb.inc(1);
                    s
                })
                .collect();
            pb.finish_and_clear();
            let sigma = es.sigma();
            let mut fitness = Vec::with_capacity(xs.len());
            for (k, ((cand, pen), s)) in cands.iter().zip(&scored).enumerate() {
                if s.score > best.0 {
                    best = (s.score, cand.clone(), *s, evaluation);
                }
                rows.push(gen, k, s, best.0, sigma, &to_vec(cand), &space, *pen);
                fitness.push(-s.score + pen);
                evaluation += 1;
            }
            es.tell(&xs, &fitness);
        }

        let mut m = Metrics::new();
        // With courses drawn anew per generation the best score is partly a lucky
        // draw: the start, the best candidate and the final mean meet on fresh
        // courses (draw generations + 1), and the best of them there is written.
        let (first, best) = if let Some(cs) = &obj.courses {
            let mut val = (*obj).clone();
            val.courses = Some(CourseSet { count: p.validation_courses, ..cs.clone() });
            let (mean, _) = es.repair(es.mean());
            let picks = [start.clone(), best.1.clone(), space.gait(&start, &mean)];
            let draw = p.generations + 1;
            let scored: Vec<Scored> = picks.par_iter().map(|g| val.evaluate_on(g, draw)).collect();
            for (name, s) in ["start", "best", "mean"].iter().zip(&scored) {
                m.insert(format!("validation_score_{name}"), s.score);
                m.insert(format!("validation_success_fraction_{name}"), s.success_fraction);
            }
            // Ties keep the earlier pick: the start unless something beats it.
            let k = (1..3).fold(0, |k, i| if scored[i].score > scored[k].score { i } else { k });
            m.insert("validation_chosen".into(), k as f64);
            let eval = [0, best.3, evaluation][k];
            (scored[0], (scored[k].score, picks[k].clone(), scored[k], eval))
        } else {
            (first, best)
        };
        let (best_score, best_gait, best_parts, best_eval) = best;
        let mut out = gaits.clone();
        out.gaits[g] = best_gait;
        let header = format!(
            "Written by stage `{}` (gait_tune) of pipeline `{}` from {}.\n\
             Controller `{}` tuned by CMA-ES ({} evaluations): score {:.3} -> {:.3}\n\
             (stair success {:.3} -> {:.3}); the other controllers are copied from the input{}.\n\
             Same format as pipelines/gaits.toml.",
            ctx.stage,
            ctx.pipeline,
            ctx.input_stage_names("gaits")
                .first()
                .map(|s| format!("stage `{s}`"))
                .unwrap_or_else(|| input.display().to_string()),
            p.controller,
            evaluation,
            first.score,
            best_score,
            first.success_fraction,
            best_parts.success_fraction,
            added_from.map(|f| format!(", and `{}` was added as a copy of `{f}`", p.controller)).unwrap_or_default(),
        );
        let text = gait_file_text(&header, &out);
        GaitSet::parse(&text, "the written gait file").context("gait_tune wrote a gait file it cannot read")?;
        let path = ctx.output("gaits")?;
        std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        data::write_parquet(ctx.output("history")?, &rows.table(&space), &ctx.file_meta())
            .context("writing the tuning history")?;

        m.insert("initial_score".into(), first.score);
        m.insert("final_score".into(), best_score);
        m.insert("improvement".into(), best_score - first.score);
        m.insert("evaluations".into(), evaluation as f64);
        m.insert("best_evaluation".into(), best_eval as f64);
        m.insert("initial_success_fraction".into(), first.success_fraction);
        m.insert("final_success_fraction".into(), best_parts.success_fraction);
        m.insert("final_speed_mps".into(), best_parts.speed_mps);
        m.insert("final_sigma".into(), es.sigma());
        m.insert("sim_seconds".into(), rows.sim_seconds.iter().sum());
        m.insert("wall_seconds".into(), wall.elapsed().as_secs_f64());
        Ok(m)
    }
}

/// The history table's columns, row by row.
#[derive(Default)]
struct History {
    generation: Vec<i64>,
    index: Vec<i64>,
    score: Vec<f64>,
    best: Vec<f64>,
    sigma: Vec<f64>,
    success: Vec<f64>,
    speed: Vec<f64>,
    survived: Vec<f64>,
    sim_seconds: Vec<f64>,
    penalty: Vec<f64>,
    params: Vec<Vec<f64>>,
}

impl History {
    #[allow(clippy::too_many_arguments)]
    fn push(
        &mut self,
        generation: usize,
        index: usize,
        s: &crate::sim::biped::tune::Scored,
        best: f64,
        sigma: f64,
        v: &[f64],
        space: &ParamSpace,
        penalty: f64,
    ) {
        self.generation.push(generation as i64);
        self.index.push(index as i64);
        self.score.push(s.score);
        self.best.push(best);
        self.sigma.push(sigma);
        self.success.push(s.success_fraction);
        self.speed.push(s.speed_mps);
        self.survived.push(s.flat_survived_s);
        self.sim_seconds.push(s.sim_seconds);
        self.penalty.push(penalty);
        self.params.push(space.index.iter().map(|&i| v[i]).collect());
    }

    fn table(&self, space: &ParamSpace) -> Table {
        let n = self.score.len();
        let mut t = Table::new()
            .i64("evaluation", "", (0..n as i64).collect())
            .i64("generation", "", self.generation.clone())
            .i64("index", "", self.index.clone())
            .f64("score", "points", self.score.clone())
            .f64("best_so_far", "points", self.best.clone())
            .f64("sigma", "range", self.sigma.clone())
            .f64("success_fraction", "1", self.success.clone())
            .f64("speed_mps", "m/s", self.speed.clone())
            .f64("flat_survived_s", "s", self.survived.clone())
            .f64("sim_seconds", "s", self.sim_seconds.clone())
            .f64("box_penalty", "points", self.penalty.clone());
        for (k, name) in space.names().iter().enumerate() {
            let unit = match param_kind(name) {
                ParamKind::Duration => "s",
                ParamKind::Gain => "rad/m or rad s/m",
                ParamKind::Angle => "rad",
            };
            t = t.f64(&param_column(name), unit, self.params.iter().map(|r| r[k]).collect());
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::params::{Params, RawParams};

    fn params(text: &str) -> Result<GaitTuneParams, ParamError> {
        let t: toml::Table = toml::from_str(text).unwrap();
        let raw: RawParams = t.into_iter().collect();
        let p = GaitTuneParams::from_raw(&raw)?;
        GaitTune::check(&p)?;
        Ok(p)
    }

    #[test]
    fn defaults_tune_all_17_parameters_around_the_start() {
        let p = params("controller = \"high_step\"").unwrap();
        let g = GaitSet::builtin().gaits[2].clone();
        let s = p.space(&g);
        assert_eq!(s.index, (0..17).collect::<Vec<_>>());
        assert!((s.lo[0] - (g.dt - 0.05)).abs() < 1e-12 && (s.hi[4] - (g.state0.swing_hip + 0.3)).abs() < 1e-12);
        assert!((s.hi[1] - (g.state0.cd + 0.5)).abs() < 1e-12);
        let p = params(
            "controller = \"walk\"\nparameters = [\"dt\", \"state1.cd\"]\nranges = { \"state1.cd\" = [1.0, 2.0] }",
        )
        .unwrap();
        let s = p.space(&g);
        assert_eq!((s.index.clone(), s.lo[1], s.hi[1]), (vec![0, 9], 1.0, 2.0));
    }

    #[test]
    fn bad_params_name_the_parameter() {
        let e = params("controller = \"walk\"\nparameters = [\"state0.swing_hp\"]").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("parameters"));
        assert!(e.message.contains("`state0.swing_hp`") && e.message.contains("state0.swing_hip"), "{}", e.message);
        let e = params("controller = \"walk\"\nranges = { dt = [0.4, 0.3] }").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("ranges"));
        assert!(e.message.contains("lo < hi"), "{}", e.message);
        let e = params("controller = \"walk\"\nparameters = [\"dt\"]\nranges = { \"state0.cd\" = [0.0, 1.0] }")
            .unwrap_err();
        assert!(e.message.contains("not a tuned parameter"), "{}", e.message);
        let e = params("controller = \"walk\"\npopulation = 1").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("population"));
        let e = params("controller = \"walk\"\nflat_s = 15.0").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("flat_s"));
        let e = params("controller = \"walk\"\nheights_m = []").unwrap_err();
        assert_eq!(e.key.as_deref(), Some("heights_m"));
        let e = params("parameters = []").unwrap_err();
        assert!(e.message.contains("missing required parameter `controller`"), "{}", e.message);
    }
}
