//! The stair dataset: identical output whatever the thread count or the
//! sharding, rows that carry the state they were simulated from, labels that
//! depend on the stair, and "success" rows that really are a stable gait.

use std::sync::Arc;

use gaitlab::data::{ColumnData, Table};
use gaitlab::sim::biped::dataset::{extended_state, Reason, FEATURE_NAMES};
use gaitlab::sim::biped::{Episode, Fsm, GaitSet, Side, StepEvent, Terrain};
use gaitlab::stages::params::{Params, RawParams};
use gaitlab::stages::stairs_dataset::{Prepared, StairsParams};

fn small(shards: i64) -> StairsParams {
    let mut raw = RawParams::new();
    for (k, v) in [("stances", 2), ("distances", 2), ("heights", 2), ("shards", shards)] {
        raw.insert(k.to_string(), toml::Value::Integer(v));
    }
    raw.insert("warmup_s".into(), toml::Value::Float(8.0));
    raw.insert("sample_s".into(), toml::Value::Float(4.0));
    StairsParams::from_raw(&raw).expect("valid params")
}

fn gaits() -> Arc<GaitSet> {
    Arc::new(GaitSet::builtin())
}

fn shards_with_threads(p: &StairsParams, threads: usize) -> Vec<String> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let prep = Prepared::new(p, 2008, gaits());
        (0..p.shards).map(|k| format!("{:?}", prep.shard(k, p.shards, &|| {}).0)).collect()
    })
}

fn f64s<'a>(t: &'a Table, name: &str) -> &'a [f64] {
    match &t.column(name).unwrap_or_else(|| panic!("missing {name}")).data {
        ColumnData::F64(v) => v,
        other => panic!("{name}: expected f64, got {other:?}"),
    }
}

fn i64s<'a>(t: &'a Table, name: &str) -> &'a [i64] {
    match &t.column(name).unwrap_or_else(|| panic!("missing {name}")).data {
        ColumnData::I64(v) => v,
        other => panic!("{name}: expected i64, got {other:?}"),
    }
}

fn bools<'a>(t: &'a Table, name: &str) -> &'a [bool] {
    match &t.column(name).unwrap_or_else(|| panic!("missing {name}")).data {
        ColumnData::Bool(v) => v,
        other => panic!("{name}: expected bool, got {other:?}"),
    }
}

#[test]
fn output_is_identical_with_one_and_two_threads() {
    let p = small(3);
    let one = shards_with_threads(&p, 1);
    let two = shards_with_threads(&p, 2);
    assert_eq!(one, two);
    assert_eq!(one.len(), 3);
}

/// The unsharded table and the three shards, computed from separate
/// preparations: the shards, concatenated, are the table (except `meta_shard`),
/// so a shard's rows are the right (stance, distance, height) cells.
#[test]
fn shards_concatenated_equal_the_unsharded_table() {
    let whole = Prepared::new(&small(1), 2008, gaits()).shard(0, 1, &|| {}).0;
    let p = small(3);
    let prep = Prepared::new(&p, 2008, gaits());
    let parts: Vec<Table> = (0..p.shards).map(|k| prep.shard(k, p.shards, &|| {}).0).collect();
    assert!(parts.iter().all(|t| t.rows() > 0 && t.rows() < whole.rows()), "every shard has some rows, not all");
    assert_eq!(parts.iter().map(|t| t.rows()).sum::<usize>(), whole.rows());
    for c in &whole.columns {
        if c.name == "meta_shard" {
            continue;
        }
        let mut joined = match &c.data {
            ColumnData::F64(_) => ColumnData::F64(vec![]),
            ColumnData::I64(_) => ColumnData::I64(vec![]),
            ColumnData::Bool(_) => ColumnData::Bool(vec![]),
            ColumnData::Str(_) => ColumnData::Str(vec![]),
        };
        for t in &parts {
            match (&mut joined, &t.column(&c.name).unwrap().data) {
                (ColumnData::F64(a), ColumnData::F64(b)) => a.extend(b.iter().copied()),
                (ColumnData::I64(a), ColumnData::I64(b)) => a.extend(b.iter().copied()),
                (ColumnData::Bool(a), ColumnData::Bool(b)) => a.extend(b.iter().copied()),
                (ColumnData::Str(a), ColumnData::Str(b)) => a.extend(b.iter().cloned()),
                _ => panic!("column {}: types differ between shards", c.name),
            }
        }
        // NaN != NaN: compare the debug forms.
        assert_eq!(format!("{joined:?}"), format!("{:?}", c.data), "column {}", c.name);
    }
    let shard_ids: Vec<i64> = parts.iter().flat_map(|t| i64s(t, "meta_shard").to_vec()).collect();
    assert!(shard_ids.windows(2).all(|w| w[0] <= w[1]) && shard_ids[0] == 0 && *shard_ids.last().unwrap() == 2);
}

/// Each row's 19 features are the extended state of its stance at its grid
/// cell (the meta columns name them), and the stances are different states.
#[test]
fn rows_carry_the_state_they_were_simulated_from() {
    let p = small(1);
    let prep = Prepared::new(&p, 2008, gaits());
    let (t, res) = prep.shard(0, 1, &|| {});
    assert_eq!((t.rows(), res.len()), (8, 8));
    let (dist, hgt) = (prep.cfg.distance_grid(), prep.cfg.height_grid());
    let (s, i, j) = (i64s(&t, "meta_stance"), i64s(&t, "meta_distance_index"), i64s(&t, "meta_height_index"));
    for r in 0..t.rows() {
        let x = extended_state(&prep.stances[s[r] as usize].body, 0.0, dist[i[r] as usize], hgt[j[r] as usize]);
        for (c, f) in FEATURE_NAMES.iter().enumerate() {
            assert_eq!(f64s(&t, f)[r], x[c], "row {r} column {f}");
        }
    }
    // Every (stance, distance, height) cell once.
    let mut cells: Vec<(i64, i64, i64)> = (0..t.rows()).map(|r| (s[r], i[r], j[r])).collect();
    cells.sort();
    cells.dedup();
    assert_eq!(cells.len(), 8);
    assert_ne!(f64s(&t, "torso_omega_radps")[0], f64s(&t, "torso_omega_radps")[7], "the two stances are one state");
    for c in
        ["success_walk", "success_slow_walk", "success_high_step", "outcome_walk_reason", "outcome_high_step_time_s"]
    {
        assert!(t.column(c).is_some(), "missing {c}");
    }
}

/// The walk climbs a 3 cm stair from some stance and distance and fails a
/// 30 cm one from the same place (the walk fails every stair above ≈ 12 cm:
/// spec biped.md); a stair that was not in the terrain, or a label decided
/// before the stair, would give the same label at both heights.
#[test]
fn labels_depend_on_the_stair_height() {
    let p = small(1);
    let prep = Prepared::new(&p, 2008, gaits());
    let (t, _) = prep.shard(0, 1, &|| {});
    let (s, i, j) = (i64s(&t, "meta_stance"), i64s(&t, "meta_distance_index"), i64s(&t, "meta_height_index"));
    let walk = bools(&t, "success_walk");
    let label = |st: i64, d: i64, h: i64| (0..t.rows()).find(|&r| (s[r], i[r], j[r]) == (st, d, h)).map(|r| walk[r]);
    let flips = (0..2)
        .flat_map(|st| (0..2).map(move |d| (st, d)))
        .filter(|&(st, d)| label(st, d, 0) == Some(true) && label(st, d, 1) == Some(false));
    assert!(flips.count() >= 1, "walk labels: {walk:?}");
    let low = (0..t.rows()).filter(|&r| j[r] == 0 && walk[r]).count();
    let high = (0..t.rows()).filter(|&r| j[r] == 1 && walk[r]).count();
    assert!(low > high, "walk succeeded on {low} low and {high} high rows");
}

/// A success is a stable gait on the upper level, not a lucky touchdown:
/// the same trial simulated on past its success touchdown keeps walking for
/// 3 s more without a fall, with the hip past the edge (an independent loop
/// over the episode, not the dataset's trial).
#[test]
fn successes_keep_walking_after_their_success_touchdown() {
    let p = small(1);
    let prep = Prepared::new(&p, 2008, gaits());
    let (t, res) = prep.shard(0, 1, &|| {});
    let (dist, hgt) = (prep.cfg.distance_grid(), prep.cfg.height_grid());
    let (s, i, j) = (i64s(&t, "meta_stance"), i64s(&t, "meta_distance_index"), i64s(&t, "meta_height_index"));
    let mut checked = 0;
    for r in 0..t.rows() {
        for (g, out) in res[r].iter().enumerate() {
            if out.reason != Reason::Success {
                continue;
            }
            let body = &prep.stances[s[r] as usize].body;
            let edge = body.toe(Side::Right).0 + dist[i[r] as usize];
            let terrain = Terrain::single(edge, hgt[j[r] as usize]);
            let mut ep = Episode::new(prep.gaits.clone(), terrain, body, Fsm { gait: g, state: 0 }).with_dt(p.dt_s);
            while ep.time < out.time_s + 3.0 {
                if let StepEvent::Fall(why) = ep.step() {
                    panic!("row {r} gait {g}: success at {:.2} s, fell at {:.2} s ({why:?})", out.time_s, ep.time);
                }
            }
            assert!(ep.hip().0 > edge + p.climb_margin_m, "row {r} gait {g}: hip back behind the edge");
            checked += 1;
        }
    }
    assert!(checked >= 4, "only {checked} successes to check");
}

/// The trials of one stance and distance at several heights share their run
/// up to the stair (`stair_trials`): each result is the separate
/// `stair_trial`'s, bit for bit, whether the run falls before the stair, is
/// far from it (2.5 m) or starts next to it (0.1 m).
#[test]
fn shared_run_up_to_the_stair_gives_each_height_its_own_trial_bit_for_bit() {
    use gaitlab::sim::biped::dataset::{self as ds, TrialResult};
    let p = small(1);
    let prep = Prepared::new(&p, 2008, gaits());
    let heights = [0.03, 0.12, 0.21, 0.30];
    let bits = |r: &TrialResult| {
        (r.reason, r.time_s.to_bits(), r.distance_m.to_bits(), r.climbed, r.stable_distance.to_bits())
    };
    let mut compared = 0;
    let mut stepped_total = 0.0;
    let mut separate_total = 0.0;
    for st in &prep.stances {
        for delta in [0.1, 1.3, 2.5] {
            for g in 0..prep.gaits.gaits.len() {
                let (shared, stepped) =
                    ds::stair_trials(&prep.gaits, &prep.reference, &prep.cfg, &st.body, delta, &heights, g);
                assert_eq!(shared.len(), heights.len());
                for (r, &h) in shared.iter().zip(&heights) {
                    let alone = ds::stair_trial(&prep.gaits, &prep.reference, &prep.cfg, &st.body, delta, h, g);
                    assert_eq!(bits(r), bits(&alone), "stance {}, δ {delta}, h {h}, gait {g}", st.source);
                    separate_total += alone.time_s;
                    compared += 1;
                }
                stepped_total += stepped;
            }
        }
    }
    assert_eq!(compared, prep.stances.len() * 3 * prep.gaits.gaits.len() * heights.len());
    assert!(stepped_total < separate_total, "{stepped_total} stepped against {separate_total} separately");
}
