//! Stage `gpc_eval`: a trained `gpc_train` model scored on another table,
//! without refitting (e.g. the grid-trained classifiers on held-out course
//! states). Reports `test_rows`, `test_accuracy`, `test_info_bits`,
//! `test_brier` as `gpc_train` does for its test input, and
//! `test_majority`, the accuracy of always predicting the table's more
//! common class (the baseline an accuracy must beat). Name instances that
//! score course states so that their stage name contains `course`.

use anyhow::bail;

use super::gpc_train::{feature_rows, insert_test_scores, labels_any};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::gp::{GpcModel, Method};

crate::stage_params! {
    pub struct GpcEvalParams {
        /// The label the model predicts (checked against the model file; a matrix key like `gpc_train`'s).
        label: String, unit "";
        /// The model's method (checked against the model file).
        method: Method = Method::Laplace, unit "";
    }
}

pub struct GpcEval;

impl Stage for GpcEval {
    const KIND: &'static str = "gpc_eval";
    const VERSION: u32 = 1;
    const DOC: &'static str =
        "a trained GP classifier scored on another table: accuracy (and the majority-class baseline), bits, Brier";
    type Params = GpcEvalParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::one("model", "a gpc_train model file"),
            InputDecl::one("data", "table with the model's feature columns and its label"),
        ]
    }
    fn outputs(_: &GpcEvalParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("predictions", "predictions.parquet", "row, label, probability")]
    }
    fn run(p: &GpcEvalParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let mpath = ctx.input("model")?;
        let model = GpcModel::load(mpath)?;
        if model.label != p.label || model.method != p.method.as_str() {
            bail!(
                "{}: the model predicts `{}` with `{}`, but the stage's params say label `{}`, method `{}`",
                mpath.display(),
                model.label,
                model.method,
                p.label,
                p.method.as_str()
            );
        }
        let path = ctx.input("data")?;
        let df = data::read_table(path)?;
        let x = feature_rows(&df, path, &model.features)?;
        let y = labels_any(&df, path, &p.label)?;
        if x.is_empty() {
            bail!("{}: no rows to score", path.display());
        }
        let prob = model.predict_proba(&x);
        let pos = y.iter().filter(|v| **v > 0.0).count();
        let mut m = Metrics::new();
        insert_test_scores(&mut m, &prob, &y);
        m.insert("test_majority".into(), pos.max(x.len() - pos) as f64 / x.len() as f64);
        m.insert("test_positive_rate".into(), pos as f64 / x.len() as f64);
        let t = Table::new().i64("row", "", (0..x.len() as i64).collect()).f64("label", "", y).f64(
            "probability",
            "1",
            prob,
        );
        data::write_parquet(ctx.output("predictions")?, &t, &ctx.file_meta())?;
        Ok(m)
    }
}
