//! The stair dataset: success regions per controller over stair distance and
//! height, and the classifiers' p = 0.5 boundary on the test rows.

use super::super::contour::level_segments;
use super::super::markdown::{fixed, percent, MdTable};
use super::super::plot::{self, Heatmap};
use super::super::stats::{self, Axis};
use super::super::ReportError;
use super::{
    controller_of, display, method_colour, method_display, method_rank, Builder, Inputs, Predictions, StairPoints,
};

/// The test points of predictions table `i`: the single shared table, or the i-th.
fn test_points(inputs: &Inputs, i: usize) -> Option<&StairPoints> {
    match inputs.test_data.len() {
        0 => None,
        1 => inputs.test_data.first(),
        _ => inputs.test_data.get(i),
    }
}

pub(super) fn stair_dataset(b: &mut Builder) -> Result<(), ReportError> {
    let inputs = b.inputs;
    for (si, st) in inputs.stairs.iter().enumerate() {
        let title = if inputs.stairs.len() > 1 {
            format!("Stair dataset `{}`", st.points.stage)
        } else {
            "Stair dataset".to_string()
        };
        b.section(&title);
        let pts = &st.points;
        let ax = b.axis(&pts.distance);
        let ay = b.axis(&pts.height);
        b.para(&format!(
            "{} rows (extended states); stair distance takes {} values in [{} m, {} m], stair height {} values in [{} m, {} m].",
            pts.distance.len(),
            distinct(&pts.distance),
            fixed(min(&pts.distance), 3),
            fixed(max(&pts.distance), 3),
            distinct(&pts.height),
            fixed(min(&pts.height), 3),
            fixed(max(&pts.height), 3),
        ));
        let mut t = MdTable::new(&["controller", "label column", "successes", "success rate"]).labels(2);
        for (label, v) in &st.labels {
            let n = v.iter().filter(|&&x| x).count();
            t.push(vec![
                display(controller_of(label)),
                format!("`{label}`"),
                n.to_string(),
                percent(Some(n as f64 / v.len().max(1) as f64)),
            ]);
        }
        b.table(&t);
        b.para(
            "Each figure: the fraction of rows in each (distance, height) cell whose switch to that controller \
             succeeds (the region the classifier learns), the 50 % level of that fraction (white), and where \
             wired, each classifier's boundary p = 0.5: the 50 % level of the fraction of test rows it predicts \
             successful, per cell.",
        );
        let (xe, ye) = (ax.edges(), ay.edges());
        let (xc, yc) = (ax.centres(), ay.centres());
        for (label, v) in &st.labels {
            let c = controller_of(label);
            let z = stats::grid_fraction(&pts.distance, &pts.height, v, &ax, &ay);
            let mut contours =
                vec![("data: 50 % success".to_string(), level_segments(&xc, &yc, &z, 0.5), usize::MAX, 3)];
            let mut preds: Vec<(usize, &Predictions)> =
                inputs.predictions.iter().enumerate().filter(|(_, p)| p.label == *label).collect();
            preds.sort_by_key(|(_, p)| method_rank(&p.method));
            for (pi, p) in preds {
                let Some(tp) = test_points(inputs, pi) else { continue };
                let (mut dx, mut hy, mut pos) = (vec![], vec![], vec![]);
                for ((&row, split), &prob) in p.row.iter().zip(&p.split).zip(&p.probability) {
                    if split != "test" {
                        continue;
                    }
                    let r = usize::try_from(row).ok().filter(|&r| r < tp.distance.len()).ok_or_else(|| ReportError::Input {
                        path: p.stage.clone().into(),
                        message: format!(
                            "predictions row {row} is outside the test table `{}` ({} rows): wire `test_data` with the table the classifier was tested on",
                            tp.stage,
                            tp.distance.len()
                        ),
                    })?;
                    dx.push(tp.distance[r]);
                    hy.push(tp.height[r]);
                    pos.push(prob >= 0.5);
                }
                // on the test rows' own grid: a split need not cover every cell of the data
                let (tx, ty) = (b.axis(&dx), b.axis(&hy));
                let zp = stats::grid_fraction(&dx, &hy, &pos, &tx, &ty);
                // EP wide, Laplace narrow on top: where the two boundaries coincide both show
                let (colour, width) = (method_colour(&p.method), if p.method == "ep" { 6 } else { 2 });
                contours.push((
                    format!("{} p = 0.5", method_display(&p.method)),
                    level_segments(&tx.centres(), &ty.centres(), &zp, 0.5),
                    colour,
                    width,
                ));
            }
            let h = Heatmap {
                title: format!("{}: success over stair distance and height", display(c)),
                x_label: "stair distance (m)".into(),
                y_label: "stair height (m)".into(),
                z_label: "fraction successful".into(),
                x_edges: xe.clone(),
                y_edges: ye.clone(),
                z,
                z_range: (0.0, 1.0),
                contours,
            };
            let file = if inputs.stairs.len() > 1 { format!("stairs{si}_{c}.svg") } else { format!("stairs_{c}.svg") };
            b.figure(
                &file,
                &format!("success of {} over stair distance and height", display(c)),
                plot::heatmap_svg(&h)?,
            );
        }
    }
    Ok(())
}

fn distinct(v: &[f64]) -> usize {
    Axis::from_values(v, usize::MAX, 1).len()
}
fn min(v: &[f64]) -> Option<f64> {
    v.iter().copied().reduce(f64::min)
}
fn max(v: &[f64]) -> Option<f64> {
    v.iter().copied().reduce(f64::max)
}
#[cfg(test)]
mod tests {
    use super::super::tests::*;
    use super::super::*;

    #[test]
    fn stair_section_rates_figures_and_boundaries() {
        let r = build(&stair_inputs(), &Options::default()).unwrap();
        let l = lines_of(&r.markdown);
        assert!(r.markdown.contains("24 rows (extended states); stair distance takes 4 values in [0.100 m, 0.400 m], stair height 3 values in [0.000 m, 0.040 m]."));
        assert!(l.contains(&"| walk | `success_walk` | 8 | 33.3 % |"));
        assert!(l.contains(&"| high step | `success_high_step` | 12 | 50.0 % |"));
        // calibration: bins 0.2 (16 rows, none successful) and 0.9 (8 rows, all) → ECE = (16·0.2 + 8·0.1)/24
        let ece = (16.0 * 0.2 + 8.0 * 0.1) / 24.0;
        assert!(l.contains(&format!("| walk | EP | 24 | 0.4333 | 0.3333 | {ece:.4} |").as_str()), "{}", r.markdown);
        let keys: Vec<&String> = r.figures.keys().collect();
        assert_eq!(keys, ["calibration_walk.svg", "stairs_high_step.svg", "stairs_walk.svg"]);
        let svg = &r.figures["stairs_walk.svg"];
        crate::report::plot::tests::check_xml(svg).unwrap();
        // data boundary + EP + Laplace: 3 legend entries; each boundary is a horizontal line across 3 squares
        for name in ["data: 50 % success", "EP p = 0.5", "Laplace p = 0.5"] {
            assert!(svg.contains(name), "{name}");
        }
        let width =
            |w: &str| svg.split("<polyline").skip(1).filter(|t| t.contains(&format!("stroke-width=\"{w}\""))).count();
        assert_eq!((width("3"), width("6"), width("2")), (3 + 1, 3 + 1, 3 + 1));
        // walk's figure: 12 cells; high step has no classifier: one contour only
        assert!(!r.figures["stairs_high_step.svg"].contains("EP p = 0.5"));
    }

    #[test]
    fn predictions_outside_the_test_table_are_an_error_naming_the_fix() {
        let mut inp = stair_inputs();
        inp.predictions[0].row[0] = 999;
        let e = build(&inp, &Options::default()).unwrap_err().to_string();
        assert!(e.contains("predictions row 999 is outside the test table `stairs` (24 rows)"), "{e}");
    }
}
