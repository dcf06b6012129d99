//! Gait tuning: each `gait_tune` stage's best score so far against
//! evaluations (one line per stage), and a table of start and final scores.

use super::super::markdown::{fixed, MdTable};
use super::super::plot::{self, Mark, Series, XyPlot};
use super::super::ReportError;
use super::{display, Builder};

pub(super) fn tuning(b: &mut Builder) -> Result<(), ReportError> {
    let hist = &b.inputs.tuning;
    if hist.is_empty() {
        return Ok(());
    }
    b.section("Gait tuning");
    b.para(
        "Each `gait_tune` stage searches one controller's FSM parameters by CMA-ES; its score (higher is better) \
         is the stair-set success fraction × its weight, plus the flat-run bonus, minus the speed-band penalty \
         (stage docs: `pipeline stages gait_tune`). Evaluation 0 is the controller as the stage received it; \
         *final* is the best candidate, which the stage writes into its gait file (with `courses`, scores are on \
         each generation's own draw of courses, and the stage writes the winner on fresh validation courses \
         instead: next table). Scores of different stages are comparable only when their stair sets and weights \
         are.",
    );
    let mut t = MdTable::new(&[
        "stage",
        "controller",
        "evaluations",
        "start score",
        "final score",
        "start stair success",
        "final stair success",
        "best at evaluation",
    ])
    .labels(2);
    let mut series = Vec::new();
    for (i, h) in hist.iter().enumerate() {
        let n = h.score.len();
        let best_at = (0..n).fold(0, |k, j| if h.score[j] > h.score[k] { j } else { k });
        t.push(vec![
            format!("`{}`", h.stage),
            display(&h.controller),
            n.to_string(),
            fixed(h.score.first().copied(), 2),
            fixed(h.best.last().copied(), 2),
            fixed(h.success.first().copied(), 3),
            fixed(h.success.get(best_at).copied(), 3),
            h.evaluation.get(best_at).map(|e| e.to_string()).unwrap_or_default(),
        ]);
        let pts = h.evaluation.iter().zip(&h.best).map(|(e, s)| (*e as f64, *s)).collect();
        series.push(Series::new(&format!("{} ({})", display(&h.controller), h.stage), pts, Mark::Line, i));
    }
    b.table(&t);
    validation(b);
    let plot = XyPlot {
        title: "gait tuning: best score so far".into(),
        x_label: "evaluations".into(),
        y_label: "best score so far (points)".into(),
        series,
        integer_x: true,
        ..Default::default()
    };
    b.figure("gait_tuning.svg", "best score so far against evaluations, per gait_tune stage", plot::xy_svg(&plot)?);
    Ok(())
}

/// Stages that scored on random courses: the start, the best candidate and
/// the final CMA-ES mean on the same fresh validation courses, and which
/// one the stage wrote.
fn validation(b: &mut Builder) {
    // The stage's metric names for its three picks, and how the table calls them.
    let picks = [("start", "start"), ("best", "best candidate"), ("mean", "final mean")];
    let mut t = MdTable::new(&["stage", "start", "best candidate", "final mean", "written"]).labels(1);
    for m in &b.inputs.metrics {
        let Some(chosen) = m.metrics.get("validation_chosen") else { continue };
        let cell = |p: &str| {
            let g = |k: &str| m.metrics.get(&format!("validation_{k}_{p}")).copied();
            format!("{} ({})", fixed(g("score"), 2), fixed(g("success_fraction"), 3))
        };
        let mut row = vec![format!("`{}`", m.stage)];
        row.extend(picks.iter().map(|(p, _)| cell(p)));
        row.push(picks.get(*chosen as usize).map_or("?", |(_, label)| label).to_string());
        t.push(row);
    }
    if t.is_empty() {
        return;
    }
    b.para(
        "Stages scored on random courses (`courses`): score (share of course stairs climbed) of the start, the \
         best-scoring candidate and the search's final mean, on the same fresh validation courses; the stage writes \
         the best of them.",
    );
    b.table(&t);
}

#[cfg(test)]
mod tests {
    use super::super::tests::*;
    use super::super::*;

    #[test]
    fn tuning_section_tables_start_and_final_and_plots_best_so_far() {
        let inputs = Inputs {
            tuning: vec![TuningHistory {
                stage: "tune_high_step".into(),
                controller: "high_step".into(),
                evaluation: vec![0, 1, 2, 3],
                score: vec![50.0, 40.0, 61.5, 55.0],
                best: vec![50.0, 50.0, 61.5, 61.5],
                success: vec![0.2, 0.1, 0.315, 0.25],
            }],
            metrics: vec![sm("tune_high_step", &[("initial_score", 50.0), ("final_score", 61.5)])],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(
            l.contains(&"| `tune_high_step` | high step | 4 | 50.00 | 61.50 | 0.200 | 0.315 | 2 |"),
            "{}",
            r.markdown
        );
        let svg = &r.figures["gait_tuning.svg"];
        crate::report::plot::tests::check_xml(svg).unwrap();
        assert!(crate::report::plot::tests::polyline_lengths(svg).contains(&4));
        // gait_tune metrics are shown here, not again under "Other metrics"
        assert!(!r.markdown.contains("Other metrics"), "{}", r.markdown);
        assert!(!r.markdown.contains("validation courses;"), "no courses stage, no validation table");
    }

    #[test]
    fn a_courses_stage_shows_its_validation_picks() {
        let mut kv: Vec<(String, f64)> = vec![("validation_chosen".into(), 2.0)];
        for (p, s, f) in [("start", 120.5, 0.905), ("best", 126.5, 0.965), ("mean", 127.0, 0.97)] {
            kv.push((format!("validation_score_{p}"), s));
            kv.push((format!("validation_success_fraction_{p}"), f));
        }
        let kv: Vec<(&str, f64)> = kv.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        let inputs = Inputs {
            tuning: vec![TuningHistory {
                stage: "tune_c".into(),
                controller: "tall_step".into(),
                evaluation: vec![0, 1],
                score: vec![128.0, 130.0],
                best: vec![128.0, 130.0],
                success: vec![0.99, 1.0],
            }],
            metrics: vec![sm("tune_c", &kv)],
            ..Default::default()
        };
        let r = build(&inputs, &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(
            l.contains(&"| `tune_c` | 120.50 (0.905) | 126.50 (0.965) | 127.00 (0.970) | final mean |"),
            "{}",
            r.markdown
        );
    }
}
