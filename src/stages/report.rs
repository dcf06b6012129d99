//! `report`: turns a pipeline's metrics and tables into
//! `reports/<pipeline>/README.md` and SVG figures under
//! `reports/<pipeline>/figures/`.
//!
//! Every input is a list and optional, so a pipeline wires only what it has;
//! a section appears only when its inputs do (see [`crate::report::sections`]).
//! Everything but the final *Run facts* section is a deterministic function
//! of the inputs; run facts (wall times, fingerprints, finish times, timing
//! metrics, thread count, git commit) come from the engine's state files
//! and can be switched off with `run_facts = false` for a byte-stable README.

use anyhow::Context;

use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::report::facts;
use crate::report::load::{self, Wired};
use crate::report::sections::{self, is_timing, Options};

crate::stage_params! {
    pub struct ReportParams {
        /// Report title (the README's heading); none = "Results: <pipeline>".
        title: Option<String> = None, unit "";
        /// Bins of predicted probability in the reliability diagrams.
        calibration_bins: usize = 10, unit "bins";
        /// Cells per axis for a variable with more than 60 distinct values (the stair grid uses its own values).
        grid_bins: usize = 12, unit "cells";
        /// Append the run-facts section (wall times, fingerprints, threads, commit); false = a README that depends on the inputs only.
        run_facts: bool = true, unit "";
    }
}

pub struct Report;

const fn list(name: &'static str, doc: &'static str) -> InputDecl {
    InputDecl { name, required: false, many: true, doc }
}

impl Stage for Report {
    const KIND: &'static str = "report";
    // v6: the label-repeatability table in the supervisor section (v5), with the driving classifiers' accuracy on the same states.
    // v7: the supervisor section lists the climbing study's targets, met or not.
    // v8: the tuning section's validation table for gait_tune stages scored on courses.
    // v9: the learning study's hand-made PI baseline (pi_feedback): its row, its line in the figures, the learner's position against it.
    // v10: the learner-settings table compares each setting with the best of its own policy_kind.
    // v11: the reference lines of the x–y figures (the sample-efficiency baselines; the stepping θ_d line) each have their own dash pattern and grey.
    const VERSION: u32 = 11;
    const DOC: &'static str = "Markdown tables and SVG figures of the wired results (seed 001 Table 1, stair regions, calibration, supervisor, gait tuning, seed 000 Figs. 12–13)";
    type Params = ReportParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            list("metrics", "`<stage>.metrics` of any stages (gpc_train, gpc_cv, supervisor_eval, policy_eval, or anything else: shown as a table)"),
            list("stairs", "the stair dataset (stair_distance_m, stair_height_m, success_<controller>)"),
            list("predictions", "gpc_train `predictions` tables, one per classifier"),
            list("test_data", "the table the predictions' test rows index (the split's `test`): one shared, or one per predictions table"),
            list("supervisor", "supervisor_eval `courses` tables (and/or its metrics)"),
            list("stepping", "stepping results: policy_eval `sections`, gpr_grid `grid`, rl_train `curve` tables and their metrics"),
            list("walking", "walking results: policy_eval `sections`, gpr_grid `grid`, rl_train `curve` tables and their metrics"),
            list("tuning", "gait_tune `history` tables (score per evaluation)"),
        ]
    }
    fn outputs(_: &ReportParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::report("readme", "README.md", "the report: Markdown tables, figure links, run facts"),
            OutputDecl::report(
                "figures",
                "figures/",
                "SVG figures referenced by the README, and README.md listing them",
            ),
        ]
    }
    fn check(p: &ReportParams) -> Result<(), super::params::ParamError> {
        let bad = |k: &str, v: usize| {
            Err(super::params::ParamError {
                key: Some(k.into()),
                message: format!("invalid value {v} for parameter `{k}`: expected at least 2"),
            })
        };
        if p.calibration_bins < 2 {
            return bad("calibration_bins", p.calibration_bins);
        }
        if p.grid_bins < 2 {
            return bad("grid_bins", p.grid_bins);
        }
        Ok(())
    }
    fn run(p: &ReportParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let mut wired = Vec::new();
        for decl in Self::inputs() {
            let paths = ctx.input_list(decl.name);
            let stages = ctx.input_stage_names(decl.name);
            for (i, path) in paths.iter().enumerate() {
                let stage = stages.get(i).cloned().unwrap_or_else(|| path.display().to_string());
                wired.push(Wired { input: decl.name.to_string(), path: path.clone(), stage });
            }
        }
        let params_of = |stage: &str| facts::read_params(&ctx.workspace, &ctx.pipeline, stage);
        let inputs = load::load(&wired, &params_of)
            .with_context(|| format!("stage `{}`: reading the report's inputs", ctx.stage))?;
        let opts = Options {
            title: p.title.clone().unwrap_or_else(|| format!("Results: {}", ctx.pipeline)),
            calibration_bins: p.calibration_bins,
            grid_bins: p.grid_bins,
            ..Options::default()
        };
        let report =
            sections::build(&inputs, &opts).with_context(|| format!("stage `{}`: building the report", ctx.stage))?;

        let mut readme = report.markdown.clone();
        if p.run_facts {
            let mut stages: Vec<String> = wired.iter().map(|w| w.stage.clone()).collect();
            stages.sort();
            stages.dedup();
            let timings: Vec<(String, String, f64)> = inputs
                .metrics
                .iter()
                .flat_map(|m| {
                    m.metrics.iter().filter(|(k, _)| is_timing(k)).map(move |(k, v)| (m.stage.clone(), k.clone(), *v))
                })
                .collect();
            let fs = facts::read_facts(&ctx.workspace, &ctx.pipeline, &stages);
            readme.push_str(&facts::render(&fs, &timings, rayon::current_num_threads(), &ctx.file_meta().git_commit));
        }
        let out = ctx.output("readme")?;
        std::fs::write(out, &readme).with_context(|| format!("writing {}", out.display()))?;
        let dir = ctx.output("figures")?;
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let index = dir.join("README.md");
        std::fs::write(&index, report.figure_index()).with_context(|| format!("writing {}", index.display()))?;
        for (name, svg) in &report.figures {
            let f = dir.join(name);
            std::fs::write(&f, svg).with_context(|| format!("writing {}", f.display()))?;
        }
        let sections_n = report.markdown.lines().filter(|l| l.starts_with("## ")).count();
        Ok(Metrics::from([
            ("sections".into(), sections_n as f64),
            ("figures".into(), report.figures.len() as f64),
            ("inputs".into(), wired.len() as f64),
        ]))
    }
}
