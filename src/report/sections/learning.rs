//! Stepping and walking (seed 000 Figs. 10–13): the GP mean surface, the
//! per-step values before and after learning, the learning curve beside the
//! seed's result, and the actor-critic curve.

use std::collections::BTreeMap;

use super::super::contour::level_segments;
use super::super::markdown::{count, fixed, with_interval, MdTable};
use super::super::plot::{self, Heatmap, Mark, Series, XyPlot};
use super::super::stats;
use super::super::ReportError;
use super::{Builder, Curve, GridTable, MetricsKind, SectionsTable, Task};

/// `<task>_<stem>.svg`, or `<task>_<stem>_<i>.svg` when the task has `n` > 1 such figures.
fn figure_file(task: Task, stem: &str, i: usize, n: usize) -> String {
    if n > 1 {
        format!("{}_{stem}_{i}.svg", task.name())
    } else {
        format!("{}_{stem}.svg", task.name())
    }
}

/// One `policy_eval` as the learning section sees it.
#[derive(Debug, Clone)]
struct Eval {
    kind: String,
    iteration: i64,
    disturbed: bool,
    mean: f64,
    /// Half-width of the 95 % t-interval over this stage's episodes.
    ci95: f64,
    falls: f64,
    episodes: f64,
    sim_transitions: f64,
}

/// Hand-made baselines first, then the learners, in the study's order.
const KINDS: [&str; 7] =
    ["nominal", "best_constant", "feedback", "pi_feedback", "gp_model", "model_free", "model_free_10x"];

fn kind_label(kind: &str) -> &str {
    match kind {
        "nominal" => "nominal pattern",
        "best_constant" => "best constant action",
        "feedback" => "hand-made linear feedback",
        "pi_feedback" => "hand-made PI feedback (integral of the roll error)",
        "gp_model" => "actor-critic on the GP model",
        "model_free" => "model-free actor-critic (same budget)",
        "model_free_10x" => "model-free actor-critic (10× budget)",
        other => other,
    }
}

fn is_learner(kind: &str) -> bool {
    matches!(kind, "gp_model" | "model_free" | "model_free_10x")
}

fn evals(b: &Builder<'_>, task: Task) -> Vec<Eval> {
    b.metrics_of(MetricsKind::PolicyEval(task))
        .into_iter()
        .filter(|m| !super::learner_settings::is_tuning(m))
        .map(|m| {
            let get = |k: &str| m.metrics.get(k).copied();
            let iteration = get("iteration").unwrap_or(0.0).round() as i64;
            let kind = m
                .param_str("policy_kind")
                .map(str::to_string)
                .unwrap_or_else(|| if iteration == 0 { "nominal" } else { "gp_model" }.to_string());
            let disturbed =
                m.param("disturbed").and_then(|v| v.as_bool()).unwrap_or(get("disturbed").unwrap_or(0.0) > 0.5);
            Eval {
                kind,
                iteration,
                disturbed,
                mean: get(task.metric()).unwrap_or(f64::NAN),
                ci95: get(&format!("{}_ci95", task.metric())).unwrap_or(f64::NAN),
                falls: get("falls").unwrap_or(f64::NAN),
                episodes: get("episodes").unwrap_or(f64::NAN),
                sim_transitions: get("sim_transitions").unwrap_or(0.0),
            }
        })
        .collect()
}

/// A row of the study table: one (policy kind, iteration, disturbed) group.
#[derive(Debug, Clone)]
struct Group {
    mean: f64,
    /// Half-width of the 95 % interval; `over` says over what.
    ci95: f64,
    over: String,
    falls: f64,
    episodes: f64,
    sim_transitions: f64,
}

impl Group {
    fn lo(&self) -> f64 {
        self.mean - self.ci95
    }
    fn hi(&self) -> f64 {
        self.mean + self.ci95
    }
}

/// Learners (or several stages): mean and t-interval over the stages' means
/// (learner seeds); one hand-made stage: its own interval over episodes.
fn group(es: &[&Eval]) -> Group {
    let falls = es.iter().map(|e| e.falls).sum();
    let episodes = es.iter().map(|e| e.episodes).sum();
    let sim_transitions = stats::mean_std(&es.iter().map(|e| e.sim_transitions).collect::<Vec<_>>()).0;
    if es.len() == 1 && !is_learner(&es[0].kind) {
        let e = es[0];
        return Group {
            mean: e.mean,
            ci95: e.ci95,
            over: format!("{} episodes", count(Some(e.episodes))),
            falls,
            episodes,
            sim_transitions,
        };
    }
    let means: Vec<f64> = es.iter().map(|e| e.mean).collect();
    Group {
        mean: stats::mean_std(&means).0,
        ci95: stats::t_half_width(&means),
        over: format!("{} learner seed{}", es.len(), if es.len() == 1 { "" } else { "s" }),
        falls,
        episodes,
        sim_transitions,
    }
}

type Key = (usize, String, i64);

fn groups(evals: &[Eval], disturbed: bool) -> BTreeMap<Key, Group> {
    let mut by: BTreeMap<Key, Vec<&Eval>> = BTreeMap::new();
    for e in evals.iter().filter(|e| e.disturbed == disturbed) {
        let rank = KINDS.iter().position(|k| *k == e.kind).unwrap_or(KINDS.len());
        by.entry((rank, e.kind.clone(), e.iteration)).or_default().push(e);
    }
    by.into_iter().map(|(k, es)| (k, group(&es))).collect()
}

fn interval(g: Option<&Group>, d: usize) -> String {
    match g {
        Some(g) if g.ci95.is_finite() => with_interval(g.mean, Some(g.lo()), Some(g.hi()), d),
        Some(g) => fixed(Some(g.mean), d),
        None => "—".into(),
    }
}

/// The study's targets, each with the measured numbers and whether it holds.
fn targets(task: Task, dist: &BTreeMap<Key, Group>) -> Vec<String> {
    let find = |kind: &str, it: i64| dist.iter().find(|(k, _)| k.1 == kind && k.2 == it).map(|(_, g)| g);
    let last_it = |kind: &str| dist.keys().filter(|k| k.1 == kind).map(|k| k.2).max();
    let verdict = |ok: bool| if ok { "**met**" } else { "**not met**" };
    let mut out = Vec::new();
    match task {
        Task::Stepping => {
            let (Some(c), Some(g1)) = (find("best_constant", 0), find("gp_model", 1)) else { return out };
            let fb = find("feedback", 0);
            let gp: Vec<(i64, &Group)> =
                dist.iter().filter(|(k, _)| k.1 == "gp_model" && k.2 >= 1).map(|(k, g)| (k.2, g)).collect();
            let half = gp.iter().all(|(_, g)| g.mean <= 0.5 * c.mean && g.hi() < c.lo());
            out.push(format!(
                "GP-model learner at every iteration ≥ 1 at most 0.5× the best constant action ({:.3}°), intervals apart: {} ({}).",
                c.mean,
                verdict(half),
                gp.iter().map(|(i, g)| format!("iteration {i}: {:.3}° [{:.3}, {:.3}]", g.mean, g.lo(), g.hi())).collect::<Vec<_>>().join("; ")
            ));
            if let Some(f) = fb {
                let below = gp.iter().all(|(_, g)| g.hi() < f.lo());
                out.push(format!(
                    "… and below the hand-made feedback ({:.3}° [{:.3}, {:.3}]), intervals apart: {}.",
                    f.mean,
                    f.lo(),
                    f.hi(),
                    verdict(below)
                ));
            }
            // Not a target of the study: the stronger baseline for a learner with memory.
            if let Some(f) = find("pi_feedback", 0) {
                let below = gp.iter().all(|(_, g)| g.hi() < f.lo());
                let above = gp.iter().all(|(_, g)| g.lo() > f.hi());
                out.push(format!(
                    "Beside the targets, against the hand-made PI feedback ({:.3}° [{:.3}, {:.3}]; the baseline for a learner with memory): {}.",
                    f.mean,
                    f.lo(),
                    f.hi(),
                    if below {
                        "below it at every iteration, intervals apart"
                    } else if above {
                        "above it at every iteration, intervals apart"
                    } else {
                        "not separated from it at every iteration"
                    }
                ));
            }
            if let Some(g3) = last_it("gp_model").and_then(|i| find("gp_model", i)) {
                out.push(format!(
                    "Last iteration ≤ iteration 1 ({:.3}° vs {:.3}°): {}.",
                    g3.mean,
                    g1.mean,
                    verdict(g3.mean <= g1.mean)
                ));
            }
        }
        Task::Walking => {
            let Some(c) = find("best_constant", 0) else { return out };
            for (i, g) in dist.iter().filter(|(k, _)| k.1 == "gp_model" && k.2 >= 1).map(|(k, g)| (k.2, g)) {
                let ok = g.falls == 0.0 && g.mean >= 1.1 * c.mean && g.mean >= 0.20;
                out.push(format!(
                    "Iteration {i}: no falls ({} in {} episodes), ≥ 1.1× the fastest constant that never falls ({:.3} m/s) and ≥ 0.20 m/s (learned {:.3} m/s): {}.",
                    count(Some(g.falls)),
                    count(Some(g.episodes)),
                    c.mean,
                    g.mean,
                    verdict(ok)
                ));
            }
        }
    }
    // sample efficiency: the GP learner against model-free's best (plateau) result, over both budgets
    let mf = dist.iter().filter(|(k, _)| k.1 == "model_free" || k.1 == "model_free_10x").map(|(_, g)| g).fold(
        None::<&Group>,
        |a, g| match a {
            Some(a) if task_better(task, a.mean, g.mean) => Some(a),
            _ => Some(g),
        },
    );
    let has_gp = dist.keys().any(|k| k.1 == "gp_model");
    if let Some(mf) = mf.filter(|_| has_gp) {
        // the first GP-model iteration at least as good as model-free's best, with no more falls per episode
        let reach = dist
            .iter()
            .filter(|(k, g)| {
                k.1 == "gp_model"
                    && !task_better(task, mf.mean, g.mean)
                    && g.falls / g.episodes.max(1.0) <= mf.falls / mf.episodes.max(1.0)
            })
            .map(|(_, g)| g.sim_transitions)
            .fold(f64::INFINITY, f64::min);
        let ok = reach.is_finite() && reach <= mf.sim_transitions / 10.0;
        out.push(format!(
            "GP-model learner reaches model-free learning's best result ({} after {} simulator transitions, {} falls in {} episodes) with ≤ 1/10 of them and no more falls: {} ({}).",
            fixed(Some(mf.mean), 3),
            count(Some(mf.sim_transitions)),
            count(Some(mf.falls)),
            count(Some(mf.episodes)),
            verdict(ok),
            if reach.is_finite() { format!("first reached after {} transitions", count(Some(reach))) } else { "never reached".into() }
        ));
    }
    out
}

/// `a` is strictly better than `b` for the task's metric.
fn task_better(task: Task, a: f64, b: f64) -> bool {
    match task {
        Task::Stepping => a < b,
        Task::Walking => a > b,
    }
}

/// What the hand-made baselines' grid searches (`policy_search`, metric
/// `search_transitions`) ran on the simulator: their rows count no
/// transitions, since no learner used them, but they were not free.
fn search_cost(b: &Builder<'_>, task: Task) -> Option<String> {
    let parts: Vec<String> = b
        .inputs
        .metrics
        .iter()
        .filter(|m| m.param_str("task") == Some(task.name()))
        .filter_map(|m| {
            let n = m.metrics.get("search_transitions")?;
            let set = m.param_str("episode_set").or_else(|| {
                let kind = serde_json::from_value(m.param("policy_kind")?.clone()).ok()?;
                Some(crate::stages::policy_search::default_episode_set(kind))
            })?;
            let candidates = m.metrics.get("candidates").copied();
            Some(format!(
                "`{}` {} candidates, {} transitions on the {set} episodes",
                m.stage,
                count(candidates),
                count(Some(*n))
            ))
        })
        .collect();
    (!parts.is_empty()).then(|| {
        format!(
            "The hand-made baselines count no simulator transitions (no learner used them), but their grid searches \
             ran the simulator: {}.",
            parts.join("; ")
        )
    })
}

/// The study table, the sample-efficiency curve and the target checks.
fn study(b: &mut Builder<'_>, task: Task) -> Result<(), ReportError> {
    let all = evals(b, task);
    if all.is_empty() {
        return Ok(());
    }
    let dist = groups(&all, true);
    let clean = groups(&all, false);
    let (unit, d) = match task {
        Task::Stepping => ("deg", 3),
        Task::Walking => ("m/s", 3),
    };
    b.para(&format!(
        "Every policy on the same evaluation episodes (`policy_eval`, episodes drawn from the pipeline seed only). \
         Metric: {}. Disturbed: pushes, measurement noise, trunk mass and friction as in the `policy_eval` docs. \
         Intervals are 95 % Student-t intervals of the mean: over learner seeds for learners (one mean per seed), \
         over evaluation episodes for hand-made baselines; the column *over* names which.",
        task.metric_label()
    ));
    let mut t = MdTable::new(&[
        "policy",
        "iteration",
        "simulator transitions",
        &format!("disturbed ({unit}, 95 % interval)"),
        "over",
        "falls / episodes",
        &format!("undisturbed ({unit}, 95 % interval)"),
    ]);
    let keys: std::collections::BTreeSet<Key> = dist.keys().chain(clean.keys()).cloned().collect();
    for k in &keys {
        let (g, c) = (dist.get(k), clean.get(k));
        let any = g.or(c).expect("key from one of the maps");
        t.push(vec![
            kind_label(&k.1).to_string(),
            k.2.to_string(),
            count(Some(any.sim_transitions)),
            interval(g, d),
            g.map_or_else(|| c.map_or(String::new(), |c| c.over.clone()), |g| g.over.clone()),
            g.map_or("—".into(), |g| format!("{} / {}", count(Some(g.falls)), count(Some(g.episodes)))),
            interval(c, d),
        ]);
    }
    b.table(&t);
    if let Some(text) = search_cost(b, task) {
        b.para(&text);
    }
    b.para(&format!(
        "Seed 000 reports {} after one iteration, undisturbed (its Fig. {}).",
        match task {
            Task::Stepping => "0.12°",
            Task::Walking => "0.14 m/s",
        },
        if task == Task::Stepping { "13" } else { "11" }
    ));
    let checks = targets(task, &dist);
    if !checks.is_empty() {
        b.para("Targets of the study (disturbed episodes):");
        b.md.push_str(&checks.iter().map(|c| format!("- {c}\n")).collect::<String>());
        b.md.push('\n');
    }
    // sample efficiency: disturbed metric against simulator transitions, learners only
    let mut series = Vec::new();
    for (ci, kind) in ["gp_model", "model_free", "model_free_10x"].iter().enumerate() {
        let pts: Vec<&Group> = dist.iter().filter(|(k, _)| k.1 == *kind && k.2 >= 1).map(|(_, g)| g).collect();
        if pts.is_empty() {
            continue;
        }
        let x = |g: &Group| g.sim_transitions.max(1.0).log10();
        series.push(
            Series::new(kind_label(kind), pts.iter().map(|g| (x(g), g.mean)).collect(), Mark::LinePoints, ci)
                .with_band(pts.iter().map(|g| (x(g), g.lo(), g.hi())).collect()),
        );
    }
    if !series.is_empty() {
        let hlines = ["best_constant", "feedback", "pi_feedback", "nominal"]
            .iter()
            .filter_map(|k| dist.iter().find(|(key, _)| key.1 == *k).map(|(_, g)| (g.mean, kind_label(k).to_string())))
            .collect();
        let plot = XyPlot {
            title: format!("{}: sample efficiency under disturbances", task.name()),
            x_label: "log10 simulator transitions used for learning".into(),
            y_label: task.metric_label().into(),
            series,
            hlines,
            ..Default::default()
        };
        b.para(
            "Sample efficiency: the disturbed metric against the simulator transitions each learner used \
             (GP-model learner: its rollouts; model-free: its own interaction), mean over learner seeds with the \
             95 % interval shaded; grey dashed lines, one pattern each (named in the legend): the hand-made baselines on the same episodes.",
        );
        b.figure(&format!("{}_sample_efficiency.svg", task.name()), "sample efficiency", plot::xy_svg(&plot)?);
    }
    Ok(())
}

pub(super) fn learning(b: &mut Builder, task: Task) -> Result<(), ReportError> {
    let inputs = b.inputs;
    let grids: Vec<&GridTable> = inputs.grids.iter().filter(|g| g.task == task).collect();
    let mut sections: Vec<&SectionsTable> = inputs.sections.iter().filter(|s| s.task == task).collect();
    let curves: Vec<&Curve> = inputs.curves.iter().filter(|c| c.task == task).collect();
    let has_evals = b.metrics_of(MetricsKind::PolicyEval(task)).iter().any(|m| !super::learner_settings::is_tuning(m));
    if grids.is_empty() && sections.is_empty() && curves.is_empty() && !has_evals {
        return Ok(());
    }
    let title = match task {
        Task::Stepping => "Stepping (seed 000 Figs. 12–13)",
        Task::Walking => "Walking (seed 000 Figs. 10–11)",
    };
    b.section(title);
    for (gi, g) in grids.iter().enumerate() {
        let ax = b.axis(&g.x);
        let ay = b.axis(&g.y);
        let z = stats::grid_mean(&g.x, &g.y, &g.mean, &ax, &ay);
        let lo = g.mean.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = g.mean.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (xc, yc) = (ax.centres(), ay.centres());
        let levels = 6;
        let contours = (1..levels)
            .map(|i| {
                let c = lo + (hi - lo) * i as f64 / levels as f64;
                (String::new(), level_segments(&xc, &yc, &z, c), usize::MAX, 2)
            })
            .collect();
        let target = g.target.clone().unwrap_or_else(|| "target".into());
        let h = Heatmap {
            title: format!("{}: GP mean of {target}", task.name()),
            x_label: g.x_name.clone(),
            y_label: g.y_name.clone(),
            z_label: format!("GP mean of {target}"),
            x_edges: ax.edges(),
            y_edges: ay.edges(),
            z,
            z_range: (lo, hi),
            contours,
        };
        let file = figure_file(task, "gp_surface", gi, grids.len());
        b.para(&format!(
            "GP predictive mean of `{target}` over (`{}`, `{}`), the other inputs at their data mean (stage `{}`; \
             seed 000 Fig. 12); white lines: {} equally spaced levels between {} and {}.",
            g.x_name,
            g.y_name,
            g.stage,
            levels - 1,
            fixed(Some(lo), 4),
            fixed(Some(hi), 4)
        ));
        b.figure(&file, &format!("GP mean surface ({})", task.name()), plot::heatmap_svg(&h)?);
    }
    study(b, task)?;
    if !sections.is_empty() {
        sections.sort_by_key(|s| (s.iteration.unwrap_or(i64::MAX), s.stage.clone()));
        // Fig. 13: before (the nominal pattern) and after one iteration of the
        // GP-model learner (its first learner seed), disturbed when there are
        // disturbed evaluations; otherwise the lowest and highest iteration.
        let disturbed = sections.iter().any(|s| s.disturbed == Some(true));
        let pick = |kind: &str, it: i64| {
            sections.iter().copied().find(|s| {
                s.iteration == Some(it)
                    && s.policy_kind.as_deref().unwrap_or(if it == 0 { "nominal" } else { "gp_model" }) == kind
                    && s.disturbed.unwrap_or(false) == disturbed
            })
        };
        let chosen: Vec<&SectionsTable> = match (pick("nominal", 0), pick("gp_model", 1)) {
            (Some(a), Some(b)) => vec![a, b],
            _ if sections.len() > 2 => vec![sections[0], sections[sections.len() - 1]],
            _ => sections.clone(),
        };
        let series: Vec<Series> = chosen
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let st = stats::per_step(&s.k, &s.value);
                let name = match s.iteration {
                    Some(0) => "iteration 0 (nominal)".to_string(),
                    Some(it) => format!("iteration {it} (`{}`)", s.stage),
                    None => s.stage.clone(),
                };
                Series::new(&name, st.iter().map(|p| (p.k as f64, p.mean)).collect(), Mark::LinePoints, i)
                    .with_band(st.iter().map(|p| (p.k as f64, p.mean - p.std, p.mean + p.std)).collect())
            })
            .collect();
        let what = match task {
            Task::Stepping => "θ_roll per step",
            Task::Walking => "walking speed per step",
        };
        b.para(&format!(
            "Before and after learning, {what} (seed 000 {}){}: mean over evaluation episodes at each section k, shaded ± one standard deviation{}.",
            if task == Task::Stepping { "Fig. 13" } else { "Fig. 11" },
            if disturbed { ", on the disturbed episodes" } else { "" },
            if task == Task::Stepping { "; grey line: the target θ_d = −5.5°" } else { "" }
        ));
        let hlines = if task == Task::Stepping {
            vec![(crate::sim::stepping::SteppingConfig::default().theta_d.to_degrees(), "θ_d".to_string())]
        } else {
            vec![]
        };
        let plot = XyPlot {
            title: format!("{}: {what}", task.name()),
            x_label: "section k".into(),
            y_label: task.step_label().into(),
            series,
            hlines,
            integer_x: true,
            ..Default::default()
        };
        b.figure(&format!("{}_per_step.svg", task.name()), what, plot::xy_svg(&plot)?);
    }
    for (ci, c) in curves.iter().enumerate() {
        let plot = XyPlot {
            title: format!("{}: return per training episode on the GP model", task.name()),
            x_label: "episode".into(),
            y_label: "return".into(),
            series: vec![Series::new(
                &c.stage,
                c.episode.iter().zip(&c.ret).map(|(e, r)| (*e as f64, *r)).collect(),
                Mark::Line,
                ci,
            )],
            integer_x: true,
            ..Default::default()
        };
        let file = figure_file(task, "rl_curve", ci, curves.len());
        let last: Vec<f64> = c.ret.iter().rev().take(50).copied().collect();
        b.para(&format!(
            "Actor-critic training on the GP model (`{}`): {} episodes; mean return of the last {} episodes {}.",
            c.stage,
            c.episode.len(),
            last.len(),
            fixed(Some(stats::mean_std(&last).0), 3)
        ));
        b.figure(&file, "actor-critic learning curve", plot::xy_svg(&plot)?);
    }
    Ok(())
}
#[cfg(test)]
mod tests {
    use super::super::tests::*;
    use super::super::*;

    /// A policy_eval's metrics and params as the report loads them.
    fn eval(
        stage: &str,
        kind: &str,
        it: f64,
        disturbed: bool,
        mean: f64,
        ci: f64,
        falls: f64,
        used: f64,
    ) -> StageMetrics {
        let mut m = policy(stage, Task::Stepping, it, mean, 0.0, falls);
        m.metrics.insert("mean_abs_roll_error_deg_ci95".into(), ci);
        m.metrics.insert("episodes".into(), 20.0);
        m.metrics.insert("sim_transitions".into(), used);
        m.params = Some(serde_json::json!({"policy_kind": kind, "disturbed": disturbed, "iteration": it}));
        m
    }

    #[test]
    fn study_table_groups_learner_seeds_and_checks_the_targets() {
        let mut metrics = vec![
            eval("const", "best_constant", 0.0, true, 0.30, 0.02, 0.0, 0.0),
            eval("fb", "feedback", 0.0, true, 0.25, 0.02, 0.0, 0.0),
            eval("pi", "pi_feedback", 0.0, true, 0.06, 0.01, 0.0, 0.0),
            eval("nom", "nominal", 0.0, false, 1.29, 0.001, 0.0, 0.0),
        ];
        // three learner seeds at iteration 1: 0.10, 0.12, 0.14 → mean 0.12, t(2) interval ± 4.3027·0.02/√3
        for (s, v) in [0.10, 0.12, 0.14].iter().enumerate() {
            metrics.push(eval(&format!("gp1@{s}"), "gp_model", 1.0, true, *v, 0.01, 0.0, 200.0));
            metrics.push(eval(&format!("mf1@{s}"), "model_free", 1.0, true, 0.3 + *v, 0.01, 0.0, 2000.0));
        }
        let inputs = Inputs { metrics, ..Default::default() };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        let h = 4.3027 * 0.02 / 3f64.sqrt();
        let row = format!(
            "| actor-critic on the GP model | 1 | 200 | 0.120 [{:.3}, {:.3}] | 3 learner seeds | 0 / 60 | — |",
            0.12 - h,
            0.12 + h
        );
        assert!(l.contains(&row.as_str()), "{row}\n{}", r.markdown);
        assert!(
            l.contains(&"| best constant action | 0 | 0 | 0.300 [0.280, 0.320] | 20 episodes | 0 / 20 | — |"),
            "{}",
            r.markdown
        );
        assert!(
            l.contains(&"| nominal pattern | 0 | 0 | — | 20 episodes | — | 1.290 [1.289, 1.291] |"),
            "{}",
            r.markdown
        );
        // 0.12 ≤ 0.5 × 0.30 and intervals apart; below the feedback; reaches MF's best (0.40) with 200 ≤ 2000/10
        assert!(
            r.markdown.contains("at most 0.5× the best constant action (0.300°), intervals apart: **met**"),
            "{}",
            r.markdown
        );
        assert!(r.markdown.contains("below the hand-made feedback (0.250° [0.230, 0.270]), intervals apart: **met**"));
        // the PI law is a row of its own, and the learner (0.12) is above it
        assert!(
            l.contains(&"| hand-made PI feedback (integral of the roll error) | 0 | 0 | 0.060 [0.050, 0.070] | 20 episodes | 0 / 20 | — |"),
            "{}",
            r.markdown
        );
        assert!(r.markdown.contains("PI feedback (0.060° [0.050, 0.070]; the baseline for a learner with memory): above it at every iteration, intervals apart."), "{}", r.markdown);
        assert!(
            r.markdown.contains(
                "model-free learning's best result (0.420 after 2000 simulator transitions, 0 falls in 60 episodes) with ≤ 1/10 of them and no more falls: **met**"
            ),
            "{}",
            r.markdown
        );
        let svg = &r.figures["stepping_sample_efficiency.svg"];
        crate::report::plot::tests::check_xml(svg).unwrap();
        // a learner that is not better than the constant: the check says so
        let mut worse = inputs.clone();
        for m in worse.metrics.iter_mut().filter(|m| m.stage.starts_with("gp1")) {
            *m.metrics.get_mut("mean_abs_roll_error_deg").unwrap() += 0.2;
        }
        let r = build(&worse, &Options::default()).unwrap();
        assert!(r.markdown.contains("intervals apart: **not met**"), "{}", r.markdown);
        // the baselines' searches: named with their cost, the walking one not in the stepping section
        let mut with_search = inputs.clone();
        for (stage, task, kind, n) in
            [("step_const", "stepping", "best_constant", 18_800.0), ("walk_const", "walking", "best_constant", 7.0)]
        {
            with_search.metrics.push(StageMetrics {
                stage: stage.into(),
                metrics: [("search_transitions".to_string(), n), ("candidates".to_string(), 47.0)].into(),
                params: Some(serde_json::json!({"task": task, "policy_kind": kind})),
            });
        }
        let r = build(&with_search, &Options::default()).unwrap();
        assert!(
            r.markdown.contains(
                "their grid searches ran the simulator: `step_const` 47 candidates, 18800 transitions on the evaluation episodes."
            ),
            "{}",
            r.markdown
        );
        let para = r.markdown.lines().find(|l| l.contains("grid searches")).unwrap();
        assert!(!para.contains("walk_const"), "{para}");
    }
}
