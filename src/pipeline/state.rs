//! Fingerprints, content hashes and the per-stage state records.
//!
//! | hashed into a stage's fingerprint | why                                  |
//! |-----------------------------------|--------------------------------------|
//! | kind name and kind version        | a semantic change of the code        |
//! | canonical params (JSON, struct order, defaults filled) | the configuration |
//! | the pipeline's base seed          | randomness                           |
//! | content hash of every input       | the data it reads                    |
//!
//! Not hashed: wall-clock time, thread count, stage name (renaming a stage
//! keeps its cache), the compiler version (bump the kind version instead).
//!
//! A stage is fresh iff its recorded fingerprint equals the current one and
//! every output exists with its recorded size and mtime (`--verify`: its
//! recorded BLAKE3 hash). State files are written atomically (temp + rename).

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use serde::{Deserialize, Serialize};

use super::stage::Metrics;

/// Size and modification time of one file: the cheap freshness check.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileStamp {
    /// Path relative to the output root ("" for a single file).
    pub rel: String,
    pub size: u64,
    pub mtime_ns: i128,
}

/// One recorded output: where it is, its stamps and its content hash.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputRecord {
    pub path: String,
    pub hash: String,
    pub stamps: Vec<FileStamp>,
}

/// What the engine remembers of a stage's last successful run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StageState {
    pub fingerprint: String,
    pub kind: String,
    pub version: u32,
    pub params: serde_json::Value,
    pub seed: u64,
    /// Input name → content hashes of the upstream outputs, in order.
    pub inputs: BTreeMap<String, Vec<String>>,
    pub outputs: BTreeMap<String, OutputRecord>,
    pub metrics: Metrics,
    pub seconds: f64,
    pub finished_at: String,
}

/// What goes into a fingerprint, field by field (so a difference can be explained).
#[derive(Debug, Clone, Serialize)]
pub struct FingerprintInput<'a> {
    pub kind: &'a str,
    pub version: u32,
    pub params: &'a serde_json::Value,
    pub seed: u64,
    pub inputs: &'a BTreeMap<String, Vec<String>>,
}

impl FingerprintInput<'_> {
    pub fn hash(&self) -> String {
        let json = serde_json::to_vec(self).expect("fingerprint input serialises");
        blake3::hash(&json).to_hex()[..32].to_string()
    }
}

/// Why a stage must run: the first difference found, cargo-fingerprint style.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum Dirty {
    NeverRun,
    StateDamaged {
        message: String,
    },
    CodeVersionChanged {
        old: u32,
        new: u32,
    },
    KindChanged {
        old: String,
        new: String,
    },
    /// `None`: the key is absent on that side (the stage's code gained or lost a parameter).
    ParamChanged {
        key: String,
        #[serde(skip_serializing_if = "Option::is_none")]
        old: Option<serde_json::Value>,
        #[serde(skip_serializing_if = "Option::is_none")]
        new: Option<serde_json::Value>,
    },
    SeedChanged {
        old: u64,
        new: u64,
    },
    InputChanged {
        input: String,
        upstream: String,
    },
    UpstreamStale {
        upstream: String,
    },
    OutputMissing {
        output: String,
        path: String,
    },
    OutputModified {
        output: String,
        path: String,
    },
    SourceChanged {
        path: String,
    },
    Forced,
    Cancelled,
}

impl std::fmt::Display for Dirty {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Dirty::NeverRun => write!(f, "never run"),
            Dirty::StateDamaged { message } => write!(f, "state file damaged ({message})"),
            Dirty::CodeVersionChanged { old, new } => write!(f, "stage code version changed from {old} to {new}"),
            Dirty::KindChanged { old, new } => write!(f, "kind changed from `{old}` to `{new}`"),
            Dirty::ParamChanged { key, old, new } => match (old, new) {
                (Some(o), Some(n)) => write!(f, "the parameter `{key}` changed from {} to {}", show(o), show(n)),
                (None, Some(n)) => write!(f, "the stage gained the parameter `{key}` (now {})", show(n)),
                (Some(o), None) => write!(f, "the stage no longer has the parameter `{key}` (was {})", show(o)),
                (None, None) => write!(f, "the parameter `{key}` changed"),
            },
            Dirty::SeedChanged { old, new } => write!(f, "the seed changed from {old} to {new}"),
            Dirty::InputChanged { input, upstream } => write!(f, "input `{input}` changed (from `{upstream}`)"),
            Dirty::UpstreamStale { upstream } => write!(f, "upstream stage `{upstream}` is stale"),
            Dirty::OutputMissing { output, path } => write!(f, "output `{output}` is missing ({path})"),
            Dirty::OutputModified { output, path } => write!(f, "output `{output}` was modified ({path})"),
            Dirty::SourceChanged { path } => write!(f, "source file changed ({path})"),
            Dirty::Forced => write!(f, "forced"),
            Dirty::Cancelled => write!(f, "the run was cancelled"),
        }
    }
}

fn show(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "(unset)".into(),
        other => other.to_string(),
    }
}

/// First parameter that differs between two canonical param objects, with
/// its old and new value (`None`: absent on that side, as when a new version
/// of a stage adds a parameter, even one whose default is unset).
#[allow(clippy::type_complexity)]
pub fn param_diff(
    old: &serde_json::Value,
    new: &serde_json::Value,
) -> Option<(String, Option<serde_json::Value>, Option<serde_json::Value>)> {
    let empty = serde_json::Map::new();
    let o = old.as_object().unwrap_or(&empty);
    let n = new.as_object().unwrap_or(&empty);
    for (k, nv) in n {
        let ov = o.get(k);
        if ov != Some(nv) {
            return Some((k.clone(), ov.cloned(), Some(nv.clone())));
        }
    }
    for (k, ov) in o {
        if !n.contains_key(k) {
            return Some((k.clone(), Some(ov.clone()), None));
        }
    }
    None
}

fn mtime_ns(meta: &fs::Metadata) -> i128 {
    meta.modified().ok().and_then(|t| t.duration_since(UNIX_EPOCH).ok()).map(|d| d.as_nanos() as i128).unwrap_or(0)
}

/// Files under `root` (itself if a file), sorted by relative path.
pub fn list_files(root: &Path) -> std::io::Result<Vec<(String, PathBuf)>> {
    let meta = fs::metadata(root)?;
    if meta.is_file() {
        return Ok(vec![(String::new(), root.to_path_buf())]);
    }
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in fs::read_dir(&dir)? {
            let p = entry?.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(root).unwrap_or(&p).to_string_lossy().replace('\\', "/");
                out.push((rel, p));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Size/mtime stamps of a file or every file of a directory.
pub fn stamps(root: &Path) -> std::io::Result<Vec<FileStamp>> {
    list_files(root)?
        .into_iter()
        .map(|(rel, p)| {
            let m = fs::metadata(&p)?;
            Ok(FileStamp { rel, size: m.len(), mtime_ns: mtime_ns(&m) })
        })
        .collect()
}

/// Content identity of a file: BLAKE3 of what it holds, not of how it was made.
///
/// | file | hashed |
/// |---|---|
/// | Parquet (`PAR1` at both ends, whatever its name) | the data pages, the schema, the row count and every key-value pair except the `gaitlab.` provenance keys (commit, crate and kind version, fingerprint, params, stage); `gaitlab.units` is kept |
/// | `metrics.json` (`metrics` in the run cache) | the metrics without the wall-clock timing ones ([`is_timing_metric`]) |
/// | anything else | every byte |
///
/// So a rerun after a commit that writes equal data has an equal hash, and its
/// downstream stays fresh. A file that does not parse as what its name says is
/// hashed byte for byte.
pub fn hash_file(path: &Path) -> std::io::Result<blake3::Hash> {
    // Decided by content, not by name: in the run cache an output is stored under
    // its output name (`data`, `metrics`), not its file name.
    let name = path.file_name().and_then(|s| s.to_str()).unwrap_or("");
    if name == "metrics.json" || name == "metrics" {
        let bytes = fs::read(path)?;
        if let Ok(mut m) = serde_json::from_slice::<BTreeMap<String, serde_json::Value>>(&bytes) {
            m.retain(|k, _| !is_timing_metric(k));
            let mut h = blake3::Hasher::new();
            h.update(b"gaitlab metrics identity v1\0");
            h.update(&serde_json::to_vec(&m).expect("metrics serialise"));
            return Ok(h.finalize());
        }
        return Ok(blake3::hash(&bytes));
    }
    if is_parquet(path)? {
        let bytes = fs::read(path)?;
        if let Some(h) = parquet_identity(&bytes) {
            return Ok(h);
        }
        return Ok(blake3::hash(&bytes));
    }
    let mut h = blake3::Hasher::new();
    h.update_mmap_rayon(path)?;
    Ok(h.finalize())
}

/// `PAR1` at both ends.
fn is_parquet(path: &Path) -> std::io::Result<bool> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = fs::File::open(path)?;
    let len = f.metadata()?.len();
    if len < 12 {
        return Ok(false);
    }
    let (mut head, mut tail) = ([0u8; 4], [0u8; 4]);
    f.read_exact(&mut head)?;
    f.seek(SeekFrom::End(-4))?;
    f.read_exact(&mut tail)?;
    Ok(&head == b"PAR1" && &tail == b"PAR1")
}

/// Provenance keys our writer puts in Parquet footers that describe how a file was made.
const PROVENANCE_PREFIX: &str = "gaitlab.";
/// Provenance-prefixed keys that describe the content and stay in its identity.
const CONTENT_KEYS: &[&str] = &["gaitlab.units"];

/// The content identity of a Parquet file, or `None` if it is not one.
///
/// A Parquet file is `PAR1`, the column chunks, the footer (thrift metadata),
/// its length (u32 LE) and `PAR1`. The chunks come before the footer and do not
/// depend on the key-value metadata in it, so they are hashed as bytes; of the
/// footer only the schema, the row count and the non-provenance key-value pairs.
fn parquet_identity(bytes: &[u8]) -> Option<blake3::Hash> {
    let n = bytes.len();
    if n < 12 || &bytes[..4] != b"PAR1" || &bytes[n - 4..] != b"PAR1" {
        return None;
    }
    let footer_len = u32::from_le_bytes(bytes[n - 8..n - 4].try_into().ok()?) as usize;
    let footer_start = n.checked_sub(8 + footer_len)?;
    if footer_start < 4 {
        return None;
    }
    let meta = parquet::file::metadata::ParquetMetaDataReader::decode_metadata(&bytes[footer_start..n - 8]).ok()?;
    let fm = meta.file_metadata();
    let mut schema = Vec::new();
    parquet::schema::printer::print_schema(&mut schema, fm.schema());
    let mut kv: Vec<(&str, &str)> = fm
        .key_value_metadata()
        .map(|v| {
            v.iter()
                .filter(|k| !k.key.starts_with(PROVENANCE_PREFIX) || CONTENT_KEYS.contains(&k.key.as_str()))
                .map(|k| (k.key.as_str(), k.value.as_deref().unwrap_or("")))
                .collect()
        })
        .unwrap_or_default();
    kv.sort();
    let mut h = blake3::Hasher::new();
    h.update(b"gaitlab parquet identity v1\0");
    h.update(&(footer_start as u64).to_le_bytes());
    h.update(&bytes[..footer_start]);
    h.update(&schema);
    h.update(&fm.num_rows().to_le_bytes());
    for (k, v) in kv {
        h.update(&(k.len() as u64).to_le_bytes());
        h.update(k.as_bytes());
        h.update(&(v.len() as u64).to_le_bytes());
        h.update(v.as_bytes());
    }
    Some(h.finalize())
}

/// True for metrics measured on the wall clock (`wall_seconds`, `fit_seconds`,
/// `sim_seconds_per_wall_second`, …): they differ between equal reruns, so they
/// stay out of content identity (and reports show them only as run facts).
/// `sim_seconds` (simulated time) is not one.
pub fn is_timing_metric(name: &str) -> bool {
    name.contains("wall") || name == "fit_seconds" || name.ends_with("_fit_seconds") || name == "elapsed_seconds"
}

/// Content hash of a file, or of a directory as the hash of its (path, file hash) list.
pub fn hash_path(root: &Path) -> std::io::Result<String> {
    let files = list_files(root)?;
    if files.len() == 1 && files[0].0.is_empty() {
        return Ok(hash_file(&files[0].1)?.to_hex().to_string());
    }
    let mut h = blake3::Hasher::new();
    for (rel, p) in files {
        h.update(rel.as_bytes());
        h.update(&[0]);
        h.update(hash_file(&p)?.as_bytes());
    }
    Ok(h.finalize().to_hex().to_string())
}

/// Records an output as it is now on disk.
pub fn record_output(workspace: &Path, rel_path: &Path) -> std::io::Result<OutputRecord> {
    let abs = workspace.join(rel_path);
    Ok(OutputRecord { path: rel_path.to_string_lossy().to_string(), hash: hash_path(&abs)?, stamps: stamps(&abs)? })
}

/// Whether an output on disk still matches its record: `None` if it does.
pub fn check_output(workspace: &Path, rec: &OutputRecord, verify: bool) -> Option<bool> {
    let abs = workspace.join(&rec.path);
    match stamps(&abs) {
        Err(_) => Some(false), // missing
        Ok(s) if s != rec.stamps => Some(true),
        Ok(_) if verify => match hash_path(&abs) {
            Ok(h) if h == rec.hash => None,
            _ => Some(true),
        },
        Ok(_) => None,
    }
}

/// Where the engine keeps its state inside a workspace.
#[derive(Debug, Clone)]
pub struct Dirs {
    pub root: PathBuf,
}

impl Dirs {
    pub fn new(workspace: &Path) -> Self {
        Self { root: workspace.join(".pipeline") }
    }
    pub fn state_file(&self, pipeline: &str, stage: &str) -> PathBuf {
        self.root.join("state").join(pipeline).join(format!("{}.json", file_safe(stage)))
    }
    pub fn cache_dir(&self, fingerprint: &str) -> PathBuf {
        self.root.join("cache").join(fingerprint)
    }
    pub fn tmp_dir(&self) -> PathBuf {
        self.root.join("tmp")
    }
    pub fn runs_dir(&self) -> PathBuf {
        self.root.join("runs")
    }
    pub fn lock_file(&self) -> PathBuf {
        self.root.join("lock")
    }
    /// Stage instances a run is working on right now (see [`RunningRecord`]).
    pub fn running_dir(&self, pipeline: &str) -> PathBuf {
        self.root.join("running").join(pipeline)
    }
    pub fn running_file(&self, pipeline: &str, stage: &str) -> PathBuf {
        self.running_dir(pipeline).join(format!("{}.json", file_safe(stage)))
    }
}

/// A stage instance that a run has started and not yet committed: written when
/// it starts, removed when it ends, so `status` can show it while the lock
/// holder works. Only meaningful while the workspace lock is held.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunningRecord {
    pub stage: String,
    pub fingerprint: String,
    /// Seconds since the epoch.
    pub started_secs: u64,
    /// Which executor runs it (`local`, `slurm`).
    pub executor: String,
    /// The Slurm job (`1234` or `1234_5` for an array task), when there is one.
    #[serde(default)]
    pub job_id: Option<String>,
}

/// Every running record of a pipeline, by stage name.
pub fn load_running(dirs: &Dirs, pipeline: &str) -> BTreeMap<String, RunningRecord> {
    let mut out = BTreeMap::new();
    let Ok(rd) = fs::read_dir(dirs.running_dir(pipeline)) else { return out };
    for e in rd.flatten() {
        if let Ok(r) =
            fs::read(e.path()).map_err(|_| ()).and_then(|b| serde_json::from_slice::<RunningRecord>(&b).map_err(|_| ()))
        {
            out.insert(r.stage.clone(), r);
        }
    }
    out
}

/// A stage name as a file name (`@` and `,` are fine on every filesystem we target; `/` is not).
pub fn file_safe(s: &str) -> String {
    s.replace(['/', '\\'], "_")
}

/// Loads a stage's state: `Ok(None)` if never run, `Err` with a message if damaged.
pub fn load_state(path: &Path) -> Result<Option<StageState>, String> {
    match fs::read(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e.to_string()),
        Ok(bytes) => serde_json::from_slice(&bytes).map(Some).map_err(|e| format!("{}: {e}", path.display())),
    }
}

/// Writes `bytes` to `path` atomically: a temporary sibling, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(dir)?;
    let tmp =
        dir.join(format!(".{}.tmp{}", path.file_name().and_then(|s| s.to_str()).unwrap_or("x"), std::process::id()));
    {
        let mut f = fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    fs::rename(&tmp, path)
}

pub fn save_state(path: &Path, st: &StageState) -> std::io::Result<()> {
    write_atomic(path, &serde_json::to_vec_pretty(st).expect("state serialises"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn param_diff_names_a_parameter_a_stage_gained_even_when_unset() {
        let old = json!({ "bands": 6 });
        let (key, o, n) = param_diff(&old, &json!({ "bands": 6, "label_shifts_m": null })).unwrap();
        assert_eq!((key.as_str(), o, n), ("label_shifts_m", None, Some(serde_json::Value::Null)));
        let why = Dirty::ParamChanged { key, old: None, new: Some(serde_json::Value::Null) }.to_string();
        assert_eq!(why, "the stage gained the parameter `label_shifts_m` (now (unset))");
        // In --json output an absent side is left out, not written as null.
        let j =
            serde_json::to_value(Dirty::ParamChanged { key: "k".into(), old: None, new: Some(json!(null)) }).unwrap();
        assert!(j.get("old").is_none() && j.get("new") == Some(&json!(null)), "{j}");
        let (key, o, n) = param_diff(&json!({ "bands": 6, "x": 1 }), &old).unwrap();
        assert_eq!((key.as_str(), o, n), ("x", Some(json!(1)), None));
        let (_, o, n) = param_diff(&old, &json!({ "bands": 7 })).unwrap();
        assert_eq!((o, n), (Some(json!(6)), Some(json!(7))));
        assert!(param_diff(&old, &json!({ "bands": 6 })).is_none());
    }
}
