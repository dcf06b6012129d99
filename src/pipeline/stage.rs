//! The stage interface the engine runs: a kind is a name, a version (bump it
//! when its semantics change: that makes its outputs stale), a
//! [`Params`](super::params::Params) struct, declared inputs and outputs, and a
//! `run` that reads inputs and writes outputs through the [`StageCtx`]. Stages
//! know nothing about caching: the engine gives them temporary output paths
//! and moves the results into place on success.
//!
//! The engine never names a concrete kind: the binary hands it a [`Registry`]
//! (see `gaitlab::stages::registry`).

use std::collections::BTreeMap;

use super::context::StageCtx;
use super::params::{ParamDoc, ParamError, Params, RawParams};

/// Metrics a stage reports: name → value. Sorted, so records are deterministic.
pub type Metrics = BTreeMap<String, f64>;

/// An input a stage kind accepts.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct InputDecl {
    pub name: &'static str,
    /// Required inputs must be wired in the pipeline file.
    pub required: bool,
    /// Accepts a list of upstream outputs rather than exactly one.
    pub many: bool,
    pub doc: &'static str,
}

impl InputDecl {
    pub const fn one(name: &'static str, doc: &'static str) -> Self {
        Self { name, required: true, many: false, doc }
    }
    pub const fn optional(name: &'static str, doc: &'static str) -> Self {
        Self { name, required: false, many: false, doc }
    }
    pub const fn many(name: &'static str, doc: &'static str) -> Self {
        Self { name, required: true, many: true, doc }
    }
}

/// Where a stage's outputs live by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum OutputRoot {
    /// `datasets/<stage>/<file>`
    Datasets,
    /// `reports/<pipeline>/<file>`
    Reports,
    /// The path the user named (the `source` kind); nothing is written.
    External,
}

/// An output a stage kind writes: a file, or a directory when `file` ends in `/`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OutputDecl {
    pub name: &'static str,
    pub file: String,
    pub root: OutputRoot,
    pub doc: &'static str,
}

impl OutputDecl {
    pub fn dataset(name: &'static str, file: &str, doc: &'static str) -> Self {
        Self { name, file: file.to_string(), root: OutputRoot::Datasets, doc }
    }
    pub fn report(name: &'static str, file: &str, doc: &'static str) -> Self {
        Self { name, file: file.to_string(), root: OutputRoot::Reports, doc }
    }
    pub fn is_dir(&self) -> bool {
        self.file.ends_with('/')
    }
}

/// A stage kind, written once per file under `src/stages/`.
pub trait Stage: Send + Sync + 'static {
    const KIND: &'static str;
    const VERSION: u32;
    /// One line for `pipeline stages`.
    const DOC: &'static str;
    type Params: Params;
    fn inputs() -> Vec<InputDecl>;
    fn outputs(params: &Self::Params) -> Vec<OutputDecl>;
    /// Reads inputs and writes every declared output through `ctx`.
    fn run(params: &Self::Params, ctx: &StageCtx) -> anyhow::Result<Metrics>;
    /// Checks across parameters (ranges, combinations); called before anything runs.
    fn check(_params: &Self::Params) -> Result<(), ParamError> {
        Ok(())
    }
    /// What one run of this kind needs from a cluster node by default; a
    /// pipeline file's `resources` table overrides it per stage.
    fn resources(_params: &Self::Params) -> Resources {
        Resources::default()
    }
    /// A sharded kind splits one run into independent shards, each a function
    /// of (params, inputs, seed, shard index) alone, so the engine can run them
    /// anywhere (threads here, array tasks on a cluster) and then [`Stage::merge`]
    /// them. 1 (the default) means not sharded: [`Stage::run`] does it all.
    fn shards(_params: &Self::Params) -> usize {
        1
    }
    /// Computes shard `shard` of `of` into `ctx`'s outputs (the shard's own
    /// temporary folder). Only called when [`Stage::shards`] is above 1.
    fn run_shard(_params: &Self::Params, _ctx: &StageCtx, _shard: usize, _of: usize) -> anyhow::Result<Metrics> {
        anyhow::bail!("stage kind `{}` is not sharded", Self::KIND)
    }
    /// Combines the shards' outputs and metrics, in shard order, into `ctx`'s
    /// outputs. Must be deterministic: the same parts give the same bytes.
    fn merge(_params: &Self::Params, _ctx: &StageCtx, _parts: &[ShardPart]) -> anyhow::Result<Metrics> {
        anyhow::bail!("stage kind `{}` is not sharded", Self::KIND)
    }
}

/// One finished shard: its output paths (output name → path) and metrics.
#[derive(Debug, Clone)]
pub struct ShardPart {
    pub outputs: BTreeMap<String, std::path::PathBuf>,
    pub metrics: Metrics,
}

/// What a stage instance asks of a cluster node. Not part of the fingerprint:
/// where and how wide a stage runs does not change what it computes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Resources {
    /// Cores (`sbatch --cpus-per-task`; also the worker's thread count).
    #[serde(default = "Resources::default_cpus")]
    pub cpus: usize,
    /// Memory (`sbatch --mem`).
    #[serde(default = "Resources::default_mem_gb")]
    pub mem_gb: f64,
    /// Time limit (`sbatch --time`); none = the `[executor]` table's `time`, else 60 min.
    #[serde(default)]
    pub time_min: Option<u64>,
}

impl Resources {
    fn default_cpus() -> usize {
        1
    }
    fn default_mem_gb() -> f64 {
        2.0
    }
}

impl Default for Resources {
    fn default() -> Self {
        Self { cpus: Self::default_cpus(), mem_gb: Self::default_mem_gb(), time_min: None }
    }
}

/// Validated, type-erased parameters of one stage instance.
pub struct BoundParams {
    pub json: serde_json::Value,
    pub value: Box<dyn std::any::Any + Send + Sync>,
}

/// The engine's view of a stage kind: no generics, so kinds can sit in one table.
pub trait DynStage: Send + Sync {
    fn kind(&self) -> &'static str;
    fn version(&self) -> u32;
    fn doc(&self) -> &'static str;
    fn param_docs(&self) -> Vec<ParamDoc>;
    fn inputs(&self) -> Vec<InputDecl>;
    fn bind(&self, raw: &RawParams) -> Result<BoundParams, ParamError>;
    fn outputs(&self, params: &BoundParams) -> Vec<OutputDecl>;
    fn run(&self, params: &BoundParams, ctx: &StageCtx) -> anyhow::Result<Metrics>;
    fn resources(&self, params: &BoundParams) -> Resources;
    fn shards(&self, params: &BoundParams) -> usize;
    fn run_shard(&self, params: &BoundParams, ctx: &StageCtx, shard: usize, of: usize) -> anyhow::Result<Metrics>;
    fn merge(&self, params: &BoundParams, ctx: &StageCtx, parts: &[ShardPart]) -> anyhow::Result<Metrics>;
}

struct Kind<S>(std::marker::PhantomData<S>);

impl<S: Stage> DynStage for Kind<S> {
    fn kind(&self) -> &'static str {
        S::KIND
    }
    fn version(&self) -> u32 {
        S::VERSION
    }
    fn doc(&self) -> &'static str {
        S::DOC
    }
    fn param_docs(&self) -> Vec<ParamDoc> {
        S::Params::docs()
    }
    fn inputs(&self) -> Vec<InputDecl> {
        S::inputs()
    }
    fn bind(&self, raw: &RawParams) -> Result<BoundParams, ParamError> {
        let p = S::Params::from_raw(raw)?;
        S::check(&p)?;
        let json = serde_json::to_value(&p).map_err(|e| ParamError { key: None, message: e.to_string() })?;
        Ok(BoundParams { json, value: Box::new(p) })
    }
    fn outputs(&self, params: &BoundParams) -> Vec<OutputDecl> {
        S::outputs(typed::<S>(params))
    }
    fn run(&self, params: &BoundParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        S::run(typed::<S>(params), ctx)
    }
    fn resources(&self, params: &BoundParams) -> Resources {
        S::resources(typed::<S>(params))
    }
    fn shards(&self, params: &BoundParams) -> usize {
        S::shards(typed::<S>(params)).max(1)
    }
    fn run_shard(&self, params: &BoundParams, ctx: &StageCtx, shard: usize, of: usize) -> anyhow::Result<Metrics> {
        S::run_shard(typed::<S>(params), ctx, shard, of)
    }
    fn merge(&self, params: &BoundParams, ctx: &StageCtx, parts: &[ShardPart]) -> anyhow::Result<Metrics> {
        S::merge(typed::<S>(params), ctx, parts)
    }
}

fn typed<S: Stage>(p: &BoundParams) -> &S::Params {
    p.value.downcast_ref::<S::Params>().expect("params bound by the same kind")
}

/// Wraps a [`Stage`] for the registry.
pub fn kind<S: Stage>() -> Box<dyn DynStage> {
    Box::new(Kind::<S>(std::marker::PhantomData))
}

/// The stage kinds a pipeline may use, in the order `pipeline stages` lists them.
pub type Registry = [Box<dyn DynStage>];

/// Finds a kind by name.
pub fn find(kinds: &'static Registry, name: &str) -> Option<&'static dyn DynStage> {
    kinds.iter().find(|k| k.kind() == name).map(|k| k.as_ref())
}

/// `pipeline stages`: every kind (or one) with inputs, outputs and parameters.
pub fn describe(kinds: &Registry, only: Option<&str>, md: bool) -> Result<String, String> {
    let names: Vec<&str> = kinds.iter().map(|k| k.kind()).collect();
    if let Some(k) = only {
        if !names.contains(&k) {
            return Err(format!("unknown stage kind `{k}`{}", super::suggest::did_you_mean(k, &names)));
        }
    }
    let mut s = String::new();
    for k in kinds.iter().filter(|k| only.is_none_or(|o| o == k.kind())) {
        let inputs = k.inputs();
        let docs = k.param_docs();
        if md {
            s.push_str(&format!("### `{}` (version {})\n\n{}\n\n", k.kind(), k.version(), k.doc()));
            if !inputs.is_empty() {
                s.push_str("Inputs: ");
                let list: Vec<String> = inputs
                    .iter()
                    .map(|i| {
                        format!(
                            "`{}`{} — {}",
                            i.name,
                            if i.many {
                                " (list)"
                            } else if !i.required {
                                " (optional)"
                            } else {
                                ""
                            },
                            i.doc
                        )
                    })
                    .collect();
                s.push_str(&list.join("; "));
                s.push_str("\n\n");
            }
            s.push_str("| parameter | type | default | unit | meaning |\n|---|---|---|---|---|\n");
            for d in &docs {
                s.push_str(&format!(
                    "| `{}` | `{}` | {} | {} | {} |\n",
                    d.name,
                    d.ty.replace(' ', ""),
                    d.default.as_ref().map(|x| format!("`{x}`")).unwrap_or_else(|| "required".into()),
                    d.unit,
                    d.doc
                ));
            }
            s.push('\n');
        } else {
            s.push_str(&format!("{} (version {}): {}\n", k.kind(), k.version(), k.doc()));
            for i in &inputs {
                let tag = if i.many {
                    "list"
                } else if i.required {
                    "required"
                } else {
                    "optional"
                };
                s.push_str(&format!("  input  {:<22} {tag}: {}\n", i.name, i.doc));
            }
            for d in &docs {
                let unit = if d.unit.is_empty() { String::new() } else { format!(" [{}]", d.unit) };
                s.push_str(&format!(
                    "  param  {:<22} {} = {}{unit}: {}\n",
                    d.name,
                    d.ty.replace(' ', ""),
                    d.default.as_deref().unwrap_or("(required)"),
                    d.doc
                ));
            }
            s.push('\n');
        }
    }
    Ok(s)
}
