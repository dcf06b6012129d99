//! The supervisor: each policy's completion rate (8-stair courses and their
//! first 1, 2, 4 stairs), per-stair success and mean stairs climbed, with 95 %
//! intervals, falls, and the EP and Laplace supervisors compared course by
//! course, and the climbing study's targets, met or not.

use std::collections::BTreeMap;

use super::super::markdown::{count, fixed, with_interval, MdTable};
use super::super::plot::{self, BarChart};
use super::super::stats::{mean_ci95, wilson, Z95};
use super::super::ReportError;
use super::{controller_rank, display, method_display, Builder, MetricsKind, StageMetrics};

/// A value with its 95 % interval (the interval may be missing).
type Est = (f64, Option<f64>, Option<f64>);

/// One row of the supervisor table.
#[derive(Debug, Clone, PartialEq, Default)]
struct PolicyRow {
    policy: String,
    courses: Option<f64>,
    completion: Option<Est>,
    stair_success: Option<Est>,
    stairs: Option<Est>,
    /// Completion of the first k stairs, by k.
    prefix: BTreeMap<usize, Est>,
    falls: Option<f64>,
}

impl PolicyRow {
    fn new(policy: &str) -> Self {
        PolicyRow { policy: policy.into(), ..Default::default() }
    }
}

/// `ep` → `supervisor (EP)`, `ep_agg` → `supervisor (EP, aggregated)`
/// (the classifiers retrained with course states); controllers as [`display`].
fn policy_display(p: &str) -> String {
    match p {
        "ep" | "laplace" => format!("supervisor ({})", method_display(p)),
        "ep_agg" | "laplace_agg" => format!("supervisor ({}, aggregated)", method_display(&p[..p.len() - 4])),
        other => display(other),
    }
}

/// The seed's controllers in order, then any other controller, then the
/// supervisors (EP, Laplace), then the oracle.
fn policy_rank(p: &str) -> (usize, String) {
    let r = match p {
        "walk" => 0,
        "slow_walk" => 1,
        "high_step" => 2,
        "ep" => 4,
        "laplace" => 5,
        "ep_agg" => 6,
        "laplace_agg" => 7,
        "oracle" => 8,
        _ => 3,
    };
    (r, p.to_string())
}

/// `0.500 [0.300, 0.700]`; the value alone when the interval is missing.
fn with_ci(e: Option<Est>, d: usize) -> String {
    match e {
        Some((v, lo, hi)) => with_interval(v, lo, hi, d),
        None => fixed(None, d),
    }
}

fn est(m: &BTreeMap<String, f64>, name: &str) -> Option<Est> {
    let v = *m.get(name)?;
    Some((v, m.get(&format!("ci95_lo_{name}")).copied(), m.get(&format!("ci95_hi_{name}")).copied()))
}

/// The course-by-course comparison of two supervisors, as one sentence.
fn paired_line(m: &BTreeMap<String, f64>, a: &str, b: &str) -> Option<String> {
    let pre = format!("paired_{a}_{b}");
    let g = |k: &str| m.get(&format!("{pre}_{k}")).copied();
    let n = g("courses")?;
    let (da, db) = (policy_display(a), policy_display(b));
    let mut first = da.clone();
    if let Some(c) = first.get_mut(0..1) {
        c.make_ascii_uppercase();
    }
    Some(format!(
        "{first} against {db}, course by course on the same {n} courses: they differ (stairs climbed or completion) on \
         {} courses. Completed by {da} only: {}, by {db} only: {} (exact McNemar test, two-sided p = {}). More \
         stairs with {da}: {} courses, with {db}: {} (exact sign test, p = {}).",
        count(g("courses_differ")),
        count(g(&format!("completed_only_{a}"))),
        count(g(&format!("completed_only_{b}"))),
        fixed(g("mcnemar_p"), 3),
        count(g(&format!("more_stairs_{a}"))),
        count(g(&format!("more_stairs_{b}"))),
        fixed(g("sign_p"), 3),
        n = count(Some(n)),
    ))
}

pub(super) fn supervisor(b: &mut Builder) -> Result<(), ReportError> {
    let mut rows: BTreeMap<(usize, String), PolicyRow> = BTreeMap::new();
    let mut paired = Vec::new();
    for m in b.metrics_of(MetricsKind::Supervisor) {
        let m = &m.metrics;
        for k in m.keys() {
            if let Some(p) = k.strip_prefix("completion_rate_") {
                let r = rows.entry(policy_rank(p)).or_insert_with(|| PolicyRow::new(p));
                r.completion = est(m, k);
                r.stair_success = est(m, &format!("stair_success_rate_{p}"));
                r.stairs = est(m, &format!("mean_stairs_{p}"));
                r.falls = m.get(&format!("falls_{p}")).copied();
                r.courses = m.get(&format!("courses_{p}")).copied();
                for kk in [1usize, 2, 4, 8] {
                    if let Some(e) = est(m, &format!("prefix_completion_k{kk}_{p}")) {
                        r.prefix.insert(kk, e);
                    }
                }
            }
        }
        paired.extend(paired_line(m, "ep", "laplace"));
        paired.extend(paired_line(m, "ep_agg", "laplace_agg"));
    }
    for c in &b.inputs.courses {
        let mut by: BTreeMap<(usize, String), (usize, usize, Vec<f64>, usize)> = BTreeMap::new();
        for i in 0..c.policy.len() {
            let e = by.entry(policy_rank(&c.policy[i])).or_default();
            e.0 += 1;
            e.1 += c.completed[i] as usize;
            e.2.push(c.stairs_climbed[i]);
            e.3 += c.fell[i] as usize;
        }
        for (k, (n, done, stairs, falls)) in by {
            let r = rows.entry(k.clone()).or_insert_with(|| PolicyRow::new(&k.1));
            r.courses = r.courses.or(Some(n as f64));
            // the stage's own metrics take precedence; the table fills what they lack
            let (lo, hi) = wilson(done, n, Z95);
            r.completion = r.completion.or(Some((done as f64 / n as f64, Some(lo), Some(hi))));
            let (mean, lo, hi) = mean_ci95(&stairs);
            r.stairs = r.stairs.or(Some((mean, Some(lo.max(0.0)), Some(hi))));
            r.falls = r.falls.or(Some(falls as f64));
        }
    }
    if rows.is_empty() {
        return Ok(());
    }
    b.section("Supervisor");
    let rules: Vec<String> = b
        .metrics_of(MetricsKind::Supervisor)
        .iter()
        .map(|m| {
            let rule = m.param_str("rule").unwrap_or("priority");
            format!("`{}`: `{rule}`", m.stage)
        })
        .collect();
    b.para(&format!(
        "Each policy on the same random stair courses: a single controller throughout; the supervisor, which at \
         every touchdown like the dataset's stances (the next stair within the classifiers' training grid, not \
         mid-climb; elsewhere it keeps its controller) asks each controller's classifier (EP or Laplace) for its \
         probability of success and chooses by the stage's `rule`: `priority` (the seed's) takes the first \
         controller in priority order with p > `threshold` (0.5 by default), else the most probable one; `most_probable` takes the most \
         probable one (rules here: {}); and the oracle. \
         The oracle is a greedy one-stair look-ahead, not an upper bound: at every touchdown it simulates each \
         controller in priority order through the next stair with the dataset's trial (5 s, success = the stair \
         climbed, then a touchdown close to that controller's stable gait) and stops at the first that succeeds \
         (else it takes the one that stays up longest); it does not look past the next stair.",
        rules.join(", ")
    ));
    b.para(
        "Intervals are 95 %: Wilson score intervals for the rates, mean ± t(0.975, n−1)·s/√n for mean stairs (clipped to the possible range). \
         Per-stair success is stairs climbed over stairs attempted, pooled over courses (a course that ends \
         before its last stair attempted one more stair than it climbed); its interval treats stairs as \
         independent trials, which they are not quite.",
    );
    let rows: Vec<PolicyRow> = rows.into_values().collect();
    let mut t = MdTable::new(&[
        "policy",
        "courses",
        "completion rate [95 % CI]",
        "per-stair success [95 % CI]",
        "mean stairs climbed [95 % CI]",
        "falls",
    ]);
    for r in &rows {
        t.push(vec![
            policy_display(&r.policy),
            count(r.courses),
            with_ci(r.completion, 3),
            with_ci(r.stair_success, 3),
            with_ci(r.stairs, 2),
            count(r.falls),
        ]);
    }
    b.table(&t);
    let ks: Vec<usize> = {
        let mut ks: Vec<usize> = rows.iter().flat_map(|r| r.prefix.keys().copied()).collect();
        ks.sort();
        ks.dedup();
        ks
    };
    if !ks.is_empty() {
        b.para(
            "Completion of the first k stairs of each course (the hip `finish_margin_m`, 1 m by default, past the k-th edge at a touchdown, \
             before any fall), with Wilson 95 % intervals. These are prefixes of the same courses, not separate \
             k-stair courses: the stairs after the k-th are still ahead and can change the supervisor's choices \
             before it.",
        );
        let mut header = vec!["policy".to_string()];
        header.extend(ks.iter().map(|k| format!("{k} stair{}", if *k == 1 { "" } else { "s" })));
        let mut t = MdTable::new(&header);
        for r in &rows {
            let mut row = vec![policy_display(&r.policy)];
            row.extend(ks.iter().map(|k| with_ci(r.prefix.get(k).copied(), 3)));
            t.push(row);
        }
        b.table(&t);
    }
    for line in &paired {
        b.para(line);
    }
    let checks = targets(&rows);
    if !checks.is_empty() {
        b.para("Targets of the study (8-stair courses):");
        b.md.push_str(&checks.iter().map(|c| format!("- {c}\n")).collect::<String>());
        b.md.push('\n');
    }
    limits(b);
    let cats: Vec<String> = rows.iter().map(|r| policy_display(&r.policy)).collect();
    let value = |e: Option<Est>| e.map_or(f64::NAN, |e| e.0);
    let completion = BarChart {
        title: "supervisor: completion rate per policy".into(),
        y_label: "fraction of courses completed".into(),
        categories: cats.clone(),
        series: vec![("completion rate".into(), rows.iter().map(|r| value(r.completion)).collect())],
        y_range: Some((0.0, 1.0)),
    };
    b.figure("supervisor_completion.svg", "completion rate per policy", plot::bar_svg(&completion)?);
    let stairs = BarChart {
        title: "supervisor: stairs climbed per policy".into(),
        y_label: "mean stairs climbed per course".into(),
        categories: cats,
        series: vec![("mean stairs".into(), rows.iter().map(|r| value(r.stairs)).collect())],
        y_range: None,
    };
    b.figure("supervisor_stairs.svg", "stairs climbed per policy", plot::bar_svg(&stairs)?);
    Ok(())
}
/// The climbing study's targets for each supervisor present (EP and
/// Laplace, plain and aggregated): per-stair success ≥ 0.93, completion ≥ 50 %,
/// at least 20 points above the best single controller and within 10 points
/// of the oracle, each met or not with the numbers.
fn targets(rows: &[PolicyRow]) -> Vec<String> {
    let completion = |r: &PolicyRow| r.completion.map(|e| e.0);
    let is_supervisor = |p: &str| matches!(p, "ep" | "laplace" | "ep_agg" | "laplace_agg");
    let best_single = rows
        .iter()
        .filter(|r| !is_supervisor(&r.policy) && r.policy != "oracle")
        .filter_map(|r| completion(r).map(|c| (c, r)))
        .max_by(|a, b| a.0.total_cmp(&b.0));
    let oracle = rows.iter().find(|r| r.policy == "oracle").and_then(completion);
    let verdict = |ok: bool| if ok { "**met**" } else { "**not met**" };
    let mut out = Vec::new();
    for r in rows.iter().filter(|r| is_supervisor(&r.policy)) {
        let (Some(c), Some(s)) = (completion(r), r.stair_success.map(|e| e.0)) else { continue };
        let name = policy_display(&r.policy);
        let mut parts = vec![
            format!("per-stair success ≥ 0.93 ({}): {}", fixed(Some(s), 3), verdict(s >= 0.93)),
            format!("completion ≥ 0.50 ({}): {}", fixed(Some(c), 3), verdict(c >= 0.5)),
        ];
        if let Some((bc, br)) = best_single {
            parts.push(format!(
                "≥ 20 points above the best single controller ({}, {}): {}",
                policy_display(&br.policy),
                fixed(Some(bc), 3),
                verdict(c >= bc + 0.2 - 1e-12)
            ));
        }
        if let Some(o) = oracle {
            parts.push(format!(
                "within 10 points of the oracle ({}): {}",
                fixed(Some(o), 3),
                verdict(c >= o - 0.1 - 1e-12)
            ));
        }
        out.push(format!("{name}: {}.", parts.join("; ")));
    }
    out
}

/// What limits the supervisor, per stair height, from the `course_states`
/// metrics: each controller's success on the states the supervisor queried
/// on training courses, some controller's (perfect choices), and each
/// choice rule's on the same states (the driving rule's on-policy, the
/// others off-policy).
fn limits(b: &mut Builder) {
    let course_states: Vec<_> = b
        .inputs
        .metrics
        .iter()
        .filter(|m| m.metrics.contains_key("chosen_success_rate") && m.metrics.contains_key("band0_rows"))
        .collect();
    for cs in course_states {
        let m = &cs.metrics;
        // top-level keys name the controllers and rules (a band's may be missing when it is empty)
        let mut controllers: Vec<&str> = m.keys().filter_map(|k| k.strip_prefix("success_rate_")).collect();
        controllers.sort_by_key(|c| controller_rank(c));
        let rules: Vec<&str> = m.keys().filter_map(|k| k.strip_prefix("rule_success_rate_")).collect();
        let drove = cs.param_str("rule").unwrap_or("priority");
        b.para(&format!(
            "What limits the supervisor, per stair height (stage `{}`): the states at which the supervisor queried \
             its classifiers on training courses (not the evaluation courses), each labelled for every controller \
             by simulating the dataset's trial from it. *Some controller* is the share of states from which at \
             least one controller succeeds: the most that perfect choices at these states give. The rule columns \
             apply each choice rule to the driving classifiers' probabilities at the same states; the rule marked \
             *drove* chose the controllers that produced these states, the others are off-policy (on a real \
             course they would visit other states). Heights are the stair ahead's, in half-open bands (the last \
             one closed); *no stair ahead* are the touchdowns after the last stair. Compare the rules, and the \
             best single controller, on the *all heights* row: these are training courses, not the evaluation \
             courses.",
            cs.stage
        ));
        let mut header = vec!["stair height (m)".to_string(), "states".to_string()];
        header.extend(controllers.iter().map(|c| display(c)));
        header.push("some controller".into());
        header.extend(rules.iter().map(|r| format!("rule `{r}`{}", if *r == drove { " (drove)" } else { "" })));
        let mut t = MdTable::new(&header);
        // (metric prefix, row label, perfect-choices metric): the bands in order, the states with no
        // stair ahead, then all states (top-level keys, where perfect choices are the oracle's rate)
        let mut groups: Vec<(String, String, &str)> = Vec::new();
        let mut k = 0;
        while m.contains_key(&format!("band{k}_rows")) {
            let g = |name: &str| m.get(&format!("band{k}_{name}")).copied();
            groups.push((
                format!("band{k}_"),
                format!("{}–{}", fixed(g("height_min_m"), 3), fixed(g("height_max_m"), 3)),
                "any_success_rate",
            ));
            k += 1;
        }
        if m.contains_key("no_stair_rows") {
            groups.push(("no_stair_".into(), "no stair ahead".into(), "any_success_rate"));
        }
        groups.push((String::new(), "all heights".into(), "oracle_success_rate"));
        for (pre, label, any) in groups {
            let g = |name: &str| m.get(&format!("{pre}{name}")).copied();
            let mut row = vec![label, count(g("rows"))];
            row.extend(controllers.iter().map(|c| fixed(g(&format!("success_rate_{c}")), 3)));
            row.push(fixed(g(any), 3));
            row.extend(rules.iter().map(|r| fixed(g(&format!("rule_success_rate_{r}")), 3)));
            t.push(row);
        }
        b.table(&t);
        repeatability(b, cs, &controllers);
    }
}

/// Label repeatability from the same `course_states` metrics, when the stage
/// labelled states again after perturbations: per height band and
/// controller, the share of states whose label every perturbation kept, and
/// the accuracy ceiling that the perturbed labels imply.
fn repeatability(b: &mut Builder, cs: &StageMetrics, controllers: &[&str]) {
    let m = &cs.metrics;
    if !m.contains_key("perturbed_rows") {
        return;
    }
    let list = |key: &str| -> Vec<String> {
        cs.param(key)
            .and_then(|v| v.as_array())
            .map(|a| a.iter().filter_map(|x| x.as_f64()).map(|x| format!("{x:e}")).collect())
            .unwrap_or_default()
    };
    let (shifts, pushes) = (list("label_shifts_m"), list("label_pushes_mps"));
    let mut what = Vec::new();
    if !shifts.is_empty() {
        what.push(format!("the stair ahead moved by {} m", shifts.join(", ")));
    }
    if !pushes.is_empty() {
        what.push(format!("every link's horizontal velocity changed by {} m/s", pushes.join(", ")));
    }
    let courses = cs.param("perturbed_courses").and_then(|v| v.as_u64());
    let identical = m.get("perturbed_trials_identical_rate").copied();
    b.para(&format!(
        "How far a label can be predicted at all (stage `{}`): the states with a stair ahead of {} were \
         labelled again after each of these perturbations, one at a time: {}. They are far below what any \
         feature resolves (rapier steps in f32, whose positions ten metres out are about 1e-6 m apart; a moved \
         stair also makes rapier rebuild its contact caches, so it perturbs the solver's path too). {} of the \
         perturbed trials ended exactly as the unperturbed one (same reason, same time). *Kept* is the share \
         of states whose label every perturbation kept. The *ceiling* row is the mean share of the majority \
         among each state's labels (original and perturbed): were the labels of such indistinguishable states \
         independent draws, no classifier of the state could be more accurate on these states; it is \
         optimistic (over five draws even a coin flip shows a majority share of about 0.69). The last row is \
         the driving classifiers' accuracy on the same states.",
        cs.stage,
        courses.map_or("every training course".to_string(), |c| format!("the first {c} training courses")),
        what.join("; "),
        identical.map_or("An unknown share".to_string(), |r| format!("A share {}", fixed(Some(r), 3))),
    ));
    let mut header = vec!["stair height (m)".to_string(), "states".to_string()];
    header.extend(controllers.iter().map(|c| format!("{} kept", display(c))));
    let mut t = MdTable::new(&header);
    let mut k = 0;
    while m.contains_key(&format!("band{k}_rows")) {
        let g = |name: &str| m.get(&format!("band{k}_{name}")).copied();
        if g("perturbed_rows").is_some() {
            let mut row = vec![
                format!("{}–{}", fixed(g("height_min_m"), 3), fixed(g("height_max_m"), 3)),
                count(g("perturbed_rows")),
            ];
            row.extend(controllers.iter().map(|c| fixed(g(&format!("perturbation_agreement_{c}")), 3)));
            t.push(row);
        }
        k += 1;
    }
    let g = |name: &str| m.get(name).copied();
    let mut row = vec!["all heights".to_string(), count(g("perturbed_rows"))];
    row.extend(controllers.iter().map(|c| fixed(g(&format!("perturbation_agreement_{c}")), 3)));
    t.push(row);
    let mut row = vec!["ceiling (all heights)".to_string(), count(g("perturbed_rows"))];
    row.extend(controllers.iter().map(|c| fixed(g(&format!("perturbation_ceiling_accuracy_{c}")), 3)));
    t.push(row);
    let mut row = vec!["driving classifier's accuracy (all heights)".to_string(), count(g("perturbed_rows"))];
    row.extend(controllers.iter().map(|c| fixed(g(&format!("perturbed_rows_accuracy_{c}")), 3)));
    t.push(row);
    b.table(&t);
}

#[cfg(test)]
mod tests {
    use super::super::tests::*;
    use super::super::*;

    #[test]
    fn supervisor_table_from_metrics_in_policy_order() {
        let mut kv = vec![];
        for (i, p) in ["oracle", "walk", "ep", "tall_step"].iter().enumerate() {
            kv.push((format!("completion_rate_{p}"), 0.25 * (i + 1) as f64));
            kv.push((format!("mean_stairs_{p}"), 1.5 + i as f64));
            kv.push((format!("falls_{p}"), 3.0 - i as f64));
        }
        kv.push(("ci95_lo_completion_rate_ep".into(), 0.5));
        kv.push(("ci95_hi_completion_rate_ep".into(), 0.9));
        kv.push(("stair_success_rate_ep".into(), 0.8));
        kv.push(("courses_ep".into(), 10.0));
        kv.push(("prefix_completion_k1_ep".into(), 0.95));
        kv.push(("prefix_completion_k2_walk".into(), 0.6));
        let m = StageMetrics { stage: "sup".into(), metrics: kv.into_iter().collect(), params: None };
        let r = build(&Inputs { metrics: vec![m], ..Default::default() }, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        let i = l.iter().position(|x| x.starts_with("| policy | courses |")).unwrap();
        assert_eq!(
            &l[i + 2..i + 6],
            &[
                "| walk | — | 0.500 | — | 2.50 | 2 |",
                "| tall step | — | 1.000 | — | 4.50 | 0 |",
                "| supervisor (EP) | 10 | 0.750 [0.500, 0.900] | 0.800 | 3.50 | 1 |",
                "| oracle | — | 0.250 | — | 1.50 | 3 |"
            ]
        );
        let i = l.iter().position(|x| x.starts_with("| policy | 1 stair |")).unwrap();
        assert_eq!(l[i], "| policy | 1 stair | 2 stairs |");
        assert!(l.contains(&"| supervisor (EP) | 0.950 | — |"), "{l:?}");
        assert!(r.markdown.contains("greedy one-stair look-ahead, not an upper bound"));
        // The targets: the best single controller is the tall step (1.000), the oracle 0.250.
        assert!(
            l.contains(
                &"- supervisor (EP): per-stair success ≥ 0.93 (0.800): **not met**; completion ≥ 0.50 (0.750): \
                  **met**; ≥ 20 points above the best single controller (tall step, 1.000): **not met**; within 10 \
                  points of the oracle (0.250): **met**."
            ),
            "{l:?}"
        );
        assert_eq!(r.figures.keys().collect::<Vec<_>>(), ["supervisor_completion.svg", "supervisor_stairs.svg"]);
    }

    #[test]
    fn the_limits_table_reads_the_course_state_bands() {
        let kv = [
            ("chosen_success_rate", 0.7),
            ("oracle_success_rate", 0.9),
            ("rows", 30.0),
            ("success_rate_walk", 0.4),
            ("success_rate_high_step", 0.8),
            ("rule_success_rate_priority", 0.6),
            ("rule_success_rate_most_probable", 0.65),
            ("band0_rows", 20.0),
            ("band0_height_min_m", 0.03),
            ("band0_height_max_m", 0.165),
            ("band0_success_rate_walk", 0.55),
            ("band0_success_rate_high_step", 0.9),
            ("band0_any_success_rate", 0.95),
            ("band0_rule_success_rate_priority", 0.7),
            ("band1_rows", 10.0),
            ("band1_height_min_m", 0.165),
            ("band1_height_max_m", 0.3),
            ("band1_success_rate_walk", 0.1),
            ("band1_success_rate_high_step", 0.6),
            ("band1_any_success_rate", 0.8),
            ("band1_rule_success_rate_priority", 0.4),
            ("band1_rule_success_rate_most_probable", 0.5),
            ("band2_rows", 0.0),
            ("band2_height_min_m", 0.3),
            ("band2_height_max_m", 0.4),
            ("no_stair_rows", 0.0),
        ];
        let mut cs = sm("course_states", &kv);
        cs.params = Some(serde_json::json!({ "rule": "priority" }));
        let sup = sm("supervisor", &[("completion_rate_ep", 0.1)]);
        let r = build(&Inputs { metrics: vec![sup, cs], ..Default::default() }, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        let i = l.iter().position(|x| x.starts_with("| stair height (m) |")).expect("limits table");
        assert_eq!(
            l[i],
            "| stair height (m) | states | walk | high step | some controller | rule `most_probable` | rule `priority` (drove) |"
        );
        assert_eq!(l[i + 2], "| 0.030–0.165 | 20 | 0.550 | 0.900 | 0.950 | — | 0.700 |");
        assert_eq!(l[i + 3], "| 0.165–0.300 | 10 | 0.100 | 0.600 | 0.800 | 0.500 | 0.400 |");
        assert_eq!(l[i + 4], "| 0.300–0.400 | 0 | — | — | — | — | — |", "an empty band has no rates");
        assert_eq!(l[i + 5], "| no stair ahead | 0 | — | — | — | — | — |");
        assert_eq!(l[i + 6], "| all heights | 30 | 0.400 | 0.800 | 0.900 | 0.650 | 0.600 |");
        assert!(
            !r.markdown.contains("How far a label can be predicted"),
            "no repeatability table without perturbations"
        );
    }

    #[test]
    fn the_repeatability_table_reads_the_perturbed_labels() {
        let kv = [
            ("chosen_success_rate", 0.7),
            ("rows", 30.0),
            ("success_rate_walk", 0.4),
            ("success_rate_high_step", 0.8),
            ("band0_rows", 20.0),
            ("band0_height_min_m", 0.03),
            ("band0_height_max_m", 0.165),
            ("band0_perturbed_rows", 8.0),
            ("band0_perturbation_agreement_walk", 0.875),
            ("band0_perturbation_agreement_high_step", 0.75),
            ("band1_rows", 10.0),
            ("band1_height_min_m", 0.165),
            ("band1_height_max_m", 0.3),
            ("perturbed_rows", 8.0),
            ("perturbation_agreement_walk", 0.875),
            ("perturbation_agreement_high_step", 0.75),
            ("perturbation_ceiling_accuracy_walk", 0.96),
            ("perturbation_ceiling_accuracy_high_step", 0.9),
            ("perturbed_rows_accuracy_walk", 0.875),
            ("perturbed_rows_accuracy_high_step", 0.625),
            ("perturbed_trials_identical_rate", 0.9),
        ];
        let mut cs = sm("course_states", &kv);
        cs.params = Some(serde_json::json!({ "label_shifts_m": [-1e-6, 1e-6], "perturbed_courses": 20 }));
        let sup = sm("supervisor", &[("completion_rate_ep", 0.1)]);
        let r = build(&Inputs { metrics: vec![sup, cs], ..Default::default() }, &Options::default()).unwrap();
        assert!(r.markdown.contains("the first 20 training courses"), "{}", r.markdown);
        assert!(r.markdown.contains(
            "labelled again after each of these perturbations, one at a time: the stair ahead moved by -1e-6, 1e-6 m."
        ));
        assert!(r.markdown.contains("A share 0.900 of the perturbed trials ended exactly as the unperturbed one"));
        let l = lines_of(&r.markdown);
        let i = l.iter().position(|x| x.starts_with("| stair height (m) | states | walk kept |")).expect("table");
        assert_eq!(l[i + 2], "| 0.030–0.165 | 8 | 0.875 | 0.750 |", "the empty band 1 has no row");
        assert_eq!(l[i + 3], "| all heights | 8 | 0.875 | 0.750 |");
        assert_eq!(l[i + 4], "| ceiling (all heights) | 8 | 0.960 | 0.900 |");
        assert_eq!(l[i + 5], "| driving classifier's accuracy (all heights) | 8 | 0.875 | 0.625 |");
    }

    #[test]
    fn the_paired_comparison_is_one_sentence() {
        let kv = [
            ("completion_rate_ep", 0.1),
            ("completion_rate_laplace", 0.2),
            ("paired_ep_laplace_courses", 20.0),
            ("paired_ep_laplace_courses_differ", 7.0),
            ("paired_ep_laplace_completed_only_ep", 0.0),
            ("paired_ep_laplace_completed_only_laplace", 2.0),
            ("paired_ep_laplace_mcnemar_p", 0.5),
            ("paired_ep_laplace_more_stairs_ep", 3.0),
            ("paired_ep_laplace_more_stairs_laplace", 4.0),
            ("paired_ep_laplace_sign_p", 1.0),
        ];
        let m = sm("sup", &kv);
        let r = build(&Inputs { metrics: vec![m], ..Default::default() }, &Options::default()).unwrap();
        assert!(
            r.markdown.contains(
                "Supervisor (EP) against supervisor (Laplace), course by course on the same 20 courses: they differ \
                 (stairs climbed or completion) on 7 courses. Completed by supervisor (EP) only: 0, by supervisor \
                 (Laplace) only: 2 (exact McNemar test, two-sided p = 0.500)."
            ),
            "{}",
            r.markdown
        );
    }

    #[test]
    fn supervisor_table_from_the_courses_table() {
        let c = Courses {
            stage: "sup".into(),
            policy: vec!["ep".into(), "ep".into(), "walk".into(), "walk".into()],
            stairs_climbed: vec![3.0, 4.0, 1.0, 0.0],
            completed: vec![true, false, false, false],
            fell: vec![false, true, true, true],
        };
        let r = build(&Inputs { courses: vec![c], ..Default::default() }, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        // Wilson 0/2: [0, z²/(2 + z²)] = [0, 0.658]; 1/2: [0.095, 0.905]; 3, 4: 3.50 ± 12.706·0.7071/√2, clipped at 0.
        assert!(l.contains(&"| walk | 2 | 0.000 [0.000, 0.658] | — | 0.50 [0.00, 6.85] | 2 |"), "{l:?}");
        assert!(l.contains(&"| supervisor (EP) | 2 | 0.500 [0.095, 0.905] | — | 3.50 [0.00, 9.85] | 1 |"), "{l:?}");
    }
}
