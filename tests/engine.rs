//! The engine through the real binary, in temporary workspaces, with the
//! generic `synth`, `scale`, `sleep` and `source` kinds.

use std::process::{Command, Stdio};

mod common;
use common::{lines, status_of, stderr, Ws};

const CHAIN: &str = r#"
name = "t"
seed = 7

[stages.a]
kind = "synth"
params = { rows = 50 }

[stages.b]
kind = "scale"
inputs = { data = "a.data" }
params = { factor = 2.0 }

[stages.c]
kind = "synth"
params = { rows = 5, mean = 1.0 }
"#;

#[test]
fn second_run_is_cached_and_reports_recorded_metrics() {
    let ws = Ws::new(CHAIN);
    let first = ws.run_json(&["all"]);
    assert_eq!(["ran"; 3], ["a", "b", "c"].map(|s| status_of(&first, s)));
    let second = ws.run_json(&["all"]);
    assert_eq!(["cached"; 3], ["a", "b", "c"].map(|s| status_of(&second, s)));
    let a1 = first.iter().find(|l| l["stage"] == "a").unwrap();
    let a2 = second.iter().find(|l| l["stage"] == "a").unwrap();
    assert_eq!(a1["metrics"], a2["metrics"]);
    assert_eq!(a1["metrics"]["rows"], 50.0);
    assert_eq!(a1["fingerprint"], a2["fingerprint"]);
    assert_eq!(a1["outputs"]["data"], "datasets/a/data.parquet");
    let summary = second.last().unwrap();
    assert_eq!((summary["ran"].as_u64(), summary["cached"].as_u64()), (Some(0), Some(3)));
    assert!(summary["run_id"].as_str().is_some());
}

#[test]
fn set_invalidates_exactly_the_stage_and_its_downstream() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["all"]);
    let r = ws.run_json(&["all", "--set", "a.rows=20"]);
    assert_eq!(["ran", "ran", "cached"], ["a", "b", "c"].map(|s| status_of(&r, s)));
    let a = r.iter().find(|l| l["stage"] == "a").unwrap();
    assert_eq!(a["params"]["rows"], 20);
    let r = ws.run_json(&["all", "--set", "b.factor=3"]);
    assert_eq!(
        ["cached", "ran", "cached"],
        ["a", "b", "c"].map(|s| status_of(&r, s)),
        "a back to rows=50 from the run cache"
    );
    assert_eq!(r.iter().find(|l| l["stage"] == "a").unwrap()["restored"], true);
}

#[test]
fn run_cache_restores_earlier_outputs_without_recomputing() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["b", "--set", "a.rows=10"]);
    let h10 = std::fs::read(ws.path("datasets/b/data.parquet")).unwrap();
    ws.run_json(&["b", "--set", "a.rows=11"]);
    assert_ne!(h10, std::fs::read(ws.path("datasets/b/data.parquet")).unwrap());
    let third = ws.run_json(&["b", "--set", "a.rows=10"]);
    for s in ["a", "b"] {
        let l = third.iter().find(|l| l["stage"] == s).unwrap();
        assert_eq!((l["status"].as_str(), l["restored"].as_bool()), (Some("cached"), Some(true)), "{s}");
    }
    assert_eq!(h10, std::fs::read(ws.path("datasets/b/data.parquet")).unwrap());
    assert!(third.iter().all(|l| l["stage"] != "c"), "c was not asked for");
}

fn status_lines(ws: &Ws) -> String {
    let out = ws.run(&["status", "-p", "pipelines/p.toml"]);
    assert!(out.status.success(), "{}", stderr(&out));
    String::from_utf8_lossy(&out.stdout).to_string()
}

#[test]
fn status_names_the_first_reason() {
    let ws = Ws::new(CHAIN);
    assert_eq!(status_lines(&ws), "stale  a: never run\nstale  b: upstream stage `a` is stale\nstale  c: never run\n");
    ws.run_json(&["all"]);
    assert_eq!(status_lines(&ws), "fresh  a\nfresh  b\nfresh  c\n");
    ws.write_pipeline(&CHAIN.replace("factor = 2.0", "factor = 2.5"));
    assert_eq!(status_lines(&ws), "fresh  a\nstale  b: the parameter `factor` changed from 2.0 to 2.5\nfresh  c\n");
    ws.write_pipeline(CHAIN);
    std::fs::remove_file(ws.path("datasets/c/data.parquet")).unwrap();
    assert!(status_lines(&ws).contains("stale  c: output `data` is missing (datasets/c/data.parquet)\n"));
    // JSON form carries the typed reason.
    let out = ws.run(&["status", "-p", "pipelines/p.toml", "--json"]);
    let c = lines(&out).into_iter().find(|l| l["stage"] == "c").unwrap();
    assert_eq!(c["reason"]["reason"], "output_missing");
    assert_eq!(c["fresh"], false);
}

#[test]
fn modified_output_is_stale_and_rerun() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["all"]);
    let p = ws.path("datasets/a/data.parquet");
    let good = std::fs::read(&p).unwrap();
    // Replace with different bytes of the same length: caught by size or mtime.
    std::thread::sleep(std::time::Duration::from_millis(20));
    let mut bad = good.clone();
    bad[good.len() / 2] ^= 0xff;
    std::fs::write(&p, &bad).unwrap();
    assert!(status_lines(&ws).contains("stale  a: output `data` was modified (datasets/a/data.parquet)"));
    let r = ws.run_json(&["all"]);
    assert_eq!(status_of(&r, "a"), "ran", "the damaged cache copy must not be restored");
    assert_eq!(std::fs::read(&p).unwrap(), good, "same seed, same bytes");
    assert_eq!(status_of(&r, "b"), "cached", "same content hash: downstream stays fresh");
}

#[test]
fn verify_rehashes_even_when_stamps_match() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["all"]);
    let p = ws.path("datasets/c/data.parquet");
    let meta = std::fs::metadata(&p).unwrap();
    let mut bytes = std::fs::read(&p).unwrap();
    bytes[10] ^= 1;
    std::fs::write(&p, &bytes).unwrap();
    // Put the old mtime back so only the content differs.
    let f = std::fs::File::options().write(true).open(&p).unwrap();
    f.set_modified(meta.modified().unwrap()).unwrap();
    drop(f);
    assert!(status_lines(&ws).contains("fresh  c"));
    let out = ws.run(&["status", "-p", "pipelines/p.toml", "--verify"]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("stale  c: output `data` was modified"));
}

#[test]
fn source_file_edit_makes_downstream_stale() {
    let ws = Ws::new(
        r#"
name = "t"
seed = 1
[stages.mine]
kind = "source"
params = { path = "external/table.parquet" }
[stages.b]
kind = "scale"
inputs = { data = "mine.data" }
params = { column = "x", factor = 3.0 }
"#,
    );
    // Make the external table with the synth kind in another pipeline.
    std::fs::write(
        ws.path("pipelines/make.toml"),
        "name = \"m\"\nseed = 1\n[stages.s]\nkind = \"synth\"\noutputs = { data = \"external/table.parquet\" }\n",
    )
    .unwrap();
    assert!(ws.run(&["run", "all", "-p", "pipelines/make.toml"]).status.success());
    let r = ws.run_json(&["all"]);
    assert_eq!(["ran", "ran"], ["mine", "b"].map(|s| status_of(&r, s)));
    std::fs::write(
        ws.path("pipelines/make.toml"),
        "name = \"m\"\nseed = 2\n[stages.s]\nkind = \"synth\"\noutputs = { data = \"external/table.parquet\" }\n",
    )
    .unwrap();
    assert!(ws.run(&["run", "all", "-p", "pipelines/make.toml"]).status.success());
    assert!(status_lines(&ws).starts_with("stale  mine: source file changed (external/table.parquet)\n"));
    let r = ws.run_json(&["all"]);
    assert_eq!(["ran", "ran"], ["mine", "b"].map(|s| status_of(&r, s)));
}

const SLOW: &str = r#"
name = "t"
seed = 3
[stages.slow]
kind = "sleep"
params = { seconds = 4.0, bytes = 40000000 }
"#;

#[test]
fn kill_9_mid_stage_leaves_nothing_taken_as_valid() {
    let ws = Ws::new(SLOW);
    // First a complete run with other params, so there are previous outputs to keep.
    ws.run_json(&["all", "--set", "slow.seconds=0.1", "--set", "slow.bytes=1000"]);
    let before = std::fs::read(ws.path("datasets/slow/out.bin")).unwrap();
    let mut child =
        ws.cmd(&["run", "all", "-p", "pipelines/p.toml"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert_eq!(std::fs::read(ws.path("datasets/slow/out.bin")).unwrap(), before, "previous outputs intact");
    let st = status_lines(&ws);
    assert!(st.starts_with("stale  slow: the parameter `seconds` changed from 0.1 to 4.0"), "{st}");
    let r = ws.run_json(&["all", "--set", "slow.seconds=0.2"]);
    assert_eq!(status_of(&r, "slow"), "ran");
    assert_eq!(std::fs::metadata(ws.path("datasets/slow/out.bin")).unwrap().len(), 40_000_000);
    assert!(!ws.path(".pipeline/tmp").exists(), "temporary files cleaned up");
}

#[test]
fn a_second_run_is_refused_at_once() {
    let ws = Ws::new(SLOW);
    let mut child =
        ws.cmd(&["run", "all", "-p", "pipelines/p.toml"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    // Wait until the first run holds the lock (it writes its pid into the lock file).
    for _ in 0..100 {
        if std::fs::read_to_string(ws.path(".pipeline/lock")).map(|s| !s.is_empty()).unwrap_or(false) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml"]);
    let pid = child.id();
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert_eq!(stderr(&out), format!("error: another run is in progress (pid {pid}); wait for it or stop it first\n"));
}

#[test]
fn a_failing_stage_keeps_old_outputs_and_skips_downstream() {
    let ws = Ws::new(
        r#"
name = "t"
seed = 3
[stages.s]
kind = "sleep"
params = { seconds = 0.0, bytes = 10 }
[stages.after]
kind = "sleep"
inputs = { after = ["s.out"] }
params = { seconds = 0.0 }
"#,
    );
    ws.run_json(&["all"]);
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml", "--json", "--set", "s.fail=true"]);
    assert_eq!(out.status.code(), Some(1));
    let l = lines(&out);
    assert_eq!(status_of(&l, "s"), "failed");
    assert_eq!(status_of(&l, "after"), "skipped");
    assert!(l[0]["error"].as_str().unwrap().contains("failed on purpose"));
    assert_eq!(std::fs::metadata(ws.path("datasets/s/out.bin")).unwrap().len(), 10);
    assert_eq!(status_lines(&ws), "fresh  s\nfresh  after\n", "the failed run changed no state");
}

#[test]
fn damaged_state_file_is_stale_with_a_warning() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["all"]);
    std::fs::write(ws.path(".pipeline/state/t/a.json"), "{ not json").unwrap();
    let out = ws.run(&["status", "-p", "pipelines/p.toml"]);
    assert!(out.status.success());
    assert!(stderr(&out).contains("warning: "), "{}", stderr(&out));
    assert!(String::from_utf8_lossy(&out.stdout).starts_with("stale  a: state file damaged"));
    let r = ws.run_json(&["all"]);
    assert_eq!(status_of(&r, "a"), "cached", "restored from the run cache");
}

#[test]
fn dry_run_writes_nothing() {
    let ws = Ws::new(CHAIN);
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml", "--dry-run"]);
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout),
        "would run  a: never run\nwould run  b: upstream stage `a` is stale\nwould run  c: never run\n"
    );
    assert!(!ws.path(".pipeline").exists());
    assert!(!ws.path("datasets").exists());
}

#[test]
fn matrix_expands_and_jobs_run_independent_stages() {
    let ws = Ws::new(
        r#"
name = "t"
seed = 3
[stages.gen]
kind = "synth"
matrix = { rows = [3, 4], mean = [0.0, 1.0] }
[stages.scaled]
kind = "scale"
inputs = { data = "gen.data" }
matrix = { rows = [3, 4] }
"#,
    );
    // `scaled` has no `rows` param: a matrix key must be a param.
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("stage `scaled@3` (scale): unknown parameter `rows`"), "{}", stderr(&out));
    ws.write_pipeline(
        r#"
name = "t"
seed = 3
[stages.gen]
kind = "synth"
matrix = { rows = [3, 4], mean = [0.0, 1.0] }
[stages.scaled]
kind = "scale"
inputs = { data = "gen@4,1.0.data" }
matrix = { factor = [2.0, 3.0] }
"#,
    );
    let r = ws.run_json(&["all", "--jobs", "2"]);
    let names: Vec<&str> = r.iter().filter_map(|l| l["stage"].as_str()).collect();
    for n in ["gen@3,0.0", "gen@3,1.0", "gen@4,0.0", "gen@4,1.0", "scaled@2.0", "scaled@3.0"] {
        assert!(names.contains(&n), "{n} in {names:?}");
    }
    assert!(ws.path("datasets/scaled@3.0/data.parquet").exists());
    let dag = ws.run(&["dag", "-p", "pipelines/p.toml"]);
    let text = String::from_utf8_lossy(&dag.stdout);
    assert!(text.starts_with("graph TD\n"));
    assert!(text.contains("s3 -->|data| s4") && text.contains("s3 -->|data| s5"), "{text}");
}

/// Runs `run all` on `toml` and returns stderr, asserting exit code 2 and that nothing was written.
fn invalid(toml: &str) -> String {
    let ws = Ws::new(toml);
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml"]);
    assert_eq!(out.status.code(), Some(2), "stderr: {}", stderr(&out));
    assert!(!ws.path(".pipeline").exists() && !ws.path("datasets").exists(), "nothing written");
    stderr(&out)
}

#[test]
fn invalid_files_name_file_line_column() {
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.a]\nkind = \"synth\"\nparams = { rows = }\n").lines().next().unwrap(),
        "error: pipelines/p.toml:5:19: invalid literal string, expected `'`"
    );
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.a]\nkind = \"snyth\"\n"),
        "error: pipelines/p.toml:4:8: unknown stage kind `snyth`, did you mean `synth`?\n   4 | kind = \"snyth\"\n     |        ^\n"
    );
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.a]\nkind = \"synth\"\nparams = { rowz = 3 }\n")
            .lines()
            .next()
            .unwrap(),
        "error: pipelines/p.toml:5:19: stage `a` (synth): unknown parameter `rowz`, did you mean `rows`?"
    );
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.a]\nkind = \"synth\"\nparams = { rows = \"many\" }\n").lines().next().unwrap(),
        "error: pipelines/p.toml:5:19: stage `a` (synth): invalid value \"many\" for parameter `rows`: expected a non-negative integer"
    );
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.b]\nkind = \"scale\"\n").lines().next().unwrap(),
        "error: pipelines/p.toml:4:8: stage `b` (scale): missing input `data` (a Parquet table)"
    );
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.b]\nkind = \"scale\"\ninputs = { data = \"nope.data\" }\n")
            .lines()
            .next()
            .unwrap(),
        "error: pipelines/p.toml:5:19: stage `b`: input `data` refers to unknown stage `nope`"
    );
    let cyc = invalid("name = \"t\"\nseed = 1\n[stages.a]\nkind = \"scale\"\ninputs = { data = \"b.data\" }\n[stages.b]\nkind = \"scale\"\ninputs = { data = \"a.data\" }\n");
    assert!(
        cyc.lines().next().unwrap().ends_with("cycle in the stage graph: a → b → a")
            || cyc.lines().next().unwrap().ends_with("cycle in the stage graph: b → a → b"),
        "{cyc}"
    );
    assert!(cyc.starts_with("error: pipelines/p.toml:"));
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.a]\nkind = \"synth\"\n[stages.b]\nkind = \"synth\"\noutputs = { data = \"datasets/a/data.parquet\" }\n").lines().next().unwrap(),
        "error: pipelines/p.toml:6:8: stage `b` writes `datasets/a/data.parquet`, which stage output `a.data` also writes (`datasets/a/data.parquet`)"
    );
    assert_eq!(
        invalid("name = \"t\"\nseed = 1\n[stages.a]\nkind = \"synth\"\nparms = { rows = 3 }\n").lines().next().unwrap(),
        "error: pipelines/p.toml:5:1: unknown field `parms`, expected one of `kind`, `foreach`, `params`, `inputs`, `matrix`, `outputs`, `resources`"
    );
}

#[test]
fn bad_set_overrides_are_rejected_before_running() {
    let ws = Ws::new(CHAIN);
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml", "--set", "a.rows=-1"]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(stderr(&out), "error: pipelines/p.toml: stage `a`: --set a.rows: invalid value -1 for parameter `rows`: expected a non-negative integer\n");
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml", "--set", "x.rows=1"]);
    assert_eq!(stderr(&out), "error: pipelines/p.toml: --set x.rows: no stage `x` in this pipeline\n");
    assert!(!ws.path(".pipeline").exists());
}

#[test]
fn runs_are_recorded_listed_diffed_and_exported() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["all"]);
    ws.run_json(&["all", "--set", "a.rows=20"]);
    let list = ws.run(&["runs", "list"]);
    assert_eq!(String::from_utf8_lossy(&list.stdout).lines().count(), 3, "header + 2 runs");
    let show = String::from_utf8_lossy(&ws.run(&["runs", "show", "latest"]).stdout).to_string();
    assert!(show.contains("overrides  a.rows=20"), "{show}");
    assert!(show.contains("rows = 20"));
    let diff = String::from_utf8_lossy(&ws.run(&["runs", "diff", "latest~1", "latest", "--md"]).stdout).to_string();
    assert!(diff.starts_with("|  | stage | name |"), "{diff}");
    assert!(diff.contains("| param | a | rows | 50 | 20 |"), "{diff}");
    assert!(diff.contains("| metric | a | rows | 50 | 20 | -30 |"), "{diff}");
    let out = ws.run(&["runs", "export", "metrics.parquet"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(ws.path("metrics.parquet").exists());
    let rec: serde_json::Value =
        serde_json::from_str(&String::from_utf8_lossy(&ws.run(&["runs", "show", "latest", "--json"]).stdout)).unwrap();
    assert_eq!(rec["overrides"][0]["key"], "rows");
    assert!(rec["threads"].as_u64().unwrap() >= 1);
    assert_eq!(rec["stages"].as_array().unwrap().len(), 3);
}

#[test]
fn stages_lists_every_kind_with_parameter_docs() {
    let out = Command::new(env!("CARGO_BIN_EXE_pipeline")).arg("stages").output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("synth (version 1): a seeded random table"));
    assert!(text.contains("  param  rows                   usize = 100 [rows]: Number of rows."), "{text}");
    assert!(text.contains("  param  path                   String = (required): Path of the file or folder"));
}

#[test]
fn identical_stages_under_two_names_compute_once_even_with_jobs() {
    let ws = Ws::new("name = \"t\"\nseed = 1\n[stages.x]\nkind = \"synth\"\n[stages.y]\nkind = \"synth\"\n");
    let r = ws.run_json(&["all", "--jobs", "2"]);
    let mut st = [status_of(&r, "x"), status_of(&r, "y")];
    st.sort();
    assert_eq!(st, ["cached", "ran"], "the second is restored from the run cache");
    assert_eq!(
        std::fs::read(ws.path("datasets/x/data.parquet")).unwrap(),
        std::fs::read(ws.path("datasets/y/data.parquet")).unwrap()
    );
}

#[test]
fn force_reruns_only_the_named_stage() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["all"]);
    let r = ws.run_json(&["b", "--force"]);
    assert_eq!(["cached", "ran"], ["a", "b"].map(|s| status_of(&r, s)));
    assert_eq!(r.iter().find(|l| l["stage"] == "b").unwrap()["reason"]["reason"], "forced");
}

#[test]
fn input_changed_names_the_upstream_that_changed() {
    let ws = Ws::new(
        "name = \"t\"\nseed = 1\n[stages.x]\nkind = \"synth\"\n[stages.y]\nkind = \"synth\"\nparams = { rows = 7 }\n[stages.z]\nkind = \"sleep\"\ninputs = { after = [\"x.data\", \"y.data\"] }\nparams = { seconds = 0.0 }\n",
    );
    ws.run_json(&["all"]);
    let text = std::fs::read_to_string(ws.path("pipelines/p.toml")).unwrap();
    ws.write_pipeline(&text.replace("rows = 7", "rows = 8"));
    ws.run_json(&["y"]);
    assert!(status_lines(&ws).contains("stale  z: input `after` changed (from `y`)"), "{}", status_lines(&ws));
}

fn git(ws: &Ws, args: &[&str]) {
    let out = Command::new("git")
        .current_dir(ws.dir.path())
        .args(["-c", "user.name=t", "-c", "user.email=t@t", "-c", "commit.gpgsign=false"])
        .args(args)
        .output()
        .expect("git");
    assert!(out.status.success(), "git {args:?}: {}", stderr(&out));
}

/// Issue 10: Parquet files carry the commit, and metrics carry wall times; neither
/// may make a rerun with equal data invalidate its downstream.
#[test]
fn equal_data_after_a_commit_does_not_rerun_downstream() {
    let ws = Ws::new(
        "name = \"t\"\nseed = 3\n[stages.a]\nkind = \"synth\"\n[stages.b]\nkind = \"scale\"\ninputs = { data = \"a.data\" }\n\
         [stages.s]\nkind = \"sleep\"\nparams = { seconds = 0.05 }\n[stages.m]\nkind = \"sleep\"\ninputs = { after = [\"s.metrics\"] }\nparams = { seconds = 0.0 }\n",
    );
    git(&ws, &["init", "-q"]);
    git(&ws, &["add", "pipelines"]);
    git(&ws, &["commit", "-q", "-m", "one"]);
    ws.run_json(&["all"]);
    let before = std::fs::read(ws.path("datasets/a/data.parquet")).unwrap();
    let metrics_before = std::fs::read(ws.path("datasets/s/metrics.json")).unwrap();
    std::fs::write(ws.path("notes.txt"), "x").unwrap();
    git(&ws, &["add", "notes.txt"]);
    git(&ws, &["commit", "-q", "-m", "two"]);
    let r = ws.run_json(&["a", "s", "--force"]);
    assert_eq!(["ran", "ran"], ["a", "s"].map(|s| status_of(&r, s)));
    let after = std::fs::read(ws.path("datasets/a/data.parquet")).unwrap();
    assert_ne!(before, after, "the file records the new commit, so its bytes differ");
    assert_ne!(metrics_before, std::fs::read(ws.path("datasets/s/metrics.json")).unwrap(), "wall time differs");
    let st = status_lines(&ws);
    assert!(st.contains("fresh  b") && st.contains("fresh  m"), "{st}");
    let r = ws.run_json(&["all"]);
    assert_eq!(["cached", "cached"], ["b", "m"].map(|s| status_of(&r, s)));
    // A real change of the data still propagates.
    let r = ws.run_json(&["all", "--set", "a.rows=11"]);
    assert_eq!(["ran", "ran", "cached"], ["a", "b", "m"].map(|s| status_of(&r, s)));
    let b = r.iter().find(|l| l["stage"] == "b").unwrap();
    assert_eq!((b["reason"]["reason"].as_str(), b["reason"]["upstream"].as_str()), (Some("input_changed"), Some("a")));
}

#[test]
fn any_number_of_sources_may_name_the_same_file() {
    let ws = Ws::new(
        "name = \"t\"\nseed = 1\n[stages.a]\nkind = \"synth\"\n[stages.s1]\nkind = \"source\"\nparams = { path = \"mine.parquet\" }\n\
         [stages.s2]\nkind = \"source\"\nparams = { path = \"mine.parquet\" }\n[stages.b]\nkind = \"scale\"\ninputs = { data = \"s2.data\" }\n",
    );
    ws.run_json(&["a"]);
    std::fs::copy(ws.path("datasets/a/data.parquet"), ws.path("mine.parquet")).unwrap();
    let r = ws.run_json(&["all"]);
    assert_eq!(["ran", "ran", "ran"], ["s1", "s2", "b"].map(|s| status_of(&r, s)));
    // A stage may still not write a file a source reads.
    let bad = invalid(
        "name = \"t\"\nseed = 1\n[stages.s]\nkind = \"source\"\nparams = { path = \"datasets/a/data.parquet\" }\n[stages.a]\nkind = \"synth\"\n",
    );
    assert!(
        bad.contains("stage `s` reads as a source `datasets/a/data.parquet`, which stage output `a.data` also writes"),
        "{bad}"
    );
}

#[test]
fn status_shows_the_stage_a_run_is_working_on() {
    let ws = Ws::new(SLOW);
    let mut child =
        ws.cmd(&["run", "all", "-p", "pipelines/p.toml"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let mut seen = String::new();
    for _ in 0..100 {
        seen = status_lines(&ws);
        if seen.contains("running slow") {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(seen.starts_with("running slow: for "), "{seen}");
    assert!(seen.contains(&format!(" s (run pid {})", child.id())), "{seen}");
    // With the run gone, the leftover record is ignored.
    assert!(status_lines(&ws).starts_with("stale  slow: never run"), "{}", status_lines(&ws));
}

#[test]
fn unknown_targets_and_no_op_runs_are_not_listed_as_experiments() {
    let ws = Ws::new(CHAIN);
    let out = ws.run(&["run", "bb", "-p", "pipelines/p.toml"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr(&out).contains("no stage `bb` in pipelines/p.toml, did you mean `b`?"), "{}", stderr(&out));
    assert!(!ws.path(".pipeline/runs").exists(), "a refused run is not recorded");
    ws.run_json(&["all"]);
    ws.run_json(&["all"]); // everything cached
    let list = String::from_utf8_lossy(&ws.run(&["runs", "list"]).stdout).to_string();
    assert_eq!(list.lines().count(), 3, "header, one experiment, the hidden note: {list}");
    assert!(list.ends_with("(1 runs with nothing to do are hidden; --all shows them)\n"), "{list}");
    let all = String::from_utf8_lossy(&ws.run(&["runs", "list", "--all"]).stdout).to_string();
    assert_eq!(all.lines().count(), 3, "header + 2 runs: {all}");
    // A run of one stage compared with a run of all: only the shared stage is compared.
    ws.run_json(&["b", "--force"]);
    let diff = String::from_utf8_lossy(&ws.run(&["runs", "diff", "latest~1", "latest"]).stdout).to_string();
    assert!(diff.contains("have the same parameters and metrics"), "{diff}");
    assert!(diff.contains("(1 stages only in"), "{diff}");
}

#[test]
fn gc_keeps_what_the_state_needs_and_removes_the_rest() {
    let ws = Ws::new(CHAIN);
    ws.run_json(&["all"]);
    ws.run_json(&["all", "--set", "a.rows=20"]);
    let entries = || std::fs::read_dir(ws.path(".pipeline/cache")).unwrap().count();
    assert_eq!(entries(), 5, "a, b, c and the rows = 20 versions of a and b");
    let dry = ws.run(&["gc", "--dry-run", "--keep-runs", "0"]);
    assert!(dry.status.success(), "{}", stderr(&dry));
    let text = String::from_utf8_lossy(&dry.stdout).to_string();
    assert!(text.contains("would remove 2 of 5 cache entries"), "{text}");
    assert_eq!(entries(), 5, "a dry run removes nothing");
    let kept = String::from_utf8_lossy(&ws.run(&["gc", "--dry-run"]).stdout).to_string();
    assert!(kept.contains("would remove 0 of 5"), "the last runs' entries are kept by default: {kept}");
    let out = ws.run(&["gc", "--keep-runs", "0"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(entries(), 3);
    let r = ws.run_json(&["all", "--verify", "--set", "a.rows=20"]);
    assert_eq!(["cached"; 3], ["a", "b", "c"].map(|s| status_of(&r, s)), "the current state is intact");
    let r = ws.run_json(&["all"]);
    assert_eq!(r.iter().find(|l| l["stage"] == "a").unwrap()["restored"], serde_json::Value::Null, "recomputed");
    assert_eq!(status_of(&r, "a"), "ran");
}

/// Issue 11: a chain written once with `foreach` is the same as written by hand.
#[test]
fn foreach_stamps_out_a_chain_with_offsets_and_ranges() {
    let ws = Ws::new(
        "name = \"t\"\nseed = 1\n\
         [stages.\"d{i}\"]\nkind = \"synth\"\nforeach = { i = [1, 2, 3] }\nparams = { rows = \"{i}\" }\n\
         [stages.\"acc{i}\"]\nkind = \"sleep\"\nforeach = { i = [2, 3] }\ninputs = { after = [\"d{1..i}.data\", \"acc{i-1}.out\"] }\nparams = { seconds = 0.0 }\n\
         [stages.acc1]\nkind = \"sleep\"\nparams = { seconds = 0.0 }\n",
    );
    let r = ws.run_json(&["all"]);
    let mut names: Vec<&str> = r.iter().filter_map(|l| l["stage"].as_str()).collect();
    names.sort();
    assert_eq!(names, ["acc1", "acc2", "acc3", "d1", "d2", "d3"]);
    assert_eq!(common::line(&r, "d3")["metrics"]["rows"], 3.0, "a whole-string {{i}} is the number");
    // The edges of the expansion, from the Mermaid graph: `sN["name<br/>…` and `sA -->|…| sB`.
    let dag = String::from_utf8_lossy(&ws.run(&["dag", "-p", "pipelines/p.toml"]).stdout).to_string();
    let name = |id: &str| {
        dag.lines()
            .find_map(|l| {
                l.trim().strip_prefix(&format!("{id}[\"")).map(|r| r.split("<br/>").next().unwrap().to_string())
            })
            .unwrap()
    };
    let mut edges: Vec<(String, String)> = dag
        .lines()
        .filter(|l| l.contains("-->"))
        .map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            (name(t[0]), name(t[2]))
        })
        .collect();
    edges.sort();
    let want = [
        ("acc1", "acc2"),
        ("acc2", "acc3"),
        ("d1", "acc2"),
        ("d1", "acc3"),
        ("d2", "acc2"),
        ("d2", "acc3"),
        ("d3", "acc3"),
    ];
    assert_eq!(edges, want.map(|(a, b)| (a.to_string(), b.to_string())), "{dag}");
    let bad = invalid("name = \"t\"\nseed = 1\n[stages.\"x{i}\"]\nkind = \"scale\"\nforeach = { i = [1] }\ninputs = { data = \"y{j}.data\" }\n");
    assert!(
        bad.starts_with(
            "error: pipelines/p.toml:6:19: stage `x{i}`: `{j}`: `j` is not a loop variable of this stage (foreach: i)"
        ),
        "{bad}"
    );
    let bad = invalid("name = \"t\"\nseed = 1\n[stages.x]\nkind = \"synth\"\nforeach = { i = [1, 2] }\n");
    assert!(bad.contains("stage `x` loops over `i`, so its name must use it (e.g. \"x{i}\")"), "{bad}");
}

/// Regression: `--jobs 2` ran one stage at a time (the capacity check counted
/// each launch twice).
#[test]
fn jobs_2_runs_two_independent_stages_at_once() {
    let ws = Ws::new(
        "name = \"t\"\nseed = 1\n[stages.x]\nkind = \"sleep\"\nparams = { seconds = 3.0 }\n\
         [stages.y]\nkind = \"sleep\"\nparams = { seconds = 3.0, bytes = 2048 }\n",
    );
    let mut child = ws
        .cmd(&["run", "all", "-p", "pipelines/p.toml", "--jobs", "2"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut most = 0;
    for _ in 0..60 {
        let st = status_lines(&ws);
        most = most.max(st.lines().filter(|l| l.starts_with("running")).count());
        if most == 2 {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    assert!(child.wait().unwrap().success());
    assert_eq!(most, 2, "both stages ran at the same time");
}
