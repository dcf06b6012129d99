//! `pipeline`: the command line. Parses, calls the library, prints, and maps
//! errors to exit codes (1: a stage failed or a command failed, 2: invalid
//! pipeline file or usage, 3: another run holds the workspace lock).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};

use gaitlab::pipeline::executor::{self, RunOptions, Status};
use gaitlab::pipeline::lock::{LockError, RunLock};
use gaitlab::pipeline::spec::{self, Override, SpecError};
use gaitlab::pipeline::state::Dirs;
use gaitlab::pipeline::{clock, dag, tracker};

#[derive(Parser)]
#[command(
    name = "pipeline",
    version,
    about = "gaitlab: a declarative, incremental pipeline for learning biped locomotion with Gaussian processes"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(clap::Args, Clone)]
struct PipelineArg {
    /// Pipeline file.
    #[arg(short = 'p', long = "pipeline", default_value = "pipelines/paper.toml")]
    file: PathBuf,
}

#[derive(Subcommand)]
enum Cmd {
    /// Bring stages (and what they need) up to date: `all`, or stage names.
    Run {
        /// `all`, stage names (`gpc` runs every matrix instance) or instance names (`gpc@success_walk,ep`).
        #[arg(required = true)]
        stages: Vec<String>,
        #[command(flatten)]
        pipeline: PipelineArg,
        /// Rerun the named stages even if fresh.
        #[arg(long)]
        force: bool,
        /// Print what would run and why; run nothing.
        #[arg(long)]
        dry_run: bool,
        /// Override a parameter for this run: STAGE.KEY=VALUE (VALUE is TOML: 3, 0.5, true, "text", [1, 2]).
        #[arg(long = "set", value_name = "STAGE.KEY=VALUE")]
        set: Vec<String>,
        /// Run up to N independent stages at once.
        #[arg(long, short = 'j', default_value_t = 1)]
        jobs: usize,
        /// Rehash outputs instead of trusting size and mtime.
        #[arg(long)]
        verify: bool,
        /// Threads for the parallel work inside stages (default: all cores).
        #[arg(long)]
        threads: Option<usize>,
        /// One JSON object per line: a line per stage, then a summary.
        #[arg(long)]
        json: bool,
    },
    /// Every stage: fresh, or stale and the first reason why.
    Status {
        #[command(flatten)]
        pipeline: PipelineArg,
        #[arg(long)]
        verify: bool,
        #[arg(long)]
        json: bool,
    },
    /// The stage graph.
    Dag {
        #[command(flatten)]
        pipeline: PipelineArg,
        #[arg(long, value_enum, default_value_t = DagFormat::Mermaid)]
        format: DagFormat,
    },
    /// The stage kinds and their parameters (type, default, unit, documentation).
    Stages {
        /// Only this kind.
        kind: Option<String>,
        /// Markdown instead of plain text.
        #[arg(long)]
        md: bool,
    },
    /// The experiment tracker: recorded runs.
    Runs {
        #[command(subcommand)]
        command: RunsCmd,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum DagFormat {
    Mermaid,
    Dot,
}

#[derive(Subcommand)]
enum RunsCmd {
    /// Every recorded run, oldest first.
    List {
        #[arg(long)]
        json: bool,
    },
    /// One run in full (id, unique prefix, `latest` or `latest~N`).
    Show {
        run: String,
        #[arg(long)]
        json: bool,
    },
    /// Changed parameters and metric deltas between two runs.
    Diff {
        a: String,
        b: String,
        /// A Markdown table, ready for a report or a pull request.
        #[arg(long)]
        md: bool,
    },
    /// All metrics of all runs in long form (run_id, stage, metric, value) as Parquet.
    Export { file: PathBuf },
}

enum Failure {
    Stage,
    Usage(String),
    Busy(String),
    Other(anyhow::Error),
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Other(e)
    }
}

impl From<SpecError> for Failure {
    fn from(e: SpecError) -> Self {
        Failure::Usage(e.to_string())
    }
}

fn main() -> ExitCode {
    // Like other Unix tools: `pipeline runs list | head` ends quietly instead of panicking.
    // SAFETY: resetting a signal disposition at start-up, before any threads exist.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Stage) => ExitCode::from(1),
        Err(Failure::Usage(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(2)
        }
        Err(Failure::Busy(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(3)
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e}");
            for cause in e.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(1)
        }
    }
}

fn workspace() -> PathBuf {
    std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."))
}

fn dispatch(cli: Cli) -> Result<(), Failure> {
    let ws = workspace();
    let dirs = Dirs::new(&ws);
    match cli.command {
        Cmd::Run { stages, pipeline, force, dry_run, set, jobs, verify, threads, json } => {
            let overrides: Vec<Override> =
                set.iter().map(|s| Override::parse(s)).collect::<Result<_, _>>().map_err(Failure::Usage)?;
            let p = spec::load(&pipeline.file, &overrides)?;
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()
                    .map_err(|e| Failure::Other(e.into()))?;
            }
            let opts = RunOptions {
                targets: stages.clone(),
                force,
                dry_run,
                verify,
                jobs,
                show_progress: !json && std::io::stderr().is_terminal() && std::env::var_os("CI").is_none(),
            };
            if dry_run {
                let reports = executor::run(&p, &ws, &opts, |_| {})?;
                for r in &reports {
                    if json {
                        println!("{}", serde_json::to_string(r).map_err(anyhow::Error::from)?);
                    } else {
                        match (&r.status, &r.reason) {
                            (Status::Cached, _) => println!("fresh      {}", r.stage),
                            (_, Some(reason)) => println!("would run  {}: {reason}", r.stage),
                            (_, None) => println!("would run  {}", r.stage),
                        }
                    }
                }
                return Ok(());
            }
            let _lock = RunLock::acquire(&dirs.lock_file()).map_err(|e| match e {
                LockError::Busy { .. } => Failure::Busy(e.to_string()),
                other => Failure::Other(other.into()),
            })?;
            let started = clock::now_secs();
            let t0 = Instant::now();
            let mut record = tracker::RunRecord {
                run_id: tracker::new_run_id(),
                started_at: clock::iso8601(started),
                finished_at: None,
                pipeline: p.name.clone(),
                pipeline_file: pipeline.file.display().to_string(),
                pipeline_hash: p.file_hash.clone(),
                targets: stages,
                overrides,
                force,
                git_commit: tracker::git_commit(&ws),
                git_dirty: tracker::git_dirty(&ws),
                threads: rayon::current_num_threads(),
                jobs,
                seconds: 0.0,
                stages: vec![],
                ran: 0,
                cached: 0,
                failed: 0,
                skipped: 0,
            };
            record.save(&dirs)?;
            let result = executor::run(&p, &ws, &opts, |r| {
                if json {
                    if let Ok(line) = serde_json::to_string(r) {
                        println!("{line}");
                    }
                } else {
                    print_stage(r);
                }
            });
            let reports = match result {
                Ok(r) => r,
                Err(e) => {
                    record.save(&dirs)?;
                    return Err(e.into());
                }
            };
            for r in &reports {
                record.add(r);
            }
            record.seconds = t0.elapsed().as_secs_f64();
            record.finished_at = Some(clock::iso8601(clock::now_secs()));
            record.save(&dirs)?;
            if json {
                let summary = serde_json::json!({
                    "run_id": record.run_id, "ran": record.ran, "cached": record.cached,
                    "failed": record.failed, "skipped": record.skipped, "seconds": record.seconds,
                });
                println!("{summary}");
            } else {
                println!(
                    "run {}: {} ran, {} cached, {} failed, {} skipped in {:.2} s",
                    record.run_id, record.ran, record.cached, record.failed, record.skipped, record.seconds
                );
            }
            if record.failed > 0 {
                return Err(Failure::Stage);
            }
            Ok(())
        }
        Cmd::Status { pipeline, verify, json } => {
            let p = spec::load(&pipeline.file, &[])?;
            for (stage, kind, reason) in executor::status(&p, &ws, verify) {
                if json {
                    let v = serde_json::json!({
                        "stage": stage, "kind": kind, "fresh": reason.is_none(),
                        "reason": reason.as_ref().map(|r| serde_json::to_value(r).unwrap_or_default()),
                        "message": reason.as_ref().map(|r| r.to_string()),
                    });
                    println!("{v}");
                } else {
                    match reason {
                        None => println!("fresh  {stage}"),
                        Some(r) => println!("stale  {stage}: {r}"),
                    }
                }
            }
            Ok(())
        }
        Cmd::Dag { pipeline, format } => {
            let p = spec::load(&pipeline.file, &[])?;
            print!(
                "{}",
                match format {
                    DagFormat::Mermaid => dag::mermaid(&p),
                    DagFormat::Dot => dag::dot(&p),
                }
            );
            Ok(())
        }
        Cmd::Stages { kind, md } => {
            let text = gaitlab::stages::describe(kind.as_deref(), md).map_err(Failure::Usage)?;
            print!("{text}");
            Ok(())
        }
        Cmd::Runs { command } => runs(&dirs, command),
    }
}

fn print_stage(r: &executor::StageReport) {
    let status = match (r.status, r.restored) {
        (Status::Cached, true) => "restored",
        (Status::Cached, false) => "cached",
        (Status::Ran, _) => "ran",
        (Status::Failed, _) => "FAILED",
        (Status::Skipped, _) => "skipped",
        (Status::Stale, _) => "stale",
    };
    let why = match (&r.status, &r.reason) {
        (Status::Cached, _) if !r.restored => String::new(),
        (_, Some(reason)) => format!("  ({reason})"),
        _ => String::new(),
    };
    println!("{status:<8} {:<36} {:>9.2} s{why}", r.stage, r.seconds);
    if let Some(e) = &r.error {
        eprintln!("error: {e}");
    }
}

fn runs(dirs: &Dirs, cmd: RunsCmd) -> Result<(), Failure> {
    match cmd {
        RunsCmd::List { json } => {
            let all = tracker::load_all(dirs);
            if json {
                for r in &all {
                    println!("{}", serde_json::to_string(r).map_err(anyhow::Error::from)?);
                }
            } else if all.is_empty() {
                println!("no runs recorded yet");
            } else {
                print!("{}", tracker::list_table(&all));
            }
        }
        RunsCmd::Show { run, json } => {
            let r = tracker::find(dirs, &run)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r).map_err(anyhow::Error::from)?);
            } else {
                print!("{}", tracker::show(&r));
            }
        }
        RunsCmd::Diff { a, b, md } => {
            let (ra, rb) = (tracker::find(dirs, &a)?, tracker::find(dirs, &b)?);
            print!("{}", tracker::diff_table(&ra, &rb, md));
        }
        RunsCmd::Export { file } => {
            let n = tracker::export(dirs, Path::new(&file))?;
            println!("wrote {n} metric rows to {}", file.display());
        }
    }
    Ok(())
}
