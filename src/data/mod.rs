//! Parquet in and out. Writing uses arrow + parquet (zstd, file-level
//! key-value metadata, per-column units); reading uses polars. Files open
//! unchanged in pyarrow, DuckDB and polars. Large tables may be written as
//! hive-style partitions `dir/shard=K/part-0.parquet`; [`read_table`] reads
//! either form.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use polars::prelude::{DataFrame, ParquetReader, SerReader};

#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("{path}: missing column `{column}` (columns: {available})")]
    MissingColumn { path: PathBuf, column: String, available: String },
    #[error("{path}: column `{column}` is {dtype}, expected {expected}")]
    WrongType { path: PathBuf, column: String, dtype: String, expected: String },
    #[error("{path}: column `{column}`, row {row}: {message}")]
    BadValue { path: PathBuf, column: String, row: usize, message: String },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

/// Provenance written into every file's key-value metadata.
#[derive(Debug, Clone, Default)]
pub struct FileMeta {
    pub stage: String,
    pub kind: String,
    pub kind_version: u32,
    pub fingerprint: String,
    pub params_json: String,
    pub crate_version: String,
    pub git_commit: String,
}

/// Column values, one variant per physical type we write.
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnData {
    F64(Vec<f64>),
    I64(Vec<i64>),
    Bool(Vec<bool>),
    Str(Vec<String>),
}

impl ColumnData {
    pub fn len(&self) -> usize {
        match self {
            ColumnData::F64(v) => v.len(),
            ColumnData::I64(v) => v.len(),
            ColumnData::Bool(v) => v.len(),
            ColumnData::Str(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    pub name: String,
    /// Physical unit (`m`, `rad/s`, `1` for dimensionless, `` for labels).
    pub unit: String,
    pub data: ColumnData,
}

/// A table to write: named, typed columns of equal length.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table {
    pub columns: Vec<Column>,
}

impl Table {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn f64(mut self, name: &str, unit: &str, v: Vec<f64>) -> Self {
        self.columns.push(Column { name: name.into(), unit: unit.into(), data: ColumnData::F64(v) });
        self
    }
    pub fn i64(mut self, name: &str, unit: &str, v: Vec<i64>) -> Self {
        self.columns.push(Column { name: name.into(), unit: unit.into(), data: ColumnData::I64(v) });
        self
    }
    pub fn bool(mut self, name: &str, v: Vec<bool>) -> Self {
        self.columns.push(Column { name: name.into(), unit: String::new(), data: ColumnData::Bool(v) });
        self
    }
    pub fn str(mut self, name: &str, v: Vec<String>) -> Self {
        self.columns.push(Column { name: name.into(), unit: String::new(), data: ColumnData::Str(v) });
        self
    }
    pub fn rows(&self) -> usize {
        self.columns.first().map(|c| c.data.len()).unwrap_or(0)
    }
    pub fn column(&self, name: &str) -> Option<&Column> {
        self.columns.iter().find(|c| c.name == name)
    }
}

/// Writes `table` to `path` as one Parquet file (zstd), with `meta` and column units.
pub fn write_parquet(path: &Path, table: &Table, meta: &FileMeta) -> Result<(), DataError> {
    let io = |e: &dyn std::fmt::Display| DataError::Io { path: path.to_path_buf(), message: e.to_string() };
    let n = table.rows();
    let mut fields = Vec::new();
    let mut arrays: Vec<ArrayRef> = Vec::new();
    let mut units = BTreeMap::new();
    for c in &table.columns {
        if c.data.len() != n {
            return Err(DataError::Invalid {
                path: path.to_path_buf(),
                message: format!("column `{}` has {} rows, expected {n}", c.name, c.data.len()),
            });
        }
        let (dt, arr): (DataType, ArrayRef) = match &c.data {
            ColumnData::F64(v) => (DataType::Float64, Arc::new(Float64Array::from(v.clone()))),
            ColumnData::I64(v) => (DataType::Int64, Arc::new(Int64Array::from(v.clone()))),
            ColumnData::Bool(v) => (DataType::Boolean, Arc::new(BooleanArray::from(v.clone()))),
            ColumnData::Str(v) => (DataType::Utf8, Arc::new(StringArray::from(v.clone()))),
        };
        let mut field = Field::new(&c.name, dt, false);
        if !c.unit.is_empty() {
            field = field.with_metadata(std::collections::HashMap::from([("unit".to_string(), c.unit.clone())]));
            units.insert(c.name.clone(), c.unit.clone());
        }
        fields.push(field);
        arrays.push(arr);
    }
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), arrays).map_err(|e| io(&e))?;
    let kv = vec![
        KeyValue::new("gaitlab.stage".into(), meta.stage.clone()),
        KeyValue::new("gaitlab.kind".into(), meta.kind.clone()),
        KeyValue::new("gaitlab.kind_version".into(), meta.kind_version.to_string()),
        KeyValue::new("gaitlab.fingerprint".into(), meta.fingerprint.clone()),
        KeyValue::new("gaitlab.params".into(), meta.params_json.clone()),
        KeyValue::new("gaitlab.crate_version".into(), meta.crate_version.clone()),
        KeyValue::new("gaitlab.git_commit".into(), meta.git_commit.clone()),
        KeyValue::new("gaitlab.units".into(), serde_json::to_string(&units).unwrap_or_default()),
    ];
    let props = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::try_new(3).map_err(|e| io(&e))?))
        .set_key_value_metadata(Some(kv))
        .build();
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io(&e))?;
    }
    let file = File::create(path).map_err(|e| io(&e))?;
    let mut w = ArrowWriter::try_new(file, schema, Some(props)).map_err(|e| io(&e))?;
    w.write(&batch).map_err(|e| io(&e))?;
    w.close().map_err(|e| io(&e))?;
    Ok(())
}

/// Path of shard `k` inside a hive-partitioned table directory.
pub fn shard_path(dir: &Path, k: usize) -> PathBuf {
    dir.join(format!("shard={k}")).join("part-0.parquet")
}

/// Writes one table per shard as `dir/shard=K/part-0.parquet`.
pub fn write_shards(dir: &Path, shards: &[Table], meta: &FileMeta) -> Result<(), DataError> {
    for (k, t) in shards.iter().enumerate() {
        write_parquet(&shard_path(dir, k), t, meta)?;
    }
    Ok(())
}

/// The Parquet files that make up a table: the file itself, or a directory's
/// `shard=K/*.parquet` files ordered by K (then name), or its plain `*.parquet` files.
pub fn table_files(path: &Path) -> Result<Vec<PathBuf>, DataError> {
    let io = |e: &dyn std::fmt::Display| DataError::Io { path: path.to_path_buf(), message: e.to_string() };
    if path.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    if !path.is_dir() {
        return Err(DataError::Io { path: path.to_path_buf(), message: "no such file or directory".into() });
    }
    let mut files: Vec<(u64, PathBuf)> = Vec::new();
    for entry in std::fs::read_dir(path).map_err(|e| io(&e))? {
        let p = entry.map_err(|e| io(&e))?.path();
        let name = p.file_name().and_then(|s| s.to_str()).unwrap_or("").to_string();
        if p.is_dir() {
            if let Some(k) = name.strip_prefix("shard=").and_then(|k| k.parse::<u64>().ok()) {
                let mut parts: Vec<PathBuf> = std::fs::read_dir(&p)
                    .map_err(|e| io(&e))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
                    .collect();
                parts.sort();
                files.extend(parts.into_iter().map(|f| (k, f)));
            }
        } else if p.extension().is_some_and(|x| x == "parquet") {
            files.push((u64::MAX, p));
        }
    }
    files.sort();
    if files.is_empty() {
        return Err(DataError::Invalid { path: path.to_path_buf(), message: "no Parquet files found".into() });
    }
    Ok(files.into_iter().map(|(_, p)| p).collect())
}

/// Reads a Parquet file or a partitioned directory into one polars DataFrame.
pub fn read_table(path: &Path) -> Result<DataFrame, DataError> {
    let mut out: Option<DataFrame> = None;
    for f in table_files(path)? {
        let io = |e: &dyn std::fmt::Display| DataError::Io { path: f.clone(), message: e.to_string() };
        let file = File::open(&f).map_err(|e| io(&e))?;
        let df = ParquetReader::new(file).finish().map_err(|e| io(&e))?;
        out = Some(match out {
            None => df,
            Some(mut acc) => {
                acc.vstack_mut(&df).map_err(|e| io(&e))?;
                acc
            }
        });
    }
    out.ok_or_else(|| DataError::Invalid { path: path.to_path_buf(), message: "empty table".into() })
}

/// Numeric column `name` as f64 (integers and booleans converted), rejecting
/// nulls, NaN and infinities with the row that holds them.
pub fn column_f64(df: &DataFrame, name: &str, path: &Path) -> Result<Vec<f64>, DataError> {
    use polars::prelude::DataType as P;
    let col = df.column(name).map_err(|_| DataError::MissingColumn {
        path: path.to_path_buf(),
        column: name.to_string(),
        available: df.get_column_names().iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", "),
    })?;
    let dtype = col.dtype().clone();
    let numeric = dtype.is_primitive_numeric() || matches!(dtype, P::Boolean);
    if !numeric {
        return Err(DataError::WrongType {
            path: path.to_path_buf(),
            column: name.to_string(),
            dtype: dtype.to_string(),
            expected: "a numeric column".into(),
        });
    }
    let s = col
        .as_materialized_series()
        .cast(&P::Float64)
        .map_err(|e| DataError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    let ca = s.f64().map_err(|e| DataError::Io { path: path.to_path_buf(), message: e.to_string() })?;
    let mut out = Vec::with_capacity(ca.len());
    for (row, v) in ca.iter().enumerate() {
        match v {
            Some(x) if x.is_finite() => out.push(x),
            Some(x) => {
                return Err(DataError::BadValue {
                    path: path.to_path_buf(),
                    column: name.to_string(),
                    row,
                    message: format!("{x} is not a finite number"),
                })
            }
            None => {
                return Err(DataError::BadValue {
                    path: path.to_path_buf(),
                    column: name.to_string(),
                    row,
                    message: "missing value (null)".into(),
                })
            }
        }
    }
    Ok(out)
}

/// Names of the numeric (or boolean) columns of `df`, in table order.
pub fn numeric_columns(df: &DataFrame) -> Vec<String> {
    df.columns()
        .iter()
        .filter(|c| c.dtype().is_primitive_numeric() || matches!(c.dtype(), polars::prelude::DataType::Boolean))
        .map(|c| c.name().to_string())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> FileMeta {
        FileMeta { stage: "t".into(), kind: "test".into(), ..Default::default() }
    }

    #[test]
    fn shards_read_back_in_shard_order() {
        let dir = tempfile::tempdir().unwrap();
        let shards: Vec<Table> =
            (0..12).map(|k| Table::new().i64("k", "", vec![k; 3]).f64("x", "m", vec![k as f64 * 0.5; 3])).collect();
        write_shards(dir.path(), &shards, &meta()).unwrap();
        let df = read_table(dir.path()).unwrap();
        assert_eq!(df.height(), 36);
        let k = column_f64(&df, "k", dir.path()).unwrap();
        let want: Vec<f64> = (0..12).flat_map(|k| [k as f64; 3]).collect();
        assert_eq!(k, want, "shard=10 sorts after shard=9");
    }

    #[test]
    fn column_errors_name_file_column_and_row() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        let t = Table::new()
            .f64("x", "m", vec![1.0, f64::NAN])
            .str("name", vec!["a".into(), "b".into()])
            .bool("ok", vec![true, false]);
        write_parquet(&p, &t, &meta()).unwrap();
        let df = read_table(&p).unwrap();
        let e = column_f64(&df, "x", &p).unwrap_err().to_string();
        assert_eq!(e, format!("{}: column `x`, row 1: NaN is not a finite number", p.display()));
        let e = column_f64(&df, "y", &p).unwrap_err().to_string();
        assert_eq!(e, format!("{}: missing column `y` (columns: x, name, ok)", p.display()));
        let e = column_f64(&df, "name", &p).unwrap_err().to_string();
        assert!(e.ends_with("column `name` is str, expected a numeric column"), "{e}");
        assert_eq!(column_f64(&df, "ok", &p).unwrap(), vec![1.0, 0.0]);
        assert_eq!(numeric_columns(&df), vec!["x", "ok"]);
    }

    #[test]
    fn ragged_tables_are_rejected_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        let t = Table::new().f64("x", "m", vec![1.0, 2.0]).f64("y", "m", vec![1.0]);
        assert!(write_parquet(&p, &t, &meta()).unwrap_err().to_string().contains("column `y` has 1 rows, expected 2"));
        assert!(!p.exists());
    }
}
