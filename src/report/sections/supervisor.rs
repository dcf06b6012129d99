//! The supervisor: each policy's completion rate, stairs climbed and falls.

use std::collections::BTreeMap;

use super::super::markdown::{count, fixed, MdTable};
use super::super::plot::{self, BarChart};
use super::super::ReportError;
use super::{display, method_display, Builder, MetricsKind, POLICIES};

/// One row of the supervisor table.
#[derive(Debug, Clone, PartialEq)]
struct PolicyRow {
    policy: String,
    courses: Option<f64>,
    completion: Option<f64>,
    stairs: Option<f64>,
    falls: Option<f64>,
}

impl PolicyRow {
    fn new(policy: &str) -> Self {
        PolicyRow { policy: policy.into(), courses: None, completion: None, stairs: None, falls: None }
    }
}

/// `ep` → `supervisor (EP)`; controllers as [`display`].
fn policy_display(p: &str) -> String {
    match p {
        "ep" | "laplace" => format!("supervisor ({})", method_display(p)),
        other => display(other),
    }
}

fn policy_rank(p: &str) -> (usize, String) {
    (POLICIES.iter().position(|s| *s == p).unwrap_or(POLICIES.len()), p.to_string())
}

pub(super) fn supervisor(b: &mut Builder) -> Result<(), ReportError> {
    let mut rows: BTreeMap<(usize, String), PolicyRow> = BTreeMap::new();
    for m in b.metrics_of(MetricsKind::Supervisor) {
        for (k, v) in &m.metrics {
            if let Some(p) = k.strip_prefix("completion_rate_") {
                let r = rows.entry(policy_rank(p)).or_insert_with(|| PolicyRow::new(p));
                r.completion = Some(*v);
                r.stairs = m.metrics.get(&format!("mean_stairs_{p}")).copied();
                r.falls = m.metrics.get(&format!("falls_{p}")).copied();
            }
        }
    }
    for c in &b.inputs.courses {
        let mut by: BTreeMap<(usize, String), (usize, usize, f64, usize)> = BTreeMap::new();
        for i in 0..c.policy.len() {
            let e = by.entry(policy_rank(&c.policy[i])).or_default();
            e.0 += 1;
            e.1 += c.completed[i] as usize;
            e.2 += c.stairs_climbed[i];
            e.3 += c.fell[i] as usize;
        }
        for (k, (n, done, stairs, falls)) in by {
            let r = rows.entry(k.clone()).or_insert_with(|| PolicyRow::new(&k.1));
            let n_f = n as f64;
            r.courses = Some(n_f);
            // the stage's own metrics take precedence; the table fills what they lack
            r.completion = r.completion.or(Some(done as f64 / n_f));
            r.stairs = r.stairs.or(Some(stairs / n_f));
            r.falls = r.falls.or(Some(falls as f64));
        }
    }
    if rows.is_empty() {
        return Ok(());
    }
    b.section("Supervisor");
    b.para(
        "Each policy on the same random stair courses: a single controller throughout, the supervisor choosing \
         a controller at every touchdown with the EP or Laplace classifiers, and the oracle (which knows every \
         outcome).",
    );
    let rows: Vec<PolicyRow> = rows.into_values().collect();
    let mut t = MdTable::new(&["policy", "courses", "completion rate", "mean stairs climbed", "falls"]);
    for r in &rows {
        t.push(vec![
            policy_display(&r.policy),
            count(r.courses),
            fixed(r.completion, 3),
            fixed(r.stairs, 2),
            count(r.falls),
        ]);
    }
    b.table(&t);
    let cats: Vec<String> = rows.iter().map(|r| policy_display(&r.policy)).collect();
    let completion = BarChart {
        title: "supervisor: completion rate per policy".into(),
        y_label: "fraction of courses completed".into(),
        categories: cats.clone(),
        series: vec![("completion rate".into(), rows.iter().map(|r| r.completion.unwrap_or(f64::NAN)).collect())],
        y_range: Some((0.0, 1.0)),
    };
    b.figure("supervisor_completion.svg", "completion rate per policy", plot::bar_svg(&completion)?);
    let stairs = BarChart {
        title: "supervisor: stairs climbed per policy".into(),
        y_label: "mean stairs climbed per course".into(),
        categories: cats,
        series: vec![("mean stairs".into(), rows.iter().map(|r| r.stairs.unwrap_or(f64::NAN)).collect())],
        y_range: None,
    };
    b.figure("supervisor_stairs.svg", "stairs climbed per policy", plot::bar_svg(&stairs)?);
    Ok(())
}
#[cfg(test)]
mod tests {
    use super::super::tests::*;
    use super::super::*;

    #[test]
    fn supervisor_table_from_metrics_in_policy_order() {
        let mut kv = vec![];
        for (i, p) in ["oracle", "walk", "ep"].iter().enumerate() {
            kv.push((format!("completion_rate_{p}"), 0.25 * (i + 1) as f64));
            kv.push((format!("mean_stairs_{p}"), 1.5 + i as f64));
            kv.push((format!("falls_{p}"), 3.0 - i as f64));
        }
        let m = StageMetrics { stage: "sup".into(), metrics: kv.into_iter().collect(), params: None };
        let r = build(&Inputs { metrics: vec![m], ..Default::default() }, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        let i = l.iter().position(|x| x.starts_with("| policy |")).unwrap();
        assert_eq!(
            &l[i + 2..i + 5],
            &[
                "| walk | — | 0.500 | 2.50 | 2 |",
                "| supervisor (EP) | — | 0.750 | 3.50 | 1 |",
                "| oracle | — | 0.250 | 1.50 | 3 |"
            ]
        );
        assert_eq!(r.figures.keys().collect::<Vec<_>>(), ["supervisor_completion.svg", "supervisor_stairs.svg"]);
    }

    #[test]
    fn supervisor_table_from_the_courses_table() {
        let c = Courses {
            stage: "sup".into(),
            policy: vec!["ep".into(), "ep".into(), "walk".into(), "walk".into()],
            stairs_climbed: vec![3.0, 4.0, 1.0, 0.0],
            completed: vec![true, false, false, false],
            fell: vec![false, true, true, true],
        };
        let r = build(&Inputs { courses: vec![c], ..Default::default() }, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(l.contains(&"| walk | 2 | 0.000 | 0.50 | 2 |"));
        assert!(l.contains(&"| supervisor (EP) | 2 | 0.500 | 3.50 | 1 |"));
    }
}
