//! Stage `course_states`: the states a supervisor actually meets on stair
//! courses, labelled for every controller by simulation (dataset
//! aggregation, issue 14).
//!
//! It runs the supervisor with the classifiers of one method (input
//! `models`, param `method`) on `courses` random training courses, drawn
//! from their own seed stream (`course_states/course<c>`), so they are
//! disjoint from `supervisor_eval`'s evaluation courses
//! (`supervisor_eval/course<c>`). At every touchdown where the supervisor
//! queries its classifiers (see `sim::biped::supervisor::course_state`:
//! stair ahead within the training grid, not mid-climb) it records the
//! extended state, then labels it for each controller with the dataset's own
//! trial from a clone of the episode switched to that controller: climb the
//! stair the state describes, then a stable touchdown, within the look-ahead
//! horizon. Columns: `meta_course`, `meta_touchdown`, `meta_time_s`,
//! `meta_chosen` (the supervisor's choice), the 19 features,
//! `success_<controller>` and `outcome_<controller>_reason` per controller,
//! and `meta_p_<controller>` (the driving classifier's probability), so a table
//! of course states reads like the stair dataset and feeds `split` (group by
//! `meta_course`), `concat` and `gpc_train` unchanged.
//!
//! Metrics: `rows`, `courses`, `success_rate_<controller>`,
//! `accuracy_<controller>` (the driving classifier's, threshold 0.5: every
//! row is new to it), `chosen_success_rate` (rows where the chosen
//! controller succeeds) and `oracle_success_rate` (rows where some
//! controller succeeds). Off-policy, on these same rows, with the driving
//! classifiers' probabilities: `rule_success_rate_<rule>` for each
//! [`ChoiceRule`] (rows where that rule's choice succeeds), to choose the
//! supervisor's rule on training courses. Per stair-height band (`bands`
//! equal bands over [height_min_m, height_max_m], band k =
//! [`band<k>_height_min_m`, `band<k>_height_max_m`), the last one closed;
//! only states with a stair ahead): `band<k>_rows`,
//! `band<k>_success_rate_<controller>`, `band<k>_any_success_rate` (some
//! controller succeeds: what perfect choices would give there) and
//! `band<k>_rule_success_rate_<rule>`; the rates are left out for an empty
//! band. The states with no stair ahead (after the last stair) have the
//! same metrics under the prefix `no_stair_` instead of `band<k>_`.
//!
//! Label repeatability (params `label_shifts_m`, `label_pushes_mps`, off by
//! default): the states of the first `perturbed_courses` courses that have a
//! stair ahead are labelled again after each perturbation: the stair, and
//! the course past it, moved by each shift (1e-6 m is about one step of
//! rapier's f32 positions ten metres out), or every link's horizontal
//! velocity changed by each push; both far below what a feature resolves.
//! A shift changes the terrain's colliders, which rapier stores in f32
//! (centres 10–100 m out, 1–8e-6 m apart) and whose contact caches it
//! then rebuilds: tiny shifts can round away, and the rest also perturb the
//! solver's path; pushes touch no collider. Metrics (only when some row
//! was perturbed): `perturbed_rows`, `perturbed_trials_identical_rate` (share of
//! perturbed trials whose reason and time equal the unperturbed trial's:
//! perturbations that changed nothing), and per controller
//! `perturbation_agreement_<controller>` (share of those rows whose perturbed
//! labels all equal the label; also per band, with `band<k>_perturbed_rows`,
//! `band<k>_perturbation_agreement_<controller>`),
//! `perturbation_ceiling_accuracy_<controller>` (mean over the rows of the
//! majority's share among the label and its perturbed labels: were the
//! labels of such nearby states independent draws, no classifier of the
//! state could do better on these rows; optimistic, since even a coin flip
//! shows a majority share of about 0.69 over five draws) and
//! `perturbed_rows_accuracy_<controller>` (the driving classifier's
//! accuracy on the same rows).

use std::sync::Arc;

use anyhow::Context;
use rayon::prelude::*;

use super::params::ParamError;
use super::stairs_dataset::feature_unit;
use super::supervisor_eval::{classifier_policies, load_classifier, start_stance, SupervisorEval, SupervisorParams};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::gp::Method;
use crate::seed::derive_seed;
use crate::sim::biped::dataset::{Reason, Reference, TrialResult, FEATURE_NAMES};
use crate::sim::biped::supervisor::{
    choose, course_queries, random_course, ChoiceRule, Perturbation, Policy, QueryState,
};
use crate::sim::biped::GaitSet;

crate::stage_params! {
    pub struct CourseStatesParams {
        ..supervisor: SupervisorParams;
        /// The classifiers of this method drive the supervisor (the rest are as in supervisor_eval; `courses` = training courses).
        method: Method = Method::Ep, unit "";
        /// Stair-height bands of the per-height metrics.
        bands: usize = 6, unit "bands";
        /// Label repeatability: moves of the stair ahead (and the course past it) after which states are labelled again, e.g. [-1e-6, 1e-6]; none by default.
        label_shifts_m: Option<Vec<f64>> = None, unit "m";
        /// Label repeatability: pushes (every link's horizontal velocity changed by this much) after which states are labelled again; none by default.
        label_pushes_mps: Option<Vec<f64>> = None, unit "m/s";
        /// Label repeatability on the states of the first this many courses only (default: every course).
        perturbed_courses: Option<usize> = None, unit "courses";
    }
}

pub struct CourseStates;

impl Stage for CourseStates {
    const KIND: &'static str = "course_states";
    // v4: perturbation metrics (perturbed_rows_accuracy_*, perturbed_trials_identical_rate).
    const VERSION: u32 = 4;
    const DOC: &'static str =
        "the states the supervisor queries on random training courses (their own seeds), each labelled for every \
         controller by simulating the dataset's trial from a clone of that state (dataset aggregation)";
    type Params = CourseStatesParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::one("gaits", "the gait file (TOML)"),
            InputDecl::many("models", "gpc_train model files, one per controller (those of `method` are used)"),
        ]
    }
    fn outputs(_: &CourseStatesParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("data", "data.parquet", "one row per queried touchdown, labelled per controller")]
    }
    fn check(p: &CourseStatesParams) -> Result<(), ParamError> {
        if p.bands == 0 {
            return Err(ParamError { key: Some("bands".into()), message: "expected at least 1 band, got 0".into() });
        }
        if p.bands > 1 && p.supervisor.height_min_m >= p.supervisor.height_max_m {
            return Err(ParamError {
                key: Some("bands".into()),
                message: format!(
                    "{} height bands need height_min_m < height_max_m, got {} and {}",
                    p.bands, p.supervisor.height_min_m, p.supervisor.height_max_m
                ),
            });
        }
        for (key, list) in [("label_shifts_m", &p.label_shifts_m), ("label_pushes_mps", &p.label_pushes_mps)] {
            if let Some(bad) = list.iter().flatten().find(|v| !v.is_finite()) {
                return Err(ParamError {
                    key: Some(key.into()),
                    message: format!("expected finite numbers, got {bad}"),
                });
            }
        }
        SupervisorEval::check(&p.supervisor)
    }
    fn run(p: &CourseStatesParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let gaits = Arc::new(GaitSet::load(ctx.input("gaits")?)?);
        let (dc, cc) = p.supervisor.configs();
        let mut models = Vec::new();
        for path in ctx.input_list("models") {
            let c = load_classifier(path)?;
            if c.method() == p.method.as_str() {
                models.push((path.display().to_string(), c));
            }
        }
        if models.is_empty() {
            anyhow::bail!(
                "input `models`: no `{}` classifier among the {} files",
                p.method.as_str(),
                ctx.input_list("models").len()
            );
        }
        let (_, policy) = classifier_policies(models, &gaits)?.into_iter().next().expect("one method");
        let Policy::Classifiers(bound) = &policy else { unreachable!("classifier policy") };
        let reference = Reference::build(&gaits, &dc);
        let start = start_stance(&gaits, &dc)?;
        let n = p.supervisor.courses;
        let pb = ctx.progress(n as u64, "courses");
        let perturbations: Vec<Perturbation> =
            (p.label_shifts_m.iter().flatten().map(|&d| Perturbation::StairShift(d)))
                .chain(p.label_pushes_mps.iter().flatten().map(|&d| Perturbation::Push(d)))
                .collect();
        let perturbed_courses = p.perturbed_courses.unwrap_or(n);
        let per_course: Vec<Vec<QueryState>> = (0..n)
            .into_par_iter()
            .map(|c| {
                let terrain = random_course(&cc, derive_seed(ctx.seed, &format!("course_states/course{c}")));
                let pert = if c < perturbed_courses { &perturbations[..] } else { &[] };
                let (_, q) = course_queries(&gaits, &reference, &dc, &cc, &terrain, &start, &policy, pert, true);
                pb.inc(1);
                q
            })
            .collect();
        pb.finish_and_clear();

        let ng = gaits.gaits.len();
        let rows: Vec<(usize, &QueryState)> =
            per_course.iter().enumerate().flat_map(|(c, qs)| qs.iter().map(move |q| (c, q))).collect();
        let probs: Vec<Vec<f64>> = rows.iter().map(|(_, q)| bound.iter().map(|b| b.p(&q.x)).collect()).collect();
        let mut t = Table::new()
            .i64("meta_course", "", rows.iter().map(|(c, _)| *c as i64).collect())
            .i64("meta_touchdown", "", rows.iter().map(|(_, q)| q.touchdown as i64).collect())
            .f64("meta_time_s", "s", rows.iter().map(|(_, q)| q.time_s).collect())
            .str("meta_chosen", rows.iter().map(|(_, q)| gaits.gaits[q.chosen].name.clone()).collect());
        for (f, name) in FEATURE_NAMES.iter().enumerate() {
            t = t.f64(name, feature_unit(name), rows.iter().map(|(_, q)| q.x[f]).collect());
        }
        let ok = |q: &QueryState, g: usize| q.outcomes[g].reason == Reason::Success;
        let mut m = Metrics::new();
        let nr = rows.len().max(1) as f64;
        for g in 0..ng {
            let name = &gaits.gaits[g].name;
            t = t
                .bool(&format!("success_{name}"), rows.iter().map(|(_, q)| ok(q, g)).collect())
                .str(
                    &format!("outcome_{name}_reason"),
                    rows.iter().map(|(_, q)| q.outcomes[g].reason.as_str().to_string()).collect(),
                )
                .f64(&format!("meta_p_{name}"), "1", probs.iter().map(|p| p[g]).collect());
            let succ = rows.iter().filter(|(_, q)| ok(q, g)).count();
            let right = rows.iter().zip(&probs).filter(|((_, q), p)| (p[g] > 0.5) == ok(q, g)).count();
            m.insert(format!("success_rate_{name}"), succ as f64 / nr);
            m.insert(format!("accuracy_{name}"), right as f64 / nr);
        }
        // Label repeatability: on rows labelled again after each perturbation,
        // how often every label agrees, the accuracy of predicting the
        // majority of those labels (what a classifier that cannot resolve the
        // perturbations could at best reach on these rows, were the labels
        // independent draws; with few perturbations an optimistic bound), and
        // the driving classifier's accuracy on the same rows.
        let pidx: Vec<usize> = (0..rows.len()).filter(|&i| !rows[i].1.perturbed.is_empty()).collect();
        if !pidx.is_empty() {
            let perturbed: Vec<&QueryState> = pidx.iter().map(|&i| rows[i].1).collect();
            let np = pidx.len() as f64;
            m.insert("perturbed_rows".into(), np);
            // Trials whose outcome (reason and time) is the unperturbed one to the step:
            // a perturbation that changed nothing (e.g. rounded away) shows here.
            let (mut same, mut trials) = (0usize, 0usize);
            for q in &perturbed {
                for pr in &q.perturbed {
                    trials += pr.len();
                    same += pr
                        .iter()
                        .zip(&q.outcomes)
                        .filter(|(a, b)| a.reason == b.reason && a.time_s == b.time_s)
                        .count();
                }
            }
            m.insert("perturbed_trials_identical_rate".into(), same as f64 / trials.max(1) as f64);
            for g in 0..ng {
                let name = &gaits.gaits[g].name;
                let (agree, ceiling) = repeatability(&perturbed, g);
                m.insert(format!("perturbation_agreement_{name}"), agree / np);
                m.insert(format!("perturbation_ceiling_accuracy_{name}"), ceiling / np);
                let right = pidx.iter().filter(|&&i| (probs[i][g] > 0.5) == ok(rows[i].1, g)).count();
                m.insert(format!("perturbed_rows_accuracy_{name}"), right as f64 / np);
            }
        }
        m.insert("rows".into(), rows.len() as f64);
        m.insert("courses".into(), n as f64);
        m.insert("chosen_success_rate".into(), rows.iter().filter(|(_, q)| ok(q, q.chosen)).count() as f64 / nr);
        m.insert(
            "oracle_success_rate".into(),
            rows.iter().filter(|(_, q)| (0..ng).any(|g| ok(q, g))).count() as f64 / nr,
        );
        let rule_choices: Vec<(ChoiceRule, Vec<usize>)> =
            ChoiceRule::ALL.iter().map(|&r| (r, probs.iter().map(|p| choose(p, r, cc.threshold)).collect())).collect();
        for (r, chosen) in &rule_choices {
            let hits = rows.iter().zip(chosen).filter(|((_, q), &g)| ok(q, g)).count();
            m.insert(format!("rule_success_rate_{}", r.as_str()), hits as f64 / nr);
        }
        // Per height band (and for the states with no stair ahead): what each
        // controller, perfect choices and each rule achieve there.
        let h_col = FEATURE_NAMES.iter().position(|n| *n == "stair_height_m").expect("stair_height_m is a feature");
        let width = (cc.height_max_m - cc.height_min_m) / p.bands as f64;
        let mut groups: Vec<(String, Vec<usize>)> = (0..p.bands).map(|k| (format!("band{k}_"), Vec::new())).collect();
        groups.push(("no_stair_".into(), Vec::new()));
        for (i, (_, q)) in rows.iter().enumerate() {
            let gi = if q.stair_ahead {
                height_band(q.x[h_col], cc.height_min_m, cc.height_max_m, p.bands)
            } else {
                p.bands
            };
            groups[gi].1.push(i);
        }
        for (k, (pre, members)) in groups.iter().enumerate() {
            if k < p.bands {
                m.insert(format!("{pre}height_min_m"), cc.height_min_m + k as f64 * width);
                m.insert(format!("{pre}height_max_m"), cc.height_min_m + (k + 1) as f64 * width);
            }
            m.insert(format!("{pre}rows"), members.len() as f64);
            if members.is_empty() {
                continue;
            }
            let rate =
                |f: &dyn Fn(usize) -> bool| members.iter().filter(|&&i| f(i)).count() as f64 / members.len() as f64;
            for g in 0..ng {
                m.insert(format!("{pre}success_rate_{}", gaits.gaits[g].name), rate(&|i| ok(rows[i].1, g)));
            }
            m.insert(format!("{pre}any_success_rate"), rate(&|i| (0..ng).any(|g| ok(rows[i].1, g))));
            for (r, chosen) in &rule_choices {
                m.insert(format!("{pre}rule_success_rate_{}", r.as_str()), rate(&|i| ok(rows[i].1, chosen[i])));
            }
            let pm: Vec<&QueryState> = members.iter().map(|&i| rows[i].1).filter(|q| !q.perturbed.is_empty()).collect();
            if !pm.is_empty() {
                m.insert(format!("{pre}perturbed_rows"), pm.len() as f64);
                for g in 0..ng {
                    let (agree, _) = repeatability(&pm, g);
                    m.insert(format!("{pre}perturbation_agreement_{}", gaits.gaits[g].name), agree / pm.len() as f64);
                }
            }
        }
        data::write_parquet(ctx.output("data")?, &t, &ctx.file_meta()).context("writing the course states")?;
        Ok(m)
    }
}

/// Over rows labelled again after perturbations, for controller `g`: the
/// number of rows whose perturbed labels all equal the label, and the sum
/// over rows of the majority's share among the label and its perturbed ones.
fn repeatability(rows: &[&QueryState], g: usize) -> (f64, f64) {
    let ok = |r: &TrialResult| r.reason == Reason::Success;
    let (mut agree, mut ceiling) = (0.0, 0.0);
    for q in rows {
        let base = ok(&q.outcomes[g]);
        let same = q.perturbed.iter().filter(|s| ok(&s[g]) == base).count();
        if same == q.perturbed.len() {
            agree += 1.0;
        }
        let total = q.perturbed.len() + 1;
        let succ = q.perturbed.iter().filter(|s| ok(&s[g])).count() + usize::from(base);
        ceiling += succ.max(total - succ) as f64 / total as f64;
    }
    (agree, ceiling)
}

/// The band of stair height `h` among `bands` equal bands over [lo, hi]:
/// [lo + k w, lo + (k + 1) w), the last one closed; heights outside the
/// range go to the nearest end band.
pub fn height_band(h: f64, lo: f64, hi: f64, bands: usize) -> usize {
    if bands <= 1 || hi <= lo {
        return 0;
    }
    let k = ((h - lo) / ((hi - lo) / bands as f64)).floor();
    if k.is_nan() || k < 0.0 {
        0
    } else {
        (k as usize).min(bands - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::height_band;

    #[test]
    fn height_bands_are_half_open_with_the_last_closed() {
        let b = |h| height_band(h, 0.03, 0.30, 3); // [0.03, 0.12) [0.12, 0.21) [0.21, 0.30]
        assert_eq!(b(0.03), 0);
        assert_eq!(b(0.1199), 0);
        assert_eq!(b(0.1201), 1);
        assert_eq!(b(0.2101), 2);
        assert_eq!(b(0.30), 2);
        assert_eq!(b(0.01), 0, "below the range");
        assert_eq!(b(0.5), 2, "above the range");
        assert_eq!(height_band(0.2, 0.03, 0.30, 1), 0);
        assert_eq!(height_band(f64::NAN, 0.03, 0.30, 4), 0);
    }
}
