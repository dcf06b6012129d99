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
use gaitlab::pipeline::state::{self, Dirs};
use gaitlab::pipeline::{clock, dag, gc, slurm, tracker, work};
use gaitlab::stages;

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
        /// Where stages run (default: the pipeline file's `[executor]` table, else local).
        #[arg(long, value_enum)]
        executor: Option<spec::ExecutorKind>,
    },
    /// Computes one work unit inside a cluster job (the Slurm executor submits this).
    Exec {
        /// The unit's folder under `.pipeline/tmp/` (holds `unit.json`).
        #[arg(long)]
        unit: PathBuf,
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
    /// The run cache: its size per pipeline; remove entries nothing needs.
    ///
    /// Keeps every entry the current stage states point to and those of the last
    /// N experiments; never touches results not yet committed.
    Gc {
        /// Keep the cache entries of the last N experiments too.
        #[arg(long, default_value_t = 10)]
        keep_runs: usize,
        /// Show what would be removed; remove nothing.
        #[arg(long)]
        dry_run: bool,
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
    /// Recorded experiments (runs that ran or failed a stage), oldest first.
    List {
        /// Also the no-op runs (everything was cached).
        #[arg(long)]
        all: bool,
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
        /// Everything: also wall-clock timings and stages only one run has.
        #[arg(long)]
        all: bool,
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
        Cmd::Exec { unit } => {
            let done = work::exec(&unit, stages::registry())?;
            println!("{}", serde_json::to_string(&done).map_err(anyhow::Error::from)?);
            Ok(())
        }
        Cmd::Run { stages, pipeline, force, dry_run, set, jobs, verify, threads, json, executor } => {
            let overrides: Vec<Override> =
                set.iter().map(|s| Override::parse(s)).collect::<Result<_, _>>().map_err(Failure::Usage)?;
            let p = spec::load(&pipeline.file, &overrides, stages::registry())?;
            // Unknown targets are a usage error, refused before a run is recorded.
            executor::select(&p, &stages).map_err(|e| Failure::Usage(e.to_string()))?;
            if let Some(n) = threads {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n.max(1))
                    .build_global()
                    .map_err(|e| Failure::Other(e.into()))?;
            }
            let show_progress = !json && std::io::stderr().is_terminal() && std::env::var_os("CI").is_none();
            let opts = RunOptions { targets: stages.clone(), force, dry_run, verify, jobs, show_progress };
            let kind = executor.unwrap_or(p.executor.kind);
            let local = executor::Local { jobs, show_progress };
            let cluster = match kind {
                spec::ExecutorKind::Local => None,
                spec::ExecutorKind::Slurm => {
                    slurm::available()?;
                    Some(slurm::Slurm::new(p.executor.clone(), &ws)?)
                }
            };
            let exec: &dyn executor::Executor = match &cluster {
                Some(s) => s,
                None => &local,
            };
            if dry_run {
                let reports = executor::run(&p, &ws, &opts, exec, |_| {})?;
                if let Some(s) = &cluster {
                    // The arrays it would submit, one per stage.
                    let mut bases: Vec<&str> = Vec::new();
                    for r in reports.iter().filter(|r| r.status == Status::Stale) {
                        let inst = p.get(&r.stage).expect("reported instances exist");
                        if !is_source(inst) && !bases.contains(&inst.base.as_str()) {
                            bases.push(&inst.base);
                        }
                    }
                    for base in bases {
                        let insts: Vec<&spec::Instance> = reports
                            .iter()
                            .filter(|r| r.status == Status::Stale)
                            .filter_map(|r| p.get(&r.stage))
                            .filter(|i| i.base == base)
                            .collect();
                        println!("# sbatch for stage `{base}` ({} instances)", insts.len());
                        print!("{}", s.dry_run_script(&p, &insts));
                        println!();
                    }
                }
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
            let _lock = lock(&dirs)?;
            let (binary_commit, binary_dirty) = tracker::build_commit();
            let git_commit = tracker::git_commit(&ws);
            let same = tracker::same_sources_as_build(&ws);
            if let Some(w) = tracker::build_mismatch(git_commit.as_deref(), binary_commit, binary_dirty, same) {
                eprintln!("{w}");
            }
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
                git_commit,
                git_dirty: tracker::git_dirty(&ws),
                binary_commit: Some(binary_commit.to_string()),
                binary_dirty: Some(binary_dirty),
                threads: rayon::current_num_threads(),
                jobs,
                executor: exec.name().into(),
                seconds: 0.0,
                stages: vec![],
                ran: 0,
                cached: 0,
                failed: 0,
                skipped: 0,
            };
            record.save(&dirs)?;
            if cluster.is_some() {
                slurm::install_signal_handlers();
            }
            let result = executor::run(&p, &ws, &opts, exec, |r| {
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
            let p = spec::load(&pipeline.file, &[], stages::registry())?;
            // Stages the lock holder is working on right now (records are stale without a holder).
            let holder = RunLock::holder(&dirs.lock_file());
            let running = if holder.is_some() { state::load_running(&dirs, &p.name) } else { Default::default() };
            let now = clock::now_secs();
            let jobs: Vec<String> = running.values().filter_map(|r| r.job_id.clone()).collect();
            let job_states = if jobs.is_empty() { Default::default() } else { slurm::job_states(&jobs) };
            for executor::StageStatus { stage, kind, reason, outputs } in executor::status(&p, &ws, verify) {
                let run = running.get(&stage);
                let elapsed = run.map(|r| now.saturating_sub(r.started_secs));
                if json {
                    let v = serde_json::json!({
                        "stage": stage, "kind": kind, "fresh": reason.is_none() && run.is_none(),
                        "running": run.is_some(),
                        "elapsed_seconds": elapsed,
                        "job_id": run.and_then(|r| r.job_id.clone()),
                        "job_state": run.and_then(|r| r.job_id.as_ref()).and_then(|j| job_states.get(j)),
                        "outputs": outputs,
                        "reason": reason.as_ref().map(|r| serde_json::to_value(r).unwrap_or_default()),
                        "message": reason.as_ref().map(|r| r.to_string()),
                    });
                    println!("{v}");
                } else if let Some(r) = run {
                    let job = r
                        .job_id
                        .as_deref()
                        .map(|j| match job_states.get(j) {
                            Some(s) => format!(", slurm job {j} {s}"),
                            None => format!(", slurm job {j}"),
                        })
                        .unwrap_or_default();
                    println!(
                        "running {stage}: for {} (run pid {}{job})",
                        clock::duration(elapsed.unwrap_or(0)),
                        holder.as_deref().unwrap_or("?")
                    );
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
            let p = spec::load(&pipeline.file, &[], stages::registry())?;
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
            let text =
                gaitlab::pipeline::stage::describe(stages::registry(), kind.as_deref(), md).map_err(Failure::Usage)?;
            print!("{text}");
            Ok(())
        }
        Cmd::Gc { keep_runs, dry_run } => {
            let _lock = lock(&dirs)?;
            let plan = gc::plan(&dirs, keep_runs)?;
            if !dry_run {
                gc::apply(&plan)?;
            }
            print!("{}", gc::render(&plan, dry_run));
            Ok(())
        }
        Cmd::Runs { command } => runs(&dirs, command),
    }
}

/// Takes the workspace lock (exit code 3 when another run holds it).
fn lock(dirs: &Dirs) -> Result<RunLock, Failure> {
    RunLock::acquire(&dirs.lock_file()).map_err(|e| match e {
        LockError::Busy { .. } => Failure::Busy(e.to_string()),
        other => Failure::Other(other.into()),
    })
}

fn is_source(inst: &spec::Instance) -> bool {
    inst.outputs.values().any(|(d, _)| d.root == gaitlab::pipeline::stage::OutputRoot::External)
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
        RunsCmd::List { all, json } => {
            let runs = tracker::load_all(dirs);
            let hidden = runs.iter().filter(|r| !all && !r.is_experiment()).count();
            let shown: Vec<tracker::RunRecord> = runs.into_iter().filter(|r| all || r.is_experiment()).collect();
            if json {
                for r in &shown {
                    println!("{}", serde_json::to_string(r).map_err(anyhow::Error::from)?);
                }
            } else {
                if shown.is_empty() {
                    println!("no runs recorded yet");
                } else {
                    print!("{}", tracker::list_table(&shown));
                }
                if hidden > 0 {
                    println!("({hidden} runs with nothing to do are hidden; --all shows them)");
                }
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
        RunsCmd::Diff { a, b, md, all } => {
            let (ra, rb) = (tracker::find(dirs, &a)?, tracker::find(dirs, &b)?);
            print!("{}", tracker::diff_table(&ra, &rb, md, all));
        }
        RunsCmd::Export { file } => {
            let n = tracker::export(dirs, Path::new(&file))?;
            println!("wrote {n} metric rows to {}", file.display());
        }
    }
    Ok(())
}
