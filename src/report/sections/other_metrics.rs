//! Every other wired stage's metrics, timings left out.

use super::super::markdown::{fixed, MdTable};
use super::{is_timing, Builder, MetricsKind};

/// A metric value: integers as integers, else 4 significant digits.
pub fn number(x: f64) -> String {
    if !x.is_finite() {
        return "—".into();
    }
    if x == x.round() && x.abs() < 1e12 {
        return format!("{}", x as i64);
    }
    let mag = x.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{x:.3e}");
    }
    fixed(Some(x), (3 - mag).max(0) as usize)
}

pub(super) fn other_metrics(b: &mut Builder) {
    let others = b.metrics_of(MetricsKind::Other);
    let rows: Vec<(&str, &str, f64)> = others
        .iter()
        .flat_map(|m| {
            m.metrics.iter().filter(|(k, _)| !is_timing(k)).map(move |(k, v)| (m.stage.as_str(), k.as_str(), *v))
        })
        .collect();
    if rows.is_empty() {
        return;
    }
    b.section("Other metrics");
    b.para("Metrics of the other wired stages, as they report them (4 significant digits).");
    let mut t = MdTable::new(&["stage", "metric", "value"]).labels(2);
    for (s, k, v) in rows {
        t.push(vec![format!("`{s}`"), format!("`{k}`"), number(v)]);
    }
    b.table(&t);
}
#[cfg(test)]
mod tests {
    use super::super::tests::*;
    use super::super::*;

    #[test]
    fn other_metrics_skip_timings_and_format_numbers() {
        let inputs = Inputs {
            metrics: vec![sm("synth", &[("rows", 200.0), ("x_mean", 0.0123456), ("wall_seconds", 9.87)])],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(l.contains(&"| `synth` | `rows` | 200 |"));
        assert!(l.contains(&"| `synth` | `x_mean` | 0.01235 |"));
        assert!(!r.markdown.contains("wall_seconds"));
        assert_eq!(number(1234.5678), "1235");
        assert_eq!(number(12.345678), "12.35");
        assert_eq!(number(-0.5), "-0.5000");
        assert_eq!(number(1.5e-7), "1.500e-7");
    }
}
