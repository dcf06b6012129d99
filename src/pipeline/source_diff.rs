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

/// Hash of `git diff REV -- src Cargo.toml Cargo.lock` in `dir`: the
/// working tree's sources against commit `rev` (None outside git, or when
/// `rev` is not in the repository).
pub fn source_diff_hash_from(dir: &std::path::Path, rev: &str) -> Option<u64> {
    let out = std::process::Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(["diff", rev, "--", "src", "Cargo.toml", "Cargo.lock"])
        .output()
        .ok()?;
    out.status.success().then(|| hash_bytes(&out.stdout))
}

/// [`source_diff_hash_from`] against `HEAD`: the uncommitted changes.
pub fn source_diff_hash(dir: &std::path::Path) -> Option<u64> {
    source_diff_hash_from(dir, "HEAD")
}
