//! Stage `concat`: the rows of several tables, one after another, in the
//! order the inputs are listed (dataset aggregation: the training rows of the
//! stair grid and of the course states in one training table).
//!
//! The output has the columns every input has, in the first input's order;
//! a column some input lacks is left out, and the metric `dropped_columns`
//! counts them (the log names them). A shared column must have the same type
//! everywhere. The metric `rows_<i>` gives each input's row count, and the
//! column `source_column` (default `meta_source_table`: 0, 1, …) which
//! input a row came from.

use anyhow::bail;

use super::split::read_full_table;
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Column, ColumnData, Table};

crate::stage_params! {
    pub struct ConcatParams {
        /// Name of the added column that says which input (0, 1, …) a row came from.
        source_column: String = "meta_source_table".to_string(), unit "";
    }
}

pub struct Concat;

fn same_type(a: &ColumnData, b: &ColumnData) -> bool {
    std::mem::discriminant(a) == std::mem::discriminant(b)
}

fn type_name(c: &ColumnData) -> &'static str {
    match c {
        ColumnData::F64(_) => "float64",
        ColumnData::I64(_) => "int64",
        ColumnData::Bool(_) => "bool",
        ColumnData::Str(_) => "string",
    }
}

fn append(into: &mut ColumnData, from: &ColumnData) {
    match (into, from) {
        (ColumnData::F64(a), ColumnData::F64(b)) => a.extend_from_slice(b),
        (ColumnData::I64(a), ColumnData::I64(b)) => a.extend_from_slice(b),
        (ColumnData::Bool(a), ColumnData::Bool(b)) => a.extend_from_slice(b),
        (ColumnData::Str(a), ColumnData::Str(b)) => a.extend_from_slice(b),
        _ => unreachable!("types checked before appending"),
    }
}

impl Stage for Concat {
    const KIND: &'static str = "concat";
    const VERSION: u32 = 1;
    const DOC: &'static str = "the rows of several tables one after another (the columns all of them have)";
    type Params = ConcatParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::many("tables", "tables to stack, in order")]
    }
    fn outputs(_: &ConcatParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset("data", "data.parquet", "the stacked rows, plus meta_source_table")]
    }
    fn run(p: &ConcatParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let paths = ctx.input_list("tables");
        if paths.is_empty() {
            bail!("concat: input `tables` lists no table");
        }
        let tables: Vec<Table> = paths.iter().map(|p| read_full_table(p)).collect::<anyhow::Result<_>>()?;
        let mut m = Metrics::new();
        let mut out = Table::new();
        let mut dropped = Vec::new();
        for c in &tables[0].columns {
            let mut col = Column { name: c.name.clone(), unit: c.unit.clone(), data: c.data.clone() };
            let mut everywhere = true;
            for (t, path) in tables.iter().zip(paths).skip(1) {
                match t.column(&c.name) {
                    Some(o) if same_type(&o.data, &c.data) => append(&mut col.data, &o.data),
                    Some(o) => bail!(
                        "concat: column `{}` is {} in {} but {} in {}",
                        c.name,
                        type_name(&c.data),
                        paths[0].display(),
                        type_name(&o.data),
                        path.display()
                    ),
                    None => everywhere = false,
                }
            }
            if everywhere {
                out.columns.push(col);
            } else {
                dropped.push(c.name.clone());
            }
        }
        for t in &tables[1..] {
            dropped.extend(t.columns.iter().filter(|c| tables[0].column(&c.name).is_none()).map(|c| c.name.clone()));
        }
        if out.columns.is_empty() {
            bail!("concat: the tables share no column");
        }
        if !dropped.is_empty() {
            eprintln!("{}: columns not in every input, left out: {}", ctx.stage, dropped.join(", "));
        }
        let source: Vec<i64> =
            tables.iter().enumerate().flat_map(|(i, t)| std::iter::repeat_n(i as i64, t.rows())).collect();
        if out.column(&p.source_column).is_some() {
            bail!(
                "concat: the inputs already have a column `{}`; set `source_column` to another name",
                p.source_column
            );
        }
        out = out.i64(&p.source_column, "", source);
        for (i, t) in tables.iter().enumerate() {
            m.insert(format!("rows_{i}"), t.rows() as f64);
        }
        m.insert("rows".into(), out.rows() as f64);
        m.insert("dropped_columns".into(), dropped.len() as f64);
        data::write_parquet(ctx.output("data")?, &out, &ctx.file_meta())?;
        Ok(m)
    }
}
