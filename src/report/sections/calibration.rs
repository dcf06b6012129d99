//! Calibration: reliability of the predicted probabilities on the test rows.

use std::collections::BTreeMap;

use super::super::markdown::{acc, MdTable};
use super::super::plot::{self, Mark, Series, XyPlot};
use super::super::stats;
use super::super::ReportError;
use super::{
    controller_of, controller_rank, display, method_colour, method_display, method_rank, Builder, Predictions,
};

pub(super) fn calibration(b: &mut Builder) -> Result<(), ReportError> {
    let inputs = b.inputs;
    let mut by_label: BTreeMap<(usize, String), Vec<&Predictions>> = BTreeMap::new();
    for p in &inputs.predictions {
        if p.split.iter().any(|s| s == "test") {
            by_label.entry(controller_rank(controller_of(&p.label))).or_default().push(p);
        }
    }
    if by_label.is_empty() {
        return Ok(());
    }
    b.section("Calibration (test set)");
    b.para(&format!(
        "Reliability of the predicted probabilities on the test rows: rows are put in {} equal-width bins of \
         predicted probability; each point is a bin's mean prediction against the observed frequency of success. \
         ECE = Σ (bin rows / rows) · |frequency − mean prediction|.",
        b.opts.calibration_bins
    ));
    let mut t =
        MdTable::new(&["controller", "method", "test rows", "mean prediction", "observed rate", "ECE"]).labels(2);
    let mut figs = Vec::new();
    for ((_, c), mut ps) in by_label {
        ps.sort_by_key(|p| method_rank(&p.method));
        let mut series = Vec::new();
        for p in ps {
            let (mut pr, mut y) = (vec![], vec![]);
            for ((s, &pi), &yi) in p.split.iter().zip(&p.probability).zip(&p.y) {
                if s == "test" {
                    pr.push(pi);
                    y.push(yi > 0.0);
                }
            }
            let bins = stats::reliability(&pr, &y, b.opts.calibration_bins);
            let n = pr.len() as f64;
            t.push(vec![
                display(&c),
                method_display(&p.method),
                pr.len().to_string(),
                acc(Some(pr.iter().sum::<f64>() / n)),
                acc(Some(y.iter().filter(|&&v| v).count() as f64 / n)),
                acc(Some(stats::ece(&bins))),
            ]);
            let colour = method_colour(&p.method);
            series.push(Series::new(
                &method_display(&p.method),
                bins.iter().map(|b| (b.mean_p, b.freq)).collect(),
                Mark::LinePoints,
                colour,
            ));
        }
        series.insert(0, Series::new("perfect calibration", vec![(0.0, 0.0), (1.0, 1.0)], Mark::Line, 6));
        let plot = XyPlot {
            title: format!("{}: reliability on the test set", display(&c)),
            x_label: "predicted probability of success".into(),
            y_label: "observed frequency of success".into(),
            series,
            hlines: vec![],
            x_range: Some((0.0, 1.0)),
            y_range: Some((0.0, 1.0)),
            integer_x: false,
        };
        figs.push((
            format!("calibration_{c}.svg"),
            format!("reliability of the {} classifiers", display(&c)),
            plot::xy_svg(&plot)?,
        ));
    }
    b.table(&t);
    for (f, cap, svg) in figs {
        b.figure(&f, &cap, svg);
    }
    Ok(())
}
