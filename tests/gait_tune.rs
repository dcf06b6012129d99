//! The `gait_tune` stage: a tuned gait beats its starting point on its own
//! score (re-scored from the written gait file), the outputs do not depend
//! on the thread count, bad names fail with the stage and parameter named,
//! and the tuning pipelines are valid.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use gaitlab::data;
use gaitlab::sim::biped::tune::StairObjective;
use gaitlab::sim::biped::GaitSet;
use gaitlab::stages::gait_tune::{GaitTune, GaitTuneParams};
use gaitlab::stages::params::{Params, RawParams};
use gaitlab::stages::{Stage, StageCtx};

fn params(text: &str) -> GaitTuneParams {
    let t: toml::Table = toml::from_str(text).unwrap();
    let raw: RawParams = t.into_iter().collect();
    let p = GaitTuneParams::from_raw(&raw).unwrap_or_else(|e| panic!("{}", e.message));
    GaitTune::check(&p).unwrap_or_else(|e| panic!("{}", e.message));
    p
}

/// A context whose `gaits` input is the shipped gait file (copied into `dir`).
fn ctx(dir: &Path, out: &str, p: &GaitTuneParams) -> StageCtx {
    let gaits = dir.join("gaits.toml");
    std::fs::write(&gaits, gaitlab::sim::biped::gait::GAITS_TOML).unwrap();
    let o = dir.join(out);
    std::fs::create_dir_all(&o).unwrap();
    StageCtx {
        stage: "tune".into(),
        kind: GaitTune::KIND,
        version: GaitTune::VERSION,
        seed: 2008,
        pipeline: "test".into(),
        workspace: dir.to_path_buf(),
        fingerprint: "f".into(),
        params_json: serde_json::to_value(p).unwrap(),
        inputs: BTreeMap::from([("gaits".to_string(), vec![gaits])]),
        input_stages: BTreeMap::from([("gaits".to_string(), vec!["gaits".to_string()])]),
        outputs: BTreeMap::from([
            ("gaits".to_string(), o.join("gaits.toml")),
            ("history".to_string(), o.join("history.parquet")),
        ]),
        show_progress: false,
    }
}

fn outputs(c: &StageCtx) -> (PathBuf, PathBuf) {
    (c.outputs["gaits"].clone(), c.outputs["history"].clone())
}

/// The stage's objective for `p` (stances from every other controller), for re-scoring.
fn objective(p: &GaitTuneParams, gaits: &GaitSet) -> StairObjective {
    let g = gaits.index(&p.controller).unwrap();
    let sources: Vec<usize> = (0..gaits.gaits.len()).filter(|&o| o != g).collect();
    p.objective(gaits, g, &sources)
}

/// The high step on a 20 cm stair at three distances, from one walk stance,
/// one slow-walk stance and one of its own, with a speed band [1.1, 1.4]
/// m/s just above its flat speed over 8–14 s (≈ 1.05 m/s): 1 + 4 × 6
/// evaluations. The written gait, scored
/// again from the file by an objective built here, must beat the start
/// strictly and equal the stage's `final_score`.
#[test]
fn a_tuned_gait_beats_its_starting_point_on_its_own_score() {
    let dir = tempfile::tempdir().unwrap();
    let p = params(
        "controller = \"high_step\"\nheights_m = [0.2]\ndistances_m = [0.3, 0.8, 1.3]\nstances_per_gait = 1\n\
         own_stances = 1\nwarmup_s = 8.0\nsample_s = 6.0\nflat_s = 14.0\nspeed_min_mps = 1.1\nspeed_max_mps = 1.4\n\
         generations = 4\npopulation = 6",
    );
    let c = ctx(dir.path(), "out", &p);
    let m = GaitTune::run(&p, &c).unwrap();
    let (gaits_out, history) = outputs(&c);
    let start = GaitSet::builtin();
    let tuned = GaitSet::load(&gaits_out).unwrap();
    // only the tuned controller changed
    assert_eq!(tuned.gaits.len(), start.gaits.len());
    for (i, (a, b)) in tuned.gaits.iter().zip(&start.gaits).enumerate() {
        assert_eq!(a == b, i != 2, "controller {i} ({})", a.name);
    }
    let obj = objective(&p, &start);
    let before = obj.score(&start.gaits[2]);
    let after = obj.score(&tuned.gaits[2]);
    assert!(after > before, "tuned {after} does not beat the start {before}");
    assert_eq!(before, m["initial_score"]);
    assert_eq!(after, m["final_score"]);
    assert_eq!(m["evaluations"], 25.0);
    // the history: one row per evaluation, best-so-far its running maximum, ending at the final score
    let df = data::read_table(&history).unwrap();
    let score = data::column_f64(&df, "score", &history).unwrap();
    let best = data::column_f64(&df, "best_so_far", &history).unwrap();
    assert_eq!(score.len(), 25);
    let mut run = f64::NEG_INFINITY;
    for (s, b) in score.iter().zip(&best) {
        run = run.max(*s);
        assert_eq!(*b, run);
    }
    assert_eq!(*best.last().unwrap(), after);
    assert_eq!(data::column_f64(&df, "p_state0_swing_hip", &history).unwrap()[0], start.gaits[2].state0.swing_hip);
}

/// `pushes_mps` runs every stair trial once per push, from the stance with
/// its horizontal velocities changed: a zero push is the unpushed objective
/// again (the same trials twice: the same success fraction, twice the stair
/// time), and a push of 0.2 m/s changes what the trials simulate.
#[test]
fn pushes_run_each_stair_trial_once_per_push_from_a_changed_state() {
    let base = "controller = \"high_step\"\nheights_m = [0.15, 0.25]\ndistances_m = [0.4, 1.2]\nstances_per_gait = 1\n\
                own_stances = 1\nwarmup_s = 8.0\nsample_s = 6.0\nflat_s = 14.0\n";
    let gaits = GaitSet::builtin();
    let g = gaits.index("high_step").unwrap();
    let score =
        |pushes: &str| objective(&params(&format!("{base}pushes_mps = {pushes}")), &gaits).evaluate(&gaits.gaits[g]);
    let (plain, twice, pushed) = (score("[0.0]"), score("[0.0, 0.0]"), score("[0.2]"));
    assert!(plain.success_fraction > 0.0, "{plain:?}");
    assert_eq!(twice.success_fraction, plain.success_fraction);
    let stairs = |s: &gaitlab::sim::biped::tune::Scored| s.sim_seconds - 14.0;
    assert!((stairs(&twice) - 2.0 * stairs(&plain)).abs() < 1e-9, "{twice:?} vs {plain:?}");
    assert_ne!(stairs(&pushed), stairs(&plain), "a push must change the trials");
}

/// With `courses`, each generation draws its own courses, and the gait
/// written is the validation winner: its validation score is the stage's
/// `final_score`, at least the start's (`initial_score`), and re-scoring
/// the written gait on the validation draw gives it again.
#[test]
fn with_courses_each_generation_draws_new_courses_and_the_validation_winner_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let p = params(
        "controller = \"tall_step\"\ncourses = 2\ncourse_stairs = 2\nvalidation_courses = 3\nwarmup_s = 8.0\n\
         sample_s = 6.0\nflat_s = 14.0\nspeed_min_mps = 0.6\nspeed_max_mps = 1.4\ngenerations = 2\npopulation = 3",
    );
    let c = ctx(dir.path(), "out", &p);
    let m = GaitTune::run(&p, &c).unwrap();
    for k in ["validation_score_start", "validation_score_best", "validation_score_mean", "validation_chosen"] {
        assert!(m.contains_key(k), "{k} missing: {m:?}");
    }
    assert_eq!(m["initial_score"], m["validation_score_start"]);
    assert!(m["final_score"] >= m["initial_score"], "{m:?}");
    let chosen = ["start", "best", "mean"][m["validation_chosen"] as usize];
    assert_eq!(m["final_score"], m[&format!("validation_score_{chosen}")]);
    let (gaits_out, history) = outputs(&c);
    assert_eq!(data::column_f64(&data::read_table(&history).unwrap(), "score", &history).unwrap().len(), 7);
    // The stage's objective, rebuilt: draws differ, and the validation draw re-scores the written gait.
    let start = GaitSet::builtin();
    let g = start.index("tall_step").unwrap();
    let mut obj = objective(&p, &start);
    let set = std::sync::Arc::new(start.clone());
    let seed = gaitlab::seed::derive_seed(2008, "gait_tune/tall_step/0");
    obj.courses = Some(gaitlab::sim::biped::tune::CourseSet {
        cfg: gaitlab::sim::biped::supervisor::CourseConfig { stairs: 2, ..Default::default() },
        start: gaitlab::stages::supervisor_eval::start_stance(&set, &obj.cfg).unwrap(),
        count: 3,
        seed: gaitlab::seed::derive_seed(seed, "courses"),
    });
    let cs = obj.courses.as_ref().unwrap();
    assert_ne!(cs.courses(1), cs.courses(2), "each draw must be new courses");
    let tuned = GaitSet::load(&gaits_out).unwrap();
    assert_eq!(obj.evaluate_on(&tuned.gaits[g], 3).score, m["final_score"]);
    assert_eq!(obj.evaluate_on(&start.gaits[g], 3).score, m["initial_score"]);
}

/// `start_from` adds a controller that is not in the file, as a copy of
/// another, at the end, and tunes it; the others are written unchanged. A
/// `start_from` that is not in the file is named in the error.
#[test]
fn a_new_controller_starts_as_a_copy_and_is_appended() {
    let dir = tempfile::tempdir().unwrap();
    let p = params(
        "controller = \"step_copy\"\nstart_from = \"high_step\"\nparameters = [\"dt\"]\nheights_m = [0.2]\n\
         distances_m = [0.8]\nstances_per_gait = 1\nown_stances = 1\nwarmup_s = 8.0\nsample_s = 6.0\nflat_s = 14.0\n\
         generations = 1\npopulation = 2",
    );
    let c = ctx(dir.path(), "out", &p);
    GaitTune::run(&p, &c).unwrap();
    let (gaits_out, history) = outputs(&c);
    let start = GaitSet::builtin();
    let tuned = GaitSet::load(&gaits_out).unwrap();
    let n = start.gaits.len();
    assert_eq!(tuned.gaits.len(), n + 1);
    assert_eq!(&tuned.gaits[..n], &start.gaits[..]);
    assert_eq!(tuned.gaits[n].name, "step_copy");
    let hs = &start.gaits[start.index("high_step").unwrap()];
    assert_eq!(tuned.gaits[n].state0, hs.state0, "only dt is tuned");
    let df = data::read_table(&history).unwrap();
    assert_eq!(data::column_f64(&df, "p_dt", &history).unwrap()[0], hs.dt, "evaluation 0 is the copy");

    let bad = params("controller = \"step_copy\"\nstart_from = \"hgh_step\"");
    let c = ctx(dir.path(), "bad", &bad);
    let e = GaitTune::run(&bad, &c).unwrap_err().to_string();
    assert!(e.contains("start_from") && e.contains("hgh_step"), "{e}");
    assert!(GaitTune::check(&GaitTuneParams { controller: "Tall Step".into(), ..bad }).is_err());
}

/// The same tuning with 1 and 2 threads writes the same bytes.
#[test]
fn gait_tune_outputs_do_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let p = params(
        "controller = \"walk\"\nparameters = [\"dt\", \"state0.swing_hip\", \"state1.cd\"]\nheights_m = [0.09]\n\
         distances_m = [0.5]\nstances_per_gait = 1\nown_stances = 1\nwarmup_s = 8.0\nsample_s = 6.0\nflat_s = 14.0\n\
         generations = 2\npopulation = 4",
    );
    let run = |threads: usize, out: &str| {
        let c = ctx(dir.path(), out, &p);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        let m = pool.install(|| GaitTune::run(&p, &c)).unwrap();
        let (g, h) = outputs(&c);
        (std::fs::read(g).unwrap(), std::fs::read(h).unwrap(), m["final_score"])
    };
    let one = run(1, "one");
    let two = run(2, "two");
    assert_eq!(one.0, two.0, "gait files differ");
    assert_eq!(one.1, two.1, "histories differ");
    assert_eq!(one.2, two.2);
}

#[test]
fn an_unknown_controller_names_the_stage_the_parameter_and_the_known_ones() {
    let dir = tempfile::tempdir().unwrap();
    let p = params("controller = \"run\"");
    let e = GaitTune::run(&p, &ctx(dir.path(), "out", &p)).unwrap_err().to_string();
    assert!(
        e.contains("stage `tune`")
            && e.contains("`controller`")
            && e.contains("`run`")
            && e.contains("walk, slow_walk, high_step"),
        "{e}"
    );
    let p = params("controller = \"walk\"\nstance_gaits = [\"hop\"]");
    let e = GaitTune::run(&p, &ctx(dir.path(), "out", &p)).unwrap_err().to_string();
    assert!(e.contains("`stance_gaits`") && e.contains("`hop`"), "{e}");
}

/// Every pipeline file in `pipelines/` validates and plans its report;
/// `tune.toml` and `tune_smoke.toml` plan source → four gait_tune stages →
/// report.
#[test]
fn the_pipeline_files_are_valid() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let expected = [
        ("tune", &["tune_high_step", "tune_walk", "tune_slow_walk", "tune_tall_step", "report"][..]),
        ("tune_smoke", &["tune_high_step", "tune_walk", "tune_slow_walk", "tune_tall_step", "report"][..]),
        ("tune_robust", &["tune_tall_step_robust", "report"][..]),
    ];
    let mut names: Vec<String> = std::fs::read_dir(root.join("pipelines"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .filter(|p| std::fs::read_to_string(p).unwrap().contains("[stages."))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert!(names.len() >= 8 && names.iter().any(|n| n == "paper"), "{names:?}");
    for name in &names {
        let file = std::fs::read_to_string(root.join(format!("pipelines/{name}.toml"))).unwrap();
        let ws = common::Ws::new(&file);
        std::fs::write(ws.path("pipelines/gaits.toml"), gaitlab::sim::biped::gait::GAITS_TOML).unwrap();
        let out = ws.run(&["run", "all", "-p", "pipelines/p.toml", "--dry-run"]);
        let err = common::stderr(&out);
        assert!(out.status.success(), "{name}: {err}");
        let text = String::from_utf8_lossy(&out.stdout).to_string() + &err;
        let stages = expected.iter().find(|(n, _)| n == name).map_or(&["report"][..], |(_, s)| s);
        for stage in stages {
            assert!(text.contains(stage), "{name}: {stage} not planned:\n{text}");
        }
    }
}
