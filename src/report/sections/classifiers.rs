//! Classifiers: seed 001 Table 1 with the seed's published numbers beside
//! this run's, then what the seed did not report.

use std::collections::{BTreeMap, BTreeSet};

use super::super::markdown::{acc, count, fixed, pm, MdTable};
use super::{
    classifier_of, controller_of, controller_rank, display, method_display, method_rank, Builder, MetricsKind,
    StageMetrics, SEED_TABLE1,
};

type Key = (String, String); // (label, method)

fn classifier_metrics<'a>(ms: &[&'a StageMetrics]) -> BTreeMap<Key, &'a StageMetrics> {
    let mut out = BTreeMap::new();
    for m in ms {
        if let Some(k) = classifier_of(&m.stage, m.params.as_ref()) {
            out.entry(k).or_insert(*m);
        }
    }
    out
}

fn get(m: Option<&StageMetrics>, key: &str) -> Option<f64> {
    m.and_then(|m| m.metrics.get(key).copied())
}

pub(super) fn classifiers(b: &mut Builder) {
    let train = classifier_metrics(&b.metrics_of(MetricsKind::GpcTrain));
    let cv = classifier_metrics(&b.metrics_of(MetricsKind::GpcCv));
    if train.is_empty() && cv.is_empty() {
        return;
    }
    let mut labels: Vec<String> =
        train.keys().chain(cv.keys()).map(|k| k.0.clone()).collect::<BTreeSet<_>>().into_iter().collect();
    labels.sort_by_key(|l| controller_rank(controller_of(l)));
    b.section("Classifiers (seed 001 Table 1)");
    b.para(
        "Accuracy of the GP classifiers per controller: *this run* beside the numbers seed 001 publishes \
         (Table 1). Train accuracy is on the training rows, test accuracy on the held-out rows.",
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
        let g = |m: &str, k: &str| get(train.get(&(l.clone(), m.to_string())).copied(), k);
        t1.push(vec![
            display(c),
            "this run".into(),
            acc(g("ep", "train_accuracy")),
            acc(g("ep", "test_accuracy")),
            acc(g("laplace", "train_accuracy")),
            acc(g("laplace", "test_accuracy")),
        ]);
    }
    b.table(&t1);
    b.para(
        "What the seed does not report: the approximate log marginal likelihood (nats), the test information \
         (bits, mean log₂ p(y) + 1), the test Brier score, the fitted hyperparameters (on standardised inputs), \
         optimiser evaluations, and cross-validated accuracy (mean ± std over folds, `gpc_cv`). Fit times are \
         under *Run facts*.",
    );
    let mut t2 = MdTable::new(&[
        "controller",
        "method",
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
    .labels(2);
    let mut keys: Vec<&Key> = train.keys().chain(cv.keys()).collect::<BTreeSet<_>>().into_iter().collect();
    keys.sort_by_key(|k| (controller_rank(controller_of(&k.0)), method_rank(&k.1)));
    for k in keys {
        let m = train.get(k).copied();
        let c = cv.get(k).copied();
        t2.push(vec![
            display(controller_of(&k.0)),
            method_display(&k.1),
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
    b.table(&t2);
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
        // slow walk has no inputs: no rows
        assert!(!r.markdown.contains("slow walk"));
        // walk rows precede high-step rows (the seed's order)
        let wi = l.iter().position(|x| x.starts_with("| walk | this run")).unwrap();
        let hi = l.iter().position(|x| x.starts_with("| high step | this run")).unwrap();
        assert!(wi < hi);
        assert!(
            l.contains(
                &"| walk | EP | 1000 | 7000 | -123.46 | 0.612 | 0.0712 | 1.235 | 4.568 | 17 | 0.9432 ± 0.0123 |"
            ),
            "{}",
            r.markdown
        );
        assert!(l.contains(&"| walk | Laplace | 1000 | 7000 | -123.46 | 0.612 | 0.0712 | 1.235 | 4.568 | 17 | — |"));
        // fit time is a timing: not in the deterministic sections
        assert!(!r.markdown.contains("3.21"));
        assert!(r.figures.is_empty());
    }
}
