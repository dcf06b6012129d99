//! SVG figures, drawn with plotters' SVG backend.
//!
//! Text: plotters is built without its `ttf` feature, so it uses its "naive"
//! font (plotters 0.3.7 `src/style/font/naive.rs`): text sizes are estimated
//! (0.7 em per character) and the SVG backend writes each label as a
//! `<text>` element with `font-family="sans-serif"`; the viewer picks the
//! font. No font files are read, so figures are the same on every machine.
//!
//! Three kinds of figure cover the report: x–y plots (lines, points, a
//! shaded spread band, horizontal reference lines), heatmaps over two
//! variables with optional contour overlays and a colour bar, and bar
//! charts over named categories. Each returns the SVG text.

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::contour::Segment;
use super::ReportError;

/// Figure size in pixels.
pub const SIZE: (u32, u32) = (720, 480);

/// Colours for series, in order (colour-blind-safe Okabe–Ito palette).
pub const PALETTE: [RGBColor; 7] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
];

pub fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    Line,
    Points,
    LinePoints,
}

/// One series of an x–y plot.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    /// A spread band (x, low, high), drawn shaded under the line.
    pub band: Option<Vec<(f64, f64, f64)>>,
    pub mark: Mark,
    pub colour: usize,
}

impl Series {
    pub fn new(name: &str, points: Vec<(f64, f64)>, mark: Mark, colour: usize) -> Self {
        Self { name: name.to_string(), points, band: None, mark, colour }
    }
    pub fn with_band(mut self, band: Vec<(f64, f64, f64)>) -> Self {
        self.band = Some(band);
        self
    }
}

/// Reference lines' (dash, gap, grey level): distinct patterns, so that
/// several baselines in one plot can be told apart in print as on screen.
const HLINE_STYLES: [(i32, i32, u8); 4] = [(10, 4, 40), (3, 3, 70), (14, 4, 110), (6, 2, 140)];

/// An x–y plot.
#[derive(Debug, Clone, Default)]
pub struct XyPlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Horizontal reference lines (y, legend name), drawn grey, each with its own dash pattern.
    pub hlines: Vec<(f64, String)>,
    /// Fixed ranges; `None` = the data range with a margin.
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// The x axis counts (iterations, sections): label integers only.
    pub integer_x: bool,
}

fn err(figure: &str) -> impl Fn(&dyn std::fmt::Display) -> ReportError + '_ {
    move |e| ReportError::Plot { figure: figure.to_string(), message: e.to_string() }
}

/// Every chart here: f64 × f64 axes on an SVG string.
type Chart<'a, 'b> = ChartContext<
    'a,
    SVGBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// The series legend, upper right, boxed on `background`.
fn legend<'a>(chart: &mut Chart<'a, 'a>, background: RGBAColor) -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(background)
        .border_style(BLACK)
        .draw()
}

/// A tick label: at most 4 decimals, trailing zeros dropped, no `-0`.
pub fn tick(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
    if s == "-0" {
        "0".into()
    } else {
        s
    }
}

/// A tick label on an integer axis (iterations, sections): blank between integers.
pub fn int_tick(v: f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        tick(v.round())
    } else {
        String::new()
    }
}

const LABEL_FONT: (&str, u32) = ("sans-serif", 13);
const DESC_FONT: (&str, u32) = ("sans-serif", 14);

/// The range of `v` widened by 5 % (or ±0.5 when flat); (0, 1) when empty.
pub fn padded_range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in v.filter(|x| x.is_finite()) {
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    if hi - lo < 1e-12 {
        return (lo - 0.5, hi + 0.5);
    }
    let m = 0.05 * (hi - lo);
    (lo - m, hi + m)
}

/// Renders an x–y plot to SVG.
pub fn xy_svg(p: &XyPlot) -> Result<String, ReportError> {
    let e = err(&p.title);
    let xr = p.x_range.unwrap_or_else(|| padded_range(p.series.iter().flat_map(|s| s.points.iter().map(|q| q.0))));
    let yr = p.y_range.unwrap_or_else(|| {
        padded_range(
            p.series
                .iter()
                .flat_map(|s| {
                    let band = s.band.iter().flatten().flat_map(|b| [b.1, b.2]);
                    s.points.iter().map(|q| q.1).chain(band).collect::<Vec<_>>()
                })
                .chain(p.hlines.iter().map(|h| h.0)),
        )
    });
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&p.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(|x| e(&x))?;
        let xf = |v: &f64| if p.integer_x { int_tick(*v) } else { tick(*v) };
        let yf = |v: &f64| tick(*v);
        chart
            .configure_mesh()
            .x_desc(&p.x_label)
            .y_desc(&p.y_label)
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .label_style(LABEL_FONT)
            .axis_desc_style(DESC_FONT)
            .light_line_style(WHITE)
            .draw()
            .map_err(|x| e(&x))?;
        for s in &p.series {
            if let Some(band) = &s.band {
                let mut poly: Vec<(f64, f64)> = band.iter().map(|b| (b.0, b.2)).collect();
                poly.extend(band.iter().rev().map(|b| (b.0, b.1)));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, colour(s.colour).mix(0.18).filled())))
                    .map_err(|x| e(&x))?;
            }
        }
        for (i, (y, name)) in p.hlines.iter().enumerate() {
            // One dash pattern and shade per line, the legend sample drawn the same way.
            let (dash, gap, shade) = HLINE_STYLES[i % HLINE_STYLES.len()];
            let grey = RGBColor(shade, shade, shade);
            chart
                .draw_series(DashedLineSeries::new(vec![(xr.0, *y), (xr.1, *y)], dash, gap, grey.stroke_width(2)))
                .map_err(|x| e(&x))?
                .label(name.clone())
                .legend(move |(x, y)| {
                    // Two periods of the pattern, so the sample shows it whole.
                    let len = (2 * (dash + gap)).max(24);
                    DashedPathElement::new(vec![(x, y), (x + len, y)], dash, gap, grey.stroke_width(2))
                });
        }
        for s in &p.series {
            let c = colour(s.colour);
            let pts = s.points.clone();
            let anno = match s.mark {
                Mark::Line | Mark::LinePoints => {
                    chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(2))).map_err(|x| e(&x))?
                }
                Mark::Points => {
                    chart.draw_series(pts.iter().map(|q| Circle::new(*q, 3, c.filled()))).map_err(|x| e(&x))?
                }
            };
            anno.label(s.name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
            if s.mark == Mark::LinePoints {
                chart.draw_series(pts.iter().map(|q| Circle::new(*q, 3, c.filled()))).map_err(|x| e(&x))?;
            }
        }
        if !p.series.is_empty() || !p.hlines.is_empty() {
            legend(&mut chart, WHITE.mix(0.85)).map_err(|x| e(&x))?;
        }
        root.present().map_err(|x| e(&x))?;
    }
    Ok(buf)
}

/// A heatmap of `z[i][j]` over cells with edges `x_edges` × `y_edges`, with
/// contour overlays (legend name, segments, palette colour).
#[derive(Debug, Clone, Default)]
pub struct Heatmap {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Colour-bar label.
    pub z_label: String,
    pub x_edges: Vec<f64>,
    pub y_edges: Vec<f64>,
    pub z: Vec<Vec<Option<f64>>>,
    pub z_range: (f64, f64),
    /// Contour overlays: (legend name, empty for none; segments; palette
    /// colour index, `usize::MAX` for white; line width in px, so that
    /// coinciding boundaries stay visible: a wide one under a narrow one).
    pub contours: Vec<(String, Vec<Segment>, usize, u32)>,
}

/// A perceptually ordered map from [0, 1] to colour (viridis anchors, linearly interpolated).
pub fn colormap(t: f64) -> RGBColor {
    const A: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let s = t * (A.len() - 1) as f64;
    let i = (s.floor() as usize).min(A.len() - 2);
    let f = s - i as f64;
    let mix = |a: f64, b: f64| (a + f * (b - a)).round() as u8;
    RGBColor(mix(A[i].0, A[i + 1].0), mix(A[i].1, A[i + 1].1), mix(A[i].2, A[i + 1].2))
}

/// Renders a heatmap to SVG (cells, contours, colour bar on the right).
pub fn heatmap_svg(h: &Heatmap) -> Result<String, ReportError> {
    let e = err(&h.title);
    if h.x_edges.len() < 2 || h.y_edges.len() < 2 {
        return Err(ReportError::Plot {
            figure: h.title.clone(),
            message: "a heatmap needs at least one cell per axis".into(),
        });
    }
    let (xr, yr) = ((h.x_edges[0], h.x_edges[h.x_edges.len() - 1]), (h.y_edges[0], h.y_edges[h.y_edges.len() - 1]));
    let (z0, z1) = h.z_range;
    let scale = |z: f64| if z1 > z0 { (z - z0) / (z1 - z0) } else { 0.5 };
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let (main, bar) = root.split_horizontally(SIZE.0 - 110);
        let mut chart = ChartBuilder::on(&main)
            .caption(&h.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(|x| e(&x))?;
        let f = |v: &f64| tick(*v);
        chart
            .configure_mesh()
            .x_desc(&h.x_label)
            .y_desc(&h.y_label)
            .x_label_formatter(&f)
            .y_label_formatter(&f)
            .label_style(LABEL_FONT)
            .axis_desc_style(DESC_FONT)
            .disable_mesh()
            .draw()
            .map_err(|x| e(&x))?;
        let mut cells = Vec::new();
        for (i, row) in h.z.iter().enumerate() {
            for (j, z) in row.iter().enumerate() {
                if let (Some(z), Some(xa), Some(xb), Some(ya), Some(yb)) =
                    (z, h.x_edges.get(i), h.x_edges.get(i + 1), h.y_edges.get(j), h.y_edges.get(j + 1))
                {
                    cells.push(Rectangle::new([(*xa, *ya), (*xb, *yb)], colormap(scale(*z)).filled()));
                }
            }
        }
        chart.draw_series(cells).map_err(|x| e(&x))?;
        for (name, segs, c, w) in &h.contours {
            let col = if *c == usize::MAX { WHITE } else { colour(*c) };
            let w = *w;
            let anno = chart
                .draw_series(segs.iter().map(|(a, b)| PathElement::new(vec![*a, *b], col.stroke_width(w))))
                .map_err(|x| e(&x))?;
            if !name.is_empty() {
                anno.label(name.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(w)));
            }
        }
        if h.contours.iter().any(|c| !c.0.is_empty()) {
            // grey behind the legend, so a white contour's sample shows
            legend(&mut chart, RGBColor(170, 170, 170).mix(0.9)).map_err(|x| e(&x))?;
        }
        colour_bar(&bar, &h.z_label, (z0, z1)).map_err(|x| e(&x))?;
        root.present().map_err(|x| e(&x))?;
    }
    Ok(buf)
}

fn colour_bar(area: &DrawingArea<SVGBackend, Shift>, label: &str, (z0, z1): (f64, f64)) -> Result<(), String> {
    let (z0, z1) = if z1 > z0 { (z0, z1) } else { (z0 - 0.5, z0 + 0.5) };
    let mut chart = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(54)
        .margin_right(8)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..1.0, z0..z1)
        .map_err(|x| x.to_string())?;
    let f = |v: &f64| tick(*v);
    chart
        .configure_mesh()
        .disable_x_axis()
        .disable_mesh()
        .y_desc(label)
        .y_labels(6)
        .y_label_formatter(&f)
        .label_style(LABEL_FONT)
        .axis_desc_style(DESC_FONT)
        .draw()
        .map_err(|x| x.to_string())?;
    let n = 50;
    chart
        .draw_series((0..n).map(|i| {
            let a = z0 + (z1 - z0) * i as f64 / n as f64;
            let b = z0 + (z1 - z0) * (i + 1) as f64 / n as f64;
            Rectangle::new([(0.0, a), (1.0, b)], colormap((i as f64 + 0.5) / n as f64).filled())
        }))
        .map_err(|x| x.to_string())?;
    Ok(())
}

/// A bar chart: one bar per category, one group of bars per series.
#[derive(Debug, Clone, Default)]
pub struct BarChart {
    pub title: String,
    pub y_label: String,
    pub categories: Vec<String>,
    /// (series name, value per category).
    pub series: Vec<(String, Vec<f64>)>,
    pub y_range: Option<(f64, f64)>,
}

/// Renders a grouped bar chart to SVG.
pub fn bar_svg(b: &BarChart) -> Result<String, ReportError> {
    let e = err(&b.title);
    let n = b.categories.len().max(1);
    let k = b.series.len().max(1);
    let yr = b.y_range.unwrap_or_else(|| {
        let hi = b.series.iter().flat_map(|s| s.1.iter().copied()).filter(|v| v.is_finite()).fold(0.0, f64::max);
        (0.0, if hi > 0.0 { 1.1 * hi } else { 1.0 })
    });
    let cats = b.categories.clone();
    let fmt = move |x: &f64| {
        let i = x.round();
        if (x - i).abs() < 1e-6 && i >= 0.0 {
            cats.get(i as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(&b.title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), yr.0..yr.1)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(2 * n + 1)
            .x_label_formatter(&fmt)
            .y_label_formatter(&|v: &f64| tick(*v))
            .label_style(LABEL_FONT)
            .axis_desc_style(DESC_FONT)
            .y_desc(&b.y_label)
            .draw()
            .map_err(|x| e(&x))?;
        let w = 0.8 / k as f64;
        for (si, (name, vals)) in b.series.iter().enumerate() {
            let c = colour(si);
            chart
                .draw_series(vals.iter().enumerate().filter(|(_, v)| v.is_finite()).map(|(ci, v)| {
                    let x0 = ci as f64 - 0.4 + w * si as f64;
                    Rectangle::new([(x0, yr.0.max(0.0)), (x0 + w * 0.92, *v)], c.filled())
                }))
                .map_err(|x| e(&x))?
                .label(name.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
        }
        if b.series.len() > 1 {
            legend(&mut chart, WHITE.mix(0.85)).map_err(|x| e(&x))?;
        }
        root.present().map_err(|x| e(&x))?;
    }
    Ok(buf)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A small XML well-formedness check: tags nest and close, attributes are
    /// quoted, the document has one root. Enough for the SVG plotters writes.
    pub(crate) fn check_xml(s: &str) -> Result<(), String> {
        let mut stack: Vec<String> = Vec::new();
        let mut roots = 0;
        let mut rest = s;
        while let Some(i) = rest.find('<') {
            let text = &rest[..i];
            if text.contains('&') && !text.split('&').skip(1).all(|t| t.contains(';')) {
                return Err(format!("bad entity in {text:?}"));
            }
            rest = &rest[i..];
            if let Some(r) = rest.strip_prefix("<?") {
                rest = &r[r.find("?>").ok_or("unclosed <?")? + 2..];
                continue;
            }
            if let Some(r) = rest.strip_prefix("<!--") {
                rest = &r[r.find("-->").ok_or("unclosed comment")? + 3..];
                continue;
            }
            let end = rest.find('>').ok_or("unclosed tag")?;
            let tag = &rest[1..end];
            rest = &rest[end + 1..];
            if !tag.matches('"').count().is_multiple_of(2) {
                return Err(format!("unbalanced quotes in <{tag}>"));
            }
            if let Some(name) = tag.strip_prefix('/') {
                match stack.pop() {
                    Some(open) if open == name.trim() => {}
                    other => return Err(format!("</{name}> closes {other:?}")),
                }
            } else {
                let name = tag.split_whitespace().next().ok_or("empty tag")?.trim_end_matches('/').to_string();
                if stack.is_empty() {
                    roots += 1;
                }
                if !tag.ends_with('/') {
                    stack.push(name);
                }
            }
        }
        if !stack.is_empty() {
            return Err(format!("unclosed {stack:?}"));
        }
        if roots != 1 {
            return Err(format!("{roots} root elements"));
        }
        Ok(())
    }

    /// Point counts of the `<polyline>` elements of an SVG.
    pub(crate) fn polyline_lengths(s: &str) -> Vec<usize> {
        s.split("<polyline")
            .skip(1)
            .map(|t| {
                t.split("points=\"")
                    .nth(1)
                    .and_then(|p| p.split('"').next())
                    .map(|p| p.split_whitespace().count())
                    .unwrap_or(0)
            })
            .collect()
    }

    #[test]
    fn xy_plot_is_well_formed_with_one_polyline_per_line_series() {
        let line = |off: f64| (0..7).map(|i| (i as f64, off + (i as f64).sin())).collect::<Vec<_>>();
        let p = XyPlot {
            title: "test & <plot>".into(),
            x_label: "k".into(),
            y_label: "θ_roll (deg)".into(),
            series: vec![
                Series::new("a", line(0.0), Mark::Line, 0).with_band((0..7).map(|i| (i as f64, -1.0, 1.0)).collect()),
                Series::new("b", line(2.0), Mark::LinePoints, 1),
                Series::new("c", line(4.0), Mark::Points, 2),
            ],
            hlines: vec![(0.12, "seed".into())],
            ..Default::default()
        };
        let svg = xy_svg(&p).unwrap();
        check_xml(&svg).unwrap();
        assert!(svg.contains("&lt;plot&gt;"), "title escaped");
        assert!(svg.contains("<text"), "text is rendered without a font feature");
        assert!(svg.contains("θ_roll (deg)"));
        // two line series of 7 points; legend entries and the reference line have 2
        let lens = polyline_lengths(&svg);
        assert_eq!(lens.iter().filter(|&&n| n == 7).count(), 2, "{lens:?}");
        // LinePoints and Points: 7 markers each
        assert_eq!(svg.matches("<circle").count(), 14);
        // one band
        assert_eq!(svg.matches("<polygon").count(), 1);
        // the same input gives the same bytes
        assert_eq!(svg, xy_svg(&p).unwrap());
    }

    #[test]
    fn heatmap_draws_one_rect_per_present_cell_and_the_contours() {
        let h = Heatmap {
            title: "success".into(),
            x_label: "d".into(),
            y_label: "h".into(),
            z_label: "fraction".into(),
            x_edges: vec![0.0, 1.0, 2.0, 3.0],
            y_edges: vec![0.0, 1.0, 2.0],
            z: vec![vec![Some(0.0), Some(1.0)], vec![None, Some(0.5)], vec![Some(0.2), Some(0.9)]],
            z_range: (0.0, 1.0),
            contours: vec![("EP".into(), vec![((0.5, 0.5), (1.5, 1.5)), ((1.5, 1.5), (2.5, 1.0))], 0, 3)],
        };
        let svg = heatmap_svg(&h).unwrap();
        check_xml(&svg).unwrap();
        // 5 cells + 50 colour-bar slices + backgrounds/legend boxes: count the viridis cells by colour
        let c0 = colormap(0.0);
        let c1 = colormap(1.0);
        assert!(svg.contains(&format!("#{:02X}{:02X}{:02X}", c0.0, c0.1, c0.2)), "lowest colour present");
        assert!(svg.contains(&format!("#{:02X}{:02X}{:02X}", c1.0, c1.1, c1.2)));
        let rects = svg.matches("<rect").count();
        let mut empty = h.clone();
        empty.z = vec![vec![None, None]; 3];
        let rects_empty = heatmap_svg(&empty).unwrap().matches("<rect").count();
        assert_eq!(rects - rects_empty, 5);
        // two contour segments + one legend sample, drawn 3 px wide (axes and ticks are 1 px)
        assert_eq!(svg.split("<polyline").skip(1).filter(|t| t.contains("stroke-width=\"3\"")).count(), 3);
    }

    #[test]
    fn bar_chart_has_one_rect_per_finite_value() {
        let b = BarChart {
            title: "completion".into(),
            y_label: "rate".into(),
            categories: vec!["walk".into(), "ep".into(), "oracle".into()],
            series: vec![("completion".into(), vec![0.5, 0.9, f64::NAN])],
            y_range: Some((0.0, 1.0)),
        };
        let svg = bar_svg(&b).unwrap();
        check_xml(&svg).unwrap();
        let mut none = b.clone();
        none.series[0].1 = vec![f64::NAN; 3];
        assert_eq!(svg.matches("<rect").count() - bar_svg(&none).unwrap().matches("<rect").count(), 2);
        for c in ["walk", "ep", "oracle"] {
            assert!(svg.lines().any(|l| l.trim() == c), "category label {c} drawn");
        }
    }

    #[test]
    fn tick_labels() {
        assert_eq!(
            (tick(0.0), tick(-0.00001), tick(0.05), tick(-0.1), tick(12.0)),
            ("0".into(), "0".into(), "0.05".into(), "-0.1".into(), "12".into())
        );
        assert_eq!((int_tick(2.0), int_tick(2.5)), ("2".into(), String::new()));
    }

    #[test]
    fn colormap_ends_and_clamps() {
        assert_eq!(colormap(0.0), RGBColor(68, 1, 84));
        assert_eq!(colormap(1.0), RGBColor(253, 231, 37));
        assert_eq!(colormap(2.0), colormap(1.0));
        assert_eq!(colormap(f64::NAN), colormap(0.0));
    }
}
