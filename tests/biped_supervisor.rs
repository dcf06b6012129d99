//! The supervisor's logic with hand-written classifiers (thresholds on the
//! stair height), independent of the GP classifiers.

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

fn rules() -> Vec<Bound> {
    vec![
        Bound::new(HeightRule::boxed("success_walk", 0.05)).unwrap(),
        Bound::new(HeightRule::boxed("success_slow_walk", 0.10)).unwrap(),
        Bound::new(HeightRule::boxed("success_high_step", 1.0)).unwrap(),
    ]
}

#[test]
fn the_supervisor_picks_high_step_before_a_high_stair_and_walk_after() {
    let gaits = Arc::new(GaitSet::builtin());
    let dc = DatasetConfig { warmup_s: 8.0, sample_s: 4.0, ..DatasetConfig::default() };
    let cc = CourseConfig { horizon_s: 12.0, ..CourseConfig::default() };
    let reference = Reference::build(&gaits, &dc);
    let start = start_stance(&gaits, &dc).unwrap();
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
}

#[test]
fn classifier_sets_are_grouped_by_method_and_checked() {
    let gaits = GaitSet::builtin();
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

/// The oracle against single controllers on a few random courses (slow:
/// `cargo test --release --test biped_supervisor -- --ignored --nocapture`).
#[test]
#[ignore]
fn oracle_climbs_at_least_as_far_as_the_walk_alone() {
    use gaitlab::sim::biped::supervisor::random_course;
    use gaitlab::stages::supervisor_eval::evaluate;
    let gaits = Arc::new(GaitSet::builtin());
    let dc = DatasetConfig::default();
    let cc = CourseConfig { stairs: 4, horizon_s: 25.0, ..CourseConfig::default() };
    let reference = Reference::build(&gaits, &dc);
    let start = start_stance(&gaits, &dc).unwrap();
    let n: usize = std::env::var("COURSES").ok().and_then(|s| s.parse().ok()).unwrap_or(4);
    let courses: Vec<Terrain> = (0..n).map(|c| random_course(&cc, 100 + c as u64)).collect();
    let policies: Vec<(String, Policy)> = vec![
        ("walk".into(), Policy::Single(0)),
        ("slow_walk".into(), Policy::Single(1)),
        ("high_step".into(), Policy::Single(2)),
        ("rule".into(), Policy::Classifiers(rules())),
        ("oracle".into(), Policy::Oracle),
    ];
    let res = evaluate(&gaits, &reference, &dc, &cc, &start, &courses, &policies, &|| {});
    for ((name, _), r) in policies.iter().zip(&res) {
        let stairs: usize = r.iter().map(|c| c.stairs_climbed).sum();
        let done = r.iter().filter(|c| c.completed).count();
        let falls = r.iter().filter(|c| c.fell).count();
        eprintln!("{name}: stairs {stairs}/{} completed {done}/{n} falls {falls}", n * cc.stairs);
    }
    let total = |i: usize| res[i].iter().map(|c| c.stairs_climbed).sum::<usize>();
    assert!(total(4) >= total(0), "oracle {} < walk {}", total(4), total(0));
}
