//! The GP stage kinds end to end on small tables: split → gpc_train /
//! gpc_cv / gpr_train, and the bad-data errors users see.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use gaitlab::data::{self, Table};
use gaitlab::gp::{GpcModel, GprModel};
use gaitlab::stages::params::{Params, RawParams};
use gaitlab::stages::{gpc_cv, gpc_train, gpr_train, split, Stage, StageCtx};

fn ctx(dir: &Path, kind: &'static str, inputs: &[(&str, Vec<PathBuf>)], outputs: &[(&str, &str)]) -> StageCtx {
    StageCtx {
        stage: kind.to_string(),
        kind,
        version: 1,
        seed: 7,
        pipeline: "test".into(),
        workspace: dir.to_path_buf(),
        fingerprint: "f".into(),
        params_json: serde_json::json!({}),
        inputs: inputs.iter().map(|(k, v)| (k.to_string(), v.clone())).collect::<BTreeMap<_, _>>(),
        input_stages: inputs
            .iter()
            .map(|(k, v)| (k.to_string(), v.iter().map(|_| "upstream".to_string()).collect()))
            .collect(),
        outputs: outputs.iter().map(|(k, f)| (k.to_string(), dir.join(f))).collect(),
        show_progress: false,
    }
}

fn params<P: Params>(toml_text: &str) -> P {
    let t: toml::Table = toml::from_str(toml_text).unwrap();
    let raw: RawParams = t.into_iter().collect();
    P::from_raw(&raw).unwrap_or_else(|e| panic!("{}", e.message))
}

/// Two features, a ±1 label, a bool label column and an outcome column that must not be default features.
fn table(n: usize) -> Table {
    let a: Vec<f64> = (0..n).map(|i| ((i * 37) % 101) as f64 / 50.0 - 1.0).collect();
    let b: Vec<f64> = (0..n).map(|i| ((i * 53) % 97) as f64 / 48.0 - 1.0).collect();
    let label: Vec<i64> = a.iter().zip(&b).map(|(a, b)| if (3.0 * a).sin() + b > 0.0 { 1 } else { -1 }).collect();
    Table::new()
        .f64("a", "m", a.clone())
        .f64("b", "rad", b.clone())
        .i64("label", "", label.clone())
        .bool("success_walk", label.iter().map(|l| *l > 0).collect())
        .f64("outcome_distance", "m", label.iter().map(|l| *l as f64 * 3.0).collect())
        .f64("target", "m", a.iter().zip(&b).map(|(a, b)| (2.0 * a).sin() + 0.5 * b).collect())
}

#[test]
fn split_then_gpc_train_predicts_held_out_rows() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let src = d.join("data.parquet");
    data::write_parquet(&src, &table(120), &Default::default()).unwrap();
    let sp: split::SplitParams = params("train = 80\nstratify = \"label\"\nseed = 3");
    let c = ctx(d, "split", &[("data", vec![src.clone()])], &[("train", "train.parquet"), ("test", "test.parquet")]);
    let m = split::Split::run(&sp, &c).unwrap();
    assert_eq!((m["train_rows"], m["test_rows"]), (80.0, 40.0));
    let tr = data::read_table(&d.join("train.parquet")).unwrap();
    assert_eq!(tr.width(), 6, "split keeps every column and adds none");

    for method in ["laplace", "ep"] {
        let gp: gpc_train::GpcParams =
            params(&format!("label = \"label\"\nmethod = \"{method}\"\nexclude = [\"target\"]"));
        let c = ctx(
            d,
            "gpc_train",
            &[("train", vec![d.join("train.parquet")]), ("test", vec![d.join("test.parquet")])],
            &[("model", "model.json"), ("predictions", "pred.parquet")],
        );
        let m = gpc_train::GpcTrain::run(&gp, &c).unwrap();
        for key in [
            "lml",
            "length_scale",
            "signal_variance",
            "train_accuracy",
            "test_accuracy",
            "test_info_bits",
            "test_brier",
            "fit_seconds",
            "evaluations",
        ] {
            assert!(m[key].is_finite(), "{method}: metric {key}");
        }
        assert!(m["test_accuracy"] > 0.8, "{method}: test accuracy {}", m["test_accuracy"]);
        assert!(m["test_info_bits"] > 0.2, "{method}: {} bits", m["test_info_bits"]);
        let model = GpcModel::load(&d.join("model.json")).unwrap();
        assert_eq!(
            model.features,
            vec!["a".to_string(), "b".to_string()],
            "bool, success_ and outcome_ columns are not default features"
        );
        assert_eq!(model.method, method);
        let pred = data::read_table(&d.join("pred.parquet")).unwrap();
        assert_eq!(pred.height(), 120);
        let p = model.predict_proba(&[vec![0.5, 0.9], vec![-0.5, -0.9]]);
        assert!(p[0] > 0.5 && p[1] < 0.5, "{p:?}");
    }

    let cv: gpc_cv::GpcCvParams = params("label = \"label\"\nfolds = 3\nseed = 2\nexclude = [\"target\"]");
    let c = ctx(d, "gpc_cv", &[("train", vec![src.clone()])], &[("folds", "folds.parquet")]);
    let m = gpc_cv::GpcCv::run(&cv, &c).unwrap();
    assert!(m["cv_accuracy_mean"] > 0.8 && m["cv_accuracy_std"] >= 0.0 && m["cv_lml_mean"] < 0.0, "{m:?}");
    assert_eq!(data::read_table(&d.join("folds.parquet")).unwrap().height(), 3);
}

#[test]
fn gpr_train_concatenates_list_inputs_and_beats_linear() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let t = table(150);
    let (p1, p2, p3) = (d.join("a.parquet"), d.join("b.parquet"), d.join("t.parquet"));
    let rows = |lo: usize, hi: usize| Table {
        columns: t
            .columns
            .iter()
            .map(|c| data::Column {
                name: c.name.clone(),
                unit: c.unit.clone(),
                data: match &c.data {
                    data::ColumnData::F64(v) => data::ColumnData::F64(v[lo..hi].to_vec()),
                    data::ColumnData::I64(v) => data::ColumnData::I64(v[lo..hi].to_vec()),
                    data::ColumnData::Bool(v) => data::ColumnData::Bool(v[lo..hi].to_vec()),
                    data::ColumnData::Str(v) => data::ColumnData::Str(v[lo..hi].to_vec()),
                },
            })
            .collect(),
    };
    data::write_parquet(&p1, &rows(0, 60), &Default::default()).unwrap();
    data::write_parquet(&p2, &rows(60, 110), &Default::default()).unwrap();
    data::write_parquet(&p3, &rows(110, 150), &Default::default()).unwrap();
    let gp: gpr_train::GprParams = params("targets = [\"target\"]\nfeatures = [\"a\", \"b\"]");
    let c = ctx(
        d,
        "gpr_train",
        &[("train", vec![p1, p2]), ("test", vec![p3])],
        &[("model", "gpr.json"), ("predictions", "gpr.parquet")],
    );
    let m = gpr_train::GprTrain::run(&gp, &c).unwrap();
    assert_eq!(m["train_rows"], 110.0);
    assert!(m["rmse_target"] < 0.5 * m["rmse_linear_target"], "{m:?}");
    assert!(m["nlpd_target"] < m["nlpd_linear_target"], "{m:?}");
    let model = GprModel::load(&d.join("gpr.json")).unwrap();
    let (mean, var) = model.predict(&[0.2, 0.1])[0];
    let want = (0.4f64).sin() + 0.05;
    assert!((mean - want).abs() < 0.05 && var > 0.0, "{mean} vs {want}");
}

fn run_gpc_err(d: &Path, t: &Table, p: &str) -> String {
    let path = d.join("bad.parquet");
    data::write_parquet(&path, t, &Default::default()).unwrap();
    let gp: gpc_train::GpcParams = params(p);
    let c = ctx(d, "gpc_train", &[("train", vec![path])], &[("model", "m.json"), ("predictions", "p.parquet")]);
    format!("{:#}", gpc_train::GpcTrain::run(&gp, &c).unwrap_err())
}

#[test]
fn bad_data_errors_name_file_column_and_row() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut a: Vec<f64> = (0..10).map(|i| i as f64).collect();
    a[4] = f64::NAN;
    let t = Table::new().f64("a", "", a).i64("label", "", (0..10).map(|i| if i % 2 == 0 { 1 } else { -1 }).collect());
    let e = run_gpc_err(d, &t, "label = \"label\"");
    assert!(e.contains("bad.parquet") && e.contains("`a`") && e.contains("row 4"), "{e}");

    let t = Table::new().f64("a", "", (0..10).map(|i| i as f64).collect()).i64("label", "", vec![1; 10]);
    let e = run_gpc_err(d, &t, "label = \"label\"");
    assert!(e.contains("one class"), "{e}");

    let t = Table::new().f64("a", "", (0..10).map(|i| i as f64).collect()).i64(
        "label",
        "",
        (0..10).map(|i| i % 3).collect(),
    );
    let e = run_gpc_err(d, &t, "label = \"label\"");
    assert!(e.contains("two classes") && e.contains("`label`"), "{e}");

    let t = Table::new().f64("a", "", (0..10).map(|i| i as f64).collect()).i64(
        "label",
        "",
        (0..10).map(|i| i % 2).collect(),
    );
    let e = run_gpc_err(d, &t, "label = \"label\"\nfeatures = [\"nope\"]");
    assert!(e.contains("missing column `nope`"), "{e}");

    let t = Table::new().str("a", (0..10).map(|i| i.to_string()).collect()).f64("c", "", vec![1.0; 10]).i64(
        "label",
        "",
        (0..10).map(|i| i % 2).collect(),
    );
    let e = run_gpc_err(d, &t, "label = \"label\"\nfeatures = [\"a\"]");
    assert!(e.contains("`a`") && e.contains("numeric"), "{e}");

    let t = Table::new().f64("a", "", vec![1.0]).i64("label", "", vec![1]);
    let e = run_gpc_err(d, &t, "label = \"label\"");
    assert!(e.contains("at least two"), "{e}");

    // EP with logit is rejected when parameters are checked.
    let gp: gpc_train::GpcParams = params("label = \"y\"\nmethod = \"ep\"\nlikelihood = \"logit\"");
    let e = gpc_train::GpcTrain::check(&gp).unwrap_err();
    assert!(e.message.contains("probit"), "{}", e.message);
}

/// Issue 14: a grouped split never puts one group on both sides, and fills train
/// with whole groups until it has at least `train` rows.
#[test]
fn a_grouped_split_keeps_every_group_on_one_side() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let src = d.join("data.parquet");
    // 12 groups of 10 rows ("stances").
    let t = table(120).i64("meta_stance", "", (0..120).map(|i| i / 10).collect());
    data::write_parquet(&src, &t, &Default::default()).unwrap();
    let c = ctx(d, "split", &[("data", vec![src.clone()])], &[("train", "train.parquet"), ("test", "test.parquet")]);
    let groups_of = |file: &str| -> std::collections::BTreeSet<i64> {
        let df = data::read_table(&d.join(file)).unwrap();
        df.integers("meta_stance").unwrap().into_iter().map(|v| v.unwrap() as i64).collect()
    };
    for seed in [1, 2, 3] {
        let sp: split::SplitParams = params(&format!("train = 75\ngroup = \"meta_stance\"\nseed = {seed}"));
        let m = split::Split::run(&sp, &c).unwrap();
        assert_eq!((m["train_rows"], m["test_rows"]), (80.0, 40.0), "whole groups: 75 rounds up to 8 groups");
        assert_eq!((m["train_groups"], m["test_groups"]), (8.0, 4.0));
        let (tr, te) = (groups_of("train.parquet"), groups_of("test.parquet"));
        assert!(tr.is_disjoint(&te), "seed {seed}: {tr:?} and {te:?} share a group");
        assert_eq!(tr.len() + te.len(), 12);
    }
    // A random split of the same table does mix groups (so the test above can fail).
    let sp: split::SplitParams = params("train = 75\nseed = 1");
    split::Split::run(&sp, &c).unwrap();
    assert!(!groups_of("train.parquet").is_disjoint(&groups_of("test.parquet")));
    // Every group in train leaves no test rows: an error that says so.
    let sp: split::SplitParams = params("train = 115\ngroup = \"meta_stance\"");
    let e = split::Split::run(&sp, &c).unwrap_err().to_string();
    assert!(e.contains("takes all 12 groups of `meta_stance`, leaving no test rows"), "{e}");
    let bad = split::SplitParams::from_raw(
        &toml::from_str::<toml::Table>("group = \"a\"\nstratify = \"b\"").unwrap().into_iter().collect(),
    )
    .unwrap();
    assert!(split::Split::check(&bad).unwrap_err().message.contains("cannot be combined"));
}
