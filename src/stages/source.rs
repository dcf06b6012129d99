//! `source`: brings an external file or folder into the graph by content hash.
//! Nothing is copied; editing the file makes everything downstream stale.

use super::{InputDecl, Metrics, OutputDecl, OutputRoot, Stage, StageCtx};

crate::stage_params! {
    pub struct SourceParams {
        /// Path of the file or folder, relative to the workspace root.
        path: String, unit "";
    }
}

pub struct Source;

impl Stage for Source {
    const KIND: &'static str = "source";
    const VERSION: u32 = 1;
    const DOC: &'static str = "an external file or folder (e.g. your own Parquet table), tracked by content hash";
    type Params = SourceParams;
    fn inputs() -> Vec<InputDecl> {
        vec![]
    }
    fn outputs(p: &SourceParams) -> Vec<OutputDecl> {
        vec![OutputDecl { name: "data", file: p.path.clone(), root: OutputRoot::External, doc: "the file itself" }]
    }
    fn run(p: &SourceParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let path = ctx.workspace.join(&p.path);
        if !path.exists() {
            anyhow::bail!("source file {} does not exist", path.display());
        }
        Ok(Metrics::new())
    }
}
