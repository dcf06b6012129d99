//! Classifiers: seed 001 Table 1 with the seed's published numbers beside
//! this run's, then what the seed did not report.

use std::collections::{BTreeMap, BTreeSet};

use super::super::markdown::{acc, count, fixed, pm, MdTable};
use super::{
    classifier_of, controller_of, controller_rank, display, method_display, method_rank, Builder, MetricsKind,
    StageMetrics, SEED_TABLE1,
};

type Key = (String, String); // (label, method)

/// The stage family of an instance: `gpc_stance@success_walk,ep` → `gpc_stance`.
fn family(stage: &str) -> &str {
    stage.split_once('@').map_or(stage, |(b, _)| b)
}

/// Classifier stages by family, then (label, method). The family `gpc`
/// (the seed's random split) comes first, aggregated ones (`agg` in the
/// name) last, the rest in name order between.
fn classifier_metrics<'a>(ms: &[&'a StageMetrics]) -> Vec<(String, BTreeMap<Key, &'a StageMetrics>)> {
    type Order = (bool, bool, String);
    let mut out: BTreeMap<Order, BTreeMap<Key, &'a StageMetrics>> = BTreeMap::new();
    for m in ms {
        if let Some(k) = classifier_of(&m.stage, m.params.as_ref()) {
            let f = family(&m.stage).to_string();
            out.entry((f != "gpc", f.contains("agg"), f)).or_default().entry(k).or_insert(*m);
        }
    }
    out.into_iter().map(|((_, _, f), v)| (f, v)).collect()
}

/// How a classifier family was trained, from its name (see `pipelines/paper.toml`).
fn family_display(f: &str) -> String {
    if f.contains("stance") {
        format!("this run, split by stance (`{f}`)")
    } else if f.contains("agg") {
        format!("this run, + course states (`{f}`)")
    } else if f == "gpc" {
        "this run".into()
    } else {
        format!("this run (`{f}`)")
    }
}

fn merged<'a>(fams: &[(String, BTreeMap<Key, &'a StageMetrics>)]) -> BTreeMap<Key, &'a StageMetrics> {
    let mut out = BTreeMap::new();
    for (_, m) in fams {
        for (k, v) in m {
            out.entry(k.clone()).or_insert(*v);
        }
    }
    out
}

fn get(m: Option<&StageMetrics>, key: &str) -> Option<f64> {
    m.and_then(|m| m.metrics.get(key).copied())
}

pub(super) fn classifiers(b: &mut Builder) {
    let fams = classifier_metrics(&b.metrics_of(MetricsKind::GpcTrain));
    let cv = merged(&classifier_metrics(&b.metrics_of(MetricsKind::GpcCv)));
    if fams.is_empty() && cv.is_empty() {
        return;
    }
    let mut labels: Vec<String> = fams
        .iter()
        .flat_map(|(_, m)| m.keys())
        .chain(cv.keys())
        .map(|k| k.0.clone())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    labels.sort_by_key(|l| controller_rank(controller_of(l)));
    b.section("Classifiers (seed 001 Table 1)");
    b.para(
        "Accuracy of the GP classifiers per controller: *this run* beside the numbers seed 001 publishes \
         (Table 1). Train accuracy is on the training rows, test accuracy on the held-out rows. The seed's split \
         draws test rows at random, so the same start stances are on both sides; *split by stance* holds out \
         whole start stances (`split` with `group = \"meta_stance\"`), which measures generalisation to new \
         stances; *+ course states* trains on the random split's training rows plus the training courses' \
         states (dataset aggregation, below) and tests on the random split's test rows.",
    );
    let mut t1 =
        MdTable::new(&["controller", "source", "EP train", "EP test", "Laplace train", "Laplace test"]).labels(2);
    for l in &labels {
        let c = controller_of(l);
        if let Some(s) = SEED_TABLE1.iter().find(|s| s.0 == c) {
            t1.push(vec![
                display(c),
                "seed 001".into(),
                acc(Some(s.1)),
                acc(Some(s.2)),
                acc(Some(s.3)),
                acc(Some(s.4)),
            ]);
        }
        for (f, train) in &fams {
            let g = |m: &str, k: &str| get(train.get(&(l.clone(), m.to_string())).copied(), k);
            if g("ep", "train_accuracy").is_none() && g("laplace", "train_accuracy").is_none() {
                continue;
            }
            t1.push(vec![
                display(c),
                family_display(f),
                acc(g("ep", "train_accuracy")),
                acc(g("ep", "test_accuracy")),
                acc(g("laplace", "train_accuracy")),
                acc(g("laplace", "test_accuracy")),
            ]);
        }
    }
    b.table(&t1);
    course_accuracy(b, &labels);
    b.para(
        "What the seed does not report: the approximate log marginal likelihood (nats), the test information \
         (bits, mean log₂ p(y) + 1), the test Brier score, the fitted hyperparameters (on standardised inputs), \
         optimiser evaluations, and cross-validated accuracy (mean ± std over folds, `gpc_cv`). Fit times are \
         under *Run facts*.",
    );
    let mut t2 = MdTable::new(&[
        "controller",
        "method",
        "classifiers",
        "train rows",
        "test rows",
        "log marginal likelihood",
        "test information (bits)",
        "test Brier",
        "length scale",
        "signal variance",
        "evaluations",
        "CV accuracy",
    ])
    .labels(3);
    for (f, train) in &fams {
        let mut keys: Vec<&Key> = train.keys().collect();
        keys.sort_by_key(|k| (controller_rank(controller_of(&k.0)), method_rank(&k.1)));
        for k in keys {
            let m = train.get(k).copied();
            let c = if f == "gpc" { cv.get(k).copied() } else { None };
            t2.push(vec![
                display(controller_of(&k.0)),
                method_display(&k.1),
                format!("`{f}`"),
                count(get(m, "train_rows")),
                count(get(m, "test_rows")),
                fixed(get(m, "lml"), 2),
                fixed(get(m, "test_info_bits"), 3),
                acc(get(m, "test_brier")),
                fixed(get(m, "length_scale"), 3),
                fixed(get(m, "signal_variance"), 3),
                count(get(m, "evaluations")),
                pm(get(c, "cv_accuracy_mean"), get(c, "cv_accuracy_std"), 4),
            ]);
        }
    }
    b.table(&t2);
}

/// Accuracy on held-out course states (`gpc_eval` stages whose name contains
/// `course`): per controller, each classifier family beside the majority
/// baseline of the same rows.
fn course_accuracy(b: &mut Builder, labels: &[String]) {
    let evals: Vec<&StageMetrics> =
        b.metrics_of(MetricsKind::GpcEval).into_iter().filter(|m| m.stage.contains("course")).collect();
    let fams = classifier_metrics(&evals);
    if fams.is_empty() {
        return;
    }
    b.para(
        "Accuracy on held-out course states: the touchdowns at which the supervisor queried its classifiers on \
         training courses (stage `course_states`, courses disjoint from the evaluation courses), labelled for \
         every controller by simulating the dataset's trial from that state, split by course; the rows here are \
         the held-out courses. *Majority* is always predicting the more common outcome on those rows. Each \
         family of classifiers is named by its stage: the grid-trained ones, and those retrained with the \
         training courses' states.",
    );
    let mut header = vec!["controller".to_string(), "rows".into(), "majority".into()];
    for (f, _) in &fams {
        header.push(format!("EP (`{f}`)"));
        header.push(format!("Laplace (`{f}`)"));
    }
    let mut t = MdTable::new(&header).labels(1);
    for l in labels {
        let any = fams
            .iter()
            .flat_map(|(_, m)| ["ep", "laplace"].map(|me| m.get(&(l.clone(), me.to_string()))))
            .flatten()
            .next();
        let Some(any) = any else { continue };
        let mut row =
            vec![display(controller_of(l)), count(get(Some(any), "test_rows")), acc(get(Some(any), "test_majority"))];
        for (_, m) in &fams {
            for me in ["ep", "laplace"] {
                row.push(acc(get(m.get(&(l.clone(), me.to_string())).copied(), "test_accuracy")));
            }
        }
        t.push(row);
    }
    b.table(&t);
}

#[cfg(test)]
mod tests {
    use super::super::tests::*;
    use super::super::*;

    #[test]
    fn table1_rows_come_from_the_metrics_and_the_seed() {
        let inputs = Inputs {
            metrics: vec![
                gpc("gpc@success_walk,ep", 0.96123, 0.93456),
                gpc("gpc@success_walk,laplace", 0.95, 0.931),
                gpc("gpc@success_high_step,ep", 0.8, 0.7),
                sm("cv@success_walk,ep", &[("cv_accuracy_mean", 0.94321), ("cv_accuracy_std", 0.01234)]),
                gpc("gpc_stance@success_walk,ep", 0.99, 0.61),
                sm(
                    "gpc_course@success_walk,ep",
                    &[("test_accuracy", 0.8), ("test_majority", 0.7), ("test_rows", 50.0)],
                ),
                sm(
                    "gpc_agg_course@success_walk,ep",
                    &[("test_accuracy", 0.9), ("test_majority", 0.7), ("test_rows", 50.0)],
                ),
            ],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(l.contains(&"| controller | source | EP train | EP test | Laplace train | Laplace test |"));
        assert!(l.contains(&"| walk | seed 001 | 0.9640 | 0.9353 | 0.9560 | 0.9321 |"), "{}", r.markdown);
        assert!(l.contains(&"| walk | this run | 0.9612 | 0.9346 | 0.9500 | 0.9310 |"));
        assert!(l.contains(&"| high step | seed 001 | 0.8260 | 0.7756 | 0.8230 | 0.7731 |"));
        assert!(l.contains(&"| high step | this run | 0.8000 | 0.7000 | — | — |"));
        // the grouped split's row follows the random split's; course states: grid-trained, then aggregated
        let wi = l.iter().position(|x| x.starts_with("| walk | this run |")).unwrap();
        assert_eq!(l[wi + 1], "| walk | this run, split by stance (`gpc_stance`) | 0.9900 | 0.6100 | — | — |");
        assert!(l.contains(
            &"| controller | rows | majority | EP (`gpc_course`) | Laplace (`gpc_course`) | EP (`gpc_agg_course`) | Laplace (`gpc_agg_course`) |"
        ));
        assert!(l.contains(&"| walk | 50 | 0.7000 | 0.8000 | — | 0.9000 | — |"), "{}", r.markdown);
        // slow walk has no inputs: no rows
        assert!(!r.markdown.contains("slow walk"));
        // walk rows precede high-step rows (the seed's order)
        let wi = l.iter().position(|x| x.starts_with("| walk | this run")).unwrap();
        let hi = l.iter().position(|x| x.starts_with("| high step | this run")).unwrap();
        assert!(wi < hi);
        assert!(
            l.contains(
                &"| walk | EP | `gpc` | 1000 | 7000 | -123.46 | 0.612 | 0.0712 | 1.235 | 4.568 | 17 | 0.9432 ± 0.0123 |"
            ),
            "{}",
            r.markdown
        );
        assert!(
            l.contains(&"| walk | Laplace | `gpc` | 1000 | 7000 | -123.46 | 0.612 | 0.0712 | 1.235 | 4.568 | 17 | — |")
        );
        // fit time is a timing: not in the deterministic sections
        assert!(!r.markdown.contains("3.21"));
        assert!(r.figures.is_empty());
    }
}
