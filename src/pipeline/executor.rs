//! Runs a validated pipeline: decides per stage whether it is fresh, restores
//! from the run cache, or runs it; commits outputs atomically; records state.
//!
//! Commit protocol for one stage (each step survives `kill -9`):
//! 1. the stage writes into `.pipeline/tmp/<fingerprint>/`;
//! 2. on success the outputs move (rename) to `.pipeline/cache/<fp>.partial/`,
//!    get a `record.json`, and the folder is renamed to `.pipeline/cache/<fp>/`;
//! 3. each output is hard-linked (or copied) next to its final path and renamed
//!    over it;
//! 4. the stage's state file is replaced atomically.
//!
//! A crash before 4 leaves the old state, whose recorded stamps no longer match
//! a replaced output, so `status` calls the stage stale, never fresh.

use std::collections::BTreeMap;
use std::fs;
use std::path::Path;
use std::sync::mpsc;
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use serde::Serialize;

use super::context::StageCtx;
use super::spec::{Instance, Pipeline};
use super::state::{self, Dirs, Dirty, FingerprintInput, StageState};
use crate::stages::{Metrics, OutputRoot};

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
    pub seconds: f64,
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

/// Runs the pipeline; calls `on_stage` as each stage finishes (in completion order).
pub fn run(
    p: &Pipeline,
    workspace: &Path,
    opts: &RunOptions,
    mut on_stage: impl FnMut(&StageReport),
) -> Result<Vec<StageReport>> {
    let dirs = Dirs::new(workspace);
    let selected = select(p, &opts.targets)?;
    if !opts.dry_run {
        // We hold the lock: leftovers of a crashed run are garbage.
        let _ = fs::remove_dir_all(dirs.tmp_dir());
    }
    let mut known: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    let mut reports: BTreeMap<usize, StageReport> = BTreeMap::new();
    let mut pending: Vec<usize> = selected.clone();
    let jobs = opts.jobs.max(1);

    std::thread::scope(|scope| -> Result<()> {
        let (tx, rx) = mpsc::channel::<(usize, Job, Result<(StageState, bool)>, f64)>();
        let mut running = 0usize;
        let mut inflight: std::collections::BTreeSet<String> = std::collections::BTreeSet::new();
        loop {
            // Dispatch every ready stage (all selected upstreams finished).
            let mut k = 0;
            while k < pending.len() {
                let idx = pending[k];
                let inst = &p.instances[idx];
                let ups: Vec<usize> =
                    inst.inputs.values().flatten().map(|r| p.index(&r.stage).expect("resolved")).collect();
                let blocked = ups.iter().any(|u| selected.contains(u) && !reports.contains_key(u));
                if blocked {
                    k += 1;
                    continue;
                }
                let upstream_failed = ups
                    .iter()
                    .find(|u| reports.get(u).is_some_and(|r| matches!(r.status, Status::Failed | Status::Skipped)));
                if let Some(u) = upstream_failed {
                    let rep = skipped(inst, &p.instances[*u].name);
                    on_stage(&rep);
                    reports.insert(idx, rep);
                    pending.remove(k);
                    continue;
                }
                if !opts.dry_run && running >= jobs {
                    k += 1;
                    continue;
                }
                pending.remove(k);
                let forced = opts.force && is_target(inst, &opts.targets);
                match evaluate(p, inst, &dirs, workspace, &known, opts.verify) {
                    Freshness::Fresh(st) if !forced => {
                        known.insert(
                            inst.name.clone(),
                            st.outputs.iter().map(|(n, r)| (n.clone(), r.hash.clone())).collect(),
                        );
                        let rep = report_of(inst, Status::Cached, None, false, &st, 0.0);
                        on_stage(&rep);
                        reports.insert(idx, rep);
                    }
                    fresh_or_stale => {
                        let (reason, fp, ih) = match fresh_or_stale {
                            Freshness::Fresh(st) => {
                                (Dirty::Forced, Some(st.fingerprint.clone()), Some(st.inputs.clone()))
                            }
                            Freshness::Stale { reason, fingerprint, input_hashes } => {
                                (if forced { Dirty::Forced } else { reason }, fingerprint, input_hashes)
                            }
                        };
                        if opts.dry_run {
                            // Downstream of a stage that would run is reported as stale too.
                            let rep = StageReport {
                                stage: inst.name.clone(),
                                kind: inst.kind.kind().into(),
                                params: inst.params.json.clone(),
                                status: Status::Stale,
                                reason: Some(reason),
                                restored: false,
                                seconds: 0.0,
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
                        if inflight.contains(&fingerprint) {
                            // The same computation is running under another name: wait for it,
                            // then restore its outputs from the run cache.
                            pending.insert(k, idx);
                            k += 1;
                            continue;
                        }
                        inflight.insert(fingerprint.clone());
                        let job = Job { fingerprint, input_hashes, reason };
                        let tx = tx.clone();
                        let dirs = dirs.clone();
                        running += 1;
                        scope.spawn(move || {
                            let t0 = Instant::now();
                            let res = execute(p, inst, &dirs, workspace, &job, opts, forced);
                            let _ = tx.send((idx, job, res, t0.elapsed().as_secs_f64()));
                        });
                    }
                }
            }
            if running == 0 {
                if pending.is_empty() {
                    break;
                }
                continue; // newly unblocked (e.g. after a dry-run report)
            }
            let (idx, job, res, secs) = rx.recv().expect("a worker is running");
            running -= 1;
            inflight.remove(&job.fingerprint);
            let inst = &p.instances[idx];
            let rep = match res {
                Ok((st, restored)) => {
                    known.insert(
                        inst.name.clone(),
                        st.outputs.iter().map(|(n, r)| (n.clone(), r.hash.clone())).collect(),
                    );
                    let status = if restored { Status::Cached } else { Status::Ran };
                    report_of(inst, status, Some(job.reason), restored, &st, if restored { secs } else { st.seconds })
                }
                Err(e) => StageReport {
                    stage: inst.name.clone(),
                    kind: inst.kind.kind().into(),
                    params: inst.params.json.clone(),
                    status: Status::Failed,
                    reason: Some(job.reason),
                    restored: false,
                    seconds: secs,
                    fingerprint: job.fingerprint.clone(),
                    metrics: Metrics::new(),
                    outputs: outputs_of(inst),
                    error: Some(format!("{e:#}")),
                },
            };
            on_stage(&rep);
            reports.insert(idx, rep);
        }
        Ok(())
    })?;
    let _ = fs::remove_dir_all(dirs.tmp_dir());
    Ok(selected.iter().filter_map(|k| reports.remove(k)).collect())
}

fn outputs_of(inst: &Instance) -> BTreeMap<String, String> {
    inst.outputs.iter().map(|(n, (_, p))| (n.clone(), p.display().to_string())).collect()
}

fn skipped(inst: &Instance, because: &str) -> StageReport {
    StageReport {
        stage: inst.name.clone(),
        kind: inst.kind.kind().into(),
        params: inst.params.json.clone(),
        status: Status::Skipped,
        reason: Some(Dirty::UpstreamStale { upstream: because.into() }),
        restored: false,
        seconds: 0.0,
        fingerprint: String::new(),
        metrics: Metrics::new(),
        outputs: outputs_of(inst),
        error: Some(format!("upstream stage `{because}` did not succeed")),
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
        seconds,
        fingerprint: st.fingerprint.clone(),
        metrics: st.metrics.clone(),
        outputs: outputs_of(inst),
        error: None,
    }
}

/// Restores from the run cache or runs the stage, then commits. Returns the new state
/// and whether it was a restore.
fn execute(
    p: &Pipeline,
    inst: &Instance,
    dirs: &Dirs,
    ws: &Path,
    job: &Job,
    opts: &RunOptions,
    forced: bool,
) -> Result<(StageState, bool)> {
    if is_source(inst) {
        return run_source(p, inst, dirs, ws, job);
    }
    if !forced {
        if let Some(st) = try_restore(p, inst, dirs, ws, job)? {
            return Ok((st, true));
        }
    }
    let tmp = dirs.tmp_dir().join(format!("{}-{}", job.fingerprint, state::file_safe(&inst.name)));
    let _ = fs::remove_dir_all(&tmp);
    fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let mut outputs = BTreeMap::new();
    for (name, (decl, _)) in &inst.outputs {
        let path = tmp.join(name).join(decl.file.trim_end_matches('/').rsplit('/').next().unwrap_or(name));
        if decl.is_dir() {
            fs::create_dir_all(&path)?;
        } else {
            fs::create_dir_all(path.parent().expect("has parent"))?;
        }
        outputs.insert(name.clone(), path);
    }
    let mut inputs = BTreeMap::new();
    for (name, refs) in &inst.inputs {
        let paths = refs
            .iter()
            .map(|r| {
                let up = p.get(&r.stage).expect("resolved");
                ws.join(&up.outputs[&r.output].1)
            })
            .collect();
        inputs.insert(name.clone(), paths);
    }
    let ctx = StageCtx {
        stage: inst.name.clone(),
        kind: inst.kind.kind(),
        version: inst.kind.version(),
        seed: p.seed,
        pipeline: p.name.clone(),
        workspace: ws.to_path_buf(),
        fingerprint: job.fingerprint.clone(),
        params_json: inst.params.json.clone(),
        inputs,
        input_stages: inst
            .inputs
            .iter()
            .map(|(n, refs)| (n.clone(), refs.iter().map(|r| r.stage.clone()).collect()))
            .collect(),
        outputs: outputs.clone(),
        show_progress: opts.show_progress,
    };
    let t0 = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| inst.kind.run(&inst.params, &ctx)));
    let seconds = t0.elapsed().as_secs_f64();
    let metrics = match result {
        Ok(Ok(mut m)) => {
            // JSON has no NaN: a non-finite metric is dropped (with a warning), not recorded as null.
            m.retain(|k, v| {
                let ok = v.is_finite();
                if !ok {
                    eprintln!("warning: stage `{}`: metric `{k}` is {v}; not recorded", inst.name);
                }
                ok
            });
            m
        }
        Ok(Err(e)) => {
            let _ = fs::remove_dir_all(&tmp);
            return Err(e.context(format!("stage `{}` ({}) failed", inst.name, inst.kind.kind())));
        }
        Err(panic) => {
            let _ = fs::remove_dir_all(&tmp);
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            return Err(anyhow!("stage `{}` ({}) panicked: {msg}", inst.name, inst.kind.kind()));
        }
    };
    if let Some(m) = outputs.get("metrics") {
        fs::write(m, serde_json::to_vec_pretty(&metrics)?)?;
    }
    for (name, path) in &outputs {
        let empty_dir = path.is_dir() && fs::read_dir(path).map(|mut d| d.next().is_none()).unwrap_or(true);
        if !path.exists() || empty_dir {
            let _ = fs::remove_dir_all(&tmp);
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
    let _ = fs::remove_dir_all(&tmp);
    // 3. into place, 4. state
    materialize(inst, &cache, ws, &mut st)?;
    let hashes: BTreeMap<&String, &String> = st.outputs.iter().map(|(n, r)| (n, &r.hash)).collect();
    state::write_atomic(&cache.join("hashes.json"), &serde_json::to_vec(&hashes)?)?;
    state::save_state(&dirs.state_file(&p.name, &inst.name), &st)?;
    Ok((st, false))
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
            fs::rename(&staged, &dst)?;
        }
        st.outputs.insert(name.clone(), state::record_output(ws, rel)?);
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
fn run_source(p: &Pipeline, inst: &Instance, dirs: &Dirs, ws: &Path, job: &Job) -> Result<(StageState, bool)> {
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
    Ok((st, false))
}

/// `pipeline status`: every instance, fresh or the first reason it is stale.
pub fn status(p: &Pipeline, workspace: &Path, verify: bool) -> Vec<(String, String, Option<Dirty>)> {
    let dirs = Dirs::new(workspace);
    let mut known = BTreeMap::new();
    let mut out = Vec::new();
    for inst in &p.instances {
        match evaluate(p, inst, &dirs, workspace, &known, verify) {
            Freshness::Fresh(st) => {
                known.insert(inst.name.clone(), st.outputs.iter().map(|(n, r)| (n.clone(), r.hash.clone())).collect());
                out.push((inst.name.clone(), inst.kind.kind().to_string(), None));
            }
            Freshness::Stale { reason, .. } => {
                out.push((inst.name.clone(), inst.kind.kind().to_string(), Some(reason)))
            }
        }
    }
    out
}
