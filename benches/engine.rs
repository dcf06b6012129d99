//! Engine overhead: a no-op `run all` over 50 fresh stages whose outputs total
//! 1 GB (only size/mtime checks), and `status --verify`, which rehashes every
//! output (reported as bytes per second).
//!
//! `cargo bench --bench engine` (set GAITLAB_BENCH_MB to change the total size).

use std::process::Command;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn workspace(total_mb: u64) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("tempdir");
    let per = total_mb * 1_000_000 / 50;
    let mut toml = String::from("name = \"bench\"\nseed = 1\n");
    for i in 0..50 {
        toml.push_str(&format!("[stages.s{i}]\nkind = \"sleep\"\nparams = {{ seconds = 0.0, bytes = {per} }}\n"));
        if i > 0 && i % 5 != 0 {
            toml.push_str(&format!("inputs = {{ after = [\"s{}.out\"] }}\n", i - 1));
        }
    }
    std::fs::create_dir_all(dir.path().join("pipelines")).unwrap();
    std::fs::write(dir.path().join("pipelines/bench.toml"), toml).unwrap();
    let out = pipeline(dir.path(), &["run", "all", "-p", "pipelines/bench.toml", "--jobs", "2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    dir
}

fn pipeline(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pipeline")).current_dir(dir).args(args).env("CI", "1").output().expect("spawn")
}

fn bench(c: &mut Criterion) {
    let mb: u64 = std::env::var("GAITLAB_BENCH_MB").ok().and_then(|s| s.parse().ok()).unwrap_or(1000);
    let ws = workspace(mb);
    let mut g = c.benchmark_group("engine");
    g.sample_size(10);
    g.bench_function(format!("noop_run_all_50_stages_{mb}MB"), |b| {
        b.iter(|| {
            let out = pipeline(ws.path(), &["run", "all", "-p", "pipelines/bench.toml"]);
            assert!(String::from_utf8_lossy(&out.stdout).contains("0 ran, 50 cached"));
        })
    });
    g.throughput(Throughput::Bytes(mb * 1_000_000));
    g.bench_function(format!("status_verify_{mb}MB"), |b| {
        b.iter(|| {
            let out = pipeline(ws.path(), &["status", "-p", "pipelines/bench.toml", "--verify"]);
            assert!(!String::from_utf8_lossy(&out.stdout).contains("stale"));
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
