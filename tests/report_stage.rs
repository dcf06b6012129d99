//! The `report` stage end to end on a synthetic workspace that mimics every
//! upstream stage's documented outputs (gpc_train, gpc_cv, stairs_dataset,
//! split, supervisor_eval, policy_eval, gpr_grid, rl_train), run through the
//! stage registry with a hand-built context.
//!
//! Set `GAITLAB_REPORT_KEEP=/some/dir` to keep the generated report there
//! (for looking at the figures).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use gaitlab::data::{self, FileMeta, Table};
use gaitlab::pipeline::context::StageCtx;
use gaitlab::pipeline::state::Dirs;
use gaitlab::stages::params::RawParams;
use rand::{Rng, SeedableRng};

fn meta(params: serde_json::Value) -> FileMeta {
    FileMeta { params_json: params.to_string(), ..Default::default() }
}

fn write_json(path: &Path, v: &serde_json::Value) -> PathBuf {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, serde_json::to_vec_pretty(v).unwrap()).unwrap();
    path.to_path_buf()
}

/// Success of a controller at stair (d, h): the walk fails on tall stairs, high step on short distances.
fn succeeds(label: &str, d: f64, h: f64, noise: f64) -> bool {
    match label {
        "success_walk" => h + 0.01 * noise < 0.02 + 0.04 * d,
        "success_slow_walk" => h + 0.01 * noise < 0.03 + 0.03 * d,
        _ => d + 0.05 * noise > 0.25 + 2.0 * h,
    }
}

struct Workspace {
    dir: tempfile::TempDir,
    inputs: BTreeMap<String, Vec<PathBuf>>,
    stages: BTreeMap<String, Vec<String>>,
}

impl Workspace {
    fn wire(&mut self, input: &str, stage: &str, path: PathBuf) {
        self.inputs.entry(input.into()).or_default().push(path);
        self.stages.entry(input.into()).or_default().push(stage.into());
    }

    fn build() -> Workspace {
        let dir = tempfile::tempdir().unwrap();
        let mut ws = Workspace { dir, inputs: BTreeMap::new(), stages: BTreeMap::new() };
        let root = ws.dir.path().to_path_buf();
        let ds = |stage: &str, file: &str| root.join("datasets").join(stage).join(file);
        let labels = ["success_walk", "success_slow_walk", "success_high_step"];

        // stair dataset: 20 distances × 10 heights × 4 stances
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut d, mut h, mut noise) = (vec![], vec![], vec![]);
        for _s in 0..4 {
            for i in 0..20 {
                for j in 0..10 {
                    d.push(0.05 + 0.025 * i as f64);
                    h.push(0.005 * j as f64);
                    noise.push(rng.random::<f64>() - 0.5);
                }
            }
        }
        let n = d.len();
        let mut t = Table::new()
            .i64("meta_row", "", (0..n as i64).collect())
            .f64("stair_distance_m", "m", d.clone())
            .f64("stair_height_m", "m", h.clone());
        for l in labels {
            t = t.bool(l, (0..n).map(|r| succeeds(l, d[r], h[r], noise[r])).collect());
        }
        data::write_shards(&ds("stairs", "data"), &[t.clone()], &meta(serde_json::json!({}))).unwrap();
        ws.wire("stairs", "stairs", ds("stairs", "data"));

        // split: odd rows are the test set
        let test_rows: Vec<usize> = (0..n).filter(|r| r % 2 == 1).collect();
        let test = Table::new().f64("stair_distance_m", "m", test_rows.iter().map(|&r| d[r]).collect()).f64(
            "stair_height_m",
            "m",
            test_rows.iter().map(|&r| h[r]).collect(),
        );
        data::write_parquet(&ds("split", "test.parquet"), &test, &meta(serde_json::json!({}))).unwrap();
        ws.wire("test_data", "split", ds("split", "test.parquet"));

        // classifiers: probability from a smooth version of the truth, sharper for EP
        for (li, l) in labels.iter().enumerate() {
            for (mi, m) in ["ep", "laplace"].iter().enumerate() {
                let stage = format!("gpc@{l},{m}");
                let sharp = if mi == 0 { 60.0 } else { 35.0 };
                let prob: Vec<f64> = test_rows
                    .iter()
                    .map(|&r| {
                        let margin = match *l {
                            "success_walk" => 0.02 + 0.04 * d[r] - h[r],
                            "success_slow_walk" => 0.03 + 0.03 * d[r] - h[r],
                            _ => (d[r] - 0.25 - 2.0 * h[r]) / 5.0,
                        };
                        1.0 / (1.0 + (-sharp * 10.0 * margin).exp())
                    })
                    .collect();
                let y: Vec<f64> =
                    test_rows.iter().map(|&r| if succeeds(l, d[r], h[r], noise[r]) { 1.0 } else { -1.0 }).collect();
                let k = test_rows.len();
                let p = Table::new()
                    .i64("row", "", (0..k as i64).collect())
                    .str("split", vec!["test".into(); k])
                    .f64("label", "", y)
                    .f64("latent_mean", "1", vec![0.0; k])
                    .f64("latent_variance", "1", vec![1.0; k])
                    .f64("probability", "1", prob);
                data::write_parquet(
                    &ds(&stage, "predictions.parquet"),
                    &p,
                    &meta(serde_json::json!({"label": l, "method": m})),
                )
                .unwrap();
                ws.wire("predictions", &stage, ds(&stage, "predictions.parquet"));
                let acc = 0.9 - 0.05 * li as f64 - 0.01 * mi as f64;
                let mp = write_json(
                    &ds(&stage, "metrics.json"),
                    &serde_json::json!({
                        "lml": -250.5 - li as f64, "length_scale": 0.8, "signal_variance": 3.0,
                        "train_accuracy": acc + 0.03, "test_accuracy": acc, "test_info_bits": 0.5,
                        "test_brier": 0.08, "fit_seconds": 1.25, "evaluations": 20, "train_rows": 400, "test_rows": 400
                    }),
                );
                ws.wire("metrics", &stage, mp);
                // engine state, for the run facts
                let st = serde_json::json!({
                    "fingerprint": format!("{:032x}", li * 2 + mi + 1), "kind": "gpc_train", "version": 1,
                    "params": {"label": l, "method": m}, "seed": 1, "inputs": {}, "outputs": {}, "metrics": {},
                    "seconds": 2.5 + li as f64, "finished_at": "2026-12-14T20:00:00Z"
                });
                write_json(&Dirs::new(&root).state_file("demo", &stage), &st);
            }
        }
        let cvp = write_json(
            &ds("cv@success_walk,ep", "metrics.json"),
            &serde_json::json!({"cv_accuracy_mean": 0.91, "cv_accuracy_std": 0.02}),
        );
        ws.wire("metrics", "cv@success_walk,ep", cvp);

        // supervisor: courses table and metrics
        let policies = ["walk", "slow_walk", "high_step", "ep", "laplace", "oracle"];
        let (mut pol, mut climbed, mut done, mut fell) = (vec![], vec![], vec![], vec![]);
        for (pi, p) in policies.iter().enumerate() {
            for c in 0..10 {
                pol.push(p.to_string());
                let ok = c < 2 + pi;
                climbed.push(if ok { 5 } else { c % 5 } as i64);
                done.push(ok);
                fell.push(!ok);
            }
        }
        let courses = Table::new()
            .i64("meta_course", "", (0..60).collect())
            .str("policy", pol)
            .i64("stairs_climbed", "stairs", climbed)
            .bool("completed", done)
            .bool("fell", fell);
        data::write_parquet(&ds("supervisor", "courses.parquet"), &courses, &meta(serde_json::json!({}))).unwrap();
        ws.wire("supervisor", "supervisor", ds("supervisor", "courses.parquet"));

        // stepping: iterations 0 and 1 (sections + metrics), a GP grid; walking: an RL curve
        for it in [0i64, 1] {
            let stage = format!("eval@stepping,{it}");
            let (mut seed, mut k, mut v) = (vec![], vec![], vec![]);
            for s in 0..5 {
                for kk in 1..=40 {
                    seed.push(s);
                    k.push(kk);
                    let amp = if it == 0 { 1.5 } else { 0.2 };
                    v.push(3.0 + amp * ((kk as f64) * 0.7 + s as f64).sin());
                }
            }
            let t = Table::new().i64("seed", "", seed).i64("k", "", k).f64("roll_deg", "deg", v);
            data::write_parquet(
                &ds(&stage, "sections.parquet"),
                &t,
                &meta(serde_json::json!({"task": "stepping", "iteration": it})),
            )
            .unwrap();
            ws.wire("stepping", &stage, ds(&stage, "sections.parquet"));
            let mp = write_json(
                &ds(&stage, "metrics.json"),
                &serde_json::json!({"mean_abs_roll_error_deg": if it == 0 { 0.9 } else { 0.15 }, "mean_abs_roll_error_deg_std": 0.03, "falls": 0, "missed_sways": 0, "iteration": it}),
            );
            ws.wire("stepping", &stage, mp);
        }
        let (mut gx, mut gy, mut gm) = (vec![], vec![], vec![]);
        for i in 0..21 {
            for j in 0..21 {
                let (x, y) = (-0.1 + 0.01 * i as f64, -0.1 + 0.005 * j as f64);
                gx.push(x);
                gy.push(y);
                gm.push(0.9 * x - 0.5 * y + 2.0 * x * y);
            }
        }
        let g = Table::new().f64("roll_rad", "", gx).f64("u_rad", "", gy).f64("mean", "", gm).f64(
            "std",
            "",
            vec![0.01; 441],
        );
        data::write_parquet(&ds("grid", "grid.parquet"), &g, &meta(serde_json::json!({"target": "next_roll_rad"})))
            .unwrap();
        ws.wire("stepping", "grid", ds("grid", "grid.parquet"));
        let c = Table::new().i64("episode", "", (0..200).collect()).f64(
            "return",
            "1",
            (0..200).map(|e| -(1.0 - e as f64 / 200.0)).collect(),
        );
        data::write_parquet(&ds("rl", "curve.parquet"), &c, &meta(serde_json::json!({}))).unwrap();
        ws.wire("walking", "rl", ds("rl", "curve.parquet"));
        ws
    }

    /// Runs the report stage into `out/` under the workspace; returns (README, figures by name).
    fn run(&self, out: &str, params: &[(&str, toml::Value)]) -> (String, BTreeMap<String, Vec<u8>>) {
        let kind = gaitlab::stages::find("report").expect("report is registered");
        let mut raw = RawParams::new();
        for (k, v) in params {
            raw.insert(k.to_string(), v.clone());
        }
        let bound = kind.bind(&raw).unwrap();
        let root = self.dir.path().join(out);
        std::fs::create_dir_all(root.join("figures")).unwrap();
        let ctx = StageCtx {
            stage: "report".into(),
            kind: "report",
            version: kind.version(),
            seed: 1,
            pipeline: "demo".into(),
            workspace: self.dir.path().to_path_buf(),
            fingerprint: "f".into(),
            params_json: bound.json.clone(),
            inputs: self.inputs.clone(),
            input_stages: self.stages.clone(),
            outputs: BTreeMap::from([
                ("readme".to_string(), root.join("README.md")),
                ("figures".to_string(), root.join("figures")),
            ]),
            show_progress: false,
        };
        let m = kind.run(&bound, &ctx).unwrap();
        let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
        let mut figs = BTreeMap::new();
        for e in std::fs::read_dir(root.join("figures")).unwrap() {
            let p = e.unwrap().path();
            figs.insert(p.file_name().unwrap().to_string_lossy().to_string(), std::fs::read(&p).unwrap());
        }
        assert_eq!(m["figures"] as usize + 1, figs.len(), "every figure written, plus the index");
        if let Ok(keep) = std::env::var("GAITLAB_REPORT_KEEP") {
            let k = PathBuf::from(keep).join(out);
            std::fs::create_dir_all(k.join("figures")).unwrap();
            std::fs::write(k.join("README.md"), &readme).unwrap();
            for (f, b) in &figs {
                std::fs::write(k.join("figures").join(f), b).unwrap();
            }
        }
        (readme, figs)
    }
}

/// Tags balance and nest, one root: enough for plotters' SVG.
fn well_formed(s: &str) -> bool {
    let mut stack: Vec<&str> = vec![];
    let mut roots = 0;
    for part in s.split('<').skip(1) {
        let Some((tag, _)) = part.split_once('>') else { return false };
        if tag.starts_with('?') || tag.starts_with('!') {
            continue;
        }
        if let Some(name) = tag.strip_prefix('/') {
            if stack.pop() != Some(name.trim()) {
                return false;
            }
        } else {
            if stack.is_empty() {
                roots += 1;
            }
            if !tag.ends_with('/') {
                stack.push(tag.split_whitespace().next().unwrap_or(""));
            }
        }
    }
    stack.is_empty() && roots == 1
}

fn before_run_facts(readme: &str) -> &str {
    &readme[..readme.find("## Run facts").expect("run facts section")]
}

#[test]
fn every_section_appears_with_tables_from_its_inputs() {
    let ws = Workspace::build();
    let (readme, figs) = ws.run("out", &[]);
    for h in [
        "# Results: demo",
        "## Classifiers (seed 001 Table 1)",
        "## Stair dataset",
        "## Calibration (test set)",
        "## Supervisor",
        "## Stepping (seed 000 Figs. 12–13)",
        "## Walking (seed 000 Figs. 10–11)",
        "## Run facts",
    ] {
        assert!(readme.lines().any(|l| l == h), "missing {h}\n{readme}");
    }
    let lines: Vec<&str> = readme.lines().collect();
    // Table 1 rows, exactly, from the metrics and the seed
    assert!(lines.contains(&"| walk | seed 001 | 0.9640 | 0.9353 | 0.9560 | 0.9321 |"));
    assert!(lines.contains(&"| walk | this run | 0.9300 | 0.9000 | 0.9200 | 0.8900 |"));
    assert!(lines.contains(&"| slow walk | this run | 0.8800 | 0.8500 | 0.8700 | 0.8400 |"));
    assert!(lines.contains(&"| high step | this run | 0.8300 | 0.8000 | 0.8200 | 0.7900 |"));
    assert!(lines.contains(
        &"| walk | EP | `gpc` | 400 | 400 | -250.50 | 0.500 | 0.0800 | 0.800 | 3.000 | 20 | 0.9100 ± 0.0200 |"
    ));
    // supervisor: the courses table, in the policies' order (walk: 2 × 5 + (2+3+4+0+1+2+3+4) = 29 stairs over 10
    // courses; 2 of 10 completed: Wilson [0.057, 0.510])
    let i = lines.iter().position(|l| l.starts_with("| policy | courses |")).unwrap();
    assert_eq!(lines[i + 2], "| walk | 10 | 0.200 [0.057, 0.510] | — | 2.90 [1.71, 4.09] | 8 |");
    assert_eq!(lines[i + 7], "| oracle | 10 | 0.700 [0.397, 0.892] | — | 4.40 [3.63, 5.17] | 3 |");
    // the stepping study table (stages without policy_kind: iteration 1 is the GP learner) and the seed's 0.12°
    assert!(lines.contains(&"| actor-critic on the GP model | 1 | 0 | — | 1 learner seed | — | 0.150 |"), "{readme}");
    assert!(readme.contains("Seed 000 reports 0.12° after one iteration"));
    // run facts: wall time and fingerprint from the state files, timings from the metrics
    assert!(
        lines.contains(&"| `gpc@success_walk,ep` | gpc_train | 2.50 | `0000000000000000` | 2026-12-14T20:00:00Z |"),
        "{readme}"
    );
    assert!(lines.contains(&"| `gpc@success_walk,ep` | `fit_seconds` | 1.25 |"));
    assert!(!before_run_facts(&readme).contains("1.25"), "timings only in the run facts");
    let names: Vec<&str> = figs.keys().map(|s| s.as_str()).collect();
    assert_eq!(
        names,
        [
            "README.md",
            "calibration_high_step.svg",
            "calibration_slow_walk.svg",
            "calibration_walk.svg",
            "stairs_high_step.svg",
            "stairs_slow_walk.svg",
            "stairs_walk.svg",
            "stepping_gp_surface.svg",
            "stepping_per_step.svg",
            "supervisor_completion.svg",
            "supervisor_stairs.svg",
            "walking_rl_curve.svg",
        ]
    );
    for (f, b) in &figs {
        if f.ends_with(".svg") {
            let s = std::str::from_utf8(b).unwrap();
            assert!(well_formed(s), "{f} is not well-formed XML");
            assert!(readme.contains(&format!("(figures/{f})")), "{f} linked from the README");
        }
    }
    // the per-step figure: two iterations × 40 sections, two bands
    let per_step = std::str::from_utf8(&figs["stepping_per_step.svg"]).unwrap();
    assert_eq!(per_step.matches("<polygon").count(), 2);
    assert_eq!(per_step.matches("<circle").count(), 80);
    // the walk boundary figure carries both classifiers' boundaries
    let walk = std::str::from_utf8(&figs["stairs_walk.svg"]).unwrap();
    assert!(walk.contains("EP p = 0.5") && walk.contains("Laplace p = 0.5") && walk.contains("data: 50 % success"));
}

#[test]
fn same_inputs_give_the_same_bytes_except_run_facts() {
    let ws = Workspace::build();
    let (a, fa) = ws.run("a", &[]);
    let (b, fb) = ws.run("b", &[]);
    assert_eq!(before_run_facts(&a), before_run_facts(&b));
    assert_eq!(fa, fb);
    // without run facts the README depends on the inputs only
    let (c, _) = ws.run("c", &[("run_facts", toml::Value::Boolean(false))]);
    assert_eq!(c, before_run_facts(&a));
    // run facts see the state: changing a recorded wall time changes only that section
    let p = Dirs::new(ws.dir.path()).state_file("demo", "gpc@success_walk,ep");
    let mut st: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    st["seconds"] = serde_json::json!(99.0);
    std::fs::write(&p, serde_json::to_vec(&st).unwrap()).unwrap();
    let (d, fd) = ws.run("d", &[]);
    assert_eq!(before_run_facts(&d), before_run_facts(&a));
    assert_eq!(fd, fa);
    assert!(d.contains("| gpc_train | 99.00 |"));
}

#[test]
fn bad_params_and_inputs_are_named() {
    let kind = gaitlab::stages::find("report").unwrap();
    let mut raw = RawParams::new();
    raw.insert("calibration_bins".into(), toml::Value::Integer(1));
    let e = kind.bind(&raw).err().unwrap();
    assert_eq!(e.key.as_deref(), Some("calibration_bins"));
    assert!(e.message.contains("expected at least 2"), "{}", e.message);

    let mut ws = Workspace::build();
    let stray = ws.dir.path().join("datasets/stairs/data");
    ws.wire("walking", "stairs_again", stray);
    let bound = kind.bind(&RawParams::new()).unwrap();
    let ctx = StageCtx {
        stage: "report".into(),
        kind: "report",
        version: 1,
        seed: 1,
        pipeline: "demo".into(),
        workspace: ws.dir.path().to_path_buf(),
        fingerprint: "f".into(),
        params_json: bound.json.clone(),
        inputs: ws.inputs.clone(),
        input_stages: ws.stages.clone(),
        outputs: BTreeMap::new(),
        show_progress: false,
    };
    let e = format!("{:#}", kind.run(&bound, &ctx).unwrap_err());
    assert!(e.contains("input `walking` from stage `stairs_again`: expected a policy_eval"), "{e}");
}
