//! The experiment tracker: one JSON record per `run` under `.pipeline/runs/`.

use std::path::Path;
use std::process::Command;

/// The workspace's git commit, if it is a git checkout.
pub fn git_commit(dir: &Path) -> Option<String> {
    let out = Command::new("git").arg("-C").arg(dir).args(["rev-parse", "HEAD"]).output().ok()?;
    out.status.success().then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}
