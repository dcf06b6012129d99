//! The Slurm executor through the real binary and a real Slurm (CI starts a
//! one-node cluster with `tools/slurm-single-node.sh`). Where no Slurm
//! answers, the tests that need one say so and pass, unless
//! `GAITLAB_REQUIRE_SLURM=1` (set by CI) makes that a failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One cluster of 2 cores: the tests take turns.
static CLUSTER: Mutex<()> = Mutex::new(());

fn slurm_up() -> bool {
    let up = Command::new("sinfo").args(["-h", "-o", "%T"]).output().map(|o| o.status.success()).unwrap_or(false);
    if !up {
        assert!(
            std::env::var_os("GAITLAB_REQUIRE_SLURM").is_none(),
            "GAITLAB_REQUIRE_SLURM is set but no Slurm answers (sinfo failed)"
        );
        eprintln!("no Slurm here (sinfo failed): skipping; tools/slurm-single-node.sh up DIR starts one");
    }
    up
}

mod common;
use common::{line, lines, stderr, Ws};

/// Polls until `f` holds (or panics after `secs`).
fn wait_for(secs: u64, what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < Duration::from_secs(secs), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn running_job(ws: &Ws, stage: &str) -> Option<String> {
    let rec: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ws.path(&format!(".pipeline/running/t/{stage}.json"))).ok()?).ok()?;
    rec["job_id"].as_str().map(String::from)
}

fn files_under(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "parquet") {
                out.push((p.strip_prefix(root).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

const MATRIX: &str = r#"
name = "t"
seed = 5
[stages.a]
kind = "synth"
params = { rows = 40 }
[stages.b]
kind = "scale"
inputs = { data = "a.data" }
matrix = { factor = [2.0, 3.0, 5.0] }
"#;

#[test]
fn slurm_results_are_byte_identical_to_local_ones() {
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_up() {
        return;
    }
    let (local, cluster) = (Ws::new(MATRIX), Ws::new(MATRIX));
    let l = local.run(&["run", "all", "-p", "pipelines/p.toml", "--json"]);
    assert!(l.status.success(), "{}", stderr(&l));
    let s = cluster.run(&["run", "all", "-p", "pipelines/p.toml", "--json", "--executor", "slurm"]);
    assert!(s.status.success(), "{}", stderr(&s));
    let s = lines(&s);
    for st in ["a", "b@2.0", "b@3.0", "b@5.0"] {
        assert_eq!(line(&s, st)["status"], "ran", "{st}");
        assert_eq!(line(&s, st)["fingerprint"], line(&lines(&l), st)["fingerprint"], "{st}");
    }
    let (fl, fs) = (files_under(&local.path("datasets")), files_under(&cluster.path("datasets")));
    assert_eq!(fl.len(), 4);
    assert_eq!(fl, fs, "every Parquet file is byte-identical");
    // The three instances of the matrix stage went out as one array.
    let scripts: Vec<String> = std::fs::read_dir(cluster.path(".pipeline/slurm"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".sbatch"))
        .collect();
    assert_eq!(scripts.len(), 2, "{scripts:?}");
    let b = scripts.iter().find(|n| n.starts_with("t-b-")).unwrap();
    let text = std::fs::read_to_string(cluster.path(&format!(".pipeline/slurm/{b}"))).unwrap();
    assert!(text.contains("#SBATCH --array=0-2"), "{text}");
    let st = String::from_utf8_lossy(&cluster.run(&["status", "-p", "pipelines/p.toml"]).stdout).to_string();
    assert_eq!(st.lines().filter(|l| l.starts_with("fresh")).count(), 4, "{st}");
}

#[test]
fn a_failing_job_fails_its_stage_with_job_id_reason_and_log_and_others_go_on() {
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_up() {
        return;
    }
    let ws = Ws::new(
        "name = \"t\"\nseed = 1\n[stages.bad]\nkind = \"sleep\"\nparams = { seconds = 0.1, fail = true }\n\
         [stages.after]\nkind = \"sleep\"\ninputs = { after = [\"bad.out\"] }\n[stages.good]\nkind = \"synth\"\n",
    );
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml", "--json", "--executor", "slurm"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let r = lines(&out);
    assert_eq!(line(&r, "good")["status"], "ran");
    assert_eq!(line(&r, "after")["status"], "skipped");
    let bad = line(&r, "bad");
    assert_eq!(bad["status"], "failed");
    let err = bad["error"].as_str().unwrap();
    assert!(err.starts_with("slurm job "), "{err}");
    assert!(err.contains("ended FAILED (reason NonZeroExitCode, exit code 1:0)"), "{err}");
    assert!(err.contains("failed on purpose (fail = true)"), "the worker's own error: {err}");
    let log = err.rsplit("log: ").next().unwrap();
    assert!(Path::new(log).exists(), "log {log} exists");
    assert!(std::fs::read_to_string(log).unwrap().contains("failed on purpose"), "the log has the worker's error");
}

#[test]
fn sigterm_of_the_controller_cancels_its_jobs() {
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_up() {
        return;
    }
    let ws = Ws::new("name = \"t\"\nseed = 1\n[stages.slow]\nkind = \"sleep\"\nparams = { seconds = 60.0 }\n");
    let child = ws
        .cmd(&["run", "all", "-p", "pipelines/p.toml", "--json", "--executor", "slurm"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut job = None;
    wait_for(30, "the job id in the running record", || {
        job = running_job(&ws, "slow");
        job.is_some()
    });
    let job = job.unwrap();
    let st = String::from_utf8_lossy(&ws.run(&["status", "-p", "pipelines/p.toml"]).stdout).to_string();
    assert!(st.contains(&format!("slurm job {job} ")), "status shows the job: {st}");
    assert!(st.contains(" RUNNING") || st.contains(" PENDING"), "and its Slurm state: {st}");
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let out = child.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let r = lines(&out);
    let err = line(&r, "slow")["error"].as_str().unwrap().to_string();
    assert!(err.contains("after the controller was interrupted"), "{err}");
    let array = job.split('_').next().unwrap().to_string();
    wait_for(30, "the job to leave the queue", || {
        let q = Command::new("squeue").args(["-h", "-j", &array, "-o", "%T"]).output().unwrap();
        let q = String::from_utf8_lossy(&q.stdout).to_string();
        !q.contains("RUNNING") && !q.contains("PENDING")
    });
    let state = Command::new("scontrol").args(["-o", "show", "job", &array]).output().unwrap();
    assert!(String::from_utf8_lossy(&state.stdout).contains("JobState=CANCELLED"), "cancelled, not finished");
}

#[test]
fn a_dead_controllers_finished_job_is_committed_not_computed_again() {
    let _g = CLUSTER.lock().unwrap_or_else(|e| e.into_inner());
    if !slurm_up() {
        return;
    }
    let ws = Ws::new("name = \"t\"\nseed = 1\n[stages.slow]\nkind = \"sleep\"\nparams = { seconds = 3.0 }\n");
    let mut child = ws
        .cmd(&["run", "all", "-p", "pipelines/p.toml", "--executor", "slurm"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for(30, "the job id in the running record", || running_job(&ws, "slow").is_some());
    child.kill().unwrap(); // SIGKILL: no chance to cancel anything
    child.wait().unwrap();
    // The job goes on without its controller and marks its result complete.
    wait_for(60, "the orphaned job's done.json", || {
        std::fs::read_dir(ws.path(".pipeline/tmp"))
            .map(|rd| rd.flatten().any(|e| e.path().join("done.json").exists()))
            .unwrap_or(false)
    });
    let logs_before = std::fs::read_dir(ws.path(".pipeline/slurm")).unwrap().count();
    let out = ws.run(&["run", "all", "-p", "pipelines/p.toml", "--json", "--executor", "slurm"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = lines(&out);
    assert_eq!(line(&r, "slow")["status"], "ran");
    assert_eq!(line(&r, "slow")["adopted"], true, "committed from the finished job");
    assert_eq!(std::fs::read_dir(ws.path(".pipeline/slurm")).unwrap().count(), logs_before, "no new job");
    assert!(std::fs::metadata(ws.path("datasets/slow/out.bin")).unwrap().len() == 1024);
}

/// Needs no Slurm: a unit left by a killed local run, edited the way another
/// build or another pipeline would differ.
#[test]
fn a_worker_refuses_a_unit_from_another_binary_or_fingerprint() {
    let ws = Ws::new("name = \"t\"\nseed = 1\n[stages.slow]\nkind = \"sleep\"\nparams = { seconds = 30.0 }\n");
    let mut child =
        ws.cmd(&["run", "all", "-p", "pipelines/p.toml"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
    let mut unit = PathBuf::new();
    wait_for(30, "the unit folder", || {
        let found = std::fs::read_dir(ws.path(".pipeline/tmp"))
            .ok()
            .and_then(|rd| rd.flatten().map(|e| e.path()).find(|p| p.join("unit.json").exists()));
        if let Some(p) = found {
            unit = p;
        }
        !unit.as_os_str().is_empty()
    });
    child.kill().unwrap();
    child.wait().unwrap();
    let file = unit.join("unit.json");
    let orig: serde_json::Value = serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap();
    let exec = |v: &serde_json::Value| {
        std::fs::write(&file, serde_json::to_vec(v).unwrap()).unwrap();
        ws.run(&["exec", "--unit", unit.to_str().unwrap()])
    };
    let mut other = orig.clone();
    other["binary"] = "0.0.1+feedbeef".into();
    let out = exec(&other);
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).contains("refusing to run stage `slow`: this worker's binary is ")
            && stderr(&out).contains("the controller submitted it from 0.0.1+feedbeef"),
        "{}",
        stderr(&out)
    );
    let mut other = orig.clone();
    other["kind_version"] = 99.into();
    let out = exec(&other);
    assert!(
        stderr(&out).contains("the controller submitted kind `sleep` version 99, this worker has `sleep` version 1"),
        "{}",
        stderr(&out)
    );
    let mut other = orig.clone();
    other["fingerprint"] = "0123".into();
    let out = exec(&other);
    assert!(stderr(&out).contains("its fingerprint here is"), "{}", stderr(&out));
    assert!(!unit.join("done.json").exists(), "nothing computed");
}

#[test]
fn without_slurm_the_slurm_executor_fails_at_once_naming_what_is_missing() {
    let ws = Ws::new(MATRIX);
    let out = ws
        .cmd(&["run", "all", "-p", "pipelines/p.toml", "--executor", "slurm"])
        .env("PATH", "/nonexistent")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr(&out).starts_with("error: the slurm executor needs `sbatch` on PATH, and it was not found"),
        "{}",
        stderr(&out)
    );
    assert!(!ws.path(".pipeline/runs").exists(), "nothing was recorded");
    assert!(!ws.path("datasets").exists(), "nothing was written");
}
