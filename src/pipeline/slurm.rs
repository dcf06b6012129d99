//! The Slurm executor: ready work units go out as Slurm jobs, built on Slurm
//! itself (`sbatch --array`, `scontrol`/`sacct`, `scancel`), not a scheduler
//! of our own.
//!
//! - Every ready unit of one stage (the instances of a matrix stage, the shards
//!   of a sharded kind) found at the same moment is one `sbatch --array`; task
//!   `i` runs `pipeline exec --unit DIR_i` on a node, writing into the unit's
//!   folder under the workspace's `.pipeline/tmp/`. So the workspace must be on
//!   a filesystem every node sees, at the same path.
//! - `resources` map to `--cpus-per-task`, `--mem` and `--time`; the
//!   `[executor]` table adds `--partition`, `--account`, a default `--time`
//!   and verbatim `extra_args`. Logs go to `.pipeline/slurm/<job>_<task>.log`.
//! - A monitor thread per array polls `scontrol -o show job` (and `sacct` for
//!   jobs Slurm no longer holds in memory, where accounting is on). A task
//!   that ends without `done.json` fails its stage with the job id, Slurm's
//!   state and reason, the exit code, the worker's own error and the log path.
//! - SIGINT/SIGTERM of the controller cancel its jobs (`scancel`). A controller
//!   that dies leaves its jobs recorded in `.pipeline/running/`; the next run
//!   cancels those still going and commits the ones that finished.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::Duration;

use anyhow::{anyhow, bail, Context, Result};

use super::executor::{Executor, Finished, Launch, CANCELLED};
use super::spec::{ExecutorConfig, Instance, Pipeline};
use super::stage::Resources;
use super::state::{self, Dirs};
use super::work::{Done, WorkUnit};

/// Checks that the Slurm commands this executor uses are on `PATH`.
pub fn available() -> Result<()> {
    for cmd in ["sbatch", "scontrol", "scancel"] {
        let ok = Command::new(cmd).arg("--version").output().map(|o| o.status.success()).unwrap_or(false);
        if !ok {
            bail!(
                "the slurm executor needs `{cmd}` on PATH, and it was not found or does not run \
                 (install Slurm's client commands and set SLURM_CONF, or run with --executor local)"
            );
        }
    }
    Ok(())
}

/// Cancels jobs (best effort: they may have ended already).
pub fn cancel(job_ids: &[String]) {
    if job_ids.is_empty() {
        return;
    }
    let _ = Command::new("scancel").args(job_ids).output();
}

/// SIGINT and SIGTERM set [`CANCELLED`] instead of killing the controller, so
/// it can cancel its jobs and record the run.
pub fn install_signal_handlers() {
    extern "C" fn on_signal(_: libc::c_int) {
        CANCELLED.store(true, Ordering::SeqCst);
    }
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

pub struct Slurm {
    pub config: ExecutorConfig,
    /// Workspace root, absolute.
    pub workspace: PathBuf,
    /// The `pipeline` binary the jobs run (this one).
    pub exe: PathBuf,
    pub poll: Duration,
}

impl Slurm {
    pub fn new(config: ExecutorConfig, workspace: &Path) -> Result<Self> {
        let exe = std::env::current_exe().context("finding this binary for the jobs to run")?;
        let workspace = std::fs::canonicalize(workspace).unwrap_or_else(|_| workspace.to_path_buf());
        Ok(Self { config, workspace, exe, poll: Duration::from_millis(500) })
    }

    fn log_dir(&self) -> PathBuf {
        self.workspace.join(".pipeline").join("slurm")
    }

    /// The batch script of one array over `units_file` (one unit folder per line).
    pub fn script(&self, job_name: &str, res: &Resources, tasks: usize, units_file: &Path) -> String {
        let mut s = String::from("#!/bin/bash\n");
        let _ = writeln!(s, "#SBATCH --job-name={job_name}");
        let _ = writeln!(s, "#SBATCH --array=0-{}", tasks.saturating_sub(1));
        let _ = writeln!(s, "#SBATCH --cpus-per-task={}", res.cpus);
        let _ = writeln!(s, "#SBATCH --mem={}M", (res.mem_gb * 1024.0).ceil() as u64);
        match (res.time_min, &self.config.time) {
            (Some(m), _) => {
                let _ = writeln!(s, "#SBATCH --time={m}");
            }
            (None, Some(t)) => {
                let _ = writeln!(s, "#SBATCH --time={t}");
            }
            (None, None) => {
                let _ = writeln!(s, "#SBATCH --time=60");
            }
        }
        if let Some(p) = &self.config.partition {
            let _ = writeln!(s, "#SBATCH --partition={p}");
        }
        if let Some(a) = &self.config.account {
            let _ = writeln!(s, "#SBATCH --account={a}");
        }
        let _ = writeln!(s, "#SBATCH --output={}/%A_%a.log", self.log_dir().display());
        let _ = writeln!(s, "set -euo pipefail");
        let _ = writeln!(s, "cd {}", shell_quote(&self.workspace.display().to_string()));
        let _ = writeln!(s, "mapfile -t UNITS < {}", shell_quote(&units_file.display().to_string()));
        let _ = writeln!(
            s,
            "exec {} exec --unit \"${{UNITS[$SLURM_ARRAY_TASK_ID]}}\"",
            shell_quote(&self.exe.display().to_string())
        );
        s
    }

    /// What `run --dry-run` prints: the script one stage's array would be.
    pub fn dry_run_script(&self, p: &Pipeline, insts: &[&Instance]) -> String {
        let tasks: usize = insts.iter().map(|i| i.kind.shards(&i.params)).sum();
        let res = widest(insts.iter().map(|i| &i.resources));
        let base = insts.first().map(|i| i.base.as_str()).unwrap_or("");
        let units = self.log_dir().join(format!("{}-{base}.units", p.name));
        self.script(&format!("gaitlab:{}:{base}", p.name), &res, tasks, &units)
    }

    /// Submits one array; returns the job id.
    fn submit(&self, p: &Pipeline, base: &str, res: &Resources, units: &[&WorkUnit]) -> Result<String> {
        let dir = self.log_dir();
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let tag = format!("{}-{base}-{}", p.name, units[0].fingerprint);
        let units_file = dir.join(format!("{tag}.units"));
        let lines: String = units.iter().map(|u| format!("{}\n", u.dir.display())).collect();
        state::write_atomic(&units_file, lines.as_bytes())?;
        let script_file = dir.join(format!("{tag}.sbatch"));
        let script = self.script(&format!("gaitlab:{}:{base}", p.name), res, units.len(), &units_file);
        state::write_atomic(&script_file, script.as_bytes())?;
        let out = Command::new("sbatch")
            .arg("--parsable")
            .args(&self.config.extra_args)
            .arg(&script_file)
            .output()
            .context("running sbatch")?;
        if !out.status.success() {
            bail!("sbatch refused {}: {}", script_file.display(), String::from_utf8_lossy(&out.stderr).trim());
        }
        let id = String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or("").to_string();
        if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
            bail!("sbatch printed no job id for {} (got {:?})", script_file.display(), id);
        }
        Ok(id)
    }
}

/// The largest request of a group (an array's tasks share one request).
fn widest<'a>(rs: impl Iterator<Item = &'a Resources>) -> Resources {
    let mut out: Option<Resources> = None;
    for r in rs {
        out = Some(match out {
            None => *r,
            Some(o) => Resources {
                cpus: o.cpus.max(r.cpus),
                mem_gb: o.mem_gb.max(r.mem_gb),
                time_min: match (o.time_min, r.time_min) {
                    (Some(a), Some(b)) => Some(a.max(b)),
                    (a, b) => a.or(b),
                },
            },
        });
    }
    out.unwrap_or_default()
}

fn shell_quote(s: &str) -> String {
    if s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-+=:@".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

impl Executor for Slurm {
    fn name(&self) -> &'static str {
        "slurm"
    }
    fn capacity(&self) -> usize {
        usize::MAX // the cluster schedules
    }
    fn launch<'scope, 'env>(
        &'env self,
        scope: &'scope std::thread::Scope<'scope, 'env>,
        p: &'env Pipeline,
        batch: Vec<Launch<'env>>,
        done: mpsc::Sender<Finished>,
    ) {
        // One array per stage (base name), tasks in launch order.
        let mut groups: BTreeMap<&str, Vec<Launch>> = BTreeMap::new();
        for l in batch {
            groups.entry(l.inst.base.as_str()).or_default().push(l);
        }
        let dirs = Dirs::new(&self.workspace);
        for (base, launches) in groups {
            let units: Vec<&WorkUnit> = launches.iter().flat_map(|l| l.units.iter().map(|(_, u)| u)).collect();
            let res = widest(launches.iter().map(|l| &l.inst.resources));
            let id = match self.submit(p, base, &res, &units) {
                Ok(id) => id,
                Err(e) => {
                    let msg = format!("{e:#}");
                    for l in launches {
                        let results = l.units.iter().map(|(k, _)| (*k, Err(anyhow!("{msg}")))).collect();
                        let _ = done.send(Finished { idx: l.idx, results });
                    }
                    continue;
                }
            };
            // Task numbers of each launch's units, and the job id in its running record.
            let mut tasks: Vec<Vec<(usize, usize, WorkUnit)>> = Vec::new();
            let mut next = 0;
            for l in &launches {
                let first = next;
                tasks.push(
                    l.units
                        .iter()
                        .map(|(k, u)| {
                            next += 1;
                            (next - 1, *k, u.clone())
                        })
                        .collect(),
                );
                let job =
                    if next - first == 1 { format!("{id}_{first}") } else { format!("{id}_[{first}-{}]", next - 1) };
                record_job(&dirs, &p.name, &l.inst.name, &job);
            }
            let idxs: Vec<usize> = launches.iter().map(|l| l.idx).collect();
            let done = done.clone();
            let log_dir = self.log_dir();
            let poll = self.poll;
            scope.spawn(move || monitor(&id, idxs, tasks, &log_dir, poll, done));
        }
    }
}

/// Slurm's state of each recorded job (`12_3` → `PENDING`), for `pipeline status`.
/// Jobs recorded as a task range (`12_[0-7]`) get the states of their tasks joined.
pub fn job_states(job_ids: &[String]) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    let arrays: BTreeSet<&str> = job_ids.iter().filter_map(|j| j.split('_').next()).collect();
    for array in arrays {
        let Some(states) = query(array) else { continue };
        for id in job_ids.iter().filter(|j| j.split('_').next() == Some(array)) {
            let tasks = id.split_once('_').map(|x| x.1).unwrap_or("").trim_matches(['[', ']']);
            let (a, b) = tasks.split_once('-').unwrap_or((tasks, tasks));
            let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) else { continue };
            let seen: BTreeSet<&str> = (a..=b).filter_map(|t| states.get(&t)).map(|s| s.state.as_str()).collect();
            if !seen.is_empty() {
                out.insert(id.clone(), seen.into_iter().collect::<Vec<_>>().join("/"));
            }
        }
    }
    out
}

fn record_job(dirs: &Dirs, pipeline: &str, stage: &str, job: &str) {
    let path = dirs.running_file(pipeline, stage);
    if let Ok(mut rec) = std::fs::read(&path)
        .map_err(|_| ())
        .and_then(|b| serde_json::from_slice::<state::RunningRecord>(&b).map_err(|_| ()))
    {
        rec.job_id = Some(job.to_string());
        let _ = state::write_atomic(&path, &serde_json::to_vec(&rec).unwrap_or_default());
    }
}

/// Slurm's view of one array task.
#[derive(Debug, Clone, PartialEq)]
struct TaskState {
    state: String,
    reason: String,
    exit_code: String,
}

const TERMINAL: [&str; 10] = [
    "COMPLETED",
    "FAILED",
    "CANCELLED",
    "TIMEOUT",
    "OUT_OF_MEMORY",
    "NODE_FAIL",
    "PREEMPTED",
    "BOOT_FAIL",
    "DEADLINE",
    "REVOKED",
];

/// Parses `scontrol -o show job ID`: one line per task (pending tasks may share
/// a line with `ArrayTaskId=2-5` or `2,4-7%2`). Returns task → state.
fn parse_scontrol(text: &str) -> BTreeMap<usize, TaskState> {
    let mut out = BTreeMap::new();
    for line in text.lines() {
        let kv: BTreeMap<&str, &str> = line.split_whitespace().filter_map(|t| t.split_once('=')).collect();
        let Some(tasks) = kv.get("ArrayTaskId") else { continue };
        let st = TaskState {
            state: kv.get("JobState").copied().unwrap_or("UNKNOWN").to_string(),
            reason: kv.get("Reason").copied().unwrap_or("None").to_string(),
            exit_code: kv.get("ExitCode").copied().unwrap_or("").to_string(),
        };
        let tasks = tasks.split('%').next().unwrap_or("");
        for part in tasks.split(',') {
            let (a, b) = part.split_once('-').unwrap_or((part, part));
            if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                for t in a..=b {
                    out.insert(t, st.clone());
                }
            }
        }
    }
    out
}

/// `sacct` for tasks Slurm no longer keeps in memory (only where accounting is on).
fn sacct(job: &str) -> BTreeMap<usize, TaskState> {
    let Ok(out) =
        Command::new("sacct").args(["-n", "-P", "-X", "-j", job, "-o", "JobID,State,ExitCode,Reason"]).output()
    else {
        return BTreeMap::new();
    };
    let mut m = BTreeMap::new();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let f: Vec<&str> = line.split('|').collect();
        if f.len() < 3 {
            continue;
        }
        if let Some(t) = f[0].split_once('_').and_then(|(_, t)| t.parse::<usize>().ok()) {
            let state = f[1].split_whitespace().next().unwrap_or("").to_string();
            m.insert(
                t,
                TaskState { state, exit_code: f[2].to_string(), reason: f.get(3).copied().unwrap_or("").to_string() },
            );
        }
    }
    m
}

fn query(job: &str) -> Option<BTreeMap<usize, TaskState>> {
    let out = Command::new("scontrol").args(["-o", "show", "job", job]).output().ok()?;
    if out.status.success() {
        Some(parse_scontrol(&String::from_utf8_lossy(&out.stdout)))
    } else {
        None // "Invalid job id": purged from memory
    }
}

/// Waits for one array and reports every launch of it.
fn monitor(
    job: &str,
    idxs: Vec<usize>,
    tasks: Vec<Vec<(usize, usize, WorkUnit)>>,
    log_dir: &Path,
    poll: Duration,
    done: mpsc::Sender<Finished>,
) {
    let mut open: BTreeSet<usize> = (0..idxs.len()).collect();
    let mut cancelled_sent = false;
    while !open.is_empty() {
        std::thread::sleep(poll);
        if CANCELLED.load(Ordering::SeqCst) && !cancelled_sent {
            cancel(&[job.to_string()]);
            cancelled_sent = true;
        }
        let live = query(job);
        let gone = live.is_none(); // purged from slurmctld's memory: every task ended
        let states = live.unwrap_or_else(|| sacct(job));
        for li in open.clone() {
            let over = tasks[li].iter().all(|(t, _, u)| match states.get(t) {
                Some(s) => TERMINAL.contains(&s.state.as_str()),
                None => gone || u.finished().is_some(),
            });
            if !over {
                continue;
            }
            let results = tasks[li]
                .iter()
                .map(|(t, k, u)| (*k, outcome(job, *t, u, states.get(t), log_dir, cancelled_sent)))
                .collect();
            let _ = done.send(Finished { idx: idxs[li], results });
            open.remove(&li);
        }
    }
}

/// The result of one finished task: its `done.json`, or why there is none.
fn outcome(
    job: &str,
    task: usize,
    u: &WorkUnit,
    st: Option<&TaskState>,
    log_dir: &Path,
    cancelled: bool,
) -> Result<Done> {
    if let Some(d) = u.finished() {
        return Ok(d);
    }
    let log = log_dir.join(format!("{job}_{task}.log"));
    let slurm = match st {
        Some(s) => format!("{} (reason {}, exit code {})", s.state, s.reason, s.exit_code),
        None => "no longer known to Slurm".to_string(),
    };
    let worker = u.failure().map(|e| format!(": {e}")).unwrap_or_default();
    let why = if cancelled { " after the controller was interrupted" } else { "" };
    Err(anyhow!("slurm job {job}_{task} ended {slurm}{why}{worker}; log: {}", log.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scontrol_lines_give_every_task_its_state() {
        let text = "JobId=7 ArrayJobId=7 ArrayTaskId=3-5%2 JobName=x JobState=PENDING Reason=Resources ExitCode=0:0\n\
                    JobId=9 ArrayJobId=7 ArrayTaskId=1 JobName=x JobState=FAILED Reason=NonZeroExitCode ExitCode=3:0\n\
                    JobId=8 ArrayJobId=7 ArrayTaskId=0 JobName=x JobState=COMPLETED Reason=None ExitCode=0:0\n";
        let m = parse_scontrol(text);
        assert_eq!(m.keys().copied().collect::<Vec<_>>(), vec![0, 1, 3, 4, 5]);
        assert_eq!(
            m[&1],
            TaskState { state: "FAILED".into(), reason: "NonZeroExitCode".into(), exit_code: "3:0".into() }
        );
        assert_eq!(m[&4].state, "PENDING");
    }

    #[test]
    fn an_array_asks_for_its_widest_member() {
        let a = Resources { cpus: 1, mem_gb: 4.0, time_min: None };
        let b = Resources { cpus: 2, mem_gb: 1.0, time_min: Some(30) };
        assert_eq!(widest([a, b].iter()), Resources { cpus: 2, mem_gb: 4.0, time_min: Some(30) });
    }

    #[test]
    fn scripts_map_resources_to_sbatch_options() {
        let s = Slurm {
            config: ExecutorConfig {
                partition: Some("gpu".into()),
                account: Some("lab".into()),
                time: Some("02:00:00".into()),
                ..Default::default()
            },
            workspace: PathBuf::from("/shared/ws"),
            exe: PathBuf::from("/opt/pipeline"),
            poll: Duration::from_millis(1),
        };
        let r = Resources { cpus: 2, mem_gb: 1.5, time_min: None };
        let text = s.script("gaitlab:p:stairs", &r, 8, Path::new("/shared/ws/.pipeline/slurm/u.units"));
        for line in [
            "#SBATCH --array=0-7",
            "#SBATCH --cpus-per-task=2",
            "#SBATCH --mem=1536M",
            "#SBATCH --time=02:00:00",
            "#SBATCH --partition=gpu",
            "#SBATCH --account=lab",
            "#SBATCH --output=/shared/ws/.pipeline/slurm/%A_%a.log",
            "exec /opt/pipeline exec --unit \"${UNITS[$SLURM_ARRAY_TASK_ID]}\"",
        ] {
            assert!(text.lines().any(|l| l == line), "missing {line:?} in\n{text}");
        }
    }
}
