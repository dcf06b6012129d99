//! Runs a validated pipeline: decides per stage whether it is fresh, restores
//! from the run cache, or has an [`Executor`] compute it; commits outputs
//! atomically; records state.
//!
//! The engine decides what is stale and in which order; an executor only
//! computes ready [work units](super::work) (an instance, or each shard of a
//! sharded kind) into their temporary folders: [`Local`] in threads here,
//! [`super::slurm::Slurm`] as Slurm jobs (one `sbatch --array` per stage's
//! ready instances and shards). Whichever ran it, the controller commits the
//! result the same way, so the cache, state and bytes do not depend on where a
//! stage ran.
//!
//! Commit protocol for one stage (each step survives `kill -9`):
//! 1. the stage writes into `.pipeline/tmp/<fingerprint>-<stage>/` and marks
//!    it complete with `done.json` (a sharded stage: one folder per shard,
//!    then a deterministic merge);
//! 2. the outputs move (rename) to `.pipeline/cache/<fp>.partial/`, get a
//!    `record.json`, and the folder is renamed to `.pipeline/cache/<fp>/`;
//! 3. each output is hard-linked (or copied) next to its final path and renamed
//!    over it;
//! 4. the stage's state file is replaced atomically.
//!
//! A crash before 4 leaves the old state, whose recorded stamps no longer match
//! a replaced output, so `status` calls the stage stale, never fresh. A unit
//! that finished (`done.json`) but was not committed because the controller
//! died is committed by the next run instead of being computed again.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use serde::Serialize;

use super::spec::{Instance, Pipeline};
use super::stage::{Metrics, OutputRoot, ShardPart};
use super::state::{self, Dirs, Dirty, FingerprintInput, StageState};
use super::work::{self, Done, WorkUnit};

#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stage or instance names; empty means all.
    pub targets: Vec<String>,
    pub force: bool,
    pub dry_run: bool,
    pub verify: bool,
    pub jobs: usize,
    pub show_progress: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ran,
    Cached,
    Failed,
    Skipped,
    /// `--dry-run`: would run.
    Stale,
}

/// What happened to one stage instance in a run.
#[derive(Debug, Clone, Serialize)]
pub struct StageReport {
    pub stage: String,
    pub kind: String,
    pub params: serde_json::Value,
    pub status: Status,
    /// Why it ran (or would run); absent when fresh.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<Dirty>,
    /// Restored from the run cache rather than recomputed.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub restored: bool,
    /// Committed from a finished result that an earlier run (whose controller
    /// died) computed, rather than computed again.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub adopted: bool,
    /// Compute time of the stage (the sum over its shards).
    pub seconds: f64,
    /// From dispatch to commit, as the controller saw it (queueing and job start included).
    pub wall_seconds: f64,
    pub fingerprint: String,
    pub metrics: Metrics,
    pub outputs: BTreeMap<String, String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Freshness of one instance given the current content hashes of its inputs.
pub enum Freshness {
    Fresh(StageState),
    Stale { reason: Dirty, fingerprint: Option<String>, input_hashes: Option<BTreeMap<String, Vec<String>>> },
}

/// Current content hashes of the upstream outputs, or the first stale upstream.
fn input_hashes(
    inst: &Instance,
    known: &BTreeMap<String, BTreeMap<String, String>>,
) -> Result<BTreeMap<String, Vec<String>>, Dirty> {
    let mut out = BTreeMap::new();
    for (name, refs) in &inst.inputs {
        let mut hs = Vec::new();
        for r in refs {
            match known.get(&r.stage).and_then(|o| o.get(&r.output)) {
                Some(h) => hs.push(h.clone()),
                None => return Err(Dirty::UpstreamStale { upstream: r.stage.clone() }),
            }
        }
        out.insert(name.clone(), hs);
    }
    Ok(out)
}

fn is_source(inst: &Instance) -> bool {
    inst.outputs.values().any(|(d, _)| d.root == OutputRoot::External)
}

/// Decides whether `inst` is fresh. `known` holds current output hashes of upstream instances.
pub fn evaluate(
    p: &Pipeline,
    inst: &Instance,
    dirs: &Dirs,
    workspace: &Path,
    known: &BTreeMap<String, BTreeMap<String, String>>,
    verify: bool,
) -> Freshness {
    let inputs = match input_hashes(inst, known) {
        Ok(h) => h,
        Err(reason) => return Freshness::Stale { reason, fingerprint: None, input_hashes: None },
    };
    let fp = FingerprintInput {
        kind: inst.kind.kind(),
        version: inst.kind.version(),
        params: &inst.params.json,
        seed: p.seed,
        inputs: &inputs,
    }
    .hash();
    let stale = |reason| Freshness::Stale { reason, fingerprint: Some(fp.clone()), input_hashes: Some(inputs.clone()) };
    let st = match state::load_state(&dirs.state_file(&p.name, &inst.name)) {
        Ok(Some(st)) => st,
        Ok(None) => return stale(Dirty::NeverRun),
        Err(message) => {
            eprintln!("warning: {message}; treating stage `{}` as stale", inst.name);
            return stale(Dirty::StateDamaged { message });
        }
    };
    if st.fingerprint != fp {
        let reason = if st.kind != inst.kind.kind() {
            Dirty::KindChanged { old: st.kind.clone(), new: inst.kind.kind().into() }
        } else if st.version != inst.kind.version() {
            Dirty::CodeVersionChanged { old: st.version, new: inst.kind.version() }
        } else if let Some((key, old, new)) = state::param_diff(&st.params, &inst.params.json) {
            Dirty::ParamChanged { key, old, new }
        } else if st.seed != p.seed {
            Dirty::SeedChanged { old: st.seed, new: p.seed }
        } else {
            let changed = inputs.iter().find(|(k, v)| st.inputs.get(*k) != Some(v));
            let (input, upstream) = match changed {
                Some((k, now)) => {
                    // The first upstream output whose content hash differs from the recorded one.
                    let old = st.inputs.get(k).cloned().unwrap_or_default();
                    let pos = now
                        .iter()
                        .zip(old.iter().map(Some).chain(std::iter::repeat(None)))
                        .position(|(n, o)| Some(n) != o)
                        .unwrap_or(0);
                    let up = inst
                        .inputs
                        .get(k)
                        .and_then(|r| r.get(pos).or(r.first()))
                        .map(|r| r.stage.clone())
                        .unwrap_or_default();
                    (k.clone(), up)
                }
                None => ("?".into(), String::new()),
            };
            Dirty::InputChanged { input, upstream }
        };
        return stale(reason);
    }
    for (name, (_, path)) in &inst.outputs {
        let Some(rec) = st.outputs.get(name) else {
            return stale(Dirty::OutputMissing { output: name.clone(), path: path.display().to_string() });
        };
        if rec.path != path.to_string_lossy() {
            return stale(Dirty::OutputMissing { output: name.clone(), path: path.display().to_string() });
        }
        match state::check_output(workspace, rec, verify) {
            None => {}
            Some(_) if is_source(inst) => return stale(Dirty::SourceChanged { path: rec.path.clone() }),
            Some(false) => return stale(Dirty::OutputMissing { output: name.clone(), path: rec.path.clone() }),
            Some(true) => return stale(Dirty::OutputModified { output: name.clone(), path: rec.path.clone() }),
        }
    }
    Freshness::Fresh(st)
}

/// Whether `inst` is one of the named targets (`all` names every stage).
fn is_target(inst: &Instance, targets: &[String]) -> bool {
    targets.is_empty() || targets.iter().any(|t| t == "all" || *t == inst.name || *t == inst.base)
}

/// The instances needed for `targets` (and everything upstream), in pipeline order.
pub fn select(p: &Pipeline, targets: &[String]) -> Result<Vec<usize>> {
    if targets.is_empty() || targets.iter().any(|t| t == "all") {
        return Ok((0..p.instances.len()).collect());
    }
    let mut want = vec![false; p.instances.len()];
    let mut stack = Vec::new();
    for t in targets {
        let hits: Vec<usize> =
            p.instances.iter().enumerate().filter(|(_, i)| &i.name == t || &i.base == t).map(|(k, _)| k).collect();
        if hits.is_empty() {
            let names: Vec<&str> = p.instances.iter().map(|i| i.base.as_str()).collect();
            return Err(anyhow!("no stage `{t}` in {}{}", p.file.display(), super::suggest::did_you_mean(t, &names)));
        }
        stack.extend(hits);
    }
    while let Some(k) = stack.pop() {
        if !want[k] {
            want[k] = true;
            for r in p.instances[k].inputs.values().flatten() {
                stack.push(p.index(&r.stage).expect("resolved input"));
            }
        }
    }
    Ok((0..p.instances.len()).filter(|&k| want[k]).collect())
}

struct Job {
    fingerprint: String,
    input_hashes: BTreeMap<String, Vec<String>>,
    reason: Dirty,
}

/// Set by SIGINT/SIGTERM (when the controller installs the handler): stop
/// dispatching, cancel what runs, end the run with the stages it cut short failed.
pub static CANCELLED: AtomicBool = AtomicBool::new(false);

/// Computes ready work units. Sends exactly one [`Finished`] per [`Launch`].
pub trait Executor: Sync {
    fn name(&self) -> &'static str;
    /// How many instances may be in flight at once.
    fn capacity(&self) -> usize;
    /// Starts computing `batch` (every launch found ready at the same moment, so
    /// an executor may group them, e.g. one job array per stage).
    fn launch<'scope, 'env>(
        &'env self,
        scope: &'scope std::thread::Scope<'scope, 'env>,
        p: &'env Pipeline,
        batch: Vec<Launch<'env>>,
        done: mpsc::Sender<Finished>,
    );
}

/// The units of one instance still to compute.
pub struct Launch<'a> {
    /// Index of the instance in the pipeline.
    pub idx: usize,
    pub inst: &'a Instance,
    /// (unit index within the instance, prepared unit).
    pub units: Vec<(usize, WorkUnit)>,
}

/// The outcome of one [`Launch`]: per unit index, its result.
pub struct Finished {
    pub idx: usize,
    pub results: Vec<(usize, Result<Done>)>,
}

/// Threads on this machine, up to `jobs` instances at once; the shards of a
/// sharded instance run one after another in its thread (each uses every core).
pub struct Local {
    pub jobs: usize,
    pub show_progress: bool,
}

impl Executor for Local {
    fn name(&self) -> &'static str {
        "local"
    }
    fn capacity(&self) -> usize {
        self.jobs.max(1)
    }
    fn launch<'scope, 'env>(
        &'env self,
        scope: &'scope std::thread::Scope<'scope, 'env>,
        p: &'env Pipeline,
        batch: Vec<Launch<'env>>,
        done: mpsc::Sender<Finished>,
    ) {
        for l in batch {
            let done = done.clone();
            scope.spawn(move || {
                let work =
                    || l.units.iter().map(|(k, u)| (*k, work::perform(p, l.inst, u, self.show_progress))).collect();
                // Concurrent stages each get their own rayon pool (of the global size; the OS
                // shares the cores). In one shared pool a stage's fine-grained parallel work
                // (the joins inside a GP factorisation) waits while its threads run another
                // stage's long tasks: an EP fit took 409 s beside `supervisor_eval`, 4.9 s alone.
                let results = match (self.jobs > 1)
                    .then(|| rayon::ThreadPoolBuilder::new().num_threads(rayon::current_num_threads()).build())
                {
                    Some(Ok(pool)) => pool.install(work),
                    _ => work(),
                };
                let _ = done.send(Finished { idx: l.idx, results });
            });
        }
    }
}

/// One stale instance being computed: its units and what came back.
struct InFlight {
    job: Job,
    units: Vec<WorkUnit>,
    results: BTreeMap<usize, Done>,
    /// Units whose result an earlier run computed (and died before committing).
    adopted: BTreeSet<usize>,
    t0: Instant,
    _running: Running,
}

/// Runs the pipeline; calls `on_stage` as each stage finishes (in completion order).
pub fn run(
    p: &Pipeline,
    workspace: &Path,
    opts: &RunOptions,
    executor: &dyn Executor,
    mut on_stage: impl FnMut(&StageReport),
) -> Result<Vec<StageReport>> {
    let dirs = Dirs::new(workspace);
    let selected = select(p, &opts.targets)?;
    if !opts.dry_run {
        // We hold the lock, so whoever left these is gone.
        clean_leftovers(&dirs, &p.name);
    }
    let mut known: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut reports: BTreeMap<usize, StageReport> = BTreeMap::new();
    let mut pending: Vec<usize> = selected.clone();
    let mut inflight: BTreeMap<usize, InFlight> = BTreeMap::new();

    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = mpsc::channel::<Finished>();
        loop {
            let cancelled = CANCELLED.load(Ordering::SeqCst);
            let mut batch: Vec<Launch> = Vec::new();
            let mut k = 0;
            while k < pending.len() {
                let idx = pending[k];
                let inst = &p.instances[idx];
                let ups: Vec<usize> =
                    inst.inputs.values().flatten().map(|r| p.index(&r.stage).expect("resolved")).collect();
                if ups.iter().any(|u| selected.contains(u) && !reports.contains_key(u)) {
                    k += 1;
                    continue;
                }
                let upstream_failed = ups
                    .iter()
                    .find(|u| reports.get(u).is_some_and(|r| matches!(r.status, Status::Failed | Status::Skipped)));
                if let Some(u) = upstream_failed {
                    let up = &p.instances[*u].name;
                    let rep = skipped(
                        inst,
                        Dirty::UpstreamStale { upstream: up.clone() },
                        format!("upstream stage `{up}` did not succeed"),
                    );
                    on_stage(&rep);
                    reports.insert(idx, rep);
                    pending.remove(k);
                    continue;
                }
                if cancelled {
                    let rep = skipped(inst, Dirty::Cancelled, "the run was cancelled before this stage started".into());
                    on_stage(&rep);
                    reports.insert(idx, rep);
                    pending.remove(k);
                    continue;
                }
                if !opts.dry_run && inflight.len() >= executor.capacity() {
                    k += 1;
                    continue;
                }
                let forced = opts.force && is_target(inst, &opts.targets);
                let (reason, fp, ih) = match evaluate(p, inst, &dirs, workspace, &known, opts.verify) {
                    Freshness::Fresh(st) if !forced => {
                        pending.remove(k);
                        known.insert(inst.name.clone(), hashes_of(&st));
                        let rep = report_of(inst, Status::Cached, None, false, &st, 0.0);
                        on_stage(&rep);
                        reports.insert(idx, rep);
                        continue;
                    }
                    Freshness::Fresh(st) => (Dirty::Forced, Some(st.fingerprint.clone()), Some(st.inputs.clone())),
                    Freshness::Stale { reason, fingerprint, input_hashes } => {
                        (if forced { Dirty::Forced } else { reason }, fingerprint, input_hashes)
                    }
                };
                if opts.dry_run {
                    // Downstream of a stage that would run is reported as stale too.
                    pending.remove(k);
                    let rep = StageReport {
                        stage: inst.name.clone(),
                        kind: inst.kind.kind().into(),
                        params: inst.params.json.clone(),
                        status: Status::Stale,
                        reason: Some(reason),
                        restored: false,
                        adopted: false,
                        seconds: 0.0,
                        wall_seconds: 0.0,
                        fingerprint: fp.unwrap_or_default(),
                        metrics: Metrics::new(),
                        outputs: outputs_of(inst),
                        error: None,
                    };
                    on_stage(&rep);
                    reports.insert(idx, rep);
                    continue;
                }
                let (Some(fingerprint), Some(input_hashes)) = (fp, ih) else {
                    unreachable!("upstreams finished, so input hashes are known")
                };
                if inflight.values().any(|f| f.job.fingerprint == fingerprint) {
                    // The same computation is running under another name: wait for it,
                    // then restore its outputs from the run cache.
                    k += 1;
                    continue;
                }
                pending.remove(k);
                let job = Job { fingerprint, input_hashes, reason };
                let t0 = Instant::now();
                // Sources and run-cache hits are quick: done here, not by the executor.
                let quick = if is_source(inst) {
                    Some(run_source(p, inst, &dirs, workspace, &job).map(|st| (st, false)))
                } else if !forced {
                    try_restore(p, inst, &dirs, workspace, &job).transpose().map(|r| r.map(|st| (st, true)))
                } else {
                    None
                };
                if let Some(res) = quick {
                    let rep = finish(inst, &job, res, t0.elapsed().as_secs_f64(), &mut known);
                    on_stage(&rep);
                    reports.insert(idx, rep);
                    continue;
                }
                match plan_units(p, inst, workspace, &job) {
                    Err(e) => {
                        let rep = failed(inst, &job, t0.elapsed().as_secs_f64(), e);
                        on_stage(&rep);
                        reports.insert(idx, rep);
                    }
                    Ok((units, results)) => {
                        let adopted: BTreeSet<usize> = results.keys().copied().collect();
                        let todo: Vec<(usize, WorkUnit)> =
                            units.iter().cloned().enumerate().filter(|(u, _)| !results.contains_key(u)).collect();
                        let running =
                            Running::start(&dirs, &p.name, &inst.name, &job.fingerprint, executor.name(), None)?;
                        inflight.insert(idx, InFlight { job, units, results, adopted, t0, _running: running });
                        if todo.is_empty() {
                            // Every unit finished in an earlier run that died before committing.
                            let _ = tx.send(Finished { idx, results: vec![] });
                        } else {
                            batch.push(Launch { idx, inst, units: todo });
                        }
                    }
                }
            }
            if !batch.is_empty() {
                executor.launch(scope, p, batch, tx.clone());
            }
            if inflight.is_empty() {
                if pending.is_empty() {
                    break;
                }
                continue;
            }
            let fin = rx.recv().expect("an executor is working");
            let idx = fin.idx;
            let inst = &p.instances[idx];
            let mut f = inflight.remove(&idx).expect("in flight");
            let mut errors = Vec::new();
            for (u, res) in fin.results {
                match res {
                    Ok(done) => {
                        f.results.insert(u, done);
                    }
                    Err(e) => errors.push(e),
                }
            }
            let secs = f.t0.elapsed().as_secs_f64();
            let rep = if let Some(e) = errors.into_iter().next() {
                failed(inst, &f.job, secs, e)
            } else {
                let res = commit(p, inst, &dirs, workspace, &f.job, &f.units, &f.results).map(|st| (st, false));
                let mut rep = finish(inst, &f.job, res, secs, &mut known);
                rep.adopted = rep.status == Status::Ran && f.adopted.len() == f.units.len();
                rep
            };
            for u in &f.units {
                let _ = fs::remove_dir_all(&u.dir);
            }
            if let Some(parent) = f.units.first().and_then(|u| u.shard.and(u.dir.parent())) {
                let _ = fs::remove_dir_all(parent);
            }
            on_stage(&rep);
            reports.insert(idx, rep);
        }
        Ok(())
    })?;
    let _ = fs::remove_dir(dirs.tmp_dir()); // only if empty: finished units not committed stay
    Ok(selected.iter().filter_map(|k| reports.remove(k)).collect())
}

fn hashes_of(st: &StageState) -> BTreeMap<String, String> {
    st.outputs.iter().map(|(n, r)| (n.clone(), r.hash.clone())).collect()
}

/// The report of a stage that was committed (or failed to be).
fn finish(
    inst: &Instance,
    job: &Job,
    res: Result<(StageState, bool)>,
    secs: f64,
    known: &mut BTreeMap<String, BTreeMap<String, String>>,
) -> StageReport {
    match res {
        Ok((st, restored)) => {
            known.insert(inst.name.clone(), hashes_of(&st));
            let status = if restored { Status::Cached } else { Status::Ran };
            let mut rep = report_of(
                inst,
                status,
                Some(job.reason.clone()),
                restored,
                &st,
                if restored { secs } else { st.seconds },
            );
            rep.wall_seconds = secs;
            rep
        }
        Err(e) => failed(inst, job, secs, e),
    }
}

fn failed(inst: &Instance, job: &Job, secs: f64, e: anyhow::Error) -> StageReport {
    StageReport {
        stage: inst.name.clone(),
        kind: inst.kind.kind().into(),
        params: inst.params.json.clone(),
        status: Status::Failed,
        reason: Some(job.reason.clone()),
        restored: false,
        adopted: false,
        seconds: secs,
        wall_seconds: secs,
        fingerprint: job.fingerprint.clone(),
        metrics: Metrics::new(),
        outputs: outputs_of(inst),
        error: Some(format!("{e:#}")),
    }
}

/// The units of a stale instance (one, or one per shard), each prepared in its
/// folder unless a finished result of the same computation is already there
/// (left by a run whose controller died): those are returned as done.
fn plan_units(p: &Pipeline, inst: &Instance, ws: &Path, job: &Job) -> Result<(Vec<WorkUnit>, BTreeMap<usize, Done>)> {
    let n = inst.kind.shards(&inst.params);
    let ws_abs = fs::canonicalize(ws).unwrap_or_else(|_| ws.to_path_buf());
    let tmp = ws_abs.join(".pipeline").join("tmp");
    let mut units = Vec::new();
    let mut done = BTreeMap::new();
    for k in 0..n {
        let shard = (n > 1).then_some((k, n));
        let unit = WorkUnit {
            workspace: ws_abs.clone(),
            pipeline_file: p.file.clone(),
            pipeline_hash: p.file_hash.clone(),
            overrides: p.overrides.clone(),
            stage: inst.name.clone(),
            kind: inst.kind.kind().into(),
            kind_version: inst.kind.version(),
            fingerprint: job.fingerprint.clone(),
            input_hashes: job.input_hashes.clone(),
            shard,
            dir: work::unit_dir(&tmp, &job.fingerprint, &inst.name, shard),
            binary: work::binary_id(),
            threads: Some(inst.resources.cpus),
        };
        match unit.finished() {
            Some(d) => {
                done.insert(k, d);
            }
            None => unit.prepare(inst).with_context(|| format!("preparing stage `{}`", inst.name))?,
        }
        units.push(unit);
    }
    Ok((units, done))
}

/// Removes what a dead run left in flight: its Slurm jobs are cancelled, unit
/// folders without `done.json` deleted. Finished units stay to be committed.
fn clean_leftovers(dirs: &Dirs, pipeline: &str) {
    let jobs: Vec<String> = state::load_running(dirs, pipeline).into_values().filter_map(|r| r.job_id).collect();
    if !jobs.is_empty() {
        super::slurm::cancel(&jobs);
    }
    let _ = fs::remove_dir_all(dirs.running_dir(pipeline));
    let Ok(rd) = fs::read_dir(dirs.tmp_dir()) else { return };
    for e in rd.flatten() {
        let dir = e.path();
        let finished = |d: &Path| d.join("done.json").exists();
        let shards: Vec<_> = fs::read_dir(&dir)
            .map(|r| {
                r.flatten()
                    .map(|e| e.path())
                    .filter(|p| p.is_dir() && p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("shard-")))
                    .collect()
            })
            .unwrap_or_default();
        if shards.is_empty() {
            if !finished(&dir) {
                let _ = remove_any(&dir);
            }
        } else {
            for s in shards.iter().filter(|s| !finished(s)) {
                let _ = fs::remove_dir_all(s);
            }
        }
    }
}

/// Merges a sharded instance's units (in the controller) and commits the result.
fn commit(
    p: &Pipeline,
    inst: &Instance,
    dirs: &Dirs,
    ws: &Path,
    job: &Job,
    units: &[WorkUnit],
    results: &BTreeMap<usize, Done>,
) -> Result<StageState> {
    let seconds: f64 = results.values().map(|d| d.seconds).sum();
    let (outputs, metrics) = if units.len() == 1 {
        (units[0].output_paths(inst), results[&0].metrics.clone())
    } else {
        let parts: Vec<ShardPart> = units
            .iter()
            .enumerate()
            .map(|(k, u)| ShardPart { outputs: u.output_paths(inst), metrics: results[&k].metrics.clone() })
            .collect();
        let dir = units[0].dir.parent().expect("shards have a parent").join("merged");
        let merged = WorkUnit { shard: None, dir, ..units[0].clone() };
        merged.prepare(inst)?;
        let outputs = merged.output_paths(inst);
        let ctx = work::context(p, inst, &merged.workspace, &job.fingerprint, outputs.clone(), false);
        let m = inst
            .kind
            .merge(&inst.params, &ctx, &parts)
            .with_context(|| format!("stage `{}` ({}): merging {} shards", inst.name, inst.kind.kind(), units.len()))?;
        let m = work::finite(m, &inst.name);
        if let Some(path) = outputs.get("metrics") {
            fs::write(path, serde_json::to_vec_pretty(&m)?)?;
        }
        (outputs, m)
    };
    for (name, path) in &outputs {
        if !path.exists() {
            return Err(anyhow!("stage `{}` ({}) did not write its output `{name}`", inst.name, inst.kind.kind()));
        }
    }
    // 2. into the run cache
    let cache = dirs.cache_dir(&job.fingerprint);
    let partial = cache.with_extension("partial");
    let _ = fs::remove_dir_all(&partial);
    fs::create_dir_all(&partial)?;
    for (name, path) in &outputs {
        fs::rename(path, partial.join(name)).with_context(|| format!("moving output `{name}` into the run cache"))?;
    }
    let mut st = new_state(p, inst, job, BTreeMap::new(), metrics, seconds);
    state::write_atomic(&partial.join("record.json"), &serde_json::to_vec_pretty(&st)?)?;
    let _ = fs::remove_dir_all(&cache);
    fs::rename(&partial, &cache)?;
    // 3. into place, 4. state
    materialize(inst, &cache, ws, &mut st)?;
    let hashes: BTreeMap<&String, &String> = st.outputs.iter().map(|(n, r)| (n, &r.hash)).collect();
    state::write_atomic(&cache.join("hashes.json"), &serde_json::to_vec(&hashes)?)?;
    state::save_state(&dirs.state_file(&p.name, &inst.name), &st)?;
    Ok(st)
}

fn outputs_of(inst: &Instance) -> BTreeMap<String, String> {
    inst.outputs.iter().map(|(n, (_, p))| (n.clone(), p.display().to_string())).collect()
}

fn skipped(inst: &Instance, reason: Dirty, error: String) -> StageReport {
    StageReport {
        stage: inst.name.clone(),
        kind: inst.kind.kind().into(),
        params: inst.params.json.clone(),
        status: Status::Skipped,
        reason: Some(reason),
        restored: false,
        adopted: false,
        seconds: 0.0,
        wall_seconds: 0.0,
        fingerprint: String::new(),
        metrics: Metrics::new(),
        outputs: outputs_of(inst),
        error: Some(error),
    }
}

fn report_of(
    inst: &Instance,
    status: Status,
    reason: Option<Dirty>,
    restored: bool,
    st: &StageState,
    seconds: f64,
) -> StageReport {
    StageReport {
        stage: inst.name.clone(),
        kind: inst.kind.kind().into(),
        params: inst.params.json.clone(),
        status,
        reason,
        restored,
        adopted: false,
        seconds,
        wall_seconds: seconds,
        fingerprint: st.fingerprint.clone(),
        metrics: st.metrics.clone(),
        outputs: outputs_of(inst),
        error: None,
    }
}

/// The running record of one stage instance, removed when dropped (success or failure).
struct Running {
    path: std::path::PathBuf,
}

impl Running {
    fn start(
        dirs: &Dirs,
        pipeline: &str,
        stage: &str,
        fp: &str,
        executor: &str,
        job_id: Option<String>,
    ) -> Result<Self> {
        let path = dirs.running_file(pipeline, stage);
        let rec = state::RunningRecord {
            stage: stage.into(),
            fingerprint: fp.into(),
            started_secs: super::clock::now_secs(),
            executor: executor.into(),
            job_id,
        };
        state::write_atomic(&path, &serde_json::to_vec(&rec)?)?;
        Ok(Self { path })
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        let _ = fs::remove_file(&self.path);
    }
}

/// Puts every cached output at its final path, atomically per output, and records it.
fn materialize(inst: &Instance, cache: &Path, ws: &Path, st: &mut StageState) -> Result<()> {
    for (name, (_, rel)) in &inst.outputs {
        let src = cache.join(name);
        let dst = ws.join(rel);
        let parent = dst.parent().expect("output path has a parent");
        fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        let fname = dst.file_name().and_then(|s| s.to_str()).unwrap_or("out");
        let staged = parent.join(format!(".{fname}.incoming{}", std::process::id()));
        let _ = remove_any(&staged);
        link_tree(&src, &staged).with_context(|| format!("placing output `{name}` at {}", dst.display()))?;
        if staged.is_dir() && dst.exists() {
            // A directory cannot replace a non-empty one in one rename: move the old one aside first.
            let old = parent.join(format!(".{fname}.old{}", std::process::id()));
            let _ = remove_any(&old);
            fs::rename(&dst, &old)?;
            fs::rename(&staged, &dst)?;
            let _ = remove_any(&old);
        } else {
            if dst.is_dir() {
                remove_any(&dst)?;
            }
            rename_into_place(&staged, &dst)?;
        }
        st.outputs.insert(name.clone(), state::record_output(ws, rel)?);
    }
    Ok(())
}

/// Renames the file `staged` onto `dst`. Where both are already links to the
/// same file (an output put in place again from the same cache entry),
/// rename(2) does nothing and leaves `staged` behind: it is removed then.
fn rename_into_place(staged: &Path, dst: &Path) -> std::io::Result<()> {
    fs::rename(staged, dst)?;
    if staged.symlink_metadata().is_ok() {
        fs::remove_file(staged)?;
    }
    Ok(())
}

fn remove_any(p: &Path) -> std::io::Result<()> {
    if p.is_dir() {
        fs::remove_dir_all(p)
    } else {
        fs::remove_file(p)
    }
}

/// Hard-links a file or a directory tree (copies where links are impossible).
fn link_tree(src: &Path, dst: &Path) -> std::io::Result<()> {
    if src.is_dir() {
        fs::create_dir_all(dst)?;
        for entry in fs::read_dir(src)? {
            let e = entry?;
            link_tree(&e.path(), &dst.join(e.file_name()))?;
        }
        Ok(())
    } else {
        fs::hard_link(src, dst).or_else(|_| fs::copy(src, dst).map(|_| ()))
    }
}

/// Restores outputs recorded under this fingerprint, if the cache entry is intact.
/// The cache shares inodes with earlier outputs, so an output edited in place would
/// also change its cached copy: every cached file is rehashed before it is trusted.
fn try_restore(p: &Pipeline, inst: &Instance, dirs: &Dirs, ws: &Path, job: &Job) -> Result<Option<StageState>> {
    let cache = dirs.cache_dir(&job.fingerprint);
    let Ok(bytes) = fs::read(cache.join("record.json")) else { return Ok(None) };
    let Ok(mut st) = serde_json::from_slice::<StageState>(&bytes) else { return Ok(None) };
    let Some(hashes) = fs::read(cache.join("hashes.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<BTreeMap<String, String>>(&b).ok())
    else {
        return Ok(None);
    };
    for name in inst.outputs.keys() {
        let ok = hashes.get(name).is_some_and(|h| state::hash_path(&cache.join(name)).ok().as_ref() == Some(h));
        if !ok {
            return Ok(None);
        }
    }
    st.outputs.clear();
    materialize(inst, &cache, ws, &mut st)?;
    state::save_state(&dirs.state_file(&p.name, &inst.name), &st)?;
    Ok(Some(st))
}

/// The state recorded for a finished stage.
fn new_state(
    p: &Pipeline,
    inst: &Instance,
    job: &Job,
    outputs: BTreeMap<String, state::OutputRecord>,
    metrics: Metrics,
    seconds: f64,
) -> StageState {
    StageState {
        fingerprint: job.fingerprint.clone(),
        kind: inst.kind.kind().into(),
        version: inst.kind.version(),
        params: inst.params.json.clone(),
        seed: p.seed,
        inputs: job.input_hashes.clone(),
        outputs,
        metrics,
        seconds,
        finished_at: super::clock::iso8601(super::clock::now_secs()),
    }
}

/// A `source` stage "runs" by hashing the external file.
fn run_source(p: &Pipeline, inst: &Instance, dirs: &Dirs, ws: &Path, job: &Job) -> Result<StageState> {
    let (_, rel) = &inst.outputs["data"];
    let abs = ws.join(rel);
    if !abs.exists() {
        return Err(anyhow!("stage `{}` (source): {} does not exist", inst.name, abs.display()));
    }
    let t0 = Instant::now();
    let rec = state::record_output(ws, rel).with_context(|| format!("hashing {}", abs.display()))?;
    let bytes: u64 = rec.stamps.iter().map(|s| s.size).sum();
    let outputs = BTreeMap::from([("data".to_string(), rec)]);
    let st =
        new_state(p, inst, job, outputs, Metrics::from([("bytes".into(), bytes as f64)]), t0.elapsed().as_secs_f64());
    state::save_state(&dirs.state_file(&p.name, &inst.name), &st)?;
    Ok(st)
}

/// One line of `pipeline status`.
pub struct StageStatus {
    pub stage: String,
    pub kind: String,
    /// Why it is stale; `None` when fresh.
    pub reason: Option<Dirty>,
    /// Content hash of each output, when fresh.
    pub outputs: BTreeMap<String, String>,
}

/// `pipeline status`: every instance, fresh or the first reason it is stale.
pub fn status(p: &Pipeline, workspace: &Path, verify: bool) -> Vec<StageStatus> {
    let dirs = Dirs::new(workspace);
    let mut known = BTreeMap::new();
    let mut out = Vec::new();
    for inst in &p.instances {
        let (stage, kind) = (inst.name.clone(), inst.kind.kind().to_string());
        match evaluate(p, inst, &dirs, workspace, &known, verify) {
            Freshness::Fresh(st) => {
                let outputs = hashes_of(&st);
                known.insert(inst.name.clone(), outputs.clone());
                out.push(StageStatus { stage, kind, reason: None, outputs });
            }
            Freshness::Stale { reason, .. } => {
                out.push(StageStatus { stage, kind, reason: Some(reason), outputs: BTreeMap::new() })
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn putting_a_file_in_place_over_a_link_to_itself_leaves_no_staged_copy() {
        let dir = tempfile::tempdir().unwrap();
        let (cached, dst, staged) =
            (dir.path().join("cached"), dir.path().join("out"), dir.path().join(".out.incoming"));
        fs::write(&cached, b"report").unwrap();
        fs::hard_link(&cached, &dst).unwrap();
        fs::hard_link(&cached, &staged).unwrap();
        rename_into_place(&staged, &dst).unwrap();
        assert!(!staged.exists(), "the staged link is left behind");
        assert_eq!(fs::read(&dst).unwrap(), b"report");
        // The ordinary case: a new file replaces the old one.
        fs::write(&staged, b"new").unwrap();
        rename_into_place(&staged, &dst).unwrap();
        assert!(!staged.exists());
        assert_eq!(fs::read(&dst).unwrap(), b"new");
        assert_eq!(fs::read(&cached).unwrap(), b"report", "the cached copy is untouched");
    }
}
