//! Learner settings compared on tuning seeds (`pipelines/tune_learning.toml`):
//! every `policy_eval` of a learner on the `tuning` episodes, grouped by
//! setting (the stage's family name without its `_eval<i>` suffix) and
//! iteration, mean and 95 % t-interval over learner seeds. Every setting
//! runs the same learner seeds on the same episodes, so the last column
//! compares each with the best one seed by seed: the mean paired difference
//! at the last iteration and its t-interval, far narrower than the two
//! settings' own intervals when the seeds' difficulty dominates. These runs
//! are kept out of the learning section, which reports the `evaluation`
//! episodes.

use std::collections::BTreeMap;

use super::super::markdown::{count, fixed, with_interval, MdTable};
use super::super::stats::mean_ci95;
use super::{Builder, MetricsKind, StageMetrics, Task};

/// A `policy_eval` run on the tuning episodes.
pub(super) fn is_tuning(m: &StageMetrics) -> bool {
    m.param_str("episode_set") == Some("tuning")
}

/// `walk_g4_a0_eval3@101` → `101` (the matrix value: the learner seed); `""` without one.
fn seed_of(stage: &str) -> &str {
    stage.split_once('@').map_or("", |(_, s)| s)
}

/// One learner seed's evaluation of a setting at one iteration.
struct Run {
    seed: String,
    value: f64,
    falls: f64,
}

fn values(runs: &[Run]) -> Vec<f64> {
    runs.iter().map(|r| r.value).collect()
}

/// Per-seed differences a − b over the seeds both have (in `a`'s order).
fn paired_differences(a: &[Run], b: &[Run]) -> Vec<f64> {
    a.iter().filter_map(|r| b.iter().find(|o| o.seed == r.seed).map(|o| r.value - o.value)).collect()
}

/// `walk_g4_a0_eval3@101` → `walk_g4_a0`.
fn setting_of(stage: &str) -> String {
    let base = stage.split_once('@').map_or(stage, |(b, _)| b);
    match base.rfind("_eval") {
        Some(i) if base[i + 5..].chars().all(|c| c.is_ascii_digit()) => base[..i].to_string(),
        _ => base.to_string(),
    }
}

pub(super) fn learner_settings(b: &mut Builder) {
    let mut any = false;
    for task in [Task::Stepping, Task::Walking] {
        // setting → iteration → one run per learner seed
        let mut by: BTreeMap<String, BTreeMap<i64, Vec<Run>>> = BTreeMap::new();
        // setting → its policy_kind: a setting is compared with the best of its own kind
        let mut kind_of: BTreeMap<String, String> = BTreeMap::new();
        for m in b.metrics_of(MetricsKind::PolicyEval(task)).into_iter().filter(|m| is_tuning(m)) {
            let Some(v) = m.metrics.get(task.metric()).copied() else { continue };
            let it = m.metrics.get("iteration").copied().unwrap_or(0.0).round() as i64;
            let falls = m.metrics.get("falls").copied().unwrap_or(0.0);
            let setting = setting_of(&m.stage);
            kind_of.insert(setting.clone(), m.param_str("policy_kind").unwrap_or("").to_string());
            let runs = by.entry(setting).or_default().entry(it).or_default();
            runs.push(Run { seed: seed_of(&m.stage).to_string(), value: v, falls });
        }
        if by.is_empty() {
            continue;
        }
        if !any {
            b.section("Learner settings (tuning seeds and episodes)");
            b.para(
                "Candidate learner settings, each run on learner seeds disjoint from the reported ones and \
                 evaluated on the `tuning` episodes (disjoint from the `evaluation` episodes every reported \
                 policy faces). Mean over learner seeds [95 % t-interval]; falls are summed over seeds and \
                 episodes. The setting is the stage name (see the pipeline file for its parameters). \
                 Δ vs best: the mean over learner seeds of (setting − best setting of the same \
                 `policy_kind`, e.g. GP-model or model-free learners) at the last iteration, seed by \
                 seed on the same episodes, with its 95 % t-interval; an interval that excludes 0 \
                 separates the two on these seeds.",
            );
            any = true;
        }
        let its: Vec<i64> = {
            let mut v: Vec<i64> = by.values().flat_map(|m| m.keys().copied()).collect();
            v.sort();
            v.dedup();
            v
        };
        let last = *its.last().expect("some iteration");
        let mut header = vec![format!("{} setting", task.name()), "seeds".into()];
        header.extend(its.iter().map(|i| format!("iteration {i}")));
        header.push(format!("falls (iteration {last})"));
        header.push(format!("Δ vs best (iteration {last}, paired)"));
        let mut t = MdTable::new(&header).labels(1);
        let lower_better = task == Task::Stepping;
        // policy_kind → its best setting at the last iteration
        let mut best: BTreeMap<&str, (&str, f64)> = BTreeMap::new();
        for (s, m) in &by {
            let Some(v) = m.get(&last).map(|runs| mean_ci95(&values(runs)).0).filter(|v| v.is_finite()) else {
                continue;
            };
            let kind = kind_of[s].as_str();
            if best.get(kind).is_none_or(|b| if lower_better { v < b.1 } else { v > b.1 }) {
                best.insert(kind, (s.as_str(), v));
            }
        }
        for (s, m) in &by {
            let seeds = m.values().map(Vec::len).max().unwrap_or(0);
            let best_of_kind = best.get(kind_of[s].as_str()).map(|b| b.0);
            let best_runs = best_of_kind.and_then(|b| by.get(b)).and_then(|m| m.get(&last));
            let mark = if best_of_kind == Some(s.as_str()) { " (best)" } else { "" };
            let mut row = vec![format!("`{s}`{mark}"), count(Some(seeds as f64))];
            for i in &its {
                row.push(match m.get(i) {
                    Some(runs) => {
                        let (mean, lo, hi) = mean_ci95(&values(runs));
                        with_interval(mean, Some(lo), Some(hi), 3)
                    }
                    None => fixed(None, 3),
                });
            }
            row.push(count(m.get(&last).map(|runs| runs.iter().map(|r| r.falls).sum())));
            let diffs = match (m.get(&last), best_runs) {
                (Some(r), Some(b)) if best_of_kind != Some(s.as_str()) => paired_differences(r, b),
                _ => Vec::new(),
            };
            row.push(if diffs.len() >= 2 {
                let (mean, lo, hi) = mean_ci95(&diffs);
                with_interval(mean, Some(lo), Some(hi), 3)
            } else {
                fixed(None, 3)
            });
            t.push(row);
        }
        b.para(&format!("{}: {}.", task.name(), task.metric_label()));
        b.table(&t);
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{lines_of, sm};
    use super::super::{build, Inputs, Options};
    use super::*;

    fn tuning_eval(stage: &str, it: f64, err: f64, set: &str) -> StageMetrics {
        let mut m = sm(stage, &[("mean_abs_roll_error_deg", err), ("iteration", it), ("falls", 0.0)]);
        m.params = Some(serde_json::json!({"policy_kind": "gp_model", "episode_set": set, "iteration": it}));
        m
    }

    #[test]
    fn settings_table_groups_seeds_and_marks_the_best_at_the_last_iteration() {
        let inputs = Inputs {
            metrics: vec![
                tuning_eval("step_a0_eval1@100", 1.0, 0.4, "tuning"),
                tuning_eval("step_a0_eval1@101", 1.0, 0.6, "tuning"),
                tuning_eval("step_a0_eval2@100", 2.0, 0.3, "tuning"),
                tuning_eval("step_a0_eval2@101", 2.0, 0.3, "tuning"),
                tuning_eval("step_a5_eval2@100", 2.0, 0.2, "tuning"),
                tuning_eval("step_a5_eval2@101", 2.0, 0.2, "tuning"),
                // a reported evaluation stays out of this table
                tuning_eval("step_eval2@0", 2.0, 0.01, "evaluation"),
            ],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(
            l.contains(&"| `step_a0` | 2 | 0.500 [-0.771, 1.771] | 0.300 [0.300, 0.300] | 0 | 0.100 [0.100, 0.100] |"),
            "{}",
            r.markdown
        );
        assert!(l.contains(&"| `step_a5` (best) | 2 | — | 0.200 [0.200, 0.200] | 0 | — |"), "{}", r.markdown);
        assert!(!r.markdown.contains("`step_eval`"));
    }

    #[test]
    fn each_setting_is_compared_with_the_best_of_its_policy_kind() {
        let mf = |stage: &str, err: f64| {
            let mut m = tuning_eval(stage, 2.0, err, "tuning");
            m.params = Some(serde_json::json!({"policy_kind": "model_free_10x", "episode_set": "tuning"}));
            m
        };
        let inputs = Inputs {
            metrics: vec![
                tuning_eval("step_a0_eval2@100", 2.0, 0.3, "tuning"),
                tuning_eval("step_a0_eval2@101", 2.0, 0.4, "tuning"),
                tuning_eval("step_a5_eval2@100", 2.0, 0.2, "tuning"),
                tuning_eval("step_a5_eval2@101", 2.0, 0.2, "tuning"),
                // a model-free setting below both: best of its own kind only
                mf("step_mf_eval2@100", 0.1),
                mf("step_mf_eval2@101", 0.1),
            ],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(l.contains(&"| `step_a5` (best) | 2 | 0.200 [0.200, 0.200] | 0 | — |"), "{}", r.markdown);
        assert!(l.contains(&"| `step_a0` | 2 | 0.350 [-0.285, 0.985] | 0 | 0.150 [-0.485, 0.785] |"), "{}", r.markdown);
        assert!(l.contains(&"| `step_mf` (best) | 2 | 0.100 [0.100, 0.100] | 0 | — |"), "{}", r.markdown);
    }

    #[test]
    fn paired_differences_match_seeds_not_positions() {
        // Seed 101 is hard for both settings: the paired differences are tight although the means' intervals overlap.
        let run = |seed: &str, value: f64| Run { seed: seed.to_string(), value, falls: 0.0 };
        let a = vec![run("100", 0.30), run("101", 0.61), run("102", 0.20)];
        let b = vec![run("101", 0.60), run("100", 0.28), run("103", 9.0)];
        let d = paired_differences(&a, &b);
        assert_eq!(d.len(), 2);
        assert!((d[0] - 0.02).abs() < 1e-12 && (d[1] - 0.01).abs() < 1e-12, "{d:?}");
        assert_eq!(seed_of("walk_nf_eval3@104"), "104");
        assert_eq!(seed_of("walk_nf_eval3"), "");
    }

    #[test]
    fn settings_are_named_by_their_family() {
        assert_eq!(setting_of("walk_g4_a0_eval3@101"), "walk_g4_a0");
        assert_eq!(setting_of("step_a5_eval1@100"), "step_a5");
        assert_eq!(setting_of("step_evaluation"), "step_evaluation");
    }
}
