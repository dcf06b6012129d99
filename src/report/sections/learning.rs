//! Stepping and walking (seed 000 Figs. 10–13): the GP mean surface, the
//! per-step values before and after learning, the learning curve beside the
//! seed's result, and the actor-critic curve.

use std::collections::BTreeMap;

use super::super::contour::level_segments;
use super::super::markdown::{count, fixed, pm, MdTable};
use super::super::plot::{self, Heatmap, Mark, Series, XyPlot};
use super::super::stats;
use super::super::ReportError;
use super::{Builder, Curve, GridTable, MetricsKind, SectionsTable, StageMetrics, Task};

/// `<task>_<stem>.svg`, or `<task>_<stem>_<i>.svg` when the task has `n` > 1 such figures.
fn figure_file(task: Task, stem: &str, i: usize, n: usize) -> String {
    if n > 1 {
        format!("{}_{stem}_{i}.svg", task.name())
    } else {
        format!("{}_{stem}.svg", task.name())
    }
}

/// (iteration, mean, spread, falls) of each `policy_eval` of `task`, ascending
/// in iteration; several stages at one iteration are averaged (spread: the
/// standard deviation of their means).
fn learning_points(b: &Builder<'_>, task: Task) -> Vec<(i64, f64, f64, f64, usize)> {
    let mut by: BTreeMap<i64, Vec<&StageMetrics>> = BTreeMap::new();
    for m in b.metrics_of(MetricsKind::PolicyEval(task)) {
        let it = m.metrics.get("iteration").copied().unwrap_or(0.0).round() as i64;
        by.entry(it).or_default().push(m);
    }
    by.into_iter()
        .map(|(it, ms)| {
            let means: Vec<f64> =
                ms.iter().map(|m| m.metrics.get(task.metric()).copied().unwrap_or(f64::NAN)).collect();
            let falls: f64 = ms.iter().map(|m| m.metrics.get("falls").copied().unwrap_or(f64::NAN)).sum();
            let (mean, spread) = if ms.len() == 1 {
                (means[0], ms[0].metrics.get(&format!("{}_std", task.metric())).copied().unwrap_or(f64::NAN))
            } else {
                stats::mean_std(&means)
            };
            (it, mean, spread, falls, ms.len())
        })
        .collect()
}

pub(super) fn learning(b: &mut Builder, task: Task) -> Result<(), ReportError> {
    let inputs = b.inputs;
    let grids: Vec<&GridTable> = inputs.grids.iter().filter(|g| g.task == task).collect();
    let mut sections: Vec<&SectionsTable> = inputs.sections.iter().filter(|s| s.task == task).collect();
    let curves: Vec<&Curve> = inputs.curves.iter().filter(|c| c.task == task).collect();
    let points = learning_points(b, task);
    if grids.is_empty() && sections.is_empty() && curves.is_empty() && points.is_empty() {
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
    if !sections.is_empty() {
        sections.sort_by_key(|s| (s.iteration.unwrap_or(i64::MAX), s.stage.clone()));
        // before = the lowest iteration, after = the highest (both, when there are several tables)
        let chosen: Vec<&SectionsTable> =
            if sections.len() > 2 { vec![sections[0], sections[sections.len() - 1]] } else { sections.clone() };
        let series: Vec<Series> = chosen
            .iter()
            .enumerate()
            .map(|(i, s)| {
                let st = stats::per_step(&s.k, &s.value);
                let name = match s.iteration {
                    Some(0) => "iteration 0 (nominal)".to_string(),
                    Some(it) => format!("iteration {it}"),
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
            "Before and after learning, {what} (seed 000 {}): mean over evaluation seeds at each section k, shaded ± one standard deviation.",
            if task == Task::Stepping { "Fig. 13" } else { "Fig. 11" }
        ));
        let plot = XyPlot {
            title: format!("{}: {what}", task.name()),
            x_label: "section k".into(),
            y_label: task.step_label().into(),
            series,
            integer_x: true,
            ..Default::default()
        };
        b.figure(&format!("{}_per_step.svg", task.name()), what, plot::xy_svg(&plot)?);
    }
    if !points.is_empty() {
        let seed_label = match task {
            Task::Stepping => "seed 000: 0.12° after one iteration",
            Task::Walking => "seed 000: 0.14 m/s after one iteration",
        };
        let plot = XyPlot {
            title: format!("{}: learning curve", task.name()),
            x_label: "learning iteration".into(),
            y_label: task.metric_label().into(),
            series: vec![Series::new(
                "this run (mean ± std over seeds)",
                points.iter().map(|p| (p.0 as f64, p.1)).collect(),
                Mark::LinePoints,
                0,
            )
            .with_band(points.iter().map(|p| (p.0 as f64, p.1 - p.2, p.1 + p.2)).collect())],
            hlines: vec![(task.seed_result(), seed_label.into())],
            x_range: None,
            y_range: None,
            integer_x: true,
        };
        b.para(&format!("Learning curve: {} after each iteration (0 = the nominal pattern), and the final metrics beside the seed's result.", task.metric_label()));
        b.figure(&format!("{}_learning_curve.svg", task.name()), "learning curve", plot::xy_svg(&plot)?);
        let (unit, d) = match task {
            Task::Stepping => ("deg", 3),
            Task::Walking => ("m/s", 3),
        };
        let mut t = MdTable::new(&["iteration", "stages", &format!("{} ({unit})", task.metric()), "falls", "seed 000"]);
        for p in &points {
            let seed = match (p.0, task) {
                (1, Task::Stepping) => format!("{}°", task.seed_result()),
                (1, Task::Walking) => format!("{} m/s", task.seed_result()),
                _ => String::new(),
            };
            t.push(vec![p.0.to_string(), p.4.to_string(), pm(Some(p.1), Some(p.2), d), count(Some(p.3)), seed]);
        }
        b.table(&t);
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

    #[test]
    fn learning_curve_table_next_to_the_seed() {
        let inputs = Inputs {
            metrics: vec![
                policy("eval@1", Task::Stepping, 1.0, 0.1534, 0.0212, 0.0),
                policy("eval@0", Task::Stepping, 0.0, 1.234, 0.5, 2.0),
                policy("walk_eval", Task::Walking, 1.0, 0.1377, 0.004, 0.0),
            ],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(l.contains(&"| iteration | stages | mean_abs_roll_error_deg (deg) | falls | seed 000 |"));
        assert!(l.contains(&"| 0 | 1 | 1.234 ± 0.500 | 2 |  |"), "{}", r.markdown);
        assert!(l.contains(&"| 1 | 1 | 0.153 ± 0.021 | 0 | 0.12° |"));
        assert!(l.contains(&"| 1 | 1 | 0.138 ± 0.004 | 0 | 0.14 m/s |"));
        assert!(
            r.figures.contains_key("stepping_learning_curve.svg")
                && r.figures.contains_key("walking_learning_curve.svg")
        );
        let svg = &r.figures["stepping_learning_curve.svg"];
        crate::report::plot::tests::check_xml(svg).unwrap();
        // the curve: one polyline through the two iterations, and 2 markers
        assert_eq!(svg.matches("<circle").count(), 2);
    }
}
