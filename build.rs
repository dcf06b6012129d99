//! Records the git commit the binary is built from and a hash of the
//! uncommitted changes to its sources, so a run can tell when the binary is
//! not the code the workspace holds (`pipeline runs show`, and a warning).
use std::process::Command;

include!("src/pipeline/source_diff.rs");

fn main() {
    for path in [".git/HEAD", ".git/refs", ".git/packed-refs", ".git/index", "src", "Cargo.toml", "Cargo.lock"] {
        println!("cargo:rerun-if-changed={path}");
    }
    let commit = Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .unwrap_or_default();
    let diff = source_diff_hash(std::path::Path::new("."));
    let dirty = diff.is_some_and(|d| d != hash_bytes(&[]));
    println!("cargo:rustc-env=GAITLAB_BUILD_COMMIT={commit}");
    println!("cargo:rustc-env=GAITLAB_BUILD_DIRTY={}", if dirty { "1" } else { "0" });
    println!("cargo:rustc-env=GAITLAB_BUILD_DIFF={}", diff.unwrap_or(0));
}
