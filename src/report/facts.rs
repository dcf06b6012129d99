//! The run-facts section: the only part of the report that changes from run
//! to run. Per upstream stage its wall time, fingerprint and finish time
//! (from the engine's state file `.pipeline/state/<pipeline>/<stage>.json`),
//! the timing metrics the stages report (fit and wall seconds), the rayon
//! thread count and the git commit.

use std::path::Path;

use super::markdown::{fixed, Align, MdTable};
use crate::pipeline::state::{load_state, Dirs};

/// What the engine recorded about one upstream stage (fields absent when it has no state).
#[derive(Debug, Clone, PartialEq)]
pub struct StageFact {
    pub stage: String,
    pub kind: Option<String>,
    pub seconds: Option<f64>,
    pub fingerprint: Option<String>,
    pub finished_at: Option<String>,
    /// Why the state could not be read, if it exists but is damaged.
    pub problem: Option<String>,
}

/// Reads the state of each stage (names sorted and deduplicated by the caller).
pub fn read_facts(workspace: &Path, pipeline: &str, stages: &[String]) -> Vec<StageFact> {
    let dirs = Dirs::new(workspace);
    stages
        .iter()
        .map(|s| {
            let mut f = StageFact {
                stage: s.clone(),
                kind: None,
                seconds: None,
                fingerprint: None,
                finished_at: None,
                problem: None,
            };
            match load_state(&dirs.state_file(pipeline, s)) {
                Ok(Some(st)) => {
                    f.kind = Some(st.kind);
                    f.seconds = Some(st.seconds);
                    f.fingerprint = Some(st.fingerprint);
                    f.finished_at = Some(st.finished_at);
                }
                Ok(None) => {}
                Err(e) => f.problem = Some(e),
            }
            f
        })
        .collect()
}

/// The parameters each stage ran with, from its state file (`None` when unknown).
pub fn read_params(workspace: &Path, pipeline: &str, stage: &str) -> Option<serde_json::Value> {
    load_state(&Dirs::new(workspace).state_file(pipeline, stage)).ok().flatten().map(|s| s.params)
}

/// The section's Markdown.
pub fn render(facts: &[StageFact], timings: &[(String, String, f64)], threads: usize, git_commit: &str) -> String {
    let mut s = String::from("## Run facts\n\n");
    s.push_str(&format!(
        "Report built with {threads} rayon thread{} at git commit {}.\n\n",
        if threads == 1 { "" } else { "s" },
        if git_commit.is_empty() { "(unknown)".to_string() } else { format!("`{git_commit}`") }
    ));
    if !facts.is_empty() {
        let mut t = MdTable::new(&["stage", "kind", "wall time (s)", "fingerprint", "finished at"]).labels(2);
        t.align[3] = Align::Left;
        t.align[4] = Align::Left;
        for f in facts {
            let fp =
                f.fingerprint.as_deref().map(|x| format!("`{}`", &x[..x.len().min(16)])).unwrap_or_else(|| "—".into());
            t.push(vec![
                format!("`{}`", f.stage),
                f.kind.clone().unwrap_or_else(|| "—".into()),
                fixed(f.seconds, 2),
                fp,
                f.finished_at
                    .clone()
                    .or_else(|| f.problem.as_ref().map(|p| format!("state unreadable: {p}")))
                    .unwrap_or_else(|| "—".into()),
            ]);
        }
        s.push_str(&t.render());
        s.push('\n');
    }
    if !timings.is_empty() {
        s.push_str("Timings the stages report among their metrics:\n\n");
        let mut t = MdTable::new(&["stage", "metric", "value"]).labels(2);
        for (st, m, v) in timings {
            t.push(vec![format!("`{st}`"), format!("`{m}`"), fixed(Some(*v), 2)]);
        }
        s.push_str(&t.render());
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_state_and_timings() {
        let facts = vec![
            StageFact {
                stage: "gpc@success_walk,ep".into(),
                kind: Some("gpc_train".into()),
                seconds: Some(12.3456),
                fingerprint: Some("0123456789abcdef0123".into()),
                finished_at: Some("2026-12-14T20:00:00Z".into()),
                problem: None,
            },
            StageFact {
                stage: "never".into(),
                kind: None,
                seconds: None,
                fingerprint: None,
                finished_at: None,
                problem: None,
            },
        ];
        let s = render(&facts, &[("gpc@success_walk,ep".into(), "fit_seconds".into(), 3.14659)], 2, "abc123");
        let l: Vec<&str> = s.lines().collect();
        assert_eq!(l[0], "## Run facts");
        assert!(l.contains(&"|---|---|---:|---|---|"));
        assert!(l.contains(&"Report built with 2 rayon threads at git commit `abc123`."));
        assert!(
            l.contains(&"| `gpc@success_walk,ep` | gpc_train | 12.35 | `0123456789abcdef` | 2026-12-14T20:00:00Z |")
        );
        assert!(l.contains(&"| `never` | — | — | — | — |"));
        assert!(l.contains(&"| `gpc@success_walk,ep` | `fit_seconds` | 3.15 |"));
    }

    #[test]
    fn reads_the_engine_state_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = Dirs::new(dir.path()).state_file("demo", "a@x,y");
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        let st = serde_json::json!({
            "fingerprint": "ff00", "kind": "synth", "version": 1, "params": {"rows": 3}, "seed": 1,
            "inputs": {}, "outputs": {}, "metrics": {}, "seconds": 0.5, "finished_at": "t"
        });
        std::fs::write(&p, serde_json::to_vec(&st).unwrap()).unwrap();
        let f = read_facts(dir.path(), "demo", &["a@x,y".into(), "b".into()]);
        assert_eq!(f[0].seconds, Some(0.5));
        assert_eq!(f[0].fingerprint.as_deref(), Some("ff00"));
        assert_eq!(f[1].kind, None);
        assert_eq!(read_params(dir.path(), "demo", "a@x,y"), Some(serde_json::json!({"rows": 3})));
    }
}
