//! Parquet in and out, with arrow-rs and parquet. Writing: zstd, file-level
//! key-value metadata, per-column units. Reading: [`read_table`] into a
//! [`Frame`] (named Arrow columns, typed accessors). Files open
//! unchanged in pyarrow, pandas, DuckDB and polars. Large tables may be written as
//! hive-style partitions `dir/shard=K/part-0.parquet`; [`read_table`] reads
//! either form.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;

mod frame;
pub use frame::{is_float, is_integer, is_number, is_string, type_name, Frame};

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

/// Reads a Parquet file or a partitioned directory into one [`Frame`], the
/// files' rows in [`table_files`] order.
///
/// Every numeric type pyarrow, pandas and polars write is read and keeps its
/// type: booleans, 8- to 64-bit signed and unsigned integers, 32- and 64-bit
/// floats; dictionary columns (pandas categoricals) are read as their values.
/// Strings, binary, dates, times and lists are read as they are (a stage may
/// copy them); a column of a type the stages cannot use (struct, decimal,
/// 16-bit float, map, …) is an error naming the file, the column and the
/// type. Every file of a partitioned table must have the same columns and types.
pub fn read_table(path: &Path) -> Result<Frame, DataError> {
    let files = table_files(path)?;
    let mut parts: Vec<(PathBuf, Vec<Field>, Vec<RecordBatch>)> = Vec::with_capacity(files.len());
    for f in files {
        let (fields, batches) = read_file(&f)?;
        if let Some((first, first_fields, _)) = parts.first() {
            let shape = |fs: &[Field]| fs.iter().map(|f| (f.name().clone(), f.data_type().clone())).collect::<Vec<_>>();
            if shape(first_fields) != shape(&fields) {
                let show = |fs: &[Field]| {
                    fs.iter()
                        .map(|f| format!("{} {}", f.name(), frame::type_name(f.data_type())))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                return Err(DataError::Invalid {
                    path: f.clone(),
                    message: format!(
                        "columns ({}) differ from those of {} ({}); every file of a table must have the same columns and types",
                        show(&fields),
                        first.display(),
                        show(first_fields)
                    ),
                });
            }
        }
        parts.push((f, fields, batches));
    }
    let fields = parts.first().map(|p| p.1.clone()).unwrap_or_default();
    let height = parts.iter().flat_map(|p| &p.2).map(|b| b.num_rows()).sum();
    let mut columns = Vec::with_capacity(fields.len());
    for (i, field) in fields.iter().enumerate() {
        let chunks: Vec<&ArrayRef> = parts.iter().flat_map(|p| &p.2).map(|b| b.column(i)).collect();
        columns.push(match chunks.as_slice() {
            [] => arrow_array::new_empty_array(field.data_type()),
            [one] => Arc::clone(one),
            many => arrow_select::concat::concat(&many.iter().map(|a| a.as_ref()).collect::<Vec<&dyn Array>>())
                .map_err(|e| DataError::Io { path: path.to_path_buf(), message: e.to_string() })?,
        });
    }
    Ok(Frame::new(fields.iter().map(|f| f.name().clone()).collect(), columns, height))
}

/// What [`read_file`] does with a column of an Arrow type.
#[derive(Debug, Clone, PartialEq)]
enum Readable {
    /// Read as it is.
    AsIs,
    /// Read as this type (a dictionary as its values: same Parquet data).
    As(DataType),
    /// Not readable here.
    No,
}

/// How a column of Arrow type `dt` is read.
fn readable(dt: &DataType) -> Readable {
    use DataType as D;
    match dt {
        D::Null
        | D::Boolean
        | D::Int8
        | D::Int16
        | D::Int32
        | D::Int64
        | D::UInt8
        | D::UInt16
        | D::UInt32
        | D::UInt64
        | D::Float32
        | D::Float64
        | D::Utf8
        | D::LargeUtf8
        | D::Utf8View
        | D::Binary
        | D::LargeBinary
        | D::BinaryView
        | D::FixedSizeBinary(_)
        | D::Date32
        | D::Date64
        | D::Time32(_)
        | D::Time64(_)
        | D::Timestamp(_, _)
        | D::Duration(_) => Readable::AsIs,
        D::List(f) | D::LargeList(f) => match readable(f.data_type()) {
            Readable::AsIs => Readable::AsIs,
            Readable::As(inner) => {
                let f = Arc::new(f.as_ref().clone().with_data_type(inner));
                Readable::As(if matches!(dt, D::List(_)) { D::List(f) } else { D::LargeList(f) })
            }
            Readable::No => Readable::No,
        },
        // pandas categoricals and other dictionaries: read as their values
        // (strings stay strings, so a stage that copies rows can copy them)
        D::Dictionary(_, v) => match readable(v) {
            Readable::AsIs => Readable::As(v.as_ref().clone()),
            other => other,
        },
        _ => Readable::No,
    }
}

/// Reads one Parquet file: its Arrow fields (as read, see [`readable`]) and
/// record batches. Errors name a column whose type cannot be read.
fn read_file(f: &Path) -> Result<(Vec<Field>, Vec<RecordBatch>), DataError> {
    use parquet::arrow::arrow_reader::{ArrowReaderOptions, ParquetRecordBatchReaderBuilder};
    let io = |e: &dyn std::fmt::Display| DataError::Io { path: f.to_path_buf(), message: e.to_string() };
    let open = |options: ArrowReaderOptions| {
        let file = File::open(f).map_err(|e| io(&e))?;
        ParquetRecordBatchReaderBuilder::try_new_with_options(file, options).map_err(|e| io(&e))
    };
    let mut builder = open(ArrowReaderOptions::new())?;
    let schema = builder.schema().clone();
    let mut changed = false;
    let mut fields = Vec::with_capacity(schema.fields().len());
    for field in schema.fields() {
        match readable(field.data_type()) {
            Readable::AsIs => fields.push(field.as_ref().clone()),
            Readable::As(dt) => {
                changed = true;
                fields.push(field.as_ref().clone().with_data_type(dt));
            }
            Readable::No => {
                return Err(DataError::WrongType {
                    path: f.to_path_buf(),
                    column: field.name().clone(),
                    dtype: field.data_type().to_string(),
                    expected: "numbers (int8 … uint64, float32, float64), booleans, strings, dates, times or lists of \
                               them; convert or drop the column"
                        .into(),
                })
            }
        }
    }
    if changed {
        // Dictionary columns: declare their value type, which the reader decodes to.
        let hint = Arc::new(Schema::new_with_metadata(fields.clone(), schema.metadata().clone()));
        builder = open(ArrowReaderOptions::new().with_schema(hint))?;
    }
    // One batch per row group at most: tables here are small, and fewer pieces concatenate faster.
    let rows = builder.metadata().file_metadata().num_rows().max(1);
    let reader = builder.with_batch_size(usize::try_from(rows).unwrap_or(usize::MAX)).build().map_err(|e| io(&e))?;
    let batches = reader.collect::<Result<Vec<_>, _>>().map_err(|e| io(&e))?;
    let fields = match batches.first() {
        Some(b) => b.schema().fields().iter().map(|f| f.as_ref().clone()).collect(),
        None => fields,
    };
    Ok((fields, batches))
}

/// Numeric column `name` as f64 (integers and booleans converted), rejecting
/// nulls, NaN and infinities with the row that holds them ([`Frame::f64`]).
pub fn column_f64(df: &Frame, name: &str, path: &Path) -> Result<Vec<f64>, DataError> {
    df.f64(name, path)
}

/// Numbers simulator episodes in order of first appearance: an episode is a
/// table (its index among the tables read) and a `meta_rollout` value, the
/// grouping by episode that the learning stages share.
#[derive(Debug, Default)]
pub struct EpisodeIds(std::collections::HashMap<(usize, i64), usize>);

impl EpisodeIds {
    /// The number of the episode of a row of table `table` with `meta_rollout` = `rollout`.
    pub fn id(&mut self, table: usize, rollout: f64) -> usize {
        let next = self.0.len();
        *self.0.entry((table, rollout as i64)).or_insert(next)
    }

    /// Episodes numbered so far.
    pub fn count(&self) -> usize {
        self.0.len()
    }
}

/// Names of the numeric (or boolean) columns of `df`, in table order.
pub fn numeric_columns(df: &Frame) -> Vec<String> {
    df.numeric_columns()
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
    fn numeric_types_read_as_they_are_dictionaries_as_values_and_unusable_types_refused() {
        use arrow_schema::{IntervalUnit, TimeUnit};
        for dt in [
            DataType::Int8,
            DataType::Int16,
            DataType::UInt8,
            DataType::UInt16,
            DataType::Int32,
            DataType::UInt64,
            DataType::Float32,
            DataType::Boolean,
            DataType::Utf8,
        ] {
            assert_eq!(readable(&dt), Readable::AsIs, "{dt}");
        }
        assert_eq!(readable(&DataType::Timestamp(TimeUnit::Microsecond, None)), Readable::AsIs);
        let list = |dt: DataType| DataType::List(Arc::new(Field::new("item", dt, true)));
        assert_eq!(readable(&list(DataType::UInt8)), Readable::AsIs);
        assert_eq!(readable(&list(DataType::Float64)), Readable::AsIs);
        // pandas categoricals: read as their values
        let dict = |v: DataType| DataType::Dictionary(Box::new(DataType::Int8), Box::new(v));
        assert_eq!(readable(&dict(DataType::LargeUtf8)), Readable::As(DataType::LargeUtf8));
        assert_eq!(readable(&dict(DataType::Int16)), Readable::As(DataType::Int16));
        assert_eq!(readable(&list(dict(DataType::Utf8))), Readable::As(list(DataType::Utf8)));
        for dt in [
            DataType::Float16,
            DataType::Decimal128(10, 2),
            DataType::Interval(IntervalUnit::MonthDayNano),
            DataType::FixedSizeList(Arc::new(Field::new("item", DataType::Float64, true)), 3),
            list(DataType::Float16),
        ] {
            assert_eq!(readable(&dt), Readable::No, "{dt}");
        }
    }

    #[test]
    fn shards_with_different_columns_are_refused_naming_both_files() {
        let dir = tempfile::tempdir().unwrap();
        write_parquet(&shard_path(dir.path(), 0), &Table::new().f64("x", "m", vec![1.0]), &meta()).unwrap();
        write_parquet(&shard_path(dir.path(), 1), &Table::new().i64("x", "m", vec![1]), &meta()).unwrap();
        let e = read_table(dir.path()).unwrap_err().to_string();
        assert!(e.contains("shard=1/part-0.parquet: columns (x i64) differ from those of "), "{e}");
        assert!(e.contains("shard=0/part-0.parquet (x f64); every file"), "{e}");
    }

    #[test]
    fn an_empty_table_keeps_its_columns() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        write_parquet(&p, &Table::new().f64("x", "m", vec![]).str("s", vec![]), &meta()).unwrap();
        let df = read_table(&p).unwrap();
        assert_eq!((df.height(), df.column_names()), (0, vec!["x", "s"]));
        assert_eq!(column_f64(&df, "x", &p).unwrap(), Vec::<f64>::new());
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
