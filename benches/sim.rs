//! Biped simulation throughput (issue 13): one stair trial of the dataset
//! (world construction included), and one simulated second of each gait on
//! flat ground from its steady gait (10 s after the start state).
//!
//! Then the same stance and gait at 10 stair heights with their shared run
//! up to the stair, as `stairs_dataset` simulates them; and the climbing
//! oracle on one two-stair course, with and without replaying its running
//! controller's look-ahead (throughput: courses).
//!
//! `cargo bench --bench sim`. Throughput is in physics steps (1 ms of
//! simulated time each): criterion's "elem/s" divided by 1000 is simulated
//! seconds per wall second on one core.
//!
//! `GAITLAB_SIM_FIXED_WORK=1` skips criterion and runs a fixed, deterministic
//! workload once (2 s of walk on flat ground and one stair trial from the
//! start state), for instruction counts under `valgrind --tool=callgrind`.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use gaitlab::sim::biped::dataset::{self as ds, DatasetConfig, Reference};
use gaitlab::sim::biped::episode::DT;
use gaitlab::sim::biped::{Episode, GaitSet};

fn steady(gaits: &Arc<GaitSet>, g: usize) -> Episode {
    let mut ep = ds::start_episode(gaits, g, DT);
    assert!(ds::run_with(&mut ep, 10.0, |_, _| None).is_none(), "gait {g} fell in its first 10 s");
    ep
}

/// The fixed workload of `GAITLAB_SIM_FIXED_WORK` (no stance sampling, so it is short).
fn fixed_work(gaits: &Arc<GaitSet>) {
    let mut ep = ds::start_episode(gaits, 0, DT);
    for _ in 0..2000 {
        ep.step();
    }
    let empty = Reference { sets: vec![Vec::new(); gaits.gaits.len()] };
    let body = gaitlab::sim::biped::Coords::simbicon_start().to_body();
    let r = ds::stair_trial(gaits, &empty, &DatasetConfig::default(), &body, 1.0, 0.15, 2);
    println!("walk hip x after 2 s {:.6}; stair trial {} after {:.3} s", ep.hip().0, r.reason.as_str(), r.time_s);
}

fn bench(c: &mut Criterion) {
    let gaits = Arc::new(GaitSet::builtin());
    if std::env::var_os("GAITLAB_SIM_FIXED_WORK").is_some() {
        fixed_work(&gaits);
        return;
    }

    let mut g = c.benchmark_group("sim");
    g.sample_size(10);
    g.warm_up_time(std::time::Duration::from_millis(500));
    g.measurement_time(std::time::Duration::from_secs(3));

    // One simulated second per gait on flat ground (the clone is set-up, not timed).
    g.throughput(Throughput::Elements(1000));
    for (i, gait) in gaits.gaits.iter().enumerate() {
        let ep = steady(&gaits, i);
        g.bench_function(format!("flat_1s_{}", gait.name), |b| {
            b.iter_batched(
                || ep.clone(),
                |mut e| {
                    for _ in 0..1000 {
                        e.step();
                    }
                    assert!(e.fallen.is_none());
                    e
                },
                BatchSize::SmallInput,
            )
        });
    }

    // One dataset trial: the first stance of a small stance pool, a 15 cm
    // stair 1 m ahead, high step (it climbs, so the trial runs past the stair).
    let cfg = DatasetConfig { stances: 4, ..DatasetConfig::default() };
    let sources = ds::sample_sources(&gaits, &cfg);
    let reference = Reference::from_normal(&sources.normal);
    let stances = ds::pick_stances(sources.pools, &cfg, 1);
    let high = gaits.index("high_step").unwrap();
    let trial = || ds::stair_trial(&gaits, &reference, &cfg, &stances[0].body, 1.0, 0.15, high);
    let r = trial();
    let steps = (r.time_s / DT).round() as u64;
    g.throughput(Throughput::Elements(steps));
    g.bench_function(format!("stair_trial_high_step_{}ms_{}", steps, r.reason.as_str()), |b| {
        b.iter(|| {
            let t = trial();
            assert_eq!(t.reason, r.reason);
            t
        })
    });

    // The dataset's unit of work: the same stance, δ and gait at the paper's
    // 10 heights, sharing the run up to the stair (`stair_trials`);
    // throughput in the trials' summed steps, as `sim_seconds` counts them.
    let heights = DatasetConfig::default().height_grid();
    let shared = || ds::stair_trials(&gaits, &reference, &cfg, &stances[0].body, 1.0, &heights, high);
    let (rs, stepped) = shared();
    let steps: u64 = rs.iter().map(|r| (r.time_s / DT).round() as u64).sum();
    g.throughput(Throughput::Elements(steps));
    g.bench_function(
        format!("stair_trials_high_step_10_heights_{}ms_stepped_{}ms", steps, (stepped / DT).round()),
        |b| {
            b.iter(|| {
                let t = shared();
                assert_eq!(t.0.len(), heights.len());
                t
            })
        },
    );

    // The oracle on one two-stair course (3 cm then 15 cm), replaying the
    // running controller's look-ahead against simulating every look-ahead
    // (`supervisor_eval`'s costliest policy).
    use gaitlab::sim::biped::supervisor::{run_course, CourseConfig, Policy};
    use gaitlab::sim::biped::{Stair, Terrain};
    let start = gaitlab::stages::supervisor_eval::start_stance(&gaits, &cfg).unwrap();
    let cc = CourseConfig { stairs: 2, horizon_s: 12.0, ..CourseConfig::default() };
    let course = Terrain::with_stairs(vec![Stair { x: 1.5, h: 0.03 }, Stair { x: 4.0, h: 0.15 }]);
    g.throughput(Throughput::Elements(1));
    for (name, policy) in [("oracle", Policy::Oracle), ("oracle_without_replay", Policy::OracleWithoutReplay)] {
        g.bench_function(format!("course_2_stairs_{name}"), |b| {
            b.iter(|| run_course(&gaits, &reference, &cfg, &cc, &course, &start, &policy))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
