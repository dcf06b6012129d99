//! Reads upstream outputs into [`Inputs`].
//!
//! Each wired path is a `metrics.json` (any input may carry metrics) or a
//! Parquet table (file or hive-partitioned folder). Tables are told apart
//! by the input they are wired to and by their columns, so the report
//! follows the upstream stages' documented schemas rather than their
//! names:
//!
//! | input | columns | becomes |
//! |---|---|---|
//! | `stairs` | `stair_distance_m`, `stair_height_m`, bool `success_*` | [`Stairs`] |
//! | `predictions` | `row`, `split`, `label`, `probability` | [`Predictions`] |
//! | `test_data` | `stair_distance_m`, `stair_height_m` | [`StairPoints`] |
//! | `supervisor` | `policy`, `stairs_climbed`, `completed`, `fell` | [`Courses`] |
//! | `stepping`, `walking` | `k` and `roll_deg` or `speed_m_s` | [`SectionsTable`] |
//! | `stepping`, `walking` | `mean`, `std` and two grid columns | [`GridTable`] |
//! | `stepping`, `walking` | `episode`, `return` | [`Curve`] |
//! | `tuning` | `evaluation`, `score`, `best_so_far`, `success_fraction` | [`TuningHistory`] |
//!
//! A classifier's label and method come from the Parquet file's
//! `gaitlab.params` metadata (the upstream stage's parameters), else from
//! its stage name; a policy evaluation's iteration likewise.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use parquet::file::reader::{FileReader, SerializedFileReader};

use super::sections::{
    classifier_of, Courses, Curve, GridTable, Inputs, Predictions, SectionsTable, StageMetrics, StairPoints, Stairs,
    Task, TuningHistory,
};
use super::ReportError;
use crate::data::{self, Frame};

/// One wired upstream output.
#[derive(Debug, Clone)]
pub struct Wired {
    /// The report's input name (`metrics`, `stairs`, …).
    pub input: String,
    pub path: PathBuf,
    /// The upstream stage instance (`gpc@success_walk,ep`).
    pub stage: String,
}

/// Reads a `metrics.json`: an object of name → number (`null`, as serde
/// writes NaN, reads back as NaN).
pub fn read_metrics(path: &Path) -> Result<BTreeMap<String, f64>, ReportError> {
    let bad = |message: String| ReportError::Input { path: path.to_path_buf(), message };
    let bytes = std::fs::read(path).map_err(|e| bad(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).map_err(|e| bad(format!("not JSON: {e}")))?;
    let obj = v.as_object().ok_or_else(|| bad("expected a JSON object of metric name → number".into()))?;
    let mut out = BTreeMap::new();
    for (k, x) in obj {
        let n = match x {
            serde_json::Value::Number(n) => n.as_f64().unwrap_or(f64::NAN),
            serde_json::Value::Null => f64::NAN,
            other => return Err(bad(format!("metric `{k}` is {other}, expected a number"))),
        };
        out.insert(k.clone(), n);
    }
    Ok(out)
}

/// The `gaitlab.params` metadata of a Parquet table (its first file), if any.
pub fn parquet_params(path: &Path) -> Option<serde_json::Value> {
    let first = data::table_files(path).ok()?.into_iter().next()?;
    let reader = SerializedFileReader::new(File::open(first).ok()?).ok()?;
    let kv = reader.metadata().file_metadata().key_value_metadata()?.clone();
    let raw = kv.into_iter().find(|k| k.key == "gaitlab.params")?.value?;
    serde_json::from_str(&raw).ok()
}

fn has(df: &Frame, c: &str) -> bool {
    df.has_column(c)
}

fn strings(df: &Frame, name: &str, path: &Path) -> Result<Vec<String>, ReportError> {
    let dtype = df.dtype(name).ok_or_else(|| ReportError::Column {
        path: path.into(),
        column: name.into(),
        message: "missing".into(),
    })?;
    let values = df.strs(name).ok_or_else(|| ReportError::Column {
        path: path.into(),
        column: name.into(),
        message: format!("is {}, expected text", data::type_name(dtype)),
    })?;
    values
        .into_iter()
        .enumerate()
        .map(|(row, v)| {
            v.map(str::to_string).ok_or_else(|| ReportError::Column {
                path: path.into(),
                column: name.into(),
                message: format!("row {row}: missing value (null)"),
            })
        })
        .collect()
}

fn bools(df: &Frame, name: &str, path: &Path) -> Result<Vec<bool>, ReportError> {
    Ok(data::column_f64(df, name, path)?.into_iter().map(|x| x > 0.5).collect())
}

fn ints(df: &Frame, name: &str, path: &Path) -> Result<Vec<i64>, ReportError> {
    Ok(data::column_f64(df, name, path)?.into_iter().map(|x| x.round() as i64).collect())
}

fn columns(df: &Frame) -> String {
    df.column_names().join(", ")
}

fn stair_points(df: &Frame, w: &Wired) -> Result<StairPoints, ReportError> {
    Ok(StairPoints {
        stage: w.stage.clone(),
        distance: data::column_f64(df, "stair_distance_m", &w.path)?,
        height: data::column_f64(df, "stair_height_m", &w.path)?,
    })
}

/// Loads every wired output. `params_of` gives an upstream stage's
/// parameters when the stage name does not identify a classifier (the
/// report stage reads them from the engine's state).
pub fn load(wired: &[Wired], params_of: &dyn Fn(&str) -> Option<serde_json::Value>) -> Result<Inputs, ReportError> {
    let mut inp = Inputs::default();
    for w in wired {
        let is_json = w.path.is_file() && w.path.extension().is_some_and(|e| e == "json");
        if is_json {
            let metrics = read_metrics(&w.path)?;
            let params = if classifier_of(&w.stage, None).is_some() { None } else { params_of(&w.stage) };
            inp.metrics.push(StageMetrics { stage: w.stage.clone(), metrics, params });
            continue;
        }
        if w.input == "metrics" {
            return Err(ReportError::Input {
                path: w.path.clone(),
                message: "input `metrics` takes `<stage>.metrics` (a metrics.json file)".into(),
            });
        }
        let df = data::read_table(&w.path)?;
        let path = &w.path;
        let unknown = |expected: &str| ReportError::Input {
            path: path.clone(),
            message: format!(
                "input `{}` from stage `{}`: expected {expected}; the table has columns {}",
                w.input,
                w.stage,
                columns(&df)
            ),
        };
        match w.input.as_str() {
            "stairs" => {
                let points = stair_points(&df, w)?;
                let mut labels = Vec::new();
                for (name, dt) in df.schema() {
                    if name.starts_with("success_") && *dt == arrow_schema::DataType::Boolean {
                        labels.push((name.to_string(), bools(&df, name, path)?));
                    }
                }
                if labels.is_empty() {
                    return Err(unknown("boolean label columns named `success_<controller>`"));
                }
                inp.stairs.push(Stairs { points, labels });
            }
            "test_data" => inp.test_data.push(stair_points(&df, w)?),
            "predictions" => {
                let params = parquet_params(path);
                let (label, method) = classifier_of(&w.stage, params.as_ref())
                    .or_else(|| classifier_of(&w.stage, params_of(&w.stage).as_ref()))
                    .ok_or_else(|| ReportError::Input {
                        path: path.clone(),
                        message: format!("cannot tell the label and method of classifier stage `{}` (no `label`/`method` parameters recorded)", w.stage),
                    })?;
                inp.predictions.push(Predictions {
                    stage: w.stage.clone(),
                    label,
                    method,
                    row: ints(&df, "row", path)?,
                    split: strings(&df, "split", path)?,
                    y: data::column_f64(&df, "label", path)?,
                    probability: data::column_f64(&df, "probability", path)?,
                });
            }
            "supervisor" => inp.courses.push(Courses {
                stage: w.stage.clone(),
                policy: strings(&df, "policy", path)?,
                stairs_climbed: data::column_f64(&df, "stairs_climbed", path)?,
                completed: bools(&df, "completed", path)?,
                fell: bools(&df, "fell", path)?,
            }),
            "stepping" | "walking" => {
                let task = if w.input == "stepping" { Task::Stepping } else { Task::Walking };
                let params = parquet_params(path);
                if has(&df, "k") && (has(&df, "roll_deg") || has(&df, "speed_m_s")) {
                    let (col, task) =
                        if has(&df, "roll_deg") { ("roll_deg", Task::Stepping) } else { ("speed_m_s", Task::Walking) };
                    let iteration = params.as_ref().and_then(|p| p.get("iteration")).and_then(|v| v.as_i64());
                    let param = |k: &str| params.as_ref().and_then(|p| p.get(k)).cloned();
                    inp.sections.push(SectionsTable {
                        stage: w.stage.clone(),
                        task,
                        iteration,
                        policy_kind: param("policy_kind").and_then(|v| v.as_str().map(str::to_string)),
                        disturbed: param("disturbed").and_then(|v| v.as_bool()),
                        k: ints(&df, "k", path)?,
                        value: data::column_f64(&df, col, path)?,
                    });
                } else if has(&df, "episode") && has(&df, "return") {
                    inp.curves.push(Curve {
                        stage: w.stage.clone(),
                        task,
                        episode: ints(&df, "episode", path)?,
                        ret: data::column_f64(&df, "return", path)?,
                    });
                } else if has(&df, "mean") && has(&df, "std") {
                    let axes: Vec<String> =
                        data::numeric_columns(&df).into_iter().filter(|c| c != "mean" && c != "std").collect();
                    if axes.len() != 2 {
                        return Err(unknown("a gpr_grid table: two grid columns, `mean` and `std`"));
                    }
                    let target =
                        params.as_ref().and_then(|p| p.get("target")).and_then(|v| v.as_str()).map(str::to_string);
                    inp.grids.push(GridTable {
                        stage: w.stage.clone(),
                        task,
                        x: data::column_f64(&df, &axes[0], path)?,
                        y: data::column_f64(&df, &axes[1], path)?,
                        mean: data::column_f64(&df, "mean", path)?,
                        x_name: axes[0].clone(),
                        y_name: axes[1].clone(),
                        target,
                    });
                } else {
                    return Err(unknown("a policy_eval `sections` table (k, roll_deg or speed_m_s), a gpr_grid table (mean, std) or an rl_train curve (episode, return)"));
                }
            }
            "tuning" => {
                let controller = parquet_params(path)
                    .and_then(|p| p.get("controller").and_then(|c| c.as_str()).map(str::to_string))
                    .unwrap_or_else(|| w.stage.clone());
                inp.tuning.push(TuningHistory {
                    stage: w.stage.clone(),
                    controller,
                    evaluation: ints(&df, "evaluation", path)?,
                    score: data::column_f64(&df, "score", path)?,
                    best: data::column_f64(&df, "best_so_far", path)?,
                    success: data::column_f64(&df, "success_fraction", path)?,
                });
            }
            other => {
                return Err(ReportError::Input {
                    path: path.clone(),
                    message: format!("unknown report input `{other}`"),
                })
            }
        }
    }
    Ok(inp)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{FileMeta, Table};

    fn meta(params: serde_json::Value) -> FileMeta {
        FileMeta { params_json: params.to_string(), ..Default::default() }
    }

    #[test]
    fn metrics_json_with_null_and_bad_values() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("metrics.json");
        std::fs::write(&p, r#"{"a": 1.5, "b": null}"#).unwrap();
        let m = read_metrics(&p).unwrap();
        assert_eq!(m["a"], 1.5);
        assert!(m["b"].is_nan());
        std::fs::write(&p, r#"{"a": "x"}"#).unwrap();
        let e = read_metrics(&p).unwrap_err().to_string();
        assert!(e.contains("metric `a` is \"x\", expected a number"), "{e}");
    }

    #[test]
    fn tables_are_told_apart_by_input_and_columns() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let w = |input: &str, file: &str, stage: &str| Wired {
            input: input.into(),
            path: d.join(file),
            stage: stage.into(),
        };
        let stairs = Table::new()
            .i64("meta_row", "", vec![0, 1])
            .f64("stair_distance_m", "m", vec![0.1, 0.2])
            .f64("stair_height_m", "m", vec![0.0, 0.02])
            .bool("success_walk", vec![true, false])
            .str("outcome_walk_reason", vec!["success".into(), "fall".into()]);
        data::write_parquet(&d.join("stairs.parquet"), &stairs, &meta(serde_json::json!({}))).unwrap();
        let preds = Table::new()
            .i64("row", "", vec![0, 1])
            .str("split", vec!["test".into(), "test".into()])
            .f64("label", "", vec![1.0, -1.0])
            .f64("latent_mean", "1", vec![0.3, -0.2])
            .f64("latent_variance", "1", vec![1.0, 1.0])
            .f64("probability", "1", vec![0.6, 0.4]);
        data::write_parquet(
            &d.join("p.parquet"),
            &preds,
            &meta(serde_json::json!({"label": "success_walk", "method": "ep"})),
        )
        .unwrap();
        let sec =
            Table::new().i64("seed", "", vec![0, 0]).i64("k", "", vec![1, 2]).f64("roll_deg", "deg", vec![0.5, 0.4]);
        data::write_parquet(
            &d.join("sec.parquet"),
            &sec,
            &meta(serde_json::json!({"task": "stepping", "iteration": 2})),
        )
        .unwrap();
        let grid = Table::new()
            .f64("roll_rad", "", vec![0.0, 1.0])
            .f64("u_rad", "", vec![0.0, 0.0])
            .f64("mean", "", vec![0.1, 0.2])
            .f64("std", "", vec![0.0, 0.0]);
        data::write_parquet(&d.join("grid.parquet"), &grid, &meta(serde_json::json!({"target": "next_roll_rad"})))
            .unwrap();
        let curve = Table::new()
            .i64("episode", "", vec![0, 1])
            .f64("return", "1", vec![-1.0, 0.0])
            .bool("terminated", vec![false, true]);
        data::write_parquet(&d.join("curve.parquet"), &curve, &meta(serde_json::json!({}))).unwrap();
        std::fs::write(d.join("m.json"), r#"{"train_accuracy": 0.9, "lml": -3}"#).unwrap();
        let wired = vec![
            w("stairs", "stairs.parquet", "stairs"),
            w("predictions", "p.parquet", "my_classifier"),
            w("test_data", "stairs.parquet", "split"),
            w("stepping", "sec.parquet", "eval_after"),
            w("stepping", "grid.parquet", "grid"),
            w("walking", "curve.parquet", "rl"),
            w("metrics", "m.json", "gpc@success_walk,laplace"),
        ];
        let inp = load(&wired, &|_| None).unwrap();
        assert_eq!(inp.stairs[0].labels, vec![("success_walk".to_string(), vec![true, false])]);
        assert_eq!((inp.predictions[0].label.as_str(), inp.predictions[0].method.as_str()), ("success_walk", "ep"));
        assert_eq!(inp.predictions[0].split, ["test", "test"]);
        assert_eq!(inp.test_data[0].height, [0.0, 0.02]);
        assert_eq!((inp.sections[0].task, inp.sections[0].iteration), (Task::Stepping, Some(2)));
        assert_eq!(
            (inp.grids[0].x_name.as_str(), inp.grids[0].y_name.as_str(), inp.grids[0].target.as_deref()),
            ("roll_rad", "u_rad", Some("next_roll_rad"))
        );
        assert_eq!((inp.curves[0].task, inp.curves[0].ret.clone()), (Task::Walking, vec![-1.0, 0.0]));
        assert_eq!(inp.metrics[0].metrics["lml"], -3.0);

        // a table that fits no schema names the input, the stage and its columns
        let e = load(&[w("walking", "stairs.parquet", "oops")], &|_| None).unwrap_err().to_string();
        assert!(
            e.contains("input `walking` from stage `oops`: expected a policy_eval")
                && e.contains("columns meta_row, stair_distance_m"),
            "{e}"
        );
        // predictions whose classifier cannot be identified
        data::write_parquet(&d.join("p2.parquet"), &preds, &meta(serde_json::json!({}))).unwrap();
        let e = load(&[w("predictions", "p2.parquet", "gpc")], &|_| None).unwrap_err().to_string();
        assert!(e.contains("cannot tell the label and method of classifier stage `gpc`"), "{e}");
        // …unless the engine's state knows its params
        let inp = load(&[w("predictions", "p2.parquet", "gpc")], &|_| {
            Some(serde_json::json!({"label": "success_high_step", "method": "laplace"}))
        })
        .unwrap();
        assert_eq!(inp.predictions[0].label, "success_high_step");
    }
}
