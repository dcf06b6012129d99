//! What the report reads, already loaded and sorted into kinds ([`Inputs`]),
//! how it is presented ([`Options`]), and what it builds ([`Report`]).

use std::collections::BTreeMap;

/// One upstream stage's metrics (`metrics.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct StageMetrics {
    pub stage: String,
    pub metrics: BTreeMap<String, f64>,
    /// The stage's parameters, when known (from its state file).
    pub params: Option<serde_json::Value>,
}

impl StageMetrics {
    /// Parameter `key`, when the parameters are known and have it.
    pub fn param(&self, key: &str) -> Option<&serde_json::Value> {
        self.params.as_ref()?.get(key)
    }

    /// Parameter `key` when it is a string.
    pub fn param_str(&self, key: &str) -> Option<&str> {
        self.param(key)?.as_str()
    }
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
    pub(super) fn metric_label(self) -> &'static str {
        match self {
            Task::Stepping => "mean |θ_roll − θ_d| over sections 10–40 (deg)",
            Task::Walking => "mean forward speed over sections 10–40 (m/s)",
        }
    }
    pub(super) fn step_label(self) -> &'static str {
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
    /// The evaluation's `policy_kind` and `disturbed` parameters, when known.
    pub policy_kind: Option<String>,
    pub disturbed: Option<bool>,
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

/// A `gait_tune` score history.
#[derive(Debug, Clone, PartialEq)]
pub struct TuningHistory {
    pub stage: String,
    /// The tuned controller (the stage's `controller` parameter; else the stage name).
    pub controller: String,
    pub evaluation: Vec<i64>,
    pub score: Vec<f64>,
    pub best: Vec<f64>,
    pub success: Vec<f64>,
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
    pub tuning: Vec<TuningHistory>,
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
