//! Stage kinds: each file is one kind; [`registry`] names them all.
//!
//! A kind is a name, a version (bump it when its semantics change: that makes
//! its outputs stale), a [`Params`](params::Params) struct, declared inputs and
//! outputs, and a `run` that reads inputs and writes outputs through the
//! [`StageCtx`]. Stages know nothing about caching: the engine gives them
//! temporary output paths and moves the results into place on success.

pub mod gpc_cv;
pub mod gpc_train;
pub mod gpr_cv;
pub mod gpr_grid;
pub mod gpr_train;
pub mod params;
pub mod policy_eval;
pub mod report;
pub mod rl_train;
pub mod source;
pub mod split;
pub mod stairs_dataset;
pub mod stepping_rollouts;
pub mod supervisor_eval;
pub mod testing;
pub mod walking_rollouts;

use std::collections::BTreeMap;

pub use crate::pipeline::context::StageCtx;
use params::{ParamDoc, ParamError, Params, RawParams};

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
}

fn typed<S: Stage>(p: &BoundParams) -> &S::Params {
    p.value.downcast_ref::<S::Params>().expect("params bound by the same kind")
}

/// Wraps a [`Stage`] for the registry.
pub fn kind<S: Stage>() -> Box<dyn DynStage> {
    Box::new(Kind::<S>(std::marker::PhantomData))
}

/// Every stage kind, in the order `pipeline stages` lists them (built once).
pub fn registry() -> &'static [Box<dyn DynStage>] {
    static KINDS: std::sync::OnceLock<Vec<Box<dyn DynStage>>> = std::sync::OnceLock::new();
    KINDS.get_or_init(all_kinds)
}

fn all_kinds() -> Vec<Box<dyn DynStage>> {
    vec![
        // generic
        kind::<source::Source>(),
        kind::<split::Split>(),
        // Gaussian processes
        kind::<gpc_train::GpcTrain>(),
        kind::<gpc_cv::GpcCv>(),
        kind::<gpr_train::GprTrain>(),
        kind::<gpr_cv::GprCv>(),
        kind::<gpr_grid::GprGrid>(),
        // climbing (seed 001)
        kind::<stairs_dataset::StairsDataset>(),
        kind::<supervisor_eval::SupervisorEval>(),
        // stepping and walking (seed 000)
        kind::<stepping_rollouts::SteppingRollouts>(),
        kind::<walking_rollouts::WalkingRollouts>(),
        kind::<rl_train::RlTrain>(),
        kind::<policy_eval::PolicyEval>(),
        // reports
        kind::<report::Report>(),
        // for trying the engine
        kind::<testing::Synth>(),
        kind::<testing::Scale>(),
        kind::<testing::Sleep>(),
    ]
}

/// Finds a kind by name.
pub fn find(name: &str) -> Option<&'static dyn DynStage> {
    registry().iter().find(|k| k.kind() == name).map(|k| k.as_ref())
}

/// `pipeline stages`: every kind (or one) with inputs, outputs and parameters.
pub fn describe(only: Option<&str>, md: bool) -> Result<String, String> {
    let kinds = registry();
    let names: Vec<&str> = kinds.iter().map(|k| k.kind()).collect();
    if let Some(k) = only {
        if !names.contains(&k) {
            return Err(format!("unknown stage kind `{k}`{}", crate::pipeline::suggest::did_you_mean(k, &names)));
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
