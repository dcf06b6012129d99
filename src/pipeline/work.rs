//! A unit of work: one stage instance, or one shard of a sharded one, computed
//! into its own temporary folder. The same [`perform`] runs it in a thread of
//! the controller (`local`) or in a cluster job (`pipeline exec --unit DIR`),
//! so a result does not depend on where it was computed.
//!
//! A unit folder `.pipeline/tmp/<fingerprint>-<instance>[/shard-K]/` holds
//! - `unit.json`: what to compute ([`WorkUnit`]), written by the controller;
//! - the outputs, written by the stage;
//! - `done.json` ([`Done`]), written atomically after every output is
//!   complete: only a unit with it is ever committed (a half-written result
//!   has none), and a controller that died can commit it on its next run;
//! - `failed.json` ([`Failed`]) instead when the stage returned an error.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::context::StageCtx;
use super::spec::{Instance, Override, Pipeline};
use super::stage::Metrics;
use super::state::{self, FingerprintInput};

/// What a worker needs to compute one unit, as the controller wrote it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WorkUnit {
    /// The workspace root (absolute; shared with cluster nodes).
    pub workspace: PathBuf,
    /// The pipeline file, relative to the workspace or absolute, and its hash.
    pub pipeline_file: PathBuf,
    pub pipeline_hash: String,
    pub overrides: Vec<Override>,
    /// Instance name (`gpc@success_walk,ep`).
    pub stage: String,
    pub kind: String,
    pub kind_version: u32,
    pub fingerprint: String,
    /// Content hashes of the inputs the fingerprint was made of.
    pub input_hashes: BTreeMap<String, Vec<String>>,
    /// Shard index and count, for a shard of a sharded kind.
    pub shard: Option<(usize, usize)>,
    /// This unit's folder (absolute).
    pub dir: PathBuf,
    /// Identity of the controller's binary ([`binary_id`]); a worker with another refuses.
    pub binary: String,
    /// Threads for the stage's parallel work (the job's cores); none = all.
    pub threads: Option<usize>,
}

/// Written by a unit that finished: its metrics and compute time.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Done {
    pub fingerprint: String,
    pub metrics: Metrics,
    pub seconds: f64,
}

/// Written by a unit whose stage returned an error or panicked.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Failed {
    pub error: String,
}

impl WorkUnit {
    pub fn unit_file(&self) -> PathBuf {
        self.dir.join("unit.json")
    }
    pub fn done_file(&self) -> PathBuf {
        self.dir.join("done.json")
    }
    pub fn failed_file(&self) -> PathBuf {
        self.dir.join("failed.json")
    }
    /// Where output `name` of this unit is written.
    pub fn output_path(&self, inst: &Instance, name: &str) -> PathBuf {
        let decl = &inst.outputs[name].0;
        self.dir.join("out").join(name).join(decl.file.trim_end_matches('/').rsplit('/').next().unwrap_or(name))
    }
    pub fn output_paths(&self, inst: &Instance) -> BTreeMap<String, PathBuf> {
        inst.outputs.keys().map(|n| (n.clone(), self.output_path(inst, n))).collect()
    }
    /// A finished result of exactly this computation, if the folder holds one.
    pub fn finished(&self) -> Option<Done> {
        let d: Done = serde_json::from_slice(&fs::read(self.done_file()).ok()?).ok()?;
        (d.fingerprint == self.fingerprint).then_some(d)
    }
    /// Why the unit failed, if its worker said so.
    pub fn failure(&self) -> Option<String> {
        let f: Failed = serde_json::from_slice(&fs::read(self.failed_file()).ok()?).ok()?;
        Some(f.error)
    }

    /// Creates the folder afresh (outputs' parent folders included) and writes `unit.json`.
    pub fn prepare(&self, inst: &Instance) -> Result<()> {
        let _ = fs::remove_dir_all(&self.dir);
        for (name, (decl, _)) in &inst.outputs {
            let path = self.output_path(inst, name);
            let dir = if decl.is_dir() { path.as_path() } else { path.parent().expect("has parent") };
            fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        state::write_atomic(&self.unit_file(), &serde_json::to_vec_pretty(self)?)?;
        Ok(())
    }
}

/// The unit folder of an instance (and shard) with this fingerprint.
pub fn unit_dir(tmp: &Path, fingerprint: &str, stage: &str, shard: Option<(usize, usize)>) -> PathBuf {
    let d = tmp.join(format!("{fingerprint}-{}", state::file_safe(stage)));
    match shard {
        Some((k, _)) => d.join(format!("shard-{k}")),
        None => d,
    }
}

/// Identity of the running binary: crate version and the BLAKE3 of the
/// executable, so a worker built from other code is never taken for this one.
pub fn binary_id() -> String {
    static ID: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    ID.get_or_init(|| {
        let exe = std::env::current_exe().ok();
        let hash = exe
            .as_deref()
            .and_then(|p| state::hash_file(p).ok())
            .map(|h| h.to_hex()[..16].to_string())
            .unwrap_or_else(|| "unknown".into());
        format!("{}+{hash}", env!("CARGO_PKG_VERSION"))
    })
    .clone()
}

/// The input paths of an instance, as the stage context wants them.
pub fn input_paths(p: &Pipeline, inst: &Instance, ws: &Path) -> BTreeMap<String, Vec<PathBuf>> {
    inst.inputs
        .iter()
        .map(|(name, refs)| {
            let paths =
                refs.iter().map(|r| ws.join(&p.get(&r.stage).expect("resolved").outputs[&r.output].1)).collect();
            (name.clone(), paths)
        })
        .collect()
}

/// The context a stage runs with, writing into `outputs`.
pub fn context(
    p: &Pipeline,
    inst: &Instance,
    ws: &Path,
    fingerprint: &str,
    outputs: BTreeMap<String, PathBuf>,
    show_progress: bool,
) -> StageCtx {
    StageCtx {
        stage: inst.name.clone(),
        kind: inst.kind.kind(),
        version: inst.kind.version(),
        seed: p.seed,
        pipeline: p.name.clone(),
        workspace: ws.to_path_buf(),
        fingerprint: fingerprint.to_string(),
        params_json: inst.params.json.clone(),
        inputs: input_paths(p, inst, ws),
        input_stages: inst
            .inputs
            .iter()
            .map(|(n, refs)| (n.clone(), refs.iter().map(|r| r.stage.clone()).collect()))
            .collect(),
        outputs,
        show_progress,
    }
}

/// Computes one prepared unit in this process and writes `done.json` (or
/// `failed.json`). Non-finite metrics are dropped with a warning (JSON has no NaN).
pub fn perform(p: &Pipeline, inst: &Instance, unit: &WorkUnit, show_progress: bool) -> Result<Done> {
    let outputs = unit.output_paths(inst);
    let ctx = context(p, inst, &unit.workspace, &unit.fingerprint, outputs.clone(), show_progress);
    let t0 = Instant::now();
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match unit.shard {
        Some((k, n)) => inst.kind.run_shard(&inst.params, &ctx, k, n),
        None => inst.kind.run(&inst.params, &ctx),
    }));
    let seconds = t0.elapsed().as_secs_f64();
    let what = match unit.shard {
        Some((k, n)) => format!("stage `{}` ({}) shard {k} of {n}", inst.name, inst.kind.kind()),
        None => format!("stage `{}` ({})", inst.name, inst.kind.kind()),
    };
    let outcome = match result {
        Ok(Ok(m)) => Ok(finite(m, &inst.name)),
        Ok(Err(e)) => Err(e.context(format!("{what} failed"))),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            Err(anyhow!("{what} panicked: {msg}"))
        }
    };
    let metrics = match outcome {
        Ok(m) => m,
        Err(e) => {
            let _ = state::write_atomic(&unit.failed_file(), &serde_json::to_vec(&Failed { error: format!("{e:#}") })?);
            return Err(e);
        }
    };
    if unit.shard.is_none() {
        if let Some(m) = outputs.get("metrics") {
            fs::write(m, serde_json::to_vec_pretty(&metrics)?)?;
        }
        for (name, path) in &outputs {
            let empty_dir = path.is_dir() && fs::read_dir(path).map(|mut d| d.next().is_none()).unwrap_or(true);
            if !path.exists() || empty_dir {
                bail!("{what} did not write its output `{name}`");
            }
        }
    }
    let done = Done { fingerprint: unit.fingerprint.clone(), metrics, seconds };
    state::write_atomic(&unit.done_file(), &serde_json::to_vec_pretty(&done)?)?;
    Ok(done)
}

/// Drops non-finite metrics with a warning.
pub fn finite(mut m: Metrics, stage: &str) -> Metrics {
    m.retain(|k, v| {
        let ok = v.is_finite();
        if !ok {
            eprintln!("warning: stage `{stage}`: metric `{k}` is {v}; not recorded");
        }
        ok
    });
    m
}

/// `pipeline exec --unit DIR`: the worker inside a cluster job. Loads the
/// pipeline as the controller did, refuses to compute under a fingerprint it
/// would not produce itself (other binary, kind version, parameters or seed),
/// then performs the unit.
pub fn exec(unit_dir: &Path, kinds: &'static super::stage::Registry) -> Result<Done> {
    let res = exec_checked(unit_dir, kinds);
    if let Err(e) = &res {
        // The controller reads why from here (a refusal happens before the stage could say so).
        let failed = unit_dir.join("failed.json");
        if !failed.exists() {
            let _ = state::write_atomic(&failed, &serde_json::to_vec(&Failed { error: format!("{e:#}") })?);
        }
    }
    res
}

fn exec_checked(unit_dir: &Path, kinds: &'static super::stage::Registry) -> Result<Done> {
    let file = unit_dir.join("unit.json");
    let unit: WorkUnit =
        serde_json::from_slice(&fs::read(&file).with_context(|| format!("reading {}", file.display()))?)
            .with_context(|| format!("parsing {}", file.display()))?;
    let mine = binary_id();
    if unit.binary != mine {
        bail!(
            "refusing to run stage `{}`: this worker's binary is {mine}, the controller submitted it from {} \
             (rebuild, or use the same binary on every node)",
            unit.stage,
            unit.binary
        );
    }
    let pipeline_file = if unit.pipeline_file.is_absolute() {
        unit.pipeline_file.clone()
    } else {
        unit.workspace.join(&unit.pipeline_file)
    };
    let p = super::spec::load(&pipeline_file, &unit.overrides, kinds).map_err(|e| anyhow!("{e}"))?;
    if p.file_hash != unit.pipeline_hash {
        bail!(
            "refusing to run stage `{}`: {} changed since the run was submitted",
            unit.stage,
            pipeline_file.display()
        );
    }
    let inst =
        p.get(&unit.stage).ok_or_else(|| anyhow!("no stage instance `{}` in {}", unit.stage, p.file.display()))?;
    if inst.kind.kind() != unit.kind || inst.kind.version() != unit.kind_version {
        bail!(
            "refusing to run stage `{}`: the controller submitted kind `{}` version {}, this worker has `{}` version {}",
            unit.stage,
            unit.kind,
            unit.kind_version,
            inst.kind.kind(),
            inst.kind.version()
        );
    }
    let fp = FingerprintInput {
        kind: inst.kind.kind(),
        version: inst.kind.version(),
        params: &inst.params.json,
        seed: p.seed,
        inputs: &unit.input_hashes,
    }
    .hash();
    if fp != unit.fingerprint {
        bail!(
            "refusing to run stage `{}`: its fingerprint here is {fp}, the controller submitted {}",
            unit.stage,
            unit.fingerprint
        );
    }
    if let Some(n) = unit.threads {
        let _ = rayon::ThreadPoolBuilder::new().num_threads(n.max(1)).build_global();
    }
    perform(&p, inst, &unit, false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A shard's metrics go to disk as JSON and come back for the merge
    /// (Slurm); they must come back bit for bit, or a merged sum differs
    /// from the local run's in its last bits (serde_json's default float
    /// parser is not exact; the crate's `float_roundtrip` feature is).
    #[test]
    fn metrics_survive_the_done_file_bit_for_bit() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut metrics = Metrics::new();
        for i in 0..20_000 {
            let v: f64 = rng.random::<f64>() * 10f64.powi(rng.random_range(-6..6));
            metrics.insert(format!("m{i}"), v);
        }
        metrics.insert("sum".into(), 383.66999999997915);
        let done = Done { fingerprint: "f".into(), metrics: metrics.clone(), seconds: 1.0 };
        let back: Done = serde_json::from_slice(&serde_json::to_vec(&done).unwrap()).unwrap();
        let bad: Vec<_> = metrics.iter().filter(|(k, v)| back.metrics[*k].to_bits() != v.to_bits()).take(3).collect();
        assert!(bad.is_empty(), "{bad:?}");
    }
}
