//! The report's sections, each built only when its inputs are present, as a
//! pure function of [`Inputs`]: the same inputs give the same Markdown and
//! the same SVG bytes. Timings found among the metrics (fit seconds, wall
//! seconds) are left out here and shown by [`super::facts`] instead.
//!
//! Sections, in order: classifiers (seed 001 Table 1 with the seed's
//! published numbers, then what the seed did not report), the stair
//! dataset (success regions and the classifiers' p = 0.5 boundary),
//! calibration, the supervisor, stepping and walking (seed 000 Figs. 12–13,
//! walking speed, the learning curve, final metrics beside the seed's 0.12°
//! and 0.14 m/s), and every other stage's metrics.
//!
//! One file per section (`classifiers`, `stair_dataset`, `calibration`,
//! `supervisor`, `tuning`, `learning` for stepping and walking, `other_metrics`);
//! `inputs` holds the loaded inputs and the built report; this file the
//! helpers they share and [`build`], which puts them in order.

mod calibration;
mod classifiers;
mod inputs;
mod learner_settings;
mod learning;
mod other_metrics;
mod stair_dataset;
mod supervisor;
mod tuning;

use std::collections::BTreeMap;

pub use inputs::*;
pub use other_metrics::number;

use super::markdown::MdTable;
use super::stats::Axis;
use super::ReportError;

/// Seed 001 Table 1: (controller, EP train, EP test, Laplace train, Laplace test).
pub const SEED_TABLE1: [(&str, f64, f64, f64, f64); 3] = [
    ("walk", 0.9640, 0.9353, 0.9560, 0.9321),
    ("slow_walk", 1.0, 0.9337, 0.9820, 0.9277),
    ("high_step", 0.826, 0.7756, 0.8230, 0.7731),
];

/// True for metrics that measure time on the wall clock (shown only in the run facts).
pub fn is_timing(metric: &str) -> bool {
    crate::pipeline::state::is_timing_metric(metric)
}

/// `success_slow_walk` → `slow_walk`; other labels unchanged.
pub fn controller_of(label: &str) -> &str {
    label.strip_prefix("success_").unwrap_or(label)
}

/// `slow_walk` → `slow walk`.
pub fn display(name: &str) -> String {
    name.replace('_', " ")
}

fn method_display(m: &str) -> String {
    match m {
        "ep" => "EP".into(),
        "laplace" => "Laplace".into(),
        other => other.to_string(),
    }
}

/// Colour index of a classifier method in every figure (EP 1, others 3).
fn method_colour(m: &str) -> usize {
    if m == "ep" {
        1
    } else {
        3
    }
}

/// Sort key putting the seed's controllers first, in the seed's order.
fn controller_rank(c: &str) -> (usize, String) {
    (SEED_TABLE1.iter().position(|s| s.0 == c).unwrap_or(SEED_TABLE1.len()), c.to_string())
}

fn method_rank(m: &str) -> (usize, String) {
    (["ep", "laplace"].iter().position(|s| *s == m).unwrap_or(2), m.to_string())
}

/// (label, method) of a classifier stage: from its parameters `label` and
/// `method` when known, else from the matrix values in its name
/// (`gpc@success_walk,ep`: `ep`/`laplace` is the method, the other value the label).
pub fn classifier_of(stage: &str, params: Option<&serde_json::Value>) -> Option<(String, String)> {
    let from_params = params.and_then(|p| {
        let label = p.get("label")?.as_str()?.to_string();
        let method = p.get("method").and_then(|m| m.as_str()).unwrap_or("laplace").to_string();
        Some((label, method))
    });
    if from_params.is_some() {
        return from_params;
    }
    let values = stage.split_once('@')?.1;
    let mut label = None;
    let mut method = None;
    for v in values.split(',') {
        match v {
            "ep" | "laplace" => method = Some(v.to_string()),
            _ if label.is_none() => label = Some(v.to_string()),
            _ => {}
        }
    }
    Some((label?, method?))
}

/// What kind of stage a metrics object comes from, told by its metric names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum MetricsKind {
    GpcTrain,
    GpcCv,
    /// `gpc_eval`: a trained classifier scored on another table.
    GpcEval,
    Supervisor,
    Tuning,
    PolicyEval(Task),
    Other,
}

fn metrics_kind(m: &BTreeMap<String, f64>) -> MetricsKind {
    if m.contains_key("train_accuracy") && m.contains_key("lml") {
        MetricsKind::GpcTrain
    } else if m.contains_key("cv_accuracy_mean") {
        MetricsKind::GpcCv
    } else if m.contains_key("test_majority") && m.contains_key("test_accuracy") {
        MetricsKind::GpcEval
    } else if m.contains_key("initial_score") && m.contains_key("final_score") {
        MetricsKind::Tuning
    } else if m.keys().any(|k| k.starts_with("completion_rate_")) {
        MetricsKind::Supervisor
    } else if m.contains_key(Task::Stepping.metric()) {
        MetricsKind::PolicyEval(Task::Stepping)
    } else if m.contains_key(Task::Walking.metric()) {
        MetricsKind::PolicyEval(Task::Walking)
    } else {
        MetricsKind::Other
    }
}

struct Builder<'a> {
    inputs: &'a Inputs,
    opts: &'a Options,
    md: String,
    figures: BTreeMap<String, String>,
    captions: BTreeMap<String, String>,
    toc: Vec<String>,
}

impl<'a> Builder<'a> {
    fn section(&mut self, title: &str) {
        self.toc.push(title.to_string());
        self.md.push_str(&format!("## {title}\n\n"));
    }
    fn para(&mut self, s: &str) {
        self.md.push_str(s);
        self.md.push_str("\n\n");
    }
    fn table(&mut self, t: &MdTable) {
        self.md.push_str(&t.render());
        self.md.push('\n');
    }
    fn figure(&mut self, file: &str, caption: &str, svg: String) {
        self.md.push_str(&format!("![{caption}](figures/{file})\n\n"));
        self.figures.insert(file.to_string(), svg);
        self.captions.insert(file.to_string(), caption.to_string());
    }
    /// The grid axis of a variable: its distinct values, or `grid_bins` cells
    /// when it has more than `max_distinct`.
    fn axis(&self, v: &[f64]) -> Axis {
        Axis::from_values(v, self.opts.max_distinct, self.opts.grid_bins)
    }
    fn metrics_of(&self, kind: MetricsKind) -> Vec<&'a StageMetrics> {
        self.inputs.metrics.iter().filter(|m| metrics_kind(&m.metrics) == kind).collect()
    }
}

/// Builds every section whose inputs are present.
pub fn build(inputs: &Inputs, opts: &Options) -> Result<Report, ReportError> {
    let mut b = Builder {
        inputs,
        opts,
        md: String::new(),
        figures: BTreeMap::new(),
        captions: BTreeMap::new(),
        toc: Vec::new(),
    };
    classifiers::classifiers(&mut b);
    stair_dataset::stair_dataset(&mut b)?;
    calibration::calibration(&mut b)?;
    supervisor::supervisor(&mut b)?;
    tuning::tuning(&mut b)?;
    for task in [Task::Stepping, Task::Walking] {
        learning::learning(&mut b, task)?;
    }
    learner_settings::learner_settings(&mut b);
    other_metrics::other_metrics(&mut b);
    let mut head = format!("# {}\n\n", opts.title);
    head.push_str(
        "Generated by the `report` stage. Every section except *Run facts* is a deterministic function of the \
         wired inputs; timings and timestamps appear only in *Run facts*.\n\n",
    );
    if !b.toc.is_empty() {
        for t in &b.toc {
            head.push_str(&format!("- [{t}](#{})\n", anchor(t)));
        }
        head.push_str(&format!("- [Run facts](#{})\n\n", anchor("Run facts")));
    } else {
        head.push_str("No result inputs are wired.\n\n");
    }
    Ok(Report { markdown: head + &b.md, figures: b.figures, captions: b.captions })
}

/// GitHub's heading anchor: lower case, spaces to `-`, punctuation dropped.
pub fn anchor(title: &str) -> String {
    title
        .to_lowercase()
        .chars()
        .filter_map(|c| {
            if c == ' ' {
                Some('-')
            } else if c.is_alphanumeric() || c == '-' || c == '_' {
                Some(c)
            } else {
                None
            }
        })
        .collect()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn sm(stage: &str, kv: &[(&str, f64)]) -> StageMetrics {
        StageMetrics {
            stage: stage.into(),
            metrics: kv.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            params: None,
        }
    }

    pub(crate) fn gpc(stage: &str, train: f64, test: f64) -> StageMetrics {
        sm(
            stage,
            &[
                ("lml", -123.456),
                ("length_scale", 1.23456),
                ("signal_variance", 4.5678),
                ("train_accuracy", train),
                ("test_accuracy", test),
                ("test_info_bits", 0.61234),
                ("test_brier", 0.071234),
                ("fit_seconds", 3.21),
                ("evaluations", 17.0),
                ("train_rows", 1000.0),
                ("test_rows", 7000.0),
            ],
        )
    }

    pub(crate) fn lines_of(md: &str) -> Vec<&str> {
        md.lines().collect()
    }

    #[test]
    fn classifier_identity_from_params_or_name() {
        assert_eq!(classifier_of("gpc@success_walk,ep", None), Some(("success_walk".into(), "ep".into())));
        assert_eq!(
            classifier_of("gpc@laplace,success_high_step", None),
            Some(("success_high_step".into(), "laplace".into()))
        );
        assert_eq!(classifier_of("gpc", None), None);
        let p = serde_json::json!({"label": "success_slow_walk", "method": "ep"});
        assert_eq!(classifier_of("whatever", Some(&p)), Some(("success_slow_walk".into(), "ep".into())));
    }

    pub(crate) fn policy(stage: &str, task: Task, it: f64, mean: f64, std: f64, falls: f64) -> StageMetrics {
        sm(
            stage,
            &[
                (task.metric(), mean),
                (&format!("{}_std", task.metric()), std),
                ("falls", falls),
                ("iteration", it),
                ("missed_sways", 0.0),
            ],
        )
    }

    pub(crate) fn stair_inputs() -> Inputs {
        // a 4 × 3 grid of stairs, 2 rows per cell; walk succeeds for short stairs
        let (mut d, mut h, mut walk, mut high) = (vec![], vec![], vec![], vec![]);
        for i in 0..4 {
            for j in 0..3 {
                for _ in 0..2 {
                    d.push(0.1 * (i + 1) as f64);
                    h.push(0.02 * j as f64);
                    walk.push(j == 0);
                    high.push(i >= 2);
                }
            }
        }
        let n = d.len();
        let points = StairPoints { stage: "stairs".into(), distance: d.clone(), height: h.clone() };
        let preds = |method: &str| Predictions {
            stage: format!("gpc@success_walk,{method}"),
            label: "success_walk".into(),
            method: method.into(),
            row: (0..n as i64).collect(),
            split: vec!["test".into(); n],
            y: walk.iter().map(|&w| if w { 1.0 } else { -1.0 }).collect(),
            probability: h.iter().map(|&hh| if hh < 0.01 { 0.9 } else { 0.2 }).collect(),
        };
        Inputs {
            stairs: vec![Stairs {
                points: points.clone(),
                labels: vec![("success_walk".into(), walk.clone()), ("success_high_step".into(), high)],
            }],
            predictions: vec![preds("ep"), preds("laplace")],
            test_data: vec![points],
            ..Default::default()
        }
    }

    #[test]
    fn same_inputs_same_bytes() {
        let mut inp = stair_inputs();
        inp.metrics.push(gpc("gpc@success_walk,ep", 0.9, 0.8));
        inp.sections.push(SectionsTable {
            stage: "e0".into(),
            task: Task::Stepping,
            iteration: Some(0),
            policy_kind: None,
            disturbed: None,
            k: vec![1, 2, 1, 2],
            value: vec![1.0, 2.0, 1.5, 2.5],
        });
        inp.sections.push(SectionsTable {
            stage: "e1".into(),
            task: Task::Stepping,
            iteration: Some(1),
            policy_kind: None,
            disturbed: None,
            k: vec![1, 2, 1, 2],
            value: vec![0.1, 0.2, 0.15, 0.25],
        });
        let xs: Vec<f64> = (0..25).map(|i| (i / 5) as f64 * 0.01).collect();
        let ys: Vec<f64> = (0..25).map(|i| (i % 5) as f64 * 0.02).collect();
        let mean = xs.iter().zip(&ys).map(|(x, y)| 0.8 * x + y).collect();
        inp.grids.push(GridTable {
            stage: "grid".into(),
            task: Task::Stepping,
            x_name: "roll_rad".into(),
            y_name: "u_rad".into(),
            target: Some("next_roll_rad".into()),
            x: xs,
            y: ys,
            mean,
        });
        inp.curves.push(Curve {
            stage: "rl".into(),
            task: Task::Walking,
            episode: (0..10).collect(),
            ret: (0..10).map(|i| i as f64).collect(),
        });
        let a = build(&inp, &Options::default()).unwrap();
        let b = build(&inp, &Options::default()).unwrap();
        assert_eq!(a, b);
        for f in ["stepping_gp_surface.svg", "stepping_per_step.svg", "walking_rl_curve.svg"] {
            crate::report::plot::tests::check_xml(&a.figures[f]).unwrap();
        }
        // per-step: two series of 2 steps, 2 bands
        assert_eq!(a.figures["stepping_per_step.svg"].matches("<polygon").count(), 2);
        assert_eq!(
            crate::report::plot::tests::polyline_lengths(&a.figures["walking_rl_curve.svg"])
                .iter()
                .filter(|&&n| n == 10)
                .count(),
            1
        );
        // GitHub anchors drop punctuation (the en dash too)
        assert!(
            a.markdown.contains("- [Stepping (seed 000 Figs. 12–13)](#stepping-seed-000-figs-1213)\n"),
            "{}",
            a.markdown
        );
    }
}
