//! What a running stage sees: its inputs (upstream output paths), temporary
//! paths for its outputs, the seed, and helpers for metadata and progress.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::data::FileMeta;

pub struct StageCtx {
    /// Instance name, e.g. `gpc@success_walk,ep`.
    pub stage: String,
    pub kind: &'static str,
    pub version: u32,
    /// The pipeline's base seed.
    pub seed: u64,
    pub pipeline: String,
    /// Workspace root (the directory holding `pipelines/`, `datasets/`, `.pipeline/`).
    pub workspace: PathBuf,
    pub fingerprint: String,
    pub params_json: serde_json::Value,
    pub inputs: BTreeMap<String, Vec<PathBuf>>,
    /// Input name → the upstream stage instance of each path in `inputs` (same order).
    pub input_stages: BTreeMap<String, Vec<String>>,
    /// Temporary paths the stage must write; moved into place on success.
    pub outputs: BTreeMap<String, PathBuf>,
    /// Show progress bars (a terminal, not `--json`, not CI).
    pub show_progress: bool,
}

impl StageCtx {
    /// The one upstream path wired to input `name`.
    pub fn input(&self, name: &str) -> Result<&Path> {
        match self.inputs.get(name).map(|v| v.as_slice()) {
            Some([p]) => Ok(p),
            Some([]) | None => Err(anyhow!("stage `{}`: input `{name}` is not wired", self.stage)),
            Some(_) => Err(anyhow!("stage `{}`: input `{name}` takes one upstream output", self.stage)),
        }
    }

    /// The upstream path of an optional input.
    pub fn input_opt(&self, name: &str) -> Option<&Path> {
        self.inputs.get(name).and_then(|v| v.first()).map(|p| p.as_path())
    }

    /// All upstream paths wired to a list input, in the order written.
    pub fn input_list(&self, name: &str) -> &[PathBuf] {
        self.inputs.get(name).map(|v| v.as_slice()).unwrap_or(&[])
    }

    /// The upstream stage instance names wired to input `name`, in the order written.
    pub fn input_stage_names(&self, name: &str) -> &[String] {
        self.input_stages.get(name).map(|v| v.as_slice()).unwrap_or(&[])
    }

    /// Where to write output `name` (a temporary path; directories already exist).
    pub fn output(&self, name: &str) -> Result<&Path> {
        self.outputs
            .get(name)
            .map(|p| p.as_path())
            .ok_or_else(|| anyhow!("stage `{}` has no output `{name}`", self.stage))
    }

    /// File-level metadata for every Parquet file this stage writes.
    pub fn file_meta(&self) -> FileMeta {
        FileMeta {
            stage: self.stage.clone(),
            kind: self.kind.to_string(),
            kind_version: self.version,
            fingerprint: self.fingerprint.clone(),
            params_json: self.params_json.to_string(),
            crate_version: env!("CARGO_PKG_VERSION").to_string(),
            git_commit: crate::pipeline::tracker::git_commit(&self.workspace).unwrap_or_default(),
        }
    }

    /// A progress bar over `len` items; hidden unless progress is shown.
    pub fn progress(&self, len: u64, what: &str) -> ProgressBar {
        let pb = ProgressBar::with_draw_target(
            Some(len),
            if self.show_progress { ProgressDrawTarget::stderr() } else { ProgressDrawTarget::hidden() },
        );
        pb.set_style(
            ProgressStyle::with_template("{prefix} {bar:30} {pos}/{len} {msg} [{elapsed_precise} eta {eta}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        pb.set_prefix(format!("{} ({what})", self.stage));
        pb
    }

    /// Seed for a named random stream of this stage: base seed mixed with a label,
    /// so streams are independent of thread count and of each other.
    pub fn stream_seed(&self, label: &str) -> u64 {
        crate::seed::derive_seed(self.seed, label)
    }
}
