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

use std::collections::{BTreeMap, BTreeSet};

use super::contour::level_segments;
use super::markdown::{acc, count, fixed, percent, pm, MdTable};
use super::plot::{self, BarChart, Heatmap, Mark, Series, XyPlot};
use super::stats::{self, Axis};
use super::ReportError;

/// One upstream stage's metrics (`metrics.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct StageMetrics {
    pub stage: String,
    pub metrics: BTreeMap<String, f64>,
    /// The stage's parameters, when known (from its state file).
    pub params: Option<serde_json::Value>,
}

/// A `gpc_train` predictions table.
#[derive(Debug, Clone, PartialEq)]
pub struct Predictions {
    pub stage: String,
    pub label: String,
    pub method: String,
    pub row: Vec<i64>,
    pub split: Vec<String>,
    /// Label, positive when > 0 (±1 or 0/1).
    pub y: Vec<f64>,
    pub probability: Vec<f64>,
}

/// Stair geometry of the rows of a table (the stair dataset or a split of it).
#[derive(Debug, Clone, PartialEq)]
pub struct StairPoints {
    pub stage: String,
    pub distance: Vec<f64>,
    pub height: Vec<f64>,
}

/// The stair dataset: geometry and the success label of each controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Stairs {
    pub points: StairPoints,
    /// (label column, e.g. `success_walk`; value per row), in table order.
    pub labels: Vec<(String, Vec<bool>)>,
}

/// The supervisor's per-course table.
#[derive(Debug, Clone, PartialEq)]
pub struct Courses {
    pub stage: String,
    pub policy: Vec<String>,
    pub stairs_climbed: Vec<f64>,
    pub completed: Vec<bool>,
    pub fell: Vec<bool>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Task {
    Stepping,
    Walking,
}

impl Task {
    pub fn name(self) -> &'static str {
        match self {
            Task::Stepping => "stepping",
            Task::Walking => "walking",
        }
    }
    /// The `policy_eval` metric of this task.
    pub fn metric(self) -> &'static str {
        match self {
            Task::Stepping => "mean_abs_roll_error_deg",
            Task::Walking => "mean_speed_mps",
        }
    }
    /// The seed's result after one iteration (seed 000: 0.12°, 0.14 m/s).
    pub fn seed_result(self) -> f64 {
        match self {
            Task::Stepping => 0.12,
            Task::Walking => 0.14,
        }
    }
    fn metric_label(self) -> &'static str {
        match self {
            Task::Stepping => "mean |θ_roll − θ_d| over sections 10–40 (deg)",
            Task::Walking => "mean forward speed over sections 10–40 (m/s)",
        }
    }
    fn step_label(self) -> &'static str {
        match self {
            Task::Stepping => "θ_roll at the section (deg)",
            Task::Walking => "walking speed (m/s)",
        }
    }
}

/// A `policy_eval` sections table: the value at each section k of each seed.
#[derive(Debug, Clone, PartialEq)]
pub struct SectionsTable {
    pub stage: String,
    pub task: Task,
    pub iteration: Option<i64>,
    pub k: Vec<i64>,
    pub value: Vec<f64>,
}

/// A `gpr_grid` table: the GP mean over a 2-D grid (seed 000 Fig. 12).
#[derive(Debug, Clone, PartialEq)]
pub struct GridTable {
    pub stage: String,
    pub task: Task,
    pub x_name: String,
    pub y_name: String,
    pub target: Option<String>,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub mean: Vec<f64>,
}

/// An `rl_train` learning curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub stage: String,
    pub task: Task,
    pub episode: Vec<i64>,
    pub ret: Vec<f64>,
}

/// Everything the report reads, already loaded and sorted into kinds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Inputs {
    pub metrics: Vec<StageMetrics>,
    pub stairs: Vec<Stairs>,
    pub predictions: Vec<Predictions>,
    /// The tables the predictions' test rows index (one shared, or one per predictions table).
    pub test_data: Vec<StairPoints>,
    pub courses: Vec<Courses>,
    pub sections: Vec<SectionsTable>,
    pub grids: Vec<GridTable>,
    pub curves: Vec<Curve>,
}

/// Presentation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub title: String,
    /// Reliability-diagram bins.
    pub calibration_bins: usize,
    /// Grid cells per axis when a variable has more than `max_distinct` values.
    pub grid_bins: usize,
    pub max_distinct: usize,
}

impl Default for Options {
    fn default() -> Self {
        Self { title: "Report".into(), calibration_bins: 10, grid_bins: 12, max_distinct: 60 }
    }
}

/// A built report: Markdown (without the run-facts section) and SVG figures by file name.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    pub markdown: String,
    pub figures: BTreeMap<String, String>,
    /// Caption of each figure, by file name.
    pub captions: BTreeMap<String, String>,
}

impl Report {
    /// `figures/README.md`: the list of figures with captions (written even
    /// when there are none, so the figures folder always has content).
    pub fn figure_index(&self) -> String {
        let mut s = String::from("# Figures\n\n");
        if self.figures.is_empty() {
            s.push_str("No figures: none of the wired inputs has a figure.\n");
        }
        for (f, c) in &self.captions {
            s.push_str(&format!("- [`{f}`]({f}): {c}\n"));
        }
        s
    }
}

/// Seed 001 Table 1: (controller, EP train, EP test, Laplace train, Laplace test).
pub const SEED_TABLE1: [(&str, f64, f64, f64, f64); 3] = [
    ("walk", 0.9640, 0.9353, 0.9560, 0.9321),
    ("slow_walk", 1.0, 0.9337, 0.9820, 0.9277),
    ("high_step", 0.826, 0.7756, 0.8230, 0.7731),
];

/// Supervisor policies in the order the biped stage defines them.
pub const POLICIES: [&str; 6] = ["walk", "slow_walk", "high_step", "ep", "laplace", "oracle"];

/// True for metrics that measure time on the wall clock (shown only in the run facts).
pub fn is_timing(metric: &str) -> bool {
    metric.contains("wall")
        || metric == "fit_seconds"
        || metric.ends_with("_fit_seconds")
        || metric == "elapsed_seconds"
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
    Supervisor,
    PolicyEval(Task),
    Other,
}

fn metrics_kind(m: &BTreeMap<String, f64>) -> MetricsKind {
    if m.contains_key("train_accuracy") && m.contains_key("lml") {
        MetricsKind::GpcTrain
    } else if m.contains_key("cv_accuracy_mean") {
        MetricsKind::GpcCv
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
    classifiers(&mut b);
    stair_dataset(&mut b)?;
    calibration(&mut b)?;
    supervisor(&mut b)?;
    for task in [Task::Stepping, Task::Walking] {
        learning(&mut b, task)?;
    }
    other_metrics(&mut b);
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

type Key = (String, String); // (label, method)

fn classifier_metrics<'a>(ms: &[&'a StageMetrics]) -> BTreeMap<Key, &'a StageMetrics> {
    let mut out = BTreeMap::new();
    for m in ms {
        if let Some(k) = classifier_of(&m.stage, m.params.as_ref()) {
            out.entry(k).or_insert(*m);
        }
    }
    out
}

fn get(m: Option<&StageMetrics>, key: &str) -> Option<f64> {
    m.and_then(|m| m.metrics.get(key).copied())
}

fn classifiers(b: &mut Builder) {
    let train = classifier_metrics(&b.metrics_of(MetricsKind::GpcTrain));
    let cv = classifier_metrics(&b.metrics_of(MetricsKind::GpcCv));
    if train.is_empty() && cv.is_empty() {
        return;
    }
    let mut labels: Vec<String> =
        train.keys().chain(cv.keys()).map(|k| k.0.clone()).collect::<BTreeSet<_>>().into_iter().collect();
    labels.sort_by_key(|l| controller_rank(controller_of(l)));
    b.section("Classifiers (seed 001 Table 1)");
    b.para(
        "Accuracy of the GP classifiers per controller: *this run* beside the numbers seed 001 publishes \
         (Table 1). Train accuracy is on the training rows, test accuracy on the held-out rows.",
    );
    let mut t1 =
        MdTable::new(&["controller", "source", "EP train", "EP test", "Laplace train", "Laplace test"]).labels(2);
    for l in &labels {
        let c = controller_of(l);
        if let Some(s) = SEED_TABLE1.iter().find(|s| s.0 == c) {
            t1.push(vec![
                display(c),
                "seed 001".into(),
                acc(Some(s.1)),
                acc(Some(s.2)),
                acc(Some(s.3)),
                acc(Some(s.4)),
            ]);
        }
        let g = |m: &str, k: &str| get(train.get(&(l.clone(), m.to_string())).copied(), k);
        t1.push(vec![
            display(c),
            "this run".into(),
            acc(g("ep", "train_accuracy")),
            acc(g("ep", "test_accuracy")),
            acc(g("laplace", "train_accuracy")),
            acc(g("laplace", "test_accuracy")),
        ]);
    }
    b.table(&t1);
    b.para(
        "What the seed does not report: the approximate log marginal likelihood (nats), the test information \
         (bits, mean log₂ p(y) + 1), the test Brier score, the fitted hyperparameters (on standardised inputs), \
         optimiser evaluations, and cross-validated accuracy (mean ± std over folds, `gpc_cv`). Fit times are \
         under *Run facts*.",
    );
    let mut t2 = MdTable::new(&[
        "controller",
        "method",
        "train rows",
        "test rows",
        "log marginal likelihood",
        "test information (bits)",
        "test Brier",
        "length scale",
        "signal variance",
        "evaluations",
        "CV accuracy",
    ])
    .labels(2);
    let mut keys: Vec<&Key> = train.keys().chain(cv.keys()).collect::<BTreeSet<_>>().into_iter().collect();
    keys.sort_by_key(|k| (controller_rank(controller_of(&k.0)), method_rank(&k.1)));
    for k in keys {
        let m = train.get(k).copied();
        let c = cv.get(k).copied();
        t2.push(vec![
            display(controller_of(&k.0)),
            method_display(&k.1),
            count(get(m, "train_rows")),
            count(get(m, "test_rows")),
            fixed(get(m, "lml"), 2),
            fixed(get(m, "test_info_bits"), 3),
            acc(get(m, "test_brier")),
            fixed(get(m, "length_scale"), 3),
            fixed(get(m, "signal_variance"), 3),
            count(get(m, "evaluations")),
            pm(get(c, "cv_accuracy_mean"), get(c, "cv_accuracy_std"), 4),
        ]);
    }
    b.table(&t2);
}

/// The test points of predictions table `i`: the single shared table, or the i-th.
fn test_points(inputs: &Inputs, i: usize) -> Option<&StairPoints> {
    match inputs.test_data.len() {
        0 => None,
        1 => inputs.test_data.first(),
        _ => inputs.test_data.get(i),
    }
}

fn stair_dataset(b: &mut Builder) -> Result<(), ReportError> {
    let inputs = b.inputs;
    for (si, st) in inputs.stairs.iter().enumerate() {
        let title = if inputs.stairs.len() > 1 {
            format!("Stair dataset `{}`", st.points.stage)
        } else {
            "Stair dataset".to_string()
        };
        b.section(&title);
        let pts = &st.points;
        let ax = Axis::from_values(&pts.distance, b.opts.max_distinct, b.opts.grid_bins);
        let ay = Axis::from_values(&pts.height, b.opts.max_distinct, b.opts.grid_bins);
        b.para(&format!(
            "{} rows (extended states); stair distance takes {} values in [{} m, {} m], stair height {} values in [{} m, {} m].",
            pts.distance.len(),
            distinct(&pts.distance),
            fixed(min(&pts.distance), 3),
            fixed(max(&pts.distance), 3),
            distinct(&pts.height),
            fixed(min(&pts.height), 3),
            fixed(max(&pts.height), 3),
        ));
        let mut t = MdTable::new(&["controller", "label column", "successes", "success rate"]).labels(2);
        for (label, v) in &st.labels {
            let n = v.iter().filter(|&&x| x).count();
            t.push(vec![
                display(controller_of(label)),
                format!("`{label}`"),
                n.to_string(),
                percent(Some(n as f64 / v.len().max(1) as f64)),
            ]);
        }
        b.table(&t);
        b.para(
            "Each figure: the fraction of rows in each (distance, height) cell whose switch to that controller \
             succeeds (the region the classifier learns), the 50 % level of that fraction (white), and where \
             wired, each classifier's boundary p = 0.5: the 50 % level of the fraction of test rows it predicts \
             successful, per cell.",
        );
        let (xe, ye) = (ax.edges(), ay.edges());
        let (xc, yc) = (ax.centres(), ay.centres());
        for (label, v) in &st.labels {
            let c = controller_of(label);
            let z = stats::grid_fraction(&pts.distance, &pts.height, v, &ax, &ay);
            let mut contours =
                vec![("data: 50 % success".to_string(), level_segments(&xc, &yc, &z, 0.5), usize::MAX, 3)];
            let mut preds: Vec<(usize, &Predictions)> =
                inputs.predictions.iter().enumerate().filter(|(_, p)| p.label == *label).collect();
            preds.sort_by_key(|(_, p)| method_rank(&p.method));
            for (pi, p) in preds {
                let Some(tp) = test_points(inputs, pi) else { continue };
                let (mut dx, mut hy, mut pos) = (vec![], vec![], vec![]);
                for ((&row, split), &prob) in p.row.iter().zip(&p.split).zip(&p.probability) {
                    if split != "test" {
                        continue;
                    }
                    let r = usize::try_from(row).ok().filter(|&r| r < tp.distance.len()).ok_or_else(|| ReportError::Input {
                        path: p.stage.clone().into(),
                        message: format!(
                            "predictions row {row} is outside the test table `{}` ({} rows): wire `test_data` with the table the classifier was tested on",
                            tp.stage,
                            tp.distance.len()
                        ),
                    })?;
                    dx.push(tp.distance[r]);
                    hy.push(tp.height[r]);
                    pos.push(prob >= 0.5);
                }
                // on the test rows' own grid: a split need not cover every cell of the data
                let (tx, ty) = (
                    Axis::from_values(&dx, b.opts.max_distinct, b.opts.grid_bins),
                    Axis::from_values(&hy, b.opts.max_distinct, b.opts.grid_bins),
                );
                let zp = stats::grid_fraction(&dx, &hy, &pos, &tx, &ty);
                // EP wide, Laplace narrow on top: where the two boundaries coincide both show
                let (colour, width) = if p.method == "ep" { (1, 6) } else { (3, 2) };
                contours.push((
                    format!("{} p = 0.5", method_display(&p.method)),
                    level_segments(&tx.centres(), &ty.centres(), &zp, 0.5),
                    colour,
                    width,
                ));
            }
            let h = Heatmap {
                title: format!("{}: success over stair distance and height", display(c)),
                x_label: "stair distance (m)".into(),
                y_label: "stair height (m)".into(),
                z_label: "fraction successful".into(),
                x_edges: xe.clone(),
                y_edges: ye.clone(),
                z,
                z_range: (0.0, 1.0),
                contours,
            };
            let file = if inputs.stairs.len() > 1 { format!("stairs{si}_{c}.svg") } else { format!("stairs_{c}.svg") };
            b.figure(
                &file,
                &format!("success of {} over stair distance and height", display(c)),
                plot::heatmap_svg(&h)?,
            );
        }
    }
    Ok(())
}

fn distinct(v: &[f64]) -> usize {
    Axis::from_values(v, usize::MAX, 1).len()
}
fn min(v: &[f64]) -> Option<f64> {
    v.iter().copied().reduce(f64::min)
}
fn max(v: &[f64]) -> Option<f64> {
    v.iter().copied().reduce(f64::max)
}

fn calibration(b: &mut Builder) -> Result<(), ReportError> {
    let inputs = b.inputs;
    let mut by_label: BTreeMap<(usize, String), Vec<&Predictions>> = BTreeMap::new();
    for p in &inputs.predictions {
        if p.split.iter().any(|s| s == "test") {
            by_label.entry(controller_rank(controller_of(&p.label))).or_default().push(p);
        }
    }
    if by_label.is_empty() {
        return Ok(());
    }
    b.section("Calibration (test set)");
    b.para(&format!(
        "Reliability of the predicted probabilities on the test rows: rows are put in {} equal-width bins of \
         predicted probability; each point is a bin's mean prediction against the observed frequency of success. \
         ECE = Σ (bin rows / rows) · |frequency − mean prediction|.",
        b.opts.calibration_bins
    ));
    let mut t =
        MdTable::new(&["controller", "method", "test rows", "mean prediction", "observed rate", "ECE"]).labels(2);
    let mut figs = Vec::new();
    for ((_, c), mut ps) in by_label {
        ps.sort_by_key(|p| method_rank(&p.method));
        let mut series = Vec::new();
        for p in ps {
            let (mut pr, mut y) = (vec![], vec![]);
            for ((s, &pi), &yi) in p.split.iter().zip(&p.probability).zip(&p.y) {
                if s == "test" {
                    pr.push(pi);
                    y.push(yi > 0.0);
                }
            }
            let bins = stats::reliability(&pr, &y, b.opts.calibration_bins);
            let n = pr.len() as f64;
            t.push(vec![
                display(&c),
                method_display(&p.method),
                pr.len().to_string(),
                acc(Some(pr.iter().sum::<f64>() / n)),
                acc(Some(y.iter().filter(|&&v| v).count() as f64 / n)),
                acc(Some(stats::ece(&bins))),
            ]);
            let colour = if p.method == "ep" { 1 } else { 3 };
            series.push(Series::new(
                &method_display(&p.method),
                bins.iter().map(|b| (b.mean_p, b.freq)).collect(),
                Mark::LinePoints,
                colour,
            ));
        }
        series.insert(0, Series::new("perfect calibration", vec![(0.0, 0.0), (1.0, 1.0)], Mark::Line, 6));
        let plot = XyPlot {
            title: format!("{}: reliability on the test set", display(&c)),
            x_label: "predicted probability of success".into(),
            y_label: "observed frequency of success".into(),
            series,
            hlines: vec![],
            x_range: Some((0.0, 1.0)),
            y_range: Some((0.0, 1.0)),
            integer_x: false,
        };
        figs.push((
            format!("calibration_{c}.svg"),
            format!("reliability of the {} classifiers", display(&c)),
            plot::xy_svg(&plot)?,
        ));
    }
    b.table(&t);
    for (f, cap, svg) in figs {
        b.figure(&f, &cap, svg);
    }
    Ok(())
}

/// One row of the supervisor table.
#[derive(Debug, Clone, PartialEq)]
struct PolicyRow {
    policy: String,
    courses: Option<f64>,
    completion: Option<f64>,
    stairs: Option<f64>,
    falls: Option<f64>,
}

/// `ep` → `supervisor (EP)`; controllers as [`display`].
fn policy_display(p: &str) -> String {
    match p {
        "ep" | "laplace" => format!("supervisor ({})", method_display(p)),
        other => display(other),
    }
}

fn policy_rank(p: &str) -> (usize, String) {
    (POLICIES.iter().position(|s| *s == p).unwrap_or(POLICIES.len()), p.to_string())
}

fn supervisor(b: &mut Builder) -> Result<(), ReportError> {
    let mut rows: BTreeMap<(usize, String), PolicyRow> = BTreeMap::new();
    for m in b.metrics_of(MetricsKind::Supervisor) {
        for (k, v) in &m.metrics {
            if let Some(p) = k.strip_prefix("completion_rate_") {
                let r = rows.entry(policy_rank(p)).or_insert(PolicyRow {
                    policy: p.into(),
                    courses: None,
                    completion: None,
                    stairs: None,
                    falls: None,
                });
                r.completion = Some(*v);
                r.stairs = m.metrics.get(&format!("mean_stairs_{p}")).copied();
                r.falls = m.metrics.get(&format!("falls_{p}")).copied();
            }
        }
    }
    for c in &b.inputs.courses {
        let mut by: BTreeMap<(usize, String), (usize, usize, f64, usize)> = BTreeMap::new();
        for i in 0..c.policy.len() {
            let e = by.entry(policy_rank(&c.policy[i])).or_default();
            e.0 += 1;
            e.1 += c.completed[i] as usize;
            e.2 += c.stairs_climbed[i];
            e.3 += c.fell[i] as usize;
        }
        for (k, (n, done, stairs, falls)) in by {
            let r = rows.entry(k.clone()).or_insert(PolicyRow {
                policy: k.1.clone(),
                courses: None,
                completion: None,
                stairs: None,
                falls: None,
            });
            let n_f = n as f64;
            r.courses = Some(n_f);
            // the stage's own metrics take precedence; the table fills what they lack
            r.completion = r.completion.or(Some(done as f64 / n_f));
            r.stairs = r.stairs.or(Some(stairs / n_f));
            r.falls = r.falls.or(Some(falls as f64));
        }
    }
    if rows.is_empty() {
        return Ok(());
    }
    b.section("Supervisor");
    b.para(
        "Each policy on the same random stair courses: a single controller throughout, the supervisor choosing \
         a controller at every touchdown with the EP or Laplace classifiers, and the oracle (which knows every \
         outcome).",
    );
    let rows: Vec<PolicyRow> = rows.into_values().collect();
    let mut t = MdTable::new(&["policy", "courses", "completion rate", "mean stairs climbed", "falls"]);
    for r in &rows {
        t.push(vec![
            policy_display(&r.policy),
            count(r.courses),
            fixed(r.completion, 3),
            fixed(r.stairs, 2),
            count(r.falls),
        ]);
    }
    b.table(&t);
    let cats: Vec<String> = rows.iter().map(|r| policy_display(&r.policy)).collect();
    let completion = BarChart {
        title: "supervisor: completion rate per policy".into(),
        y_label: "fraction of courses completed".into(),
        categories: cats.clone(),
        series: vec![("completion rate".into(), rows.iter().map(|r| r.completion.unwrap_or(f64::NAN)).collect())],
        y_range: Some((0.0, 1.0)),
    };
    b.figure("supervisor_completion.svg", "completion rate per policy", plot::bar_svg(&completion)?);
    let stairs = BarChart {
        title: "supervisor: stairs climbed per policy".into(),
        y_label: "mean stairs climbed per course".into(),
        categories: cats,
        series: vec![("mean stairs".into(), rows.iter().map(|r| r.stairs.unwrap_or(f64::NAN)).collect())],
        y_range: None,
    };
    b.figure("supervisor_stairs.svg", "stairs climbed per policy", plot::bar_svg(&stairs)?);
    Ok(())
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

fn learning(b: &mut Builder, task: Task) -> Result<(), ReportError> {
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
        let ax = Axis::from_values(&g.x, b.opts.max_distinct, b.opts.grid_bins);
        let ay = Axis::from_values(&g.y, b.opts.max_distinct, b.opts.grid_bins);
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
        let file = if grids.len() > 1 {
            format!("{}_gp_surface_{gi}.svg", task.name())
        } else {
            format!("{}_gp_surface.svg", task.name())
        };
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
        let file = if curves.len() > 1 {
            format!("{}_rl_curve_{ci}.svg", task.name())
        } else {
            format!("{}_rl_curve.svg", task.name())
        };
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

/// A metric value: integers as integers, else 4 significant digits.
pub fn number(x: f64) -> String {
    if !x.is_finite() {
        return "—".into();
    }
    if x == x.round() && x.abs() < 1e12 {
        return format!("{}", x as i64);
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{x:.3e}");
    }
    fixed(Some(x), (3 - mag).max(0) as usize)
}

fn other_metrics(b: &mut Builder) {
    let others = b.metrics_of(MetricsKind::Other);
    let rows: Vec<(&str, &str, f64)> = others
        .iter()
        .flat_map(|m| {
            m.metrics.iter().filter(|(k, _)| !is_timing(k)).map(move |(k, v)| (m.stage.as_str(), k.as_str(), *v))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    b.section("Other metrics");
    b.para("Metrics of the other wired stages, as they report them (4 significant digits).");
    let mut t = MdTable::new(&["stage", "metric", "value"]).labels(2);
    for (s, k, v) in rows {
        t.push(vec![format!("`{s}`"), format!("`{k}`"), number(v)]);
    }
    b.table(&t);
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

    fn gpc(stage: &str, train: f64, test: f64) -> StageMetrics {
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

    fn lines_of(md: &str) -> Vec<&str> {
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

    #[test]
    fn table1_rows_come_from_the_metrics_and_the_seed() {
        let inputs = Inputs {
            metrics: vec![
                gpc("gpc@success_walk,ep", 0.96123, 0.93456),
                gpc("gpc@success_walk,laplace", 0.95, 0.931),
                gpc("gpc@success_high_step,ep", 0.8, 0.7),
                sm("cv@success_walk,ep", &[("cv_accuracy_mean", 0.94321), ("cv_accuracy_std", 0.01234)]),
            ],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(l.contains(&"| controller | source | EP train | EP test | Laplace train | Laplace test |"));
        assert!(l.contains(&"| walk | seed 001 | 0.9640 | 0.9353 | 0.9560 | 0.9321 |"), "{}", r.markdown);
        assert!(l.contains(&"| walk | this run | 0.9612 | 0.9346 | 0.9500 | 0.9310 |"));
        assert!(l.contains(&"| high step | seed 001 | 0.8260 | 0.7756 | 0.8230 | 0.7731 |"));
        assert!(l.contains(&"| high step | this run | 0.8000 | 0.7000 | — | — |"));
        // slow walk has no inputs: no rows
        assert!(!r.markdown.contains("slow walk"));
        // walk rows precede high-step rows (the seed's order)
        let wi = l.iter().position(|x| x.starts_with("| walk | this run")).unwrap();
        let hi = l.iter().position(|x| x.starts_with("| high step | this run")).unwrap();
        assert!(wi < hi);
        assert!(
            l.contains(
                &"| walk | EP | 1000 | 7000 | -123.46 | 0.612 | 0.0712 | 1.235 | 4.568 | 17 | 0.9432 ± 0.0123 |"
            ),
            "{}",
            r.markdown
        );
        assert!(l.contains(&"| walk | Laplace | 1000 | 7000 | -123.46 | 0.612 | 0.0712 | 1.235 | 4.568 | 17 | — |"));
        // fit time is a timing: not in the deterministic sections
        assert!(!r.markdown.contains("3.21"));
        assert!(r.figures.is_empty());
    }

    #[test]
    fn supervisor_table_from_metrics_in_policy_order() {
        let mut kv = vec![];
        for (i, p) in ["oracle", "walk", "ep"].iter().enumerate() {
            kv.push((format!("completion_rate_{p}"), 0.25 * (i + 1) as f64));
            kv.push((format!("mean_stairs_{p}"), 1.5 + i as f64));
            kv.push((format!("falls_{p}"), 3.0 - i as f64));
        }
        let m = StageMetrics { stage: "sup".into(), metrics: kv.into_iter().collect(), params: None };
        let r = build(&Inputs { metrics: vec![m], ..Default::default() }, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        let i = l.iter().position(|x| x.starts_with("| policy |")).unwrap();
        assert_eq!(
            &l[i + 2..i + 5],
            &[
                "| walk | — | 0.500 | 2.50 | 2 |",
                "| supervisor (EP) | — | 0.750 | 3.50 | 1 |",
                "| oracle | — | 0.250 | 1.50 | 3 |"
            ]
        );
        assert_eq!(r.figures.keys().collect::<Vec<_>>(), ["supervisor_completion.svg", "supervisor_stairs.svg"]);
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
        assert!(l.contains(&"| walk | 2 | 0.000 | 0.50 | 2 |"));
        assert!(l.contains(&"| supervisor (EP) | 2 | 0.500 | 3.50 | 1 |"));
    }

    fn policy(stage: &str, task: Task, it: f64, mean: f64, std: f64, falls: f64) -> StageMetrics {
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

    #[test]
    fn other_metrics_skip_timings_and_format_numbers() {
        let inputs = Inputs {
            metrics: vec![sm("synth", &[("rows", 200.0), ("x_mean", 0.0123456), ("wall_seconds", 9.87)])],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(l.contains(&"| `synth` | `rows` | 200 |"));
        assert!(l.contains(&"| `synth` | `x_mean` | 0.01235 |"));
        assert!(!r.markdown.contains("wall_seconds"));
        assert_eq!(number(1234.5678), "1235");
        assert_eq!(number(12.345678), "12.35");
        assert_eq!(number(-0.5), "-0.5000");
        assert_eq!(number(1.5e-7), "1.500e-7");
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
    fn stair_section_rates_figures_and_boundaries() {
        let r = build(&stair_inputs(), &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(r.markdown.contains("24 rows (extended states); stair distance takes 4 values in [0.100 m, 0.400 m], stair height 3 values in [0.000 m, 0.040 m]."));
        assert!(l.contains(&"| walk | `success_walk` | 8 | 33.3 % |"));
        assert!(l.contains(&"| high step | `success_high_step` | 12 | 50.0 % |"));
        // calibration: bins 0.2 (16 rows, none successful) and 0.9 (8 rows, all) → ECE = (16·0.2 + 8·0.1)/24
        let ece = (16.0 * 0.2 + 8.0 * 0.1) / 24.0;
        assert!(l.contains(&format!("| walk | EP | 24 | 0.4333 | 0.3333 | {ece:.4} |").as_str()), "{}", r.markdown);
        let keys: Vec<&String> = r.figures.keys().collect();
        assert_eq!(keys, ["calibration_walk.svg", "stairs_high_step.svg", "stairs_walk.svg"]);
        let svg = &r.figures["stairs_walk.svg"];
        crate::report::plot::tests::check_xml(svg).unwrap();
        // data boundary + EP + Laplace: 3 legend entries; each boundary is a horizontal line across 3 squares
        for name in ["data: 50 % success", "EP p = 0.5", "Laplace p = 0.5"] {
            assert!(svg.contains(name), "{name}");
        }
        let width =
            |w: &str| svg.split("<polyline").skip(1).filter(|t| t.contains(&format!("stroke-width=\"{w}\""))).count();
        assert_eq!((width("3"), width("6"), width("2")), (3 + 1, 3 + 1, 3 + 1));
        // walk's figure: 12 cells; high step has no classifier: one contour only
        assert!(!r.figures["stairs_high_step.svg"].contains("EP p = 0.5"));
    }

    #[test]
    fn predictions_outside_the_test_table_are_an_error_naming_the_fix() {
        let mut inp = stair_inputs();
        inp.predictions[0].row[0] = 999;
        let e = build(&inp, &Options::default()).unwrap_err().to_string();
        assert!(e.contains("predictions row 999 is outside the test table `stairs` (24 rows)"), "{e}");
    }

    #[test]
    fn same_inputs_same_bytes() {
        let mut inp = stair_inputs();
        inp.metrics.push(gpc("gpc@success_walk,ep", 0.9, 0.8));
        inp.sections.push(SectionsTable {
            stage: "e0".into(),
            task: Task::Stepping,
            iteration: Some(0),
            k: vec![1, 2, 1, 2],
            value: vec![1.0, 2.0, 1.5, 2.5],
        });
        inp.sections.push(SectionsTable {
            stage: "e1".into(),
            task: Task::Stepping,
            iteration: Some(1),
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
