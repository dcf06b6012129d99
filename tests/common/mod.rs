//! What the tests through the binary share: a temporary workspace with a
//! pipeline file, and readers of the binary's output.
#![allow(dead_code)] // each test file uses its own part

use std::path::PathBuf;
use std::process::{Command, Output};

pub struct Ws {
    pub dir: tempfile::TempDir,
}

impl Ws {
    /// A workspace with `pipelines/p.toml`.
    pub fn new(pipeline: &str) -> Self {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::create_dir_all(dir.path().join("pipelines")).unwrap();
        std::fs::write(dir.path().join("pipelines/p.toml"), pipeline).unwrap();
        Ws { dir }
    }
    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }
    pub fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(env!("CARGO_BIN_EXE_pipeline"));
        c.current_dir(self.dir.path()).args(args).env("CI", "1");
        c
    }
    pub fn run(&self, args: &[&str]) -> Output {
        self.cmd(args).output().expect("spawn pipeline")
    }
    /// `run <args> -p pipelines/p.toml --json`, parsed, asserting success.
    pub fn run_json(&self, args: &[&str]) -> Vec<serde_json::Value> {
        let mut a = vec!["run"];
        a.extend_from_slice(args);
        a.extend_from_slice(&["-p", "pipelines/p.toml", "--json"]);
        let out = self.run(&a);
        assert!(out.status.success(), "run failed: {}", String::from_utf8_lossy(&out.stderr));
        lines(&out)
    }
    pub fn write_pipeline(&self, s: &str) {
        std::fs::write(self.path("pipelines/p.toml"), s).unwrap();
    }
}

/// The JSON lines of stdout.
pub fn lines(out: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
}

/// The line of one stage.
pub fn line<'a>(lines: &'a [serde_json::Value], stage: &str) -> &'a serde_json::Value {
    lines.iter().find(|l| l["stage"] == stage).unwrap_or_else(|| panic!("no line for {stage} in {lines:?}"))
}

pub fn status_of<'a>(lines: &'a [serde_json::Value], stage: &str) -> &'a str {
    line(lines, stage)["status"].as_str().unwrap()
}

pub fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).to_string()
}
