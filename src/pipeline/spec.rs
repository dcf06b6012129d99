//! Pipeline files: parsing (TOML with spans), validation and matrix expansion.
//!
//! A [`RawPipeline`] is what the file says; a [`Pipeline`] is what was
//! validated: every stage instance with its bound parameters, resolved inputs
//! and output paths. Every error names file, line and column and what was
//! expected, and is reported before anything runs.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::{Path, PathBuf};

use indexmap::IndexMap;
use serde::Deserialize;
use toml::Spanned;

use super::params::RawParams;
use super::stage::{BoundParams, DynStage, OutputDecl, OutputRoot, Registry, Resources};
use super::suggest::did_you_mean;

/// An error in a pipeline file, with the place it points at.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{rendered}")]
pub struct SpecError {
    pub file: PathBuf,
    pub line: usize,
    pub column: usize,
    pub message: String,
    pub rendered: String,
}

impl SpecError {
    fn at(file: &Path, src: &str, span: Option<Range<usize>>, message: String) -> Self {
        let start = span.map(|s| s.start).unwrap_or(0).min(src.len());
        let line_start = src[..start].rfind('\n').map(|i| i + 1).unwrap_or(0);
        let line = src[..start].matches('\n').count() + 1;
        let column = src[line_start..start].chars().count() + 1;
        let text = src[line_start..].lines().next().unwrap_or("");
        let rendered = format!(
            "{}:{line}:{column}: {message}\n{:>4} | {text}\n     | {}^",
            file.display(),
            line,
            " ".repeat(column - 1)
        );
        Self { file: file.to_path_buf(), line, column, message, rendered }
    }
    /// An error not tied to a place in the file (e.g. a `--set` override).
    fn plain(file: &Path, message: String) -> Self {
        Self {
            file: file.to_path_buf(),
            line: 0,
            column: 0,
            rendered: format!("{}: {message}", file.display()),
            message,
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPipeline {
    name: Spanned<String>,
    seed: Spanned<i64>,
    #[serde(default)]
    description: Option<String>,
    #[serde(default)]
    stages: IndexMap<String, Spanned<RawStage>>,
    #[serde(default)]
    executor: Option<ExecutorConfig>,
}

/// Where ready stages run: the `[executor]` table of a pipeline file
/// (`pipeline run --executor` overrides `kind`).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ExecutorConfig {
    #[serde(default)]
    pub kind: ExecutorKind,
    /// `sbatch --partition`.
    #[serde(default)]
    pub partition: Option<String>,
    /// `sbatch --account`.
    #[serde(default)]
    pub account: Option<String>,
    /// Default `sbatch --time` (Slurm's formats, e.g. `"02:00:00"`) for stages without `resources.time_min`.
    #[serde(default)]
    pub time: Option<String>,
    /// Further `sbatch` arguments, verbatim (e.g. `["--qos=short"]`).
    #[serde(default)]
    pub extra_args: Vec<String>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ExecutorKind {
    /// Threads on this machine.
    #[default]
    Local,
    /// Slurm jobs (sbatch, job arrays) on a filesystem the nodes share.
    Slurm,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawStage {
    kind: Spanned<String>,
    /// Loop variable → values: the table is a template ([`super::foreach`]).
    #[serde(default)]
    foreach: IndexMap<String, Spanned<Vec<i64>>>,
    #[serde(default)]
    params: IndexMap<String, Spanned<toml::Value>>,
    #[serde(default)]
    inputs: IndexMap<String, Spanned<InputRefs>>,
    #[serde(default)]
    matrix: IndexMap<String, Spanned<Vec<toml::Value>>>,
    /// Output path overrides, relative to the workspace.
    #[serde(default)]
    outputs: IndexMap<String, Spanned<String>>,
    /// Cluster resources (`cpus`, `mem_gb`, `time_min`) over the kind's defaults.
    #[serde(default)]
    resources: Option<Spanned<toml::Table>>,
}

#[derive(Deserialize, Clone)]
#[serde(untagged)]
enum InputRefs {
    One(String),
    Many(Vec<String>),
}

/// One upstream output an instance reads.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct InputRef {
    pub stage: String,
    pub output: String,
}

/// A validated stage instance (a matrix stage expands into several).
pub struct Instance {
    /// `stage` or `stage@v1,v2` for a matrix stage.
    pub name: String,
    /// The `[stages.NAME]` it came from.
    pub base: String,
    pub kind: &'static dyn DynStage,
    pub params: BoundParams,
    /// Input name → upstream outputs, in the order written.
    pub inputs: BTreeMap<String, Vec<InputRef>>,
    /// Output name → (declaration, path relative to the workspace).
    pub outputs: BTreeMap<String, (OutputDecl, PathBuf)>,
    /// Matrix values of this instance, key → value.
    pub matrix: BTreeMap<String, toml::Value>,
    /// What a cluster job of this instance asks for (not part of the fingerprint).
    pub resources: Resources,
}

pub struct Pipeline {
    pub name: String,
    pub seed: u64,
    pub description: Option<String>,
    pub file: PathBuf,
    /// BLAKE3 of the file's bytes.
    pub file_hash: String,
    /// Instances in a dependency order (upstream first; file order among equals).
    pub instances: Vec<Instance>,
    /// The `[executor]` table (defaults: local).
    pub executor: ExecutorConfig,
    /// The `--set` overrides it was loaded with (a cluster worker loads it the same way).
    pub overrides: Vec<Override>,
}

impl Pipeline {
    pub fn get(&self, name: &str) -> Option<&Instance> {
        self.instances.iter().find(|i| i.name == name)
    }
    pub fn index(&self, name: &str) -> Option<usize> {
        self.instances.iter().position(|i| i.name == name)
    }
}

/// A `--set STAGE.KEY=VALUE` override.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct Override {
    pub stage: String,
    pub key: String,
    pub value: String,
}

impl Override {
    pub fn parse(s: &str) -> Result<Self, String> {
        let (lhs, value) = s.split_once('=').ok_or_else(|| format!("--set {s}: expected STAGE.KEY=VALUE"))?;
        let (stage, key) = lhs
            .rsplit_once('.')
            .ok_or_else(|| format!("--set {s}: expected STAGE.KEY=VALUE (no `.` between stage and key)"))?;
        if stage.is_empty() || key.is_empty() {
            return Err(format!("--set {s}: expected STAGE.KEY=VALUE"));
        }
        Ok(Self { stage: stage.into(), key: key.into(), value: value.into() })
    }

    /// The value as TOML (numbers, booleans, lists), or a plain string.
    fn toml_value(&self) -> toml::Value {
        toml::from_str::<toml::Table>(&format!("v = {}", self.value))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(self.value.clone()))
    }
}

fn value_label(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

/// Reads and validates a pipeline file with overrides against the stage kinds
/// in `kinds`. Nothing is written.
pub fn load(file: &Path, overrides: &[Override], kinds: &'static Registry) -> Result<Pipeline, SpecError> {
    let src =
        std::fs::read_to_string(file).map_err(|e| SpecError::plain(file, format!("cannot read pipeline file: {e}")))?;
    parse(file, &src, overrides, kinds)
}

pub fn parse(file: &Path, src: &str, overrides: &[Override], kinds: &'static Registry) -> Result<Pipeline, SpecError> {
    let err = |span: Option<Range<usize>>, msg: String| SpecError::at(file, src, span, msg);
    let raw: RawPipeline = toml::from_str(src).map_err(|e| {
        let msg = e.message().trim().replace('\n', " ");
        err(e.span(), msg)
    })?;
    let seed = u64::try_from(*raw.seed.get_ref())
        .map_err(|_| err(Some(raw.seed.span()), "`seed` must be a non-negative integer".into()))?;
    if raw.name.get_ref().is_empty() || raw.name.get_ref().contains(['/', '\\']) {
        return Err(err(Some(raw.name.span()), "`name` must be a non-empty name without slashes".into()));
    }
    let kind_names: Vec<&str> = kinds.iter().map(|k| k.kind()).collect();

    let stages = expand_foreach(&raw.stages, &err)?;
    // Overrides must name a stage (or instance) and are checked like file values.
    for o in overrides {
        let base = o.stage.split('@').next().unwrap_or("");
        if !stages.iter().any(|(n, _)| n == base) {
            let names: Vec<&String> = stages.iter().map(|(n, _)| n).collect();
            return Err(SpecError::plain(
                file,
                format!(
                    "--set {}.{}: no stage `{}` in this pipeline{}",
                    o.stage,
                    o.key,
                    o.stage,
                    did_you_mean(&o.stage, &names)
                ),
            ));
        }
    }

    let mut instances: Vec<Instance> = Vec::new();
    let mut input_spans: BTreeMap<(String, String), Range<usize>> = BTreeMap::new();
    let mut stage_spans: BTreeMap<String, Range<usize>> = BTreeMap::new();
    for (base, stage) in &stages {
        if base.contains(['@', '.', '/', ',']) || base.is_empty() {
            return Err(err(Some(stage.span()), format!("stage name `{base}` may not contain `@`, `.`, `,` or `/`")));
        }
        let st = stage.get_ref();
        let kind_name = st.kind.get_ref();
        let proto = kinds.iter().find(|k| k.kind() == kind_name).ok_or_else(|| {
            err(
                Some(st.kind.span()),
                format!("unknown stage kind `{kind_name}`{}", did_you_mean(kind_name, &kind_names)),
            )
        })?;
        // Matrix: cartesian product in key order.
        let mut combos: Vec<Vec<(String, toml::Value)>> = vec![vec![]];
        for (key, values) in &st.matrix {
            if st.params.contains_key(key) {
                return Err(err(
                    Some(values.span()),
                    format!("parameter `{key}` is set both in `params` and in `matrix`"),
                ));
            }
            if values.get_ref().is_empty() {
                return Err(err(Some(values.span()), format!("matrix key `{key}` needs at least one value")));
            }
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    values.get_ref().iter().map(move |v| {
                        let mut c = c.clone();
                        c.push((key.clone(), v.clone()));
                        c
                    })
                })
                .collect();
        }
        for combo in combos {
            let name = if combo.is_empty() {
                base.clone()
            } else {
                format!("{base}@{}", combo.iter().map(|(_, v)| value_label(v)).collect::<Vec<_>>().join(","))
            };
            let mut params: RawParams = st.params.iter().map(|(k, v)| (k.clone(), v.get_ref().clone())).collect();
            let mut spans: BTreeMap<String, Range<usize>> =
                st.params.iter().map(|(k, v)| (k.clone(), v.span())).collect();
            for (k, v) in &combo {
                params.insert(k.clone(), v.clone());
                spans.insert(k.clone(), st.matrix[k].span());
            }
            let mut from_set: BTreeSet<String> = BTreeSet::new();
            for o in overrides.iter().filter(|o| o.stage == *base || o.stage == name) {
                params.insert(o.key.clone(), o.toml_value());
                from_set.insert(o.key.clone());
            }
            let bound = proto.bind(&params).map_err(|e| match &e.key {
                Some(k) if from_set.contains(k) => {
                    SpecError::plain(file, format!("stage `{name}`: --set {base}.{k}: {}", e.message))
                }
                Some(k) => err(spans.get(k).cloned(), format!("stage `{name}` ({kind_name}): {}", e.message)),
                None => err(Some(st.kind.span()), format!("stage `{name}` ({kind_name}): {}", e.message)),
            })?;
            let kind: &'static dyn DynStage = proto.as_ref();

            // Inputs: names must be declared; required ones wired.
            let decls = kind.inputs();
            let mut inputs = BTreeMap::new();
            for (iname, refs) in &st.inputs {
                let decl = decls.iter().find(|d| d.name == iname).ok_or_else(|| {
                    let names: Vec<&str> = decls.iter().map(|d| d.name).collect();
                    let list = if names.is_empty() { "none".to_string() } else { names.join(", ") };
                    err(
                        Some(refs.span()),
                        format!(
                            "stage `{name}` ({kind_name}): unknown input `{iname}`{} (inputs: {list})",
                            did_you_mean(iname, &names)
                        ),
                    )
                })?;
                let list = match refs.get_ref() {
                    InputRefs::One(s) => vec![s.clone()],
                    InputRefs::Many(v) => v.clone(),
                };
                if !decl.many && list.len() != 1 {
                    return Err(err(
                        Some(refs.span()),
                        format!("stage `{name}`: input `{iname}` takes exactly one `stage.output`"),
                    ));
                }
                let mut parsed = Vec::new();
                for s in list {
                    let (stage_ref, output) = s.rsplit_once('.').ok_or_else(|| {
                        err(
                            Some(refs.span()),
                            format!("stage `{name}`: input `{iname}` = \"{s}\": expected \"stage.output\""),
                        )
                    })?;
                    parsed.push(InputRef { stage: stage_ref.into(), output: output.into() });
                }
                input_spans.insert((name.clone(), iname.clone()), refs.span());
                inputs.insert(iname.clone(), parsed);
            }
            for d in &decls {
                if d.required && !inputs.contains_key(d.name) {
                    return Err(err(
                        Some(st.kind.span()),
                        format!("stage `{name}` ({kind_name}): missing input `{}` ({})", d.name, d.doc),
                    ));
                }
            }

            // Outputs: default paths unless overridden; every stage also records metrics.json.
            let mut outputs = BTreeMap::new();
            let mut decl_list = kind.outputs(&bound);
            if !decl_list.iter().any(|d| d.root == OutputRoot::External) {
                decl_list.push(OutputDecl::dataset("metrics", "metrics.json", "the stage's metrics (JSON)"));
            }
            for (oname, path) in &st.outputs {
                if !decl_list.iter().any(|d| d.name == oname) {
                    let names: Vec<&str> = decl_list.iter().map(|d| d.name).collect();
                    return Err(err(
                        Some(path.span()),
                        format!("stage `{name}`: unknown output `{oname}`{}", did_you_mean(oname, &names)),
                    ));
                }
            }
            for d in decl_list {
                let path = match (st.outputs.get(d.name), d.root) {
                    (Some(p), _) if combo.is_empty() => PathBuf::from(p.get_ref()),
                    (Some(p), _) => PathBuf::from(p.get_ref()).join(name.split_once('@').map(|x| x.1).unwrap_or("")),
                    (None, OutputRoot::Datasets) => {
                        PathBuf::from("datasets").join(&name).join(d.file.trim_end_matches('/'))
                    }
                    (None, OutputRoot::Reports) => {
                        PathBuf::from("reports").join(raw.name.get_ref()).join(d.file.trim_end_matches('/'))
                    }
                    (None, OutputRoot::External) => PathBuf::from(&d.file),
                };
                outputs.insert(d.name.to_string(), (d, path));
            }
            let mut resources = kind.resources(&bound);
            if let Some(table) = &st.resources {
                let mut merged = match toml::Value::try_from(resources) {
                    Ok(toml::Value::Table(t)) => t,
                    _ => toml::Table::new(),
                };
                merged.extend(table.get_ref().clone());
                resources = toml::Value::Table(merged).try_into::<Resources>().map_err(|e| {
                    err(Some(table.span()), format!("stage `{name}`: invalid `resources`: {}", e.to_string().trim()))
                })?;
                if resources.cpus == 0 || !(resources.mem_gb > 0.0) || resources.time_min == Some(0) {
                    return Err(err(
                        Some(table.span()),
                        format!("stage `{name}`: `resources` needs cpus ≥ 1, mem_gb > 0 and time_min ≥ 1"),
                    ));
                }
            }
            stage_spans.insert(name.clone(), st.kind.span());
            instances.push(Instance {
                name,
                base: base.clone(),
                kind,
                params: bound,
                inputs,
                outputs,
                matrix: combo.into_iter().collect(),
                resources,
            });
        }
    }

    // Resolve references: `stage.out` to one instance; a matrix base name picks the
    // instance with matching matrix values, or all instances for a list input.
    let names: Vec<String> = instances.iter().map(|i| i.name.clone()).collect();
    for idx in 0..instances.len() {
        let me_matrix = instances[idx].matrix.clone();
        let me_name = instances[idx].name.clone();
        let decls = instances[idx].kind.inputs();
        let mut resolved = BTreeMap::new();
        for (iname, refs) in &instances[idx].inputs {
            let span = input_spans.get(&(me_name.clone(), iname.clone())).cloned();
            let many = decls.iter().any(|d| d.name == iname && d.many);
            let mut out = Vec::new();
            for r in refs {
                let exact: Vec<&Instance> = instances.iter().filter(|i| i.name == r.stage).collect();
                let family: Vec<&Instance> =
                    instances.iter().filter(|i| i.base == r.stage && i.name != i.base).collect();
                let targets: Vec<&Instance> = if !exact.is_empty() {
                    exact
                } else if family.is_empty() {
                    return Err(err(
                        span,
                        format!(
                            "stage `{me_name}`: input `{iname}` refers to unknown stage `{}`{}",
                            r.stage,
                            did_you_mean(&r.stage, &names)
                        ),
                    ));
                } else {
                    // Instances agreeing on every matrix key both stages share; a list input
                    // takes all of them, a single input needs exactly one.
                    let matching: Vec<&Instance> = family
                        .into_iter()
                        .filter(|i| i.matrix.iter().all(|(k, v)| me_matrix.get(k).is_none_or(|mv| mv == v)))
                        .collect();
                    if matching.is_empty() || (!many && matching.len() != 1) {
                        return Err(err(span, format!(
                            "stage `{me_name}`: input `{iname}` = \"{}.{}\" is ambiguous: {} instances match; name one as \"{}@….{}\"",
                            r.stage, r.output, matching.len(), r.stage, r.output
                        )));
                    }
                    matching
                };
                for t in targets {
                    if !t.outputs.contains_key(&r.output) {
                        let onames: Vec<&String> = t.outputs.keys().collect();
                        return Err(err(
                            span,
                            format!(
                                "stage `{me_name}`: input `{iname}`: stage `{}` has no output `{}`{} (outputs: {})",
                                t.name,
                                r.output,
                                did_you_mean(&r.output, &onames),
                                onames.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
                            ),
                        ));
                    }
                    if t.name == me_name {
                        return Err(err(
                            span,
                            format!("stage `{me_name}`: input `{iname}` refers to the stage itself"),
                        ));
                    }
                    out.push(InputRef { stage: t.name.clone(), output: r.output.clone() });
                }
            }
            resolved.insert(iname.clone(), out);
        }
        instances[idx].inputs = resolved;
    }

    // Two instances may not write the same path (nor one inside another's folder),
    // and no stage may write a file a `source` reads. A `source` writes nothing,
    // so any number of them may name the same file.
    let mut seen: BTreeMap<PathBuf, String> = BTreeMap::new();
    let written = instances
        .iter()
        .flat_map(|i| i.outputs.iter().map(move |(o, (d, p))| (i, o, d, p)))
        .filter(|(_, _, d, _)| d.root != OutputRoot::External);
    let read = instances
        .iter()
        .flat_map(|i| i.outputs.iter().map(move |(o, (d, p))| (i, o, d, p)))
        .filter(|(_, _, d, _)| d.root == OutputRoot::External);
    for (inst, oname, decl, path) in written.chain(read) {
        let source = decl.root == OutputRoot::External;
        for (p, who) in &seen {
            if p == path || p.starts_with(path) || path.starts_with(p) {
                let verb = if source { "reads as a source" } else { "writes" };
                return Err(err(
                    stage_spans.get(&inst.name).cloned(),
                    format!(
                        "stage `{}` {verb} `{}`, which stage output `{who}` also writes (`{}`)",
                        inst.name,
                        path.display(),
                        p.display()
                    ),
                ));
            }
        }
        if !source {
            seen.insert(path.clone(), format!("{}.{}", inst.name, oname));
        }
    }

    let instances = topo_sort(instances, |name, cycle| {
        let inst_input = input_spans.iter().find(|((s, _), _)| s == name).map(|(_, sp)| sp.clone());
        err(inst_input, format!("cycle in the stage graph: {}", cycle.join(" → ")))
    })?;
    Ok(Pipeline {
        name: raw.name.into_inner(),
        seed,
        description: raw.description,
        file: file.to_path_buf(),
        file_hash: blake3::hash(src.as_bytes()).to_hex().to_string(),
        instances,
        executor: raw.executor.unwrap_or_default(),
        overrides: overrides.to_vec(),
    })
}

/// Stamps out every `foreach` template (in file order, in place of the template).
fn expand_foreach(
    raw: &IndexMap<String, Spanned<RawStage>>,
    err: &dyn Fn(Option<Range<usize>>, String) -> SpecError,
) -> Result<Vec<(String, Spanned<RawStage>)>, SpecError> {
    use super::foreach::{combinations, subst, subst_list_item, subst_value, TemplateError};
    let mut out: Vec<(String, Spanned<RawStage>)> = Vec::new();
    for (name, stage) in raw {
        let st = stage.get_ref();
        if st.foreach.is_empty() {
            out.push((name.clone(), stage.clone()));
            continue;
        }
        let at =
            |span: Range<usize>| move |e: TemplateError| err(Some(span.clone()), format!("stage `{name}`: {}", e.0));
        let mut vars = Vec::new();
        for (k, vs) in &st.foreach {
            if vs.get_ref().is_empty() {
                return Err(err(Some(vs.span()), format!("stage `{name}`: foreach `{k}` needs at least one value")));
            }
            if !name.contains(&format!("{{{k}")) {
                return Err(err(
                    Some(stage.span()),
                    format!("stage `{name}` loops over `{k}`, so its name must use it (e.g. \"{name}{{{k}}}\")"),
                ));
            }
            vars.push((k.clone(), vs.get_ref().clone()));
        }
        for env in combinations(&vars) {
            let mut s = st.clone();
            s.foreach.clear();
            let n = subst(name, &env).map_err(at(stage.span()))?;
            for v in s.params.values_mut() {
                *v = Spanned::new(v.span(), subst_value(v.get_ref(), &env).map_err(at(v.span()))?);
            }
            for refs in s.inputs.values_mut() {
                let r = match refs.get_ref() {
                    InputRefs::One(x) => InputRefs::One(subst(x, &env).map_err(at(refs.span()))?),
                    InputRefs::Many(xs) => {
                        let mut list = Vec::new();
                        for x in xs {
                            list.extend(subst_list_item(x, &env).map_err(at(refs.span()))?);
                        }
                        InputRefs::Many(list)
                    }
                };
                *refs = Spanned::new(refs.span(), r);
            }
            for o in s.outputs.values_mut() {
                *o = Spanned::new(o.span(), subst(o.get_ref(), &env).map_err(at(o.span()))?);
            }
            if raw.contains_key(&n) || out.iter().any(|(m, _)| *m == n) {
                return Err(err(Some(stage.span()), format!("stage `{name}` makes `{n}`, which is already a stage")));
            }
            out.push((n, Spanned::new(stage.span(), s)));
        }
    }
    Ok(out)
}

/// Kahn's algorithm, keeping file order among ready instances.
fn topo_sort(
    instances: Vec<Instance>,
    cycle_err: impl Fn(&str, Vec<String>) -> SpecError,
) -> Result<Vec<Instance>, SpecError> {
    let n = instances.len();
    let index: BTreeMap<&str, usize> = instances.iter().enumerate().map(|(i, x)| (x.name.as_str(), i)).collect();
    let deps: Vec<BTreeSet<usize>> = instances
        .iter()
        .map(|i| i.inputs.values().flatten().filter_map(|r| index.get(r.stage.as_str()).copied()).collect())
        .collect();
    let mut done = vec![false; n];
    let mut order = Vec::with_capacity(n);
    while order.len() < n {
        let next = (0..n).find(|&i| !done[i] && deps[i].iter().all(|&d| done[d]));
        match next {
            Some(i) => {
                done[i] = true;
                order.push(i);
            }
            None => {
                // Walk back along undone dependencies until a node repeats.
                let start = (0..n).find(|&i| !done[i]).expect("some left");
                let mut path = vec![start];
                let mut cur = start;
                loop {
                    let d = *deps[cur].iter().find(|&&d| !done[d]).expect("blocked node has an undone dep");
                    if let Some(pos) = path.iter().position(|&p| p == d) {
                        let mut cyc: Vec<String> = path[pos..].iter().map(|&i| instances[i].name.clone()).collect();
                        cyc.reverse();
                        cyc.push(cyc[0].clone());
                        return Err(cycle_err(&instances[d].name, cyc));
                    }
                    path.push(d);
                    cur = d;
                }
            }
        }
    }
    let mut slots: Vec<Option<Instance>> = instances.into_iter().map(Some).collect();
    Ok(order.into_iter().map(|i| slots[i].take().expect("each once")).collect())
}
