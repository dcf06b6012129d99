//! Times `supervisor_eval`'s course runs on paper-scale courses (8 stairs,
//! 3–30 cm, 40 s), one course at a time on one thread, interleaved: every
//! policy of the stage run separately (the oracle simulating each look-ahead
//! afresh, `Policy::OracleWithoutReplay`) against all of them run shared
//! (`run_course_shared`, the oracle replaying), and the oracle alone with
//! replay; checks the results are identical. Classifiers from a paper run's `gpc` models (`MODELS`, default
//! `datasets`).
//!
//! `COURSES=6 RAYON_NUM_THREADS=1 cargo run --release --example course_speed`

use std::sync::Arc;
use std::time::Instant;

use gaitlab::sim::biped::dataset::{DatasetConfig, Reference};
use gaitlab::sim::biped::supervisor::{random_course, run_course, run_course_shared, CourseConfig, Policy};
use gaitlab::sim::biped::GaitSet;
use gaitlab::stages::supervisor_eval::{classifier_policies, load_classifier, start_stance};

fn main() -> anyhow::Result<()> {
    let n: u64 = std::env::var("COURSES").ok().and_then(|s| s.parse().ok()).unwrap_or(8);
    let dir = std::env::var("MODELS").unwrap_or_else(|_| "datasets".into());
    let gaits = Arc::new(GaitSet::builtin());
    let mut models = Vec::new();
    for g in &gaits.gaits {
        for method in ["ep", "laplace"] {
            let path = std::path::PathBuf::from(format!("{dir}/gpc@success_{},{method}/model.json", g.name));
            models.push((path.display().to_string(), load_classifier(&path)?));
        }
    }
    let dc = DatasetConfig::default();
    let cc =
        CourseConfig { rule: gaitlab::sim::biped::supervisor::ChoiceRule::MostProbable, ..CourseConfig::default() };
    let reference = Reference::build(&gaits, &dc);
    let start = start_stance(&gaits, &dc)?;
    let mut policies: Vec<(String, Policy)> =
        (0..gaits.gaits.len()).map(|g| (gaits.gaits[g].name.clone(), Policy::Single(g))).collect();
    policies.extend(classifier_policies(models, &gaits)?);
    let separate: Vec<&Policy> = policies.iter().map(|(_, p)| p).chain([&Policy::OracleWithoutReplay]).collect();
    let shared: Vec<&Policy> = policies.iter().map(|(_, p)| p).chain([&Policy::Oracle]).collect();
    let mut t_sep = vec![0.0; separate.len()];
    let (mut t_shared, mut t_oracle) = (0.0, 0.0);
    for c in 0..n {
        let course = random_course(&cc, 1000 + c);
        let mut alone = Vec::new();
        for (i, p) in separate.iter().enumerate() {
            let t = Instant::now();
            alone.push(run_course(&gaits, &reference, &dc, &cc, &course, &start, p));
            t_sep[i] += t.elapsed().as_secs_f64();
        }
        let t = Instant::now();
        let oracle = run_course(&gaits, &reference, &dc, &cc, &course, &start, &Policy::Oracle);
        t_oracle += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let together = run_course_shared(&gaits, &reference, &dc, &cc, &course, &start, &shared);
        t_shared += t.elapsed().as_secs_f64();
        assert_eq!(alone, together, "course {c}");
        assert_eq!(alone.last(), Some(&oracle), "course {c}: the oracle with replay");
    }
    let names: Vec<String> = policies.iter().map(|(n, _)| n.clone()).chain(["oracle".to_string()]).collect();
    for (name, t) in names.iter().zip(&t_sep) {
        println!("{name:>10}: {t:6.2} s alone");
    }
    println!("    oracle: {t_oracle:6.2} s alone, replaying its running controller's look-ahead");
    let total: f64 = t_sep.iter().sum();
    println!("{n} courses: all policies separately {total:.2} s, shared {t_shared:.2} s ({:.2}x)", total / t_shared);
    Ok(())
}
