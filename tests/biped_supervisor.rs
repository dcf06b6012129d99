//! The supervisor's logic with hand-written classifiers (thresholds on the
//! stair height), independent of the GP classifiers; any number of
//! controllers; and the oracle on short courses.

use std::sync::Arc;

use gaitlab::sim::biped::dataset::{DatasetConfig, Reference};
use gaitlab::sim::biped::supervisor::{run_course, Bound, Classifier, CourseConfig, Policy};
use gaitlab::sim::biped::{GaitSet, Stair, Terrain};
use gaitlab::stages::supervisor_eval::{classifier_policies, start_stance};

/// p = 1 when the next stair is lower than `max_h`, else 0.
struct HeightRule {
    label: String,
    max_h: f64,
    features: Vec<String>,
}

impl HeightRule {
    fn boxed(label: &str, max_h: f64) -> Box<dyn Classifier> {
        Box::new(HeightRule {
            label: label.into(),
            max_h,
            features: vec!["stair_height_m".into(), "stair_distance_m".into()],
        })
    }
}

impl Classifier for HeightRule {
    fn label(&self) -> &str {
        &self.label
    }
    fn method(&self) -> &str {
        "rule"
    }
    fn features(&self) -> &[String] {
        &self.features
    }
    fn p_success(&self, row: &[f64]) -> f64 {
        if row[0] < self.max_h {
            0.9
        } else {
            0.1
        }
    }
}

/// The dataset settings with a short warm-up (8 s, stable-gait states from
/// the next 4 s), for CI-sized runs; their reference sets and start stance.
fn short_setup(gaits: &Arc<GaitSet>) -> (DatasetConfig, Reference, gaitlab::sim::biped::dataset::Stance) {
    let dc = DatasetConfig { warmup_s: 8.0, sample_s: 4.0, ..DatasetConfig::default() };
    let reference = Reference::build(gaits, &dc);
    let start = start_stance(gaits, &dc).unwrap();
    (dc, reference, start)
}

/// The seed's three controllers (walk, slow walk, high step): the gait file without the added ones.
fn seed_three() -> GaitSet {
    let mut g = GaitSet::builtin();
    g.gaits.truncate(3);
    g
}

fn rules() -> Vec<Bound> {
    vec![
        Bound::new(HeightRule::boxed("success_walk", 0.05)).unwrap(),
        Bound::new(HeightRule::boxed("success_slow_walk", 0.10)).unwrap(),
        Bound::new(HeightRule::boxed("success_high_step", 1.0)).unwrap(),
    ]
}

#[test]
fn the_supervisor_picks_high_step_before_a_high_stair_and_walk_after() {
    let gaits = Arc::new(seed_three());
    let cc = CourseConfig { horizon_s: 12.0, ..CourseConfig::default() };
    let (dc, reference, start) = short_setup(&gaits);
    let course = Terrain::with_stairs(vec![Stair { x: 2.0, h: 0.15 }, Stair { x: 5.0, h: 0.03 }]);
    let sup = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::Classifiers(rules()));
    // A 15 cm stair ahead: only the high step is predicted to succeed; past
    // it the next stair is low (3 cm), so walk takes over.
    assert!(sup.choices[2] > 0, "{sup:?}");
    assert!(sup.choices[0] > 0, "{sup:?}");
    assert_eq!(sup.choices[1], 0, "{sup:?}");
    assert!(sup.switches >= 1 && sup.completed && sup.stairs_climbed == 2, "{sup:?}");
    // Deterministic.
    let again = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::Classifiers(rules()));
    assert_eq!(sup, again);
    // A single controller never switches.
    let walk = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::Single(0));
    assert_eq!(walk.switches, 0);
    assert_eq!(walk.choices[1] + walk.choices[2], 0);
    assert_eq!(walk.choices.len(), 3);
}

/// A gait file with one controller more (a copy of the high step added as
/// the lowest-priority one): choices and classifier sets have an entry more,
/// and a rule that trusts only the added one makes the supervisor use it.
#[test]
fn the_supervisor_works_with_an_added_controller() {
    let mut set = GaitSet::builtin();
    let mut copy = set.gaits[2].clone();
    copy.name = "step_copy".into();
    set.gaits.push(copy);
    let n = set.gaits.len();
    let gaits = Arc::new(set);
    // every controller but the added one is predicted to fail above 5 cm
    let all: Vec<_> = gaits
        .gaits
        .iter()
        .enumerate()
        .map(|(i, g)| {
            (
                format!("{i}.json"),
                HeightRule::boxed(&format!("success_{}", g.name), if i + 1 == n { 1.0 } else { 0.05 }),
            )
        })
        .collect();
    let mut p = classifier_policies(all, &gaits).unwrap();
    assert_eq!(p.len(), 1);
    let three = vec![("a.json".to_string(), HeightRule::boxed("success_walk", 0.05))];
    let e = classifier_policies(three, &gaits).err().unwrap().to_string();
    assert!(e.contains("success_step_copy"), "{e}");

    let cc = CourseConfig { horizon_s: 8.0, ..CourseConfig::default() };
    let (dc, reference, start) = short_setup(&gaits);
    let course = Terrain::with_stairs(vec![Stair { x: 2.0, h: 0.15 }]);
    let sup = run_course(&gaits, &reference, &dc, &cc, &course, &start, &p.remove(0).1);
    assert_eq!(sup.choices.len(), n);
    // Before the 15 cm stair only the added one is predicted to succeed.
    assert!(sup.choices[n - 1] > 0 && sup.choices[1..n - 1].iter().all(|&c| c == 0), "{sup:?}");
}

#[test]
fn classifier_sets_are_grouped_by_method_and_checked() {
    let gaits = seed_three();
    let all = vec![
        ("a.json".to_string(), HeightRule::boxed("success_high_step", 1.0)),
        ("b.json".to_string(), HeightRule::boxed("success_walk", 0.05)),
        ("c.json".to_string(), HeightRule::boxed("success_slow_walk", 0.1)),
    ];
    let p = classifier_policies(all, &gaits).unwrap();
    assert_eq!(p.len(), 1);
    assert_eq!(p[0].0, "rule");
    match &p[0].1 {
        Policy::Classifiers(b) => assert_eq!(b[0].classifier.label(), "success_walk"),
        _ => panic!("expected classifiers"),
    }
    let partial = vec![("b.json".to_string(), HeightRule::boxed("success_walk", 0.05))];
    let e = classifier_policies(partial, &gaits).err().unwrap().to_string();
    assert!(e.contains("success_slow_walk") && e.contains("rule"), "{e}");
    let bad = vec![("x.json".to_string(), HeightRule::boxed("success_run", 0.05))];
    let e = format!("{:#}", classifier_policies(bad, &gaits).err().unwrap());
    assert!(e.contains("x.json") && e.contains("success_run"), "{e}");
}

/// The oracle (a greedy one-stair look-ahead) against the walk on two short
/// courses at CI size (a few seconds): a 3 cm stair then a 15 cm one. The
/// walk fails every stair above ≈ 12 cm, so it stops at the second; the
/// oracle, which tries each controller on the next stair before choosing,
/// climbs both. More courses, random ones:
/// `COURSES=20 cargo test --release --test biped_supervisor oracle -- --nocapture`.
#[test]
fn the_oracle_climbs_a_stair_the_walk_cannot() {
    use gaitlab::sim::biped::supervisor::random_course;
    use gaitlab::stages::supervisor_eval::evaluate;
    let gaits = Arc::new(seed_three());
    let cc = CourseConfig { stairs: 2, horizon_s: 12.0, ..CourseConfig::default() };
    let (dc, reference, start) = short_setup(&gaits);
    let mut courses = vec![
        Terrain::with_stairs(vec![Stair { x: 1.5, h: 0.03 }, Stair { x: 4.0, h: 0.15 }]),
        Terrain::with_stairs(vec![Stair { x: 2.5, h: 0.03 }, Stair { x: 4.5, h: 0.15 }]),
    ];
    let n: usize = std::env::var("COURSES").ok().and_then(|s| s.parse().ok()).unwrap_or(0);
    courses.extend((0..n).map(|c| random_course(&cc, 100 + c as u64)));
    let policies: Vec<(String, Policy)> = vec![
        ("walk".into(), Policy::Single(0)),
        ("rule".into(), Policy::Classifiers(rules())),
        ("oracle".into(), Policy::Oracle),
    ];
    let res = evaluate(&gaits, &reference, &dc, &cc, &start, &courses, &policies, &|| {});
    for ((name, _), r) in policies.iter().zip(&res) {
        let stairs: Vec<usize> = r.iter().map(|c| c.stairs_climbed).collect();
        eprintln!("{name}: stairs climbed per course {stairs:?}");
    }
    let (walk, oracle) = (&res[0], &res[2]);
    for c in 0..2 {
        assert_eq!(walk[c].stairs_climbed, 1, "course {c}: walk {:?}", walk[c]);
        assert!(oracle[c].completed && oracle[c].stairs_climbed == 2, "course {c}: oracle {:?}", oracle[c]);
        assert!(oracle[c].choices[2] > 0, "course {c}: the oracle never chose the high step: {:?}", oracle[c]);
    }
}

/// Course states (dataset aggregation) are labelled by simulation, per
/// controller: walking at a 15 cm stair, some queried touchdown is labelled
/// differently for the walk and the high step; and with the gait file's
/// order reversed, the same touchdowns get the same labels under the
/// controllers' new positions (a label follows its controller, not a column).
#[test]
fn course_states_are_labelled_per_controller_by_simulation() {
    use gaitlab::sim::biped::dataset::Reason;
    use gaitlab::sim::biped::supervisor::{course_queries, Perturbation, QueryState};
    let cc = CourseConfig { horizon_s: 8.0, ..CourseConfig::default() };
    let course = Terrain::with_stairs(vec![Stair { x: 2.5, h: 0.15 }]);
    let gaits = Arc::new(GaitSet::builtin());
    let (dc, reference, start) = short_setup(&gaits);
    // Null perturbations repeat each label exactly; with the stair moved 20 m further
    // away, past where any controller walks within the trial's horizon, none climbs it.
    let perts = [Perturbation::Push(0.0), Perturbation::StairShift(0.0), Perturbation::StairShift(20.0)];
    let (_, rows) = course_queries(&gaits, &reference, &dc, &cc, &course, &start, &Policy::Single(0), &perts, true);
    assert!(rows.len() >= 2, "{} queried touchdowns", rows.len());
    assert_eq!(rows[0].touchdown, 0, "the start stance is queried");
    let ok = |r: &QueryState, g: usize| r.outcomes[g].reason == Reason::Success;
    assert!(rows.iter().any(|r| ok(r, 2) != ok(r, 0)), "walk and high step labelled alike everywhere");
    assert!(rows.iter().any(|r| r.outcomes.iter().any(|o| o.climbed)), "nothing climbed the stair");
    for r in rows.iter().filter(|r| r.stair_ahead) {
        assert_eq!(r.perturbed.len(), perts.len());
        for g in 0..gaits.gaits.len() {
            for same in &r.perturbed[..2] {
                assert_eq!((same[g].reason, same[g].time_s), (r.outcomes[g].reason, r.outcomes[g].time_s));
            }
            assert!(!r.perturbed[2][g].climbed, "touchdown {} controller {g} climbed a stair 20 m away", r.touchdown);
        }
    }

    // Reverse the gait file: walk becomes the last, the last the first.
    let n = gaits.gaits.len();
    let mut rev = GaitSet::builtin();
    rev.gaits.reverse();
    let rev = Arc::new(rev);
    let reference_r = Reference::build(&rev, &dc);
    let start_r = gaitlab::sim::biped::dataset::Stance { gait: n - 1, ..start.clone() };
    let (_, rows_r) =
        course_queries(&rev, &reference_r, &dc, &cc, &course, &start_r, &Policy::Single(n - 1), &[], true);
    assert_eq!(rows.len(), rows_r.len());
    for (a, b) in rows.iter().zip(&rows_r) {
        assert_eq!(a.x, b.x);
        for g in 0..n {
            assert_eq!(a.outcomes[g].reason, b.outcomes[n - 1 - g].reason, "touchdown {} controller {g}", a.touchdown);
        }
    }
}

/// A trial's log answers the trial of the same run started at each of its
/// later touchdowns exactly as simulating it afresh does (every field to
/// the bit), for a run that climbs (the high step at a 15 cm
/// stair) and one that falls there (the walk); and it does answer some.
#[test]
fn a_trial_log_replays_the_later_trials_of_its_run_bit_for_bit() {
    use gaitlab::sim::biped::dataset::{trial, trial_logged};
    use gaitlab::sim::biped::{Episode, Fsm, StepEvent};
    let gaits = Arc::new(seed_three());
    let (dc, reference, start) = short_setup(&gaits);
    let edge = 1.2;
    for g in [2, 0] {
        let terrain = Terrain::with_stairs(vec![Stair { x: edge, h: 0.15 }]);
        let mut run = Episode::new(gaits.clone(), terrain, &start.body, Fsm { gait: g, state: 0 }).with_dt(dc.dt_s);
        let (first, log) = trial_logged(&mut run.clone(), Some(edge), &reference, &dc);
        let (mut answered, mut touchdowns) = (0, 0);
        while run.time < first.time_s - 1e-9 {
            match run.step() {
                StepEvent::Fall(_) => break,
                StepEvent::Touchdown(_) => {
                    touchdowns += 1;
                    let fresh = trial(&mut run.clone(), Some(edge), &reference, &dc);
                    if let Some(replayed) = log.replay(run.time, run.hip().0, &dc) {
                        answered += 1;
                        assert_eq!(replayed, fresh, "gait {g}, touchdown at {} s", run.time);
                    }
                }
                StepEvent::None => {}
            }
        }
        assert!(answered > 0 && touchdowns > 1, "gait {g} ({first:?}): {answered} of {touchdowns} replayed");
    }
}

/// The oracle replaying its running controller's look-ahead drives every
/// course exactly as the oracle that simulates each look-ahead afresh.
#[test]
fn the_oracle_with_replayed_look_aheads_equals_the_oracle_without() {
    use gaitlab::sim::biped::supervisor::random_course;
    let gaits = Arc::new(GaitSet::builtin());
    let cc = CourseConfig { stairs: 2, horizon_s: 10.0, ..CourseConfig::default() };
    let (dc, reference, start) = short_setup(&gaits);
    for c in 0..3 {
        let course = random_course(&cc, 7 + c);
        let with = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::Oracle);
        let without = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::OracleWithoutReplay);
        assert_eq!(with, without, "course {c}");
    }
}

/// Courses run for several policies at once, sharing what their choices
/// share, give each policy exactly its separate run: two identical
/// supervisors (sharing everything), the walk and the high step alone, and
/// the oracle.
#[test]
fn shared_course_runs_equal_separate_runs() {
    use gaitlab::sim::biped::supervisor::{random_course, run_course_shared};
    let gaits = Arc::new(seed_three());
    let cc = CourseConfig { stairs: 3, horizon_s: 10.0, ..CourseConfig::default() };
    let (dc, reference, start) = short_setup(&gaits);
    let policies = [
        Policy::Classifiers(rules()),
        Policy::Single(0),
        Policy::Oracle,
        Policy::Single(2),
        Policy::Classifiers(rules()),
    ];
    let refs: Vec<&Policy> = policies.iter().collect();
    for c in 0..3 {
        let course = random_course(&cc, 40 + c);
        let shared = run_course_shared(&gaits, &reference, &dc, &cc, &course, &start, &refs);
        for (p, policy) in policies.iter().enumerate() {
            let alone = run_course(&gaits, &reference, &dc, &cc, &course, &start, policy);
            assert_eq!(shared[p], alone, "course {c}, policy {p}");
        }
        assert_eq!(shared[0], shared[4]);
    }
}

/// Course-state labels with the running controller's trial replayed equal
/// the labels simulated afresh, in every field, for a supervisor that
/// switches between controllers on a two-stair course.
#[test]
fn replayed_course_state_labels_equal_fresh_ones() {
    use gaitlab::sim::biped::supervisor::course_queries;
    let gaits = Arc::new(seed_three());
    let cc = CourseConfig { horizon_s: 10.0, ..CourseConfig::default() };
    let course = Terrain::with_stairs(vec![Stair { x: 2.0, h: 0.04 }, Stair { x: 4.5, h: 0.15 }]);
    let (dc, reference, start) = short_setup(&gaits);
    let policy = Policy::Classifiers(rules());
    let (res, with) = course_queries(&gaits, &reference, &dc, &cc, &course, &start, &policy, &[], true);
    let (res_fresh, fresh) = course_queries(&gaits, &reference, &dc, &cc, &course, &start, &policy, &[], false);
    assert_eq!(res, res_fresh);
    assert!(with.len() >= 3 && res.switches > 0, "{} queried states, {res:?}", with.len());
    // The replay is tried: consecutive queried states facing the same stair
    // (the controller chosen at the first still runs at the second).
    assert!(with.windows(2).any(|w| w[0].stair_ahead && w[0].x[18] == w[1].x[18]), "no replay was possible");
    for (a, b) in with.iter().zip(&fresh) {
        assert_eq!((a.touchdown, a.chosen), (b.touchdown, b.chosen));
        assert_eq!(a.outcomes, b.outcomes, "touchdown {}", a.touchdown);
    }
}
