//! Times the climbing oracle with and without replaying the running
//! controller's look-ahead ([`TrialLog::replay`]) on paper-scale courses
//! (8 stairs, 3–30 cm, 40 s), beside the tall step alone, one course at a
//! time on one thread, interleaved, and checks the results are identical.
//!
//! `COURSES=8 cargo run --release --example oracle_replay`
//!
//! [`TrialLog::replay`]: gaitlab::sim::biped::dataset::TrialLog::replay

use std::sync::Arc;
use std::time::Instant;

use gaitlab::sim::biped::dataset::{DatasetConfig, Reference};
use gaitlab::sim::biped::supervisor::{random_course, run_course, CourseConfig, Policy};
use gaitlab::sim::biped::GaitSet;
use gaitlab::stages::supervisor_eval::start_stance;

fn main() {
    let n: u64 = std::env::var("COURSES").ok().and_then(|s| s.parse().ok()).unwrap_or(8);
    let gaits = Arc::new(GaitSet::builtin());
    let dc = DatasetConfig::default();
    let cc = CourseConfig::default();
    let reference = Reference::build(&gaits, &dc);
    let start = start_stance(&gaits, &dc).unwrap();
    let tall = Policy::Single(gaits.gaits.len() - 1);
    let (mut t_with, mut t_without, mut t_single) = (0.0, 0.0, 0.0);
    for c in 0..n {
        let course = random_course(&cc, 1000 + c);
        let t = Instant::now();
        let with = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::Oracle);
        t_with += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let without = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::OracleWithoutReplay);
        t_without += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let single = run_course(&gaits, &reference, &dc, &cc, &course, &start, &tall);
        t_single += t.elapsed().as_secs_f64();
        assert_eq!(with, without, "course {c}");
        eprintln!(
            "course {c}: oracle {} stairs in {:.1} s simulated; tall step {} stairs",
            with.stairs_climbed, with.time_s, single.stairs_climbed
        );
    }
    println!(
        "{n} courses: oracle without replay {t_without:.1} s, with replay {t_with:.1} s ({:.2}x); tall step alone {t_single:.1} s",
        t_without / t_with
    );
}
