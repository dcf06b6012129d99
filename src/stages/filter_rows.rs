//! Stage `filter_rows`: a table without the rows where a boolean column is
//! true, every column kept, rows in order.
//!
//! For the walking GP (`pipelines/paper.toml`): a transition that ends in a
//! fall (`fell`) records the fallen robot as its "next state", an outlier
//! pitch of about 1 rad against a spread of 0.1. A GP with one noise level
//! per target explains a few of them by raising that level for every input
//! (measured on the paper's walking data, iteration 3 of learner seeds 2, 3
//! and 7: the pitch-rate noise variance rose from about 0.015 to 0.025–0.069
//! and its log marginal likelihood turned negative), so model rollouts
//! everywhere get noisier. Left out, falls reach the model only as states
//! beyond the data box, which end an episode there.

use anyhow::bail;

use super::split::read_full_table;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, ColumnData, Table};

crate::stage_params! {
    pub struct FilterRowsParams {
        /// A boolean column: the rows where it is true are left out.
        drop_where: String, unit "";
        /// Not used by the filter: it lets `matrix = { seed = [...] }` give one instance per learner seed, beside the per-seed stages it reads from.
        seed: u64 = 0, unit "";
    }
}

pub struct FilterRows;

/// The entries of `c` where `keep` is true.
fn keep_rows(c: &ColumnData, keep: &[bool]) -> ColumnData {
    fn pick<T: Clone>(v: &[T], keep: &[bool]) -> Vec<T> {
        v.iter().zip(keep).filter(|(_, k)| **k).map(|(x, _)| x.clone()).collect()
    }
    match c {
        ColumnData::F64(v) => ColumnData::F64(pick(v, keep)),
        ColumnData::I64(v) => ColumnData::I64(pick(v, keep)),
        ColumnData::Bool(v) => ColumnData::Bool(pick(v, keep)),
        ColumnData::Str(v) => ColumnData::Str(pick(v, keep)),
    }
}

/// `t` without the rows where the boolean column `name` is true.
///
/// # Errors
/// If `t` has no column `name` or it is not boolean (naming `what`, the file).
pub fn drop_rows_where(t: &Table, name: &str, what: &str) -> anyhow::Result<Table> {
    let keep: Vec<bool> = match t.column(name).map(|c| &c.data) {
        Some(ColumnData::Bool(v)) => v.iter().map(|b| !b).collect(),
        Some(_) => bail!("{what}: column `{name}` is not boolean (`drop_where` needs a true/false column)"),
        None => {
            let names: Vec<&str> = t.columns.iter().map(|c| c.name.as_str()).collect();
            bail!("{what}: no column `{name}` (columns: {})", names.join(", "))
        }
    };
    let mut out = t.clone();
    for c in &mut out.columns {
        c.data = keep_rows(&c.data, &keep);
    }
    Ok(out)
}

impl Stage for FilterRows {
    const KIND: &'static str = "filter_rows";
    const VERSION: u32 = 1;
    const DOC: &'static str =
        "a table without the rows where a boolean column is true (e.g. transitions that ended in a fall)";
    type Params = FilterRowsParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::one("table", "the table to filter")]
    }
    fn outputs(_: &FilterRowsParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("data", "data.parquet", "the rows where `drop_where` is false, every column")]
    }
    fn run(p: &FilterRowsParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let path = ctx.input("table")?;
        let t = read_full_table(path)?;
        let out = drop_rows_where(&t, &p.drop_where, &path.display().to_string())?;
        data::write_parquet(ctx.output("data")?, &out, &ctx.file_meta())?;
        Ok(Metrics::from([
            ("rows_in".into(), t.rows() as f64),
            ("rows".into(), out.rows() as f64),
            ("dropped_rows".into(), (t.rows() - out.rows()) as f64),
        ]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_where_the_column_is_true_go_and_the_rest_keep_their_order() {
        let t = Table::new()
            .i64("k", "", vec![0, 1, 2, 3, 4])
            .f64("x", "m", vec![0.5, 1.5, 2.5, 3.5, 4.5])
            .bool("fell", vec![false, true, false, false, true]);
        let out = drop_rows_where(&t, "fell", "t.parquet").unwrap();
        assert_eq!(out.rows(), 3);
        assert_eq!(out.column("k").unwrap().data, ColumnData::I64(vec![0, 2, 3]));
        assert_eq!(out.column("x").unwrap().data, ColumnData::F64(vec![0.5, 2.5, 3.5]));
        assert_eq!(out.column("x").unwrap().unit, "m");
        let e = drop_rows_where(&t, "x", "t.parquet").unwrap_err().to_string();
        assert!(e.contains("t.parquet") && e.contains("`x` is not boolean"), "{e}");
        let e = drop_rows_where(&t, "falls", "t.parquet").unwrap_err().to_string();
        assert!(e.contains("no column `falls`") && e.contains("k, x, fell"), "{e}");
    }
}
