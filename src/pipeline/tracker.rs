//! The experiment tracker: one JSON record per `run` under `.pipeline/runs/`,
//! and the `runs list | show | diff | export` views over them.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{anyhow, Context, Result};
use serde::{Deserialize, Serialize};

use super::executor::StageReport;
use super::spec::Override;
use super::stage::Metrics;
use super::state::{write_atomic, Dirs};

/// The workspace's git commit, if it is a git checkout.
pub fn git_commit(dir: &Path) -> Option<String> {
    let out = Command::new("git").arg("-C").arg(dir).args(["rev-parse", "HEAD"]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Whether tracked files differ from the commit (untracked files and generated data do not count).
pub fn git_dirty(dir: &Path) -> Option<bool> {
    let out =
        Command::new("git").arg("-C").arg(dir).args(["status", "--porcelain", "--untracked-files=no"]).output().ok()?;
    out.status.success().then(|| !out.stdout.is_empty())
}

include!("source_diff.rs");

/// The commit this binary was built from (empty when built outside git) and
/// whether `src/` or the manifests had uncommitted changes then (build.rs).
pub fn build_commit() -> (&'static str, bool) {
    (env!("GAITLAB_BUILD_COMMIT"), env!("GAITLAB_BUILD_DIRTY") == "1")
}

/// Whether the workspace in `dir` holds the sources this binary was built
/// from: its working tree differs from the binary's commit (in `src/`,
/// `Cargo.toml`, `Cargo.lock`) by exactly the uncommitted changes the
/// binary was built with (none for a clean build). So a binary built from
/// an older commit still counts as the workspace's code when only reports,
/// pipelines or docs were committed since.
pub fn same_sources_as_build(dir: &Path) -> bool {
    let (commit, _) = build_commit();
    !commit.is_empty()
        && source_diff_hash_from(dir, commit).is_some_and(|h| h.to_string() == env!("GAITLAB_BUILD_DIFF"))
}

/// A warning when the binary was not built from the sources the workspace
/// holds (`same_sources` from [`same_sources_as_build`]): its outputs record
/// the workspace's commit, which then does not name the code that made them.
pub fn build_mismatch(workspace: Option<&str>, binary: &str, binary_dirty: bool, same_sources: bool) -> Option<String> {
    let ws = workspace?;
    if binary.is_empty() || same_sources {
        return None;
    }
    let short = |c: &str| c[..c.len().min(10)].to_string();
    Some(format!(
        "warning: this binary was built from commit {}{}, and the workspace's sources (src/, Cargo.toml, Cargo.lock \
         at {} and any uncommitted changes) differ from those; outputs record the workspace's commit. Rebuild \
         (`cargo run --release -- ...`) to run the code the workspace holds.",
        short(binary),
        if binary_dirty { " with uncommitted changes to src/" } else { "" },
        short(ws)
    ))
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: String,
    pub kind: String,
    pub status: String,
    #[serde(default)]
    pub reason: Option<String>,
    pub fingerprint: String,
    pub params: serde_json::Value,
    pub metrics: Metrics,
    pub seconds: f64,
    #[serde(default)]
    pub error: Option<String>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunRecord {
    pub run_id: String,
    pub started_at: String,
    pub finished_at: Option<String>,
    pub pipeline: String,
    pub pipeline_file: String,
    pub pipeline_hash: String,
    pub targets: Vec<String>,
    pub overrides: Vec<Override>,
    pub force: bool,
    pub git_commit: Option<String>,
    pub git_dirty: Option<bool>,
    /// The commit the binary was built from, and whether its sources were dirty.
    #[serde(default)]
    pub binary_commit: Option<String>,
    #[serde(default)]
    pub binary_dirty: Option<bool>,
    pub threads: usize,
    pub jobs: usize,
    /// Where the stages ran (`local`, `slurm`).
    #[serde(default = "local_executor")]
    pub executor: String,
    pub seconds: f64,
    pub stages: Vec<StageRecord>,
    pub ran: usize,
    pub cached: usize,
    pub failed: usize,
    pub skipped: usize,
}

impl RunRecord {
    /// What a user calls an experiment: a run that ran or failed something, or
    /// one that did not finish. No-op runs (everything cached) are not.
    pub fn is_experiment(&self) -> bool {
        self.ran + self.failed > 0 || self.finished_at.is_none()
    }
    pub fn path(dirs: &Dirs, id: &str) -> PathBuf {
        dirs.runs_dir().join(format!("{id}.json"))
    }
    pub fn save(&self, dirs: &Dirs) -> Result<()> {
        write_atomic(&Self::path(dirs, &self.run_id), &serde_json::to_vec_pretty(self)?)
            .with_context(|| format!("writing run record {}", self.run_id))
    }
    pub fn add(&mut self, r: &StageReport) {
        let status = serde_json::to_value(r.status).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default();
        match status.as_str() {
            "ran" => self.ran += 1,
            "cached" => self.cached += 1,
            "failed" => self.failed += 1,
            "skipped" => self.skipped += 1,
            _ => {}
        }
        self.stages.push(StageRecord {
            stage: r.stage.clone(),
            kind: r.kind.clone(),
            status,
            reason: r.reason.as_ref().map(|d| d.to_string()),
            fingerprint: r.fingerprint.clone(),
            params: r.params.clone(),
            metrics: r.metrics.clone(),
            seconds: r.seconds,
            error: r.error.clone(),
        });
    }
}

fn local_executor() -> String {
    "local".into()
}

/// A new sortable run id: UTC time plus a few hex digits against collisions.
pub fn new_run_id() -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
    let tag = blake3::hash(format!("{nanos}-{}", std::process::id()).as_bytes()).to_hex()[..2].to_string();
    // Milliseconds keep ids in start order within a second; the tag guards against ties.
    format!("{}-{:03}{tag}", super::clock::compact((nanos / 1_000_000_000) as u64), (nanos / 1_000_000) % 1000)
}

/// All run records, oldest first. Unreadable records are skipped with a warning.
pub fn load_all(dirs: &Dirs) -> Vec<RunRecord> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dirs.runs_dir()) else { return out };
    let mut paths: Vec<PathBuf> =
        rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.extension().is_some_and(|x| x == "json")).collect();
    paths.sort();
    for p in paths {
        match std::fs::read(&p)
            .map_err(|e| e.to_string())
            .and_then(|b| serde_json::from_slice::<RunRecord>(&b).map_err(|e| e.to_string()))
        {
            Ok(r) => out.push(r),
            Err(e) => eprintln!("warning: skipping damaged run record {}: {e}", p.display()),
        }
    }
    out
}

/// Finds a run by id or unique id prefix (any run), or `latest` / `latest~N`
/// (counted over experiments, the runs `runs list` shows).
pub fn find(dirs: &Dirs, id: &str) -> Result<RunRecord> {
    let all = load_all(dirs);
    if all.is_empty() {
        return Err(anyhow!("no runs recorded yet in {}", dirs.runs_dir().display()));
    }
    if let Some(rest) = id.strip_prefix("latest") {
        let back: usize = rest.strip_prefix('~').map(|n| n.parse().unwrap_or(usize::MAX)).unwrap_or(0);
        let exps: Vec<&RunRecord> = all.iter().filter(|r| r.is_experiment()).collect();
        return exps
            .iter()
            .rev()
            .nth(back)
            .map(|r| (*r).clone())
            .ok_or_else(|| anyhow!("only {} runs that ran something are recorded; `{id}` does not exist", exps.len()));
    }
    let hits: Vec<&RunRecord> = all.iter().filter(|r| r.run_id.starts_with(id)).collect();
    match hits.as_slice() {
        [one] => Ok((*one).clone()),
        [] => Err(anyhow!("no run `{id}` (see `pipeline runs list --all`)")),
        many => Err(anyhow!(
            "run id `{id}` is ambiguous: {}",
            many.iter().map(|r| r.run_id.as_str()).collect::<Vec<_>>().join(", ")
        )),
    }
}

pub fn list_table(runs: &[RunRecord]) -> String {
    let mut s = format!(
        "{:<22} {:<20} {:<12} {:>4} {:>6} {:>6} {:>8}  {}\n",
        "run", "started", "pipeline", "ran", "cached", "failed", "seconds", "commit"
    );
    for r in runs {
        let commit = r.git_commit.as_deref().map(|c| &c[..c.len().min(10)]).unwrap_or("-");
        let dirty = if r.git_dirty == Some(true) { "+dirty" } else { "" };
        s.push_str(&format!(
            "{:<22} {:<20} {:<12} {:>4} {:>6} {:>6} {:>8.2}  {commit}{dirty}\n",
            r.run_id, r.started_at, r.pipeline, r.ran, r.cached, r.failed, r.seconds
        ));
    }
    s
}

pub fn show(r: &RunRecord) -> String {
    let mut s = format!(
        "run {}\n  pipeline   {} ({}, hash {})\n  started    {}\n  finished   {}\n  git        {}{}\n  binary     {}{}\n  threads    {} (jobs {}, executor {})\n  overrides  {}\n  result     {} ran, {} cached, {} failed, {} skipped in {:.2} s\n\n",
        r.run_id,
        r.pipeline,
        r.pipeline_file,
        &r.pipeline_hash[..r.pipeline_hash.len().min(12)],
        r.started_at,
        r.finished_at.as_deref().unwrap_or("(did not finish)"),
        r.git_commit.as_deref().unwrap_or("-"),
        if r.git_dirty == Some(true) { " (dirty)" } else { "" },
        r.binary_commit.as_deref().filter(|c| !c.is_empty()).unwrap_or("-"),
        if r.binary_dirty == Some(true) { " (built from uncommitted sources)" } else { "" },
        r.threads,
        r.jobs,
        r.executor,
        if r.overrides.is_empty() { "none".to_string() } else { r.overrides.iter().map(|o| format!("{}.{}={}", o.stage, o.key, o.value)).collect::<Vec<_>>().join(" ") },
        r.ran,
        r.cached,
        r.failed,
        r.skipped,
        r.seconds
    );
    for st in &r.stages {
        s.push_str(&format!(
            "  {:<8} {:<34} {:>9.2} s  {}  {}\n",
            st.status,
            st.stage,
            st.seconds,
            &st.fingerprint[..st.fingerprint.len().min(12)],
            st.reason.as_deref().unwrap_or("")
        ));
        if let Some(e) = &st.error {
            s.push_str(&format!("           error: {e}\n"));
        }
        for (k, v) in &st.metrics {
            s.push_str(&format!("           {k} = {}\n", fmt_num(*v)));
        }
    }
    s
}

pub fn fmt_num(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e12 {
        format!("{v:.0}")
    } else if v.abs() >= 1e-3 && v.abs() < 1e6 {
        format!("{v:.4}")
    } else {
        format!("{v:.4e}")
    }
}

/// One row of a diff: a changed parameter or a metric that differs.
#[derive(Debug, Clone, PartialEq)]
pub enum DiffRow {
    Param { stage: String, key: String, a: String, b: String },
    Metric { stage: String, metric: String, a: Option<f64>, b: Option<f64> },
}

/// Changed parameters and metrics of the stages both runs have. With `all`, also
/// the stages only one run has and the wall-clock timing metrics.
pub fn diff(a: &RunRecord, b: &RunRecord, all: bool) -> Vec<DiffRow> {
    let by = |r: &RunRecord| -> BTreeMap<String, StageRecord> {
        r.stages.iter().map(|s| (s.stage.clone(), s.clone())).collect()
    };
    let (sa, sb) = (by(a), by(b));
    let names: BTreeSet<&String> =
        sa.keys().chain(sb.keys()).filter(|n| all || (sa.contains_key(*n) && sb.contains_key(*n))).collect();
    let mut rows = Vec::new();
    for n in names {
        let (x, y) = (sa.get(n), sb.get(n));
        let empty = serde_json::Map::new();
        let px = x.and_then(|s| s.params.as_object()).unwrap_or(&empty);
        let py = y.and_then(|s| s.params.as_object()).unwrap_or(&empty);
        let keys: BTreeSet<&String> = px.keys().chain(py.keys()).collect();
        for k in keys {
            let (vx, vy) = (px.get(k), py.get(k));
            if vx != vy {
                let show = |v: Option<&serde_json::Value>| v.map(|v| v.to_string()).unwrap_or_else(|| "-".into());
                rows.push(DiffRow::Param { stage: n.clone(), key: k.clone(), a: show(vx), b: show(vy) });
            }
        }
        let empty_m = Metrics::new();
        let mx = x.map(|s| &s.metrics).unwrap_or(&empty_m);
        let my = y.map(|s| &s.metrics).unwrap_or(&empty_m);
        let mkeys: BTreeSet<&String> =
            mx.keys().chain(my.keys()).filter(|k| all || !super::state::is_timing_metric(k)).collect();
        for k in mkeys {
            let (vx, vy) = (mx.get(k).copied(), my.get(k).copied());
            if vx != vy {
                rows.push(DiffRow::Metric { stage: n.clone(), metric: k.clone(), a: vx, b: vy });
            }
        }
    }
    rows
}

/// Stages only one of the two runs has: (only in a, only in b).
fn one_sided(a: &RunRecord, b: &RunRecord) -> (usize, usize) {
    let na: BTreeSet<&String> = a.stages.iter().map(|s| &s.stage).collect();
    let nb: BTreeSet<&String> = b.stages.iter().map(|s| &s.stage).collect();
    (na.difference(&nb).count(), nb.difference(&na).count())
}

/// The diff as an aligned text table, or a Markdown table with `md`.
pub fn diff_table(a: &RunRecord, b: &RunRecord, md: bool, all: bool) -> String {
    let rows = diff(a, b, all);
    let (only_a, only_b) = one_sided(a, b);
    let note = if all || only_a + only_b == 0 {
        String::new()
    } else {
        format!(
            "({only_a} stages only in {}, {only_b} only in {}: not compared; --all compares them)\n",
            a.run_id, b.run_id
        )
    };
    let opt = |v: Option<f64>| v.map(fmt_num).unwrap_or_else(|| "-".into());
    let mut table: Vec<[String; 6]> = Vec::new();
    for r in &rows {
        table.push(match r {
            DiffRow::Param { stage, key, a, b } => {
                ["param".into(), stage.clone(), key.clone(), a.clone(), b.clone(), String::new()]
            }
            DiffRow::Metric { stage, metric, a, b } => {
                let delta = match (a, b) {
                    (Some(x), Some(y)) => fmt_num(y - x),
                    _ => String::new(),
                };
                ["metric".into(), stage.clone(), metric.clone(), opt(*a), opt(*b), delta]
            }
        });
    }
    let head = ["", "stage", "name", a.run_id.as_str(), b.run_id.as_str(), "Δ"].map(String::from);
    if table.is_empty() {
        return format!("runs {} and {} have the same parameters and metrics\n{note}", a.run_id, b.run_id);
    }
    if md {
        let mut s = format!("| {} |\n|{}\n", head.join(" | "), "---|".repeat(6));
        for r in &table {
            s.push_str(&format!("| {} |\n", r.iter().map(|c| c.replace('|', "\\|")).collect::<Vec<_>>().join(" | ")));
        }
        s + &note
    } else {
        let widths: Vec<usize> = (0..6)
            .map(|i| table.iter().chain(std::iter::once(&head)).map(|r| r[i].chars().count()).max().unwrap_or(0))
            .collect();
        let line = |r: &[String; 6]| {
            r.iter().zip(&widths).map(|(c, w)| format!("{c:<w$}")).collect::<Vec<_>>().join("  ").trim_end().to_string()
                + "\n"
        };
        let mut s = line(&head);
        for r in &table {
            s.push_str(&line(r));
        }
        s + &note
    }
}

/// All metrics of all runs in long form: run_id, stage, metric, value (+ kind, status, started_at).
pub fn export(dirs: &Dirs, path: &Path) -> Result<usize> {
    let runs = load_all(dirs);
    let (mut run_id, mut started, mut stage, mut kind, mut metric, mut value) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for r in &runs {
        for s in &r.stages {
            for (k, v) in &s.metrics {
                run_id.push(r.run_id.clone());
                started.push(r.started_at.clone());
                stage.push(s.stage.clone());
                kind.push(s.kind.clone());
                metric.push(k.clone());
                value.push(*v);
            }
        }
    }
    let n = value.len();
    let t = crate::data::Table::new()
        .str("run_id", run_id)
        .str("started_at", started)
        .str("stage", stage)
        .str("kind", kind)
        .str("metric", metric)
        .f64("value", "", value);
    let meta = crate::data::FileMeta {
        stage: "runs export".into(),
        kind: "runs_export".into(),
        crate_version: env!("CARGO_PKG_VERSION").into(),
        ..Default::default()
    };
    crate::data::write_parquet(path, &t, &meta)?;
    Ok(n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_binary_from_other_sources_is_named() {
        let (a, b) = ("a".repeat(40), "b".repeat(40));
        assert_eq!(build_mismatch(Some(&a), &a, false, true), None);
        assert_eq!(build_mismatch(Some(&a), &b, false, true), None, "another commit, the same sources");
        assert_eq!(build_mismatch(None, &a, true, false), None, "not a git workspace");
        assert_eq!(build_mismatch(Some(&a), "", false, false), None, "built outside git");
        assert_eq!(build_mismatch(Some(&a), &a, true, true), None, "built from the workspace's own changes");
        let w = build_mismatch(Some(&a), &b, false, false).unwrap();
        assert!(w.contains(&b[..10]) && w.contains(&a[..10]) && !w.contains("uncommitted changes to"), "{w}");
        let w = build_mismatch(Some(&a), &a, true, false).unwrap();
        assert!(w.contains("uncommitted changes to src/"), "{w}");
        // this very binary knows its commit (the tests run from a git checkout)
        // and was built from the sources the checkout holds
        assert_eq!(build_commit().0.len(), 40);
        assert!(same_sources_as_build(Path::new(env!("CARGO_MANIFEST_DIR"))));
    }
}
