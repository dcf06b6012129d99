//! `pipeline gc`: the run cache's size, and removal of entries nothing needs.
//!
//! An entry `.pipeline/cache/<fingerprint>/` is kept when
//! - a stage state of any pipeline in this workspace records that fingerprint
//!   (the outputs in place are hard links to it), or
//! - one of the last `keep_runs` experiments ran or restored it (so switching
//!   a parameter back to a recent value still restores instead of recomputing).
//!
//! Everything else goes, as do `.partial` folders of interrupted commits.
//! Finished results not yet committed (`.pipeline/tmp/`, where workers of any
//! executor write) are never touched. The caller holds the workspace lock, so
//! no run commits while this looks.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::state::{self, Dirs};
use super::tracker;

/// One cache entry and who refers to it.
#[derive(Debug, Clone)]
pub struct Entry {
    pub fingerprint: String,
    pub path: PathBuf,
    /// Apparent size of its files.
    pub bytes: u64,
    /// Bytes only the cache holds (link count 1): what removing it frees.
    pub own_bytes: u64,
    /// Pipelines whose current state or recent runs use it.
    pub pipelines: BTreeSet<String>,
    /// Referenced by a current stage state.
    pub in_state: bool,
    pub keep: bool,
}

#[derive(Debug, Clone, Default)]
pub struct Plan {
    pub entries: Vec<Entry>,
    /// Leftover `<fingerprint>.partial` folders of interrupted commits.
    pub partial: Vec<PathBuf>,
}

impl Plan {
    pub fn removed(&self) -> impl Iterator<Item = &Entry> {
        self.entries.iter().filter(|e| !e.keep)
    }
}

/// Works out what `gc` keeps and removes; changes nothing.
pub fn plan(dirs: &Dirs, keep_runs: usize) -> Result<Plan> {
    // Fingerprint → pipelines, from current state files.
    let mut in_state: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let state_root = dirs.root.join("state");
    if let Ok(rd) = fs::read_dir(&state_root) {
        for pipe in rd.flatten().filter(|e| e.path().is_dir()) {
            let name = pipe.file_name().to_string_lossy().to_string();
            for f in fs::read_dir(pipe.path())?.flatten() {
                match state::load_state(&f.path()) {
                    Ok(Some(st)) => {
                        in_state.entry(st.fingerprint).or_default().insert(name.clone());
                    }
                    Ok(None) => {}
                    Err(e) => anyhow::bail!("cannot read stage state {e}: not collecting garbage until it is fixed"),
                }
            }
        }
    }
    // Fingerprint → pipelines, from the last `keep_runs` experiments.
    let mut in_runs: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    let runs: Vec<tracker::RunRecord> = tracker::load_all(dirs).into_iter().filter(|r| r.is_experiment()).collect();
    for r in runs.iter().rev().take(keep_runs) {
        for s in r.stages.iter().filter(|s| s.status == "ran" || s.status == "cached") {
            in_runs.entry(s.fingerprint.clone()).or_default().insert(r.pipeline.clone());
        }
    }
    let mut plan = Plan::default();
    let cache_root = dirs.root.join("cache");
    let Ok(rd) = fs::read_dir(&cache_root) else { return Ok(plan) };
    let mut paths: Vec<PathBuf> = rd.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect();
    paths.sort();
    for path in paths {
        let name = path.file_name().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
        if name.ends_with(".partial") {
            plan.partial.push(path);
            continue;
        }
        let (bytes, own_bytes) = sizes(&path).with_context(|| format!("reading {}", path.display()))?;
        let mut pipelines = BTreeSet::new();
        pipelines.extend(in_state.get(&name).into_iter().flatten().cloned());
        pipelines.extend(in_runs.get(&name).into_iter().flatten().cloned());
        let st = in_state.contains_key(&name);
        let keep = st || in_runs.contains_key(&name);
        plan.entries.push(Entry { fingerprint: name, path, bytes, own_bytes, pipelines, in_state: st, keep });
    }
    Ok(plan)
}

/// Removes what the plan does not keep. Returns the bytes freed.
pub fn apply(plan: &Plan) -> Result<u64> {
    let mut freed = 0;
    for e in plan.removed() {
        debug_assert!(!e.in_state, "never remove what the current state points to");
        fs::remove_dir_all(&e.path).with_context(|| format!("removing {}", e.path.display()))?;
        freed += e.own_bytes;
    }
    for p in &plan.partial {
        fs::remove_dir_all(p).with_context(|| format!("removing {}", p.display()))?;
    }
    Ok(freed)
}

/// (apparent bytes, bytes whose only link is the cache) of a folder.
fn sizes(dir: &Path) -> std::io::Result<(u64, u64)> {
    use std::os::unix::fs::MetadataExt;
    let (mut all, mut own) = (0, 0);
    for (_, p) in state::list_files(dir)? {
        let m = fs::metadata(&p)?;
        all += m.len();
        if m.nlink() <= 1 {
            own += m.len();
        }
    }
    Ok((all, own))
}

/// The size table per pipeline and what would go.
pub fn render(plan: &Plan, dry_run: bool) -> String {
    let mut per: BTreeMap<String, (usize, u64, u64)> = BTreeMap::new();
    for e in &plan.entries {
        let keys: Vec<String> =
            if e.pipelines.is_empty() { vec!["(unreferenced)".into()] } else { e.pipelines.iter().cloned().collect() };
        for k in keys {
            let row = per.entry(k).or_default();
            row.0 += 1;
            row.1 += e.bytes;
            row.2 += e.own_bytes;
        }
    }
    let mut s = format!("{:<20} {:>8} {:>12} {:>14}\n", "pipeline", "entries", "size", "only in cache");
    for (k, (n, b, o)) in &per {
        s.push_str(&format!("{k:<20} {n:>8} {:>12} {:>14}\n", human(*b), human(*o)));
    }
    let gone: Vec<&Entry> = plan.removed().collect();
    let freed: u64 = gone.iter().map(|e| e.own_bytes).sum();
    let verb = if dry_run { "would remove" } else { "removed" };
    for e in &gone {
        s.push_str(&format!("{verb} {} ({})\n", e.path.display(), human(e.own_bytes)));
    }
    for p in &plan.partial {
        s.push_str(&format!("{verb} {} (interrupted commit)\n", p.display()));
    }
    s.push_str(&format!("{verb} {} of {} cache entries, freeing {}\n", gone.len(), plan.entries.len(), human(freed)));
    s
}

fn human(b: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut x = b as f64;
    let mut u = 0;
    while x >= 1024.0 && u + 1 < UNITS.len() {
        x /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{b} B")
    } else {
        format!("{x:.1} {}", UNITS[u])
    }
}
