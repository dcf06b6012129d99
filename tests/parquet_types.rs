//! Every numeric Parquet type that pyarrow, pandas and polars write is read
//! by `gaitlab::data` (and so by the stages) as features, labels and
//! targets: int8 … int64, uint8 … uint64, float32, float64, bool. Files are
//! written here with arrow-rs, with and without the `ARROW:schema` key (some
//! writers leave it out); nulls and NaN are still rejected with file, column
//! and row, and a column of an unusable type is named with its type. The last
//! tests run `source` → `split` → `gpc_train` through the real binary.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::types::Int8Type;
use arrow_array::{
    Array, ArrayRef, BooleanArray, Decimal128Array, DictionaryArray, Float32Array, Float64Array, Int16Array,
    Int32Array, Int64Array, Int8Array, ListArray, RecordBatch, StringArray, StructArray, UInt16Array, UInt32Array,
    UInt64Array, UInt8Array,
};
use arrow_schema::{DataType, Field, Schema};
use gaitlab::data::{self, DataError};
use parquet::arrow::arrow_writer::ArrowWriterOptions;
use parquet::arrow::ArrowWriter;

const TYPES: [&str; 11] =
    ["int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64", "float32", "float64", "bool"];

/// Six values of each type, its extremes among them (exact in f64).
fn values(ty: &str) -> Vec<f64> {
    match ty {
        "int8" => vec![-128.0, 127.0, 0.0, -1.0, 5.0, 100.0],
        "int16" => vec![-32768.0, 32767.0, 0.0, -1.0, 5.0, 1000.0],
        "int32" => vec![i32::MIN as f64, i32::MAX as f64, 0.0, -1.0, 5.0, 1e6],
        "int64" => vec![-(2f64.powi(53)), 2f64.powi(53), 0.0, -1.0, 5.0, 1e12],
        "uint8" => vec![0.0, 255.0, 1.0, 128.0, 7.0, 200.0],
        "uint16" => vec![0.0, 65535.0, 1.0, 32768.0, 7.0, 40000.0],
        "uint32" => vec![0.0, u32::MAX as f64, 1.0, 2f64.powi(31), 7.0, 3e9],
        "uint64" => vec![0.0, 2f64.powi(53), 1.0, 2f64.powi(63), 7.0, 1e15],
        "float32" => vec![-1.5, 0.25, 0.0, 2f64.powi(100), -7.125, 2f64.powi(-10)],
        "float64" => vec![-1.5, 0.25, 0.0, 1e300, -7.125, 1e-300],
        "bool" => vec![0.0, 1.0, 1.0, 0.0, 1.0, 0.0],
        _ => unreachable!("{ty}"),
    }
}

/// An array of type `ty` holding `v` (None = null).
fn array(ty: &str, v: &[Option<f64>]) -> ArrayRef {
    macro_rules! arr {
        ($a:ty, $t:ty) => {
            Arc::new(<$a>::from(v.iter().map(|x| x.map(|x| x as $t)).collect::<Vec<_>>())) as ArrayRef
        };
    }
    match ty {
        "int8" => arr!(Int8Array, i8),
        "int16" => arr!(Int16Array, i16),
        "int32" => arr!(Int32Array, i32),
        "int64" => arr!(Int64Array, i64),
        "uint8" => arr!(UInt8Array, u8),
        "uint16" => arr!(UInt16Array, u16),
        "uint32" => arr!(UInt32Array, u32),
        "uint64" => arr!(UInt64Array, u64),
        "float32" => arr!(Float32Array, f32),
        "float64" => arr!(Float64Array, f64),
        "bool" => Arc::new(BooleanArray::from(v.iter().map(|x| x.map(|x| x != 0.0)).collect::<Vec<_>>())),
        _ => unreachable!("{ty}"),
    }
}

fn some(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|&x| Some(x)).collect()
}

/// Writes the columns with arrow-rs (uncompressed, pyarrow's nullable fields);
/// `arrow_schema`: whether to store the `ARROW:schema` key as pyarrow does.
fn write(path: &Path, cols: Vec<(&str, ArrayRef)>, arrow_schema: bool) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let fields: Vec<Field> = cols.iter().map(|(n, a)| Field::new(*n, a.data_type().clone(), true)).collect();
    let schema = Arc::new(Schema::new(fields));
    let batch = RecordBatch::try_new(schema.clone(), cols.into_iter().map(|c| c.1).collect()).unwrap();
    let opts = ArrowWriterOptions::new().with_skip_arrow_metadata(!arrow_schema);
    let mut w = ArrowWriter::try_new_with_options(std::fs::File::create(path).unwrap(), schema, opts).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
}

/// A label of each type (0/1, false/true) and a feature of each type.
fn all_types_table(path: &Path, arrow_schema: bool) {
    let mut cols = Vec::new();
    let names: Vec<(String, String)> = TYPES.iter().map(|t| (format!("label_{t}"), format!("x_{t}"))).collect();
    for (t, (label, x)) in TYPES.iter().zip(&names) {
        cols.push((label.as_str(), array(t, &some(&values("bool")))));
        cols.push((x.as_str(), array(t, &some(&values(t)))));
    }
    write(path, cols, arrow_schema);
}

#[test]
fn every_numeric_type_reads_as_label_feature_and_target() {
    let dir = tempfile::tempdir().unwrap();
    for arrow_schema in [true, false] {
        let p = dir.path().join(format!("all_{arrow_schema}.parquet"));
        all_types_table(&p, arrow_schema);
        let df = data::read_table(&p).unwrap_or_else(|e| panic!("ARROW:schema {arrow_schema}: {e}"));
        assert_eq!(df.height(), 6);
        for t in TYPES {
            let label = data::column_f64(&df, &format!("label_{t}"), &p).unwrap();
            assert_eq!(label, values("bool"), "label of type {t} (ARROW:schema {arrow_schema})");
            let x = data::column_f64(&df, &format!("x_{t}"), &p).unwrap();
            assert_eq!(x, values(t), "values of type {t} (ARROW:schema {arrow_schema})");
        }
        // every column is numeric (features by default, booleans aside, are chosen from these)
        assert_eq!(data::numeric_columns(&df).len(), 2 * TYPES.len());
        // columns keep their place and their type
        assert_eq!(df.column_names()[0..4], ["label_int8", "x_int8", "label_int16", "x_int16"]);
        for (t, want) in [
            ("int8", DataType::Int8),
            ("uint16", DataType::UInt16),
            ("uint32", DataType::UInt32),
            ("float32", DataType::Float32),
            ("bool", DataType::Boolean),
        ] {
            assert_eq!(df.dtype(&format!("x_{t}")), Some(&want), "{t}");
        }
    }
}

#[test]
fn shards_of_small_integers_stack() {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("t");
    for k in 0..3 {
        let v: Vec<Option<f64>> = (0..4).map(|i| Some((10 * k + i) as f64)).collect();
        write(
            &data::shard_path(&table, k),
            vec![("label", array("int8", &some(&[0.0, 1.0, 0.0, 1.0]))), ("x", array("uint16", &v))],
            true,
        );
    }
    let df = data::read_table(&table).unwrap();
    assert_eq!(data::column_f64(&df, "label", &table).unwrap(), [0.0, 1.0, 0.0, 1.0].repeat(3));
    let x = data::column_f64(&df, "x", &table).unwrap();
    assert_eq!(x, [0.0, 1.0, 2.0, 3.0, 10.0, 11.0, 12.0, 13.0, 20.0, 21.0, 22.0, 23.0]);
}

/// pandas and pyarrow write snappy by default; other writers gzip, lz4, brotli or zstd.
#[test]
fn tables_in_every_parquet_codec_read() {
    use parquet::basic::{BrotliLevel, Compression, GzipLevel, ZstdLevel};
    use parquet::file::properties::WriterProperties;
    let dir = tempfile::tempdir().unwrap();
    for (name, codec) in [
        ("uncompressed", Compression::UNCOMPRESSED),
        ("snappy", Compression::SNAPPY),
        ("gzip", Compression::GZIP(GzipLevel::default())),
        ("lz4", Compression::LZ4),
        ("lz4_raw", Compression::LZ4_RAW),
        ("brotli", Compression::BROTLI(BrotliLevel::default())),
        ("zstd", Compression::ZSTD(ZstdLevel::default())),
    ] {
        let p = dir.path().join(format!("{name}.parquet"));
        let batch = RecordBatch::try_from_iter([("x", array("float64", &some(&values("float64"))))]).unwrap();
        let props = WriterProperties::builder().set_compression(codec).build();
        let mut w = ArrowWriter::try_new(std::fs::File::create(&p).unwrap(), batch.schema(), Some(props)).unwrap();
        w.write(&batch).unwrap();
        w.close().unwrap();
        let df = data::read_table(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(data::column_f64(&df, "x", &p).unwrap(), values("float64"), "{name}");
    }
}

#[test]
fn nulls_and_nan_are_rejected_with_file_column_and_row() {
    let dir = tempfile::tempdir().unwrap();
    for t in TYPES {
        let p = dir.path().join(format!("null_{t}.parquet"));
        let mut v = some(&values("bool"));
        v[4] = None;
        write(&p, vec![("ok", array(t, &some(&values("bool")))), ("c", array(t, &v))], true);
        let df = data::read_table(&p).unwrap();
        let e = data::column_f64(&df, "c", &p).unwrap_err().to_string();
        assert_eq!(e, format!("{}: column `c`, row 4: missing value (null)", p.display()), "{t}");
        assert!(data::column_f64(&df, "ok", &p).is_ok());
    }
    for t in ["float32", "float64"] {
        let p = dir.path().join(format!("nan_{t}.parquet"));
        write(&p, vec![("c", array(t, &some(&[1.0, 2.0, f64::NAN])))], true);
        let df = data::read_table(&p).unwrap();
        let e = data::column_f64(&df, "c", &p).unwrap_err().to_string();
        assert_eq!(e, format!("{}: column `c`, row 2: NaN is not a finite number", p.display()), "{t}");
        let p = dir.path().join(format!("inf_{t}.parquet"));
        write(&p, vec![("c", array(t, &some(&[f64::NEG_INFINITY, 2.0])))], true);
        let e = data::column_f64(&data::read_table(&p).unwrap(), "c", &p).unwrap_err().to_string();
        assert!(e.ends_with("column `c`, row 0: -inf is not a finite number"), "{e}");
    }
}

#[test]
fn unusable_columns_are_named_with_their_type() {
    let dir = tempfile::tempdir().unwrap();
    // strings and lists read (a stage may copy them) but are not numbers
    let p = dir.path().join("strings.parquet");
    let list = ListArray::from_iter_primitive::<Int8Type, _, _>(vec![Some(vec![Some(1), Some(-2)]), Some(vec![])]);
    write(
        &p,
        vec![
            ("name", Arc::new(StringArray::from(vec!["a", "b"])) as ArrayRef),
            ("steps", Arc::new(list)),
            ("x", array("int8", &some(&[1.0, 2.0]))),
        ],
        true,
    );
    let df = data::read_table(&p).unwrap();
    let e = data::column_f64(&df, "name", &p).unwrap_err();
    assert!(matches!(e, DataError::WrongType { .. }));
    assert_eq!(e.to_string(), format!("{}: column `name` is str, expected a numeric column", p.display()));
    let e = data::column_f64(&df, "steps", &p).unwrap_err().to_string();
    assert_eq!(e, format!("{}: column `steps` is list[i8], expected a numeric column", p.display()));
    assert_eq!(data::numeric_columns(&df), ["x"]);

    // types no stage can use: the whole table is refused, naming the column
    let dec = Decimal128Array::from(vec![Some(125), None]).with_precision_and_scale(10, 2).unwrap();
    let st = StructArray::from(vec![(
        Arc::new(Field::new("a", arrow_schema::DataType::Int64, true)),
        Arc::new(Int64Array::from(vec![1, 2])) as ArrayRef,
    )]);
    for (name, a, ty) in [
        ("price", Arc::new(dec) as ArrayRef, "Decimal128(10, 2)"),
        ("pose", Arc::new(st) as ArrayRef, "Struct(\"a\": Int64)"),
    ] {
        let p = dir.path().join(format!("{name}.parquet"));
        write(&p, vec![("x", array("int8", &some(&[1.0, 2.0]))), (name, a)], true);
        let e = data::read_table(&p).unwrap_err();
        assert!(matches!(e, DataError::WrongType { .. }), "{e}");
        let e = e.to_string();
        assert!(e.starts_with(&format!("{}: column `{name}` is {ty}, expected numbers", p.display())), "{e}");
    }
}

// ---- through the binary ----------------------------------------------------

mod common;
use common::Ws;

/// `run all` of a workspace with `toml` as its pipeline, after `prepare` put its own table in place.
fn pipeline(toml: &str, prepare: impl FnOnce(&Path)) -> (Ws, std::process::Output) {
    let ws = Ws::new(toml);
    prepare(ws.dir.path());
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml"]);
    (ws, out)
}

fn metrics(dir: &Path, stage: &str) -> serde_json::Value {
    let p: PathBuf = dir.join("datasets").join(stage).join("metrics.json");
    serde_json::from_slice(&std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))).unwrap()
}

/// 40 rows: the label is x_f32 > 0 (as int8, uint16 and bool), the features small integers and float32;
/// a string and a dictionary-encoded string column.
fn own_table(path: &Path, null_at: Option<usize>) {
    let n = 40;
    let x: Vec<f64> = (0..n).map(|i| (i as f64 - 19.5) / 4.0).collect();
    let y: Vec<f64> = x.iter().map(|&v| (v > 0.0) as i32 as f64).collect();
    let mut label = some(&y);
    if let Some(r) = null_at {
        label[r] = None;
    }
    let cols = vec![
        ("label_i8", array("int8", &label)),
        ("label_u16", array("uint16", &some(&y))),
        ("label_bool", array("bool", &some(&y))),
        ("f_f32", array("float32", &some(&x))),
        ("f_i16", array("int16", &some(&x.iter().map(|v| (v * 10.0).round()).collect::<Vec<_>>()))),
        ("f_u8", array("uint8", &some(&(0..n).map(|i| (i % 7) as f64).collect::<Vec<_>>()))),
        ("name", Arc::new(StringArray::from((0..n).map(|i| format!("r{i}")).collect::<Vec<_>>())) as ArrayRef),
        // a pandas categorical
        ("group", Arc::new((0..n).map(|i| ["a", "b", "c"][i % 3]).collect::<DictionaryArray<Int8Type>>())),
    ];
    write(path, cols, true);
}

const OWN: &str = r#"
name = "own"
seed = 1

[stages.mine]
kind = "source"
params = { path = "external/t.parquet" }

[stages.split]
kind = "split"
inputs = { data = "mine.data" }
params = { train = 0.7, stratify = "label_i8", seed = 1 }

[stages.gpc_i8]
kind = "gpc_train"
inputs = { train = "split.train", test = "split.test" }
params = { label = "label_i8", features = ["f_f32", "f_i16", "f_u8"], restarts = 0 }

[stages.gpc_u16]
kind = "gpc_train"
inputs = { train = "mine.data" }
params = { label = "label_u16", features = ["f_i16"], restarts = 0 }

[stages.gpr_i16]
kind = "gpr_train"
inputs = { train = ["split.train"], test = "split.test" }
params = { targets = ["f_i16"], features = ["f_f32", "f_u8"] }
"#;

#[test]
fn pipeline_trains_on_small_integer_labels_and_features() {
    let (dir, out) = pipeline(OWN, |d| own_table(&d.join("external/t.parquet"), None));
    let dir = &dir.dir;
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // the split keeps every row and column; small integers come back as int64, float32 as float64
    let train = data::read_table(&dir.path().join("datasets/split/train.parquet")).unwrap();
    let test = data::read_table(&dir.path().join("datasets/split/test.parquet")).unwrap();
    assert_eq!((train.height(), test.height()), (28, 12));
    assert_eq!(train.width(), 8);
    let types = [
        ("label_i8", DataType::Int64),
        ("f_u8", DataType::Int64),
        ("f_f32", DataType::Float64),
        ("label_bool", DataType::Boolean),
        ("name", DataType::Utf8),
    ];
    for (c, want) in types.into_iter().chain([("group", DataType::Utf8)]) {
        assert_eq!(train.dtype(c), Some(&want), "{c}");
    }
    let p = Path::new("train");
    let l = data::column_f64(&train, "label_i8", p).unwrap();
    assert_eq!(l.iter().filter(|&&v| v == 1.0).count(), 14, "stratified on the int8 label: half positive");
    // the label is a threshold on f_f32: the classifiers separate it
    let m = metrics(dir.path(), "gpc_i8");
    assert_eq!((m["train_rows"].as_f64(), m["test_rows"].as_f64()), (Some(28.0), Some(12.0)));
    assert!(m["train_accuracy"].as_f64().unwrap() >= 0.9, "{m}");
    assert!(m["test_accuracy"].as_f64().unwrap() >= 0.9, "{m}");
    let m = metrics(dir.path(), "gpc_u16");
    assert_eq!(m["train_rows"].as_f64(), Some(40.0));
    assert!(m["train_accuracy"].as_f64().unwrap() >= 0.9, "{m}");
    // an int16 target (10 · f_f32, rounded) from float32 and uint8 inputs: the GP fits it closely
    let m = metrics(dir.path(), "gpr_i16");
    assert_eq!((m["train_rows"].as_f64(), m["test_rows"].as_f64()), (Some(28.0), Some(12.0)));
    let rmse = m["rmse_f_i16"].as_f64().unwrap();
    assert!(rmse < 1.0, "target range ±49, rmse {rmse}: {m}");
}

#[test]
fn pipeline_names_file_column_row_and_type() {
    // a null in the int8 label: the split stops at it, naming file, column and row
    let (_ws, out) = pipeline(OWN, |d| own_table(&d.join("external/t.parquet"), Some(3)));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("t.parquet: column `label_i8`, row 3: missing value (null)"), "{err}");

    // a string label: file, column and its type
    let p = OWN.replace("label = \"label_u16\"", "label = \"name\"");
    let (_ws, out) = pipeline(&p, |d| own_table(&d.join("external/t.parquet"), None));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("t.parquet: column `name` is str, expected a numeric column"), "{err}");
}
