//! Stage kinds: each file is one kind; [`registry`] names them all and is what
//! the binary hands to the engine. The interface a kind implements lives in the
//! engine ([`crate::pipeline::stage`]); it is re-exported here so a stage file
//! reads `use super::{Stage, StageCtx, ...}`.

pub mod concat;
pub mod course_states;
pub mod disturbed;
pub mod filter_rows;
pub mod gait_tune;
pub mod gpc_cv;
pub mod gpc_eval;
pub mod gpc_train;
pub mod gpr_cv;
pub mod gpr_grid;
pub mod gpr_train;
pub mod model_free_train;
pub mod policy_eval;
pub mod policy_search;
pub mod report;
pub mod rl_train;
pub mod source;
pub mod split;
pub mod stairs_dataset;
pub mod stepping_rollouts;
pub mod supervisor_eval;
pub mod testing;
pub mod walking_rollouts;

pub use crate::pipeline::context::StageCtx;
pub use crate::pipeline::params;
pub use crate::pipeline::stage::{
    kind, BoundParams, DynStage, InputDecl, Metrics, OutputDecl, OutputRoot, Registry, Resources, ShardPart, Stage,
};

/// Every stage kind, in the order `pipeline stages` lists them (built once).
pub fn registry() -> &'static Registry {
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
        kind::<gpc_eval::GpcEval>(),
        kind::<concat::Concat>(),
        kind::<filter_rows::FilterRows>(),
        kind::<gpr_train::GprTrain>(),
        kind::<gpr_cv::GprCv>(),
        kind::<gpr_grid::GprGrid>(),
        // climbing (seed 001)
        kind::<gait_tune::GaitTune>(),
        kind::<stairs_dataset::StairsDataset>(),
        kind::<supervisor_eval::SupervisorEval>(),
        kind::<course_states::CourseStates>(),
        // stepping and walking (seed 000)
        kind::<stepping_rollouts::SteppingRollouts>(),
        kind::<walking_rollouts::WalkingRollouts>(),
        kind::<rl_train::RlTrain>(),
        kind::<policy_search::PolicySearch>(),
        kind::<model_free_train::ModelFreeTrain>(),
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
    crate::pipeline::stage::find(registry(), name)
}
