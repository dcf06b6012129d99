// Shared by build.rs (via `include!`) and the tracker: a hash of the
// uncommitted changes to the sources, so a binary built from a dirty tree
// can tell whether the workspace holds the same changes.

/// Hash of `git diff HEAD -- src Cargo.toml Cargo.lock` in `dir` (None
/// outside git; the hash of the empty diff when clean).
pub fn source_diff_hash(dir: &std::path::Path) -> Option<u64> {
    use std::hash::{Hash, Hasher};
    let out = std::process::Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(["diff", "HEAD", "--", "src", "Cargo.toml", "Cargo.lock"])
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let mut h = std::hash::DefaultHasher::new();
    out.stdout.hash(&mut h);
    Some(h.finish())
}
