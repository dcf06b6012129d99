// Shared by build.rs (via `include!`) and the tracker: a hash of the
// uncommitted changes to the sources, so a binary built from a dirty tree
// can tell whether the workspace holds the same changes.

/// The hash a diff's bytes get (`hash_bytes(&[])`: a clean tree).
pub fn hash_bytes(bytes: &[u8]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut h = std::hash::DefaultHasher::new();
    bytes.hash(&mut h);
    h.finish()
}

/// Hash of `git diff HEAD -- src Cargo.toml Cargo.lock` in `dir` (None
/// outside git).
pub fn source_diff_hash(dir: &std::path::Path) -> Option<u64> {
    let out = std::process::Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(["diff", "HEAD", "--", "src", "Cargo.toml", "Cargo.lock"])
        .output()
        .ok()?;
    out.status.success().then(|| hash_bytes(&out.stdout))
}
