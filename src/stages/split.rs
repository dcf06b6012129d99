//! `split`: a seeded train/test split of any table, optionally stratified.
//!
//! Both outputs keep every column, its type and its unit, rows in their
//! original order; nothing is added. The permutation comes from
//! `derive_seed(pipeline seed, "split:<seed>")`, so changing either seed
//! changes the split and the result is the same on any machine and thread count.
//! With `stratify`, each distinct value of that column is split in the same
//! proportion (largest-remainder rounding, so the total is exact). With
//! `group`, no value of that column (e.g. the stance a row starts from) is on
//! both sides: whole groups, in a seeded order, go to train until it holds at
//! least `train` rows, so test accuracy measures generalisation to unseen
//! groups rather than interpolation within known ones.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Context};
use rand::seq::SliceRandom;
use rand::SeedableRng;

use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Column, ColumnData, Table};
use crate::seed::derive_seed;

crate::stage_params! {
    pub struct SplitParams {
        /// Training rows: a count (≥ 1), or a fraction of the table in (0, 1).
        train: f64 = 0.5, unit "rows or fraction";
        /// Column whose distinct values are split in equal proportion (e.g. the label); none by default.
        stratify: Option<String> = None, unit "";
        /// Seed of the permutation, mixed with the pipeline seed.
        seed: u64 = 0, unit "";
        /// Column whose values are never split: whole groups go to train until it has at least `train` rows; none by default.
        group: Option<String> = None, unit "";
    }
}

pub struct Split;

impl Stage for Split {
    const KIND: &'static str = "split";
    const VERSION: u32 = 1;
    const DOC: &'static str = "seeded train/test split of a table (optionally stratified); all columns kept";
    type Params = SplitParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::one("data", "a Parquet table (file or shard folder)")]
    }
    fn outputs(_: &SplitParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset("train", "train.parquet", "the training rows, all columns"),
            OutputDecl::dataset("test", "test.parquet", "the remaining rows, all columns"),
        ]
    }
    fn check(p: &SplitParams) -> Result<(), super::params::ParamError> {
        if p.stratify.is_some() && p.group.is_some() {
            return Err(super::params::ParamError {
                key: Some("group".into()),
                message: "`group` and `stratify` cannot be combined: give one".into(),
            });
        }
        let ok =
            p.train.is_finite() && ((p.train > 0.0 && p.train < 1.0) || (p.train >= 1.0 && p.train.fract() == 0.0));
        if !ok {
            return Err(super::params::ParamError {
                key: Some("train".into()),
                message: format!(
                    "invalid value {} for parameter `train`: expected a whole row count ≥ 1 or a fraction in (0, 1)",
                    p.train
                ),
            });
        }
        Ok(())
    }
    fn run(p: &SplitParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let path = ctx.input("data")?;
        let table = read_full_table(path)?;
        let n = table.rows();
        let n_train = train_count(p.train, n).with_context(|| format!("{}: cannot split {n} rows", path.display()))?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(ctx.seed, &format!("split:{}", p.seed)));
        let column = |col: &str, what: &str| {
            table.column(col).ok_or_else(|| {
                let names: Vec<&str> = table.columns.iter().map(|c| c.name.as_str()).collect();
                anyhow::anyhow!("{}: {what} column `{col}` not found (columns: {})", path.display(), names.join(", "))
            })
        };
        if let Some(col) = &p.group {
            let c = column(col, "group")?;
            let mut groups: BTreeMap<String, Vec<usize>> = BTreeMap::new();
            for i in 0..n {
                groups.entry(cell_key(&c.data, i)).or_default().push(i);
            }
            let mut order: Vec<&Vec<usize>> = groups.values().collect();
            order.shuffle(&mut rng);
            let mut train_idx = Vec::new();
            let mut taken = 0;
            while train_idx.len() < n_train && taken < order.len() {
                train_idx.extend_from_slice(order[taken]);
                taken += 1;
            }
            if taken == order.len() {
                bail!(
                    "{}: `train` = {} rows takes all {} groups of `{col}`, leaving no test rows; lower `train`",
                    path.display(),
                    p.train,
                    order.len()
                );
            }
            let mut test_idx: Vec<usize> = order[taken..].iter().flat_map(|g| g.iter().copied()).collect();
            train_idx.sort_unstable();
            test_idx.sort_unstable();
            let meta = ctx.file_meta();
            data::write_parquet(ctx.output("train")?, &take_rows(&table, &train_idx), &meta)?;
            data::write_parquet(ctx.output("test")?, &take_rows(&table, &test_idx), &meta)?;
            return Ok(Metrics::from([
                ("train_rows".into(), train_idx.len() as f64),
                ("test_rows".into(), test_idx.len() as f64),
                ("train_groups".into(), taken as f64),
                ("test_groups".into(), (order.len() - taken) as f64),
            ]));
        }
        let mut groups: BTreeMap<String, Vec<usize>> = BTreeMap::new();
        match &p.stratify {
            None => {
                groups.insert(String::new(), (0..n).collect());
            }
            Some(col) => {
                let c = column(col, "stratify")?;
                for i in 0..n {
                    groups.entry(cell_key(&c.data, i)).or_default().push(i);
                }
            }
        }
        // Largest-remainder allocation of n_train over the groups.
        let quotas: Vec<(String, f64)> =
            groups.iter().map(|(k, v)| (k.clone(), v.len() as f64 * n_train as f64 / n as f64)).collect();
        let mut alloc: BTreeMap<String, usize> = quotas.iter().map(|(k, q)| (k.clone(), q.floor() as usize)).collect();
        let mut left = n_train - alloc.values().sum::<usize>();
        let mut order: Vec<&(String, f64)> = quotas.iter().collect();
        order.sort_by(|a, b| (b.1 - b.1.floor()).total_cmp(&(a.1 - a.1.floor())).then(a.0.cmp(&b.0)));
        for (k, _) in order {
            if left == 0 {
                break;
            }
            let a = alloc.get_mut(k).expect("every group has a quota");
            if *a < groups[k].len() {
                *a += 1;
                left -= 1;
            }
        }
        let mut train_idx = Vec::with_capacity(n_train);
        let mut test_idx = Vec::with_capacity(n - n_train);
        for (k, rows) in &groups {
            let mut rows = rows.clone();
            rows.shuffle(&mut rng);
            let a = alloc[k];
            train_idx.extend_from_slice(&rows[..a]);
            test_idx.extend_from_slice(&rows[a..]);
        }
        train_idx.sort_unstable();
        test_idx.sort_unstable();
        let meta = ctx.file_meta();
        data::write_parquet(ctx.output("train")?, &take_rows(&table, &train_idx), &meta)?;
        data::write_parquet(ctx.output("test")?, &take_rows(&table, &test_idx), &meta)?;
        Ok(Metrics::from([("train_rows".into(), train_idx.len() as f64), ("test_rows".into(), test_idx.len() as f64)]))
    }
}

/// Rows for training from the `train` parameter.
fn train_count(train: f64, n: usize) -> anyhow::Result<usize> {
    if n < 2 {
        bail!("a split needs at least two rows");
    }
    let k = if train < 1.0 { (train * n as f64).round() as usize } else { train as usize };
    if k == 0 || k >= n {
        bail!(
            "`train` = {train} leaves {} training and {} test rows; expected at least one of each",
            k.min(n),
            n - k.min(n)
        );
    }
    Ok(k)
}

fn cell_key(c: &ColumnData, i: usize) -> String {
    match c {
        ColumnData::F64(v) => format!("{:?}", v[i]),
        ColumnData::I64(v) => v[i].to_string(),
        ColumnData::Bool(v) => v[i].to_string(),
        ColumnData::Str(v) => v[i].clone(),
    }
}

fn take_rows(t: &Table, idx: &[usize]) -> Table {
    let columns = t
        .columns
        .iter()
        .map(|c| Column {
            name: c.name.clone(),
            unit: c.unit.clone(),
            data: match &c.data {
                ColumnData::F64(v) => ColumnData::F64(idx.iter().map(|&i| v[i]).collect()),
                ColumnData::I64(v) => ColumnData::I64(idx.iter().map(|&i| v[i]).collect()),
                ColumnData::Bool(v) => ColumnData::Bool(idx.iter().map(|&i| v[i]).collect()),
                ColumnData::Str(v) => ColumnData::Str(idx.iter().map(|&i| v[i].clone()).collect()),
            },
        })
        .collect();
    Table { columns }
}

/// Column units recorded in a file's `gaitlab.units` metadata (empty if none).
fn read_units(path: &Path) -> BTreeMap<String, String> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let Some(first) = data::table_files(path).ok().and_then(|f| f.into_iter().next()) else { return BTreeMap::new() };
    let Ok(file) = std::fs::File::open(&first) else { return BTreeMap::new() };
    let Ok(reader) = SerializedFileReader::new(file) else { return BTreeMap::new() };
    reader
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .and_then(|kv| kv.iter().find(|k| k.key == "gaitlab.units").and_then(|k| k.value.clone()))
        .and_then(|v| serde_json::from_str(&v).ok())
        .unwrap_or_default()
}

/// Reads every column of a table into a [`Table`] (floats, integers, booleans, strings).
pub fn read_full_table(path: &Path) -> anyhow::Result<Table> {
    let df = data::read_table(path)?;
    let units = read_units(path);
    let mut t = Table::new();
    for (name, dt) in df.schema() {
        let bad_null =
            |row: usize| anyhow::anyhow!("{}: column `{name}`, row {row}: missing value (null)", path.display());
        fn no_null<T>(v: Vec<Option<T>>, bad_null: impl Fn(usize) -> anyhow::Error) -> anyhow::Result<Vec<T>> {
            v.into_iter().enumerate().map(|(i, v)| v.ok_or_else(|| bad_null(i))).collect()
        }
        let data = if data::is_float(dt) {
            ColumnData::F64(no_null(df.numbers(name).expect("float column"), bad_null)?)
        } else if data::is_integer(dt) {
            let v: Vec<i64> = df
                .integers(name)
                .expect("integer column")
                .into_iter()
                .enumerate()
                .map(|(i, v)| {
                    let v = v.ok_or_else(|| bad_null(i))?;
                    // only a uint64 above 2^63 − 1 can fail here
                    i64::try_from(v).map_err(|_| {
                        anyhow::anyhow!(
                            "{}: column `{name}`, row {i}: value {v} ({}) does not fit in int64, which `split` writes",
                            path.display(),
                            data::type_name(dt)
                        )
                    })
                })
                .collect::<anyhow::Result<_>>()?;
            ColumnData::I64(v)
        } else if *dt == arrow_schema::DataType::Boolean {
            ColumnData::Bool(no_null(df.bools(name).expect("boolean column"), bad_null)?)
        } else if data::is_string(dt) {
            let v: Vec<Option<String>> =
                df.strs(name).expect("string column").into_iter().map(|v| v.map(str::to_string)).collect();
            ColumnData::Str(no_null(v, bad_null)?)
        } else {
            bail!(
                "{}: column `{name}` has type {}, which split cannot copy (expected numbers, booleans or strings)",
                path.display(),
                data::type_name(dt)
            );
        };
        t.columns.push(Column { unit: units.get(name).cloned().unwrap_or_default(), name: name.to_string(), data });
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_count_accepts_counts_and_fractions() {
        assert_eq!(train_count(0.25, 100).unwrap(), 25);
        assert_eq!(train_count(30.0, 100).unwrap(), 30);
        assert!(train_count(100.0, 100).is_err());
        assert!(train_count(0.5, 1).is_err());
    }

    /// Regression: a uint64 above 2^63 − 1 was reported as a missing value.
    #[test]
    fn a_uint64_too_large_for_int64_is_named_not_called_missing() {
        use arrow_array::{RecordBatch, UInt64Array};
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("u.parquet");
        let col = std::sync::Arc::new(UInt64Array::from(vec![Some(1), Some(u64::MAX), None]));
        let batch = RecordBatch::try_from_iter([("u", col as arrow_array::ArrayRef)]).unwrap();
        let mut w =
            parquet::arrow::ArrowWriter::try_new(std::fs::File::create(&path).unwrap(), batch.schema(), None).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
        let e = read_full_table(&path).unwrap_err().to_string();
        assert!(e.contains("column `u`, row 1: value 18446744073709551615 (u64) does not fit in int64"), "{e}");
    }
}
