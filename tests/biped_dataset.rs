//! The stair dataset: identical output whatever the thread count, each shard
//! a function of (base seed, shard index), labels that depend on the stair.

use gaitlab::sim::biped::dataset::{Reason, FEATURE_NAMES};
use gaitlab::stages::params::{Params, RawParams};
use gaitlab::stages::stairs_dataset::{Prepared, StairsParams};

fn small() -> StairsParams {
    let mut raw = RawParams::new();
    for (k, v) in [("stances", 2), ("distances", 2), ("heights", 2), ("shards", 3)] {
        raw.insert(k.to_string(), toml::Value::Integer(v));
    }
    raw.insert("warmup_s".into(), toml::Value::Float(8.0));
    raw.insert("sample_s".into(), toml::Value::Float(4.0));
    StairsParams::from_raw(&raw).expect("valid params")
}

fn shards_with_threads(p: &StairsParams, threads: usize) -> Vec<String> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let prep = Prepared::new(p, 2008);
        (0..p.shards).map(|k| format!("{:?}", prep.shard(k, p.shards, &|| {}).0)).collect()
    })
}

#[test]
fn output_is_identical_with_one_and_two_threads() {
    let p = small();
    let one = shards_with_threads(&p, 1);
    let two = shards_with_threads(&p, 2);
    assert_eq!(one, two);
    assert_eq!(one.len(), 3);
}

#[test]
fn a_shard_depends_only_on_seed_and_index() {
    let p = small();
    let a = Prepared::new(&p, 2008);
    let b = Prepared::new(&p, 2008);
    // Shard 2 computed alone equals shard 2 computed after the others.
    let _ = a.shard(0, p.shards, &|| {});
    assert_eq!(format!("{:?}", a.shard(2, p.shards, &|| {}).0), format!("{:?}", b.shard(2, p.shards, &|| {}).0));
    let c = Prepared::new(&p, 2009);
    assert_eq!(c.stances.len(), 2);
    // Rows cover the table exactly once.
    let total: usize = (0..p.shards).map(|k| a.shard_rows(k, p.shards).len()).sum();
    assert_eq!(total, 8);
}

#[test]
fn table_has_named_features_labels_and_meta_columns() {
    let p = small();
    let prep = Prepared::new(&p, 2008);
    let (t, res) = prep.shard(0, p.shards, &|| {});
    assert_eq!(t.rows(), res.len());
    for f in FEATURE_NAMES {
        assert!(t.column(f).is_some(), "missing {f}");
    }
    for c in [
        "success_walk",
        "success_slow_walk",
        "success_high_step",
        "outcome_walk_reason",
        "outcome_high_step_time_s",
        "meta_stance",
    ] {
        assert!(t.column(c).is_some(), "missing {c}");
    }
    // Every column is a feature, a label, an outcome or bookkeeping.
    for c in &t.columns {
        let n = c.name.as_str();
        assert!(
            FEATURE_NAMES.contains(&n)
                || n.starts_with("success_")
                || n.starts_with("outcome_")
                || n.starts_with("meta_"),
            "unexpected column {n}"
        );
    }
    for r in &res {
        for t in r {
            assert!(t.time_s > 0.0 && t.time_s <= p.horizon_s + 1e-6);
            if t.reason == Reason::Success {
                assert!(t.climbed, "success without climbing");
            }
        }
    }
}
