//! Markdown tables and the rounding rules of the report.
//!
//! Numbers are rounded where they are shown, never before: accuracies to 4
//! decimals (the seed prints 4), log likelihoods and seconds to 2, bits and
//! hyperparameters to 3. A missing or non-finite value prints as `—`, so a
//! table never shows `NaN`.

/// Column alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    Left,
    Right,
}

/// A Markdown (GitHub) table: a header row and body rows of cells.
#[derive(Debug, Clone, PartialEq)]
pub struct MdTable {
    pub header: Vec<String>,
    pub align: Vec<Align>,
    pub rows: Vec<Vec<String>>,
}

impl MdTable {
    /// A table whose first column is left-aligned and the rest right-aligned (numbers).
    pub fn new<S: AsRef<str>>(header: &[S]) -> Self {
        let header: Vec<String> = header.iter().map(|s| s.as_ref().to_string()).collect();
        let align = (0..header.len()).map(|i| if i == 0 { Align::Left } else { Align::Right }).collect();
        Self { header, align, rows: Vec::new() }
    }

    /// Makes the first `n` columns left-aligned (labels), the rest right-aligned.
    pub fn labels(mut self, n: usize) -> Self {
        for (i, a) in self.align.iter_mut().enumerate() {
            *a = if i < n { Align::Left } else { Align::Right };
        }
        self
    }

    pub fn push(&mut self, row: Vec<String>) {
        self.rows.push(row);
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The table as Markdown lines ending in `\n`; short rows are padded with empty cells.
    pub fn render(&self) -> String {
        let n = self.header.len();
        let line = |cells: &[String]| {
            let mut s = String::from("|");
            for i in 0..n {
                s.push(' ');
                s.push_str(&escape(cells.get(i).map(|c| c.as_str()).unwrap_or("")));
                s.push_str(" |");
            }
            s.push('\n');
            s
        };
        let mut out = line(&self.header);
        out.push('|');
        for a in &self.align {
            out.push_str(match a {
                Align::Left => "---|",
                Align::Right => "---:|",
            });
        }
        out.push('\n');
        for r in &self.rows {
            out.push_str(&line(r));
        }
        out
    }
}

/// A cell may not contain `|` or a newline.
fn escape(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// `x` with `d` decimals, or `—` if missing or not finite.
pub fn fixed(x: Option<f64>, d: usize) -> String {
    match x {
        Some(v) if v.is_finite() => {
            let s = format!("{v:.d$}");
            // "-0.000" reads as a sign error; show zero plainly.
            if s.starts_with('-') && s[1..].chars().all(|c| c == '0' || c == '.') {
                s[1..].to_string()
            } else {
                s
            }
        }
        _ => "—".to_string(),
    }
}

/// An accuracy or probability-like score: 4 decimals.
pub fn acc(x: Option<f64>) -> String {
    fixed(x, 4)
}

/// A count (rounded to the nearest integer).
pub fn count(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{}", v.round() as i64),
        _ => "—".to_string(),
    }
}

/// `mean ± std` with `d` decimals; just the mean when the spread is missing.
pub fn pm(mean: Option<f64>, std: Option<f64>, d: usize) -> String {
    match std {
        Some(s) if s.is_finite() && mean.is_some_and(|m| m.is_finite()) => {
            format!("{} ± {}", fixed(mean, d), fixed(Some(s), d))
        }
        _ => fixed(mean, d),
    }
}

/// `value [lo, hi]` with `d` decimals (an estimate and its interval); the
/// value alone when either end is missing or not finite.
pub fn with_interval(value: f64, lo: Option<f64>, hi: Option<f64>, d: usize) -> String {
    match (lo, hi) {
        (Some(lo), Some(hi)) if lo.is_finite() && hi.is_finite() => {
            format!("{} [{}, {}]", fixed(Some(value), d), fixed(Some(lo), d), fixed(Some(hi), d))
        }
        _ => fixed(Some(value), d),
    }
}

/// A percentage of a fraction, one decimal: 0.1234 → `12.3 %`.
pub fn percent(x: Option<f64>) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{} %", fixed(Some(100.0 * v), 1)),
        _ => "—".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_header_alignment_and_rows() {
        let mut t = MdTable::new(&["a", "b"]);
        t.push(vec!["x".into(), "1".into()]);
        t.push(vec!["y|z".into()]);
        assert_eq!(t.render(), "| a | b |\n|---|---:|\n| x | 1 |\n| y\\|z |  |\n");
        let t = MdTable::new(&["a", "b", "c"]).labels(2);
        assert_eq!(t.render().lines().nth(1), Some("|---|---|---:|"));
    }

    #[test]
    fn rounding_and_missing_values() {
        assert_eq!(fixed(Some(0.93526), 4), "0.9353");
        assert_eq!(fixed(Some(-0.0001), 2), "0.00");
        assert_eq!(fixed(Some(-1.5), 1), "-1.5");
        assert_eq!(fixed(Some(f64::NAN), 2), "—");
        assert_eq!(fixed(None, 2), "—");
        assert_eq!(count(Some(2.6)), "3");
        assert_eq!(pm(Some(0.1234), Some(0.0456), 3), "0.123 ± 0.046");
        assert_eq!(pm(Some(0.1234), Some(f64::NAN), 3), "0.123");
        assert_eq!(percent(Some(0.1234)), "12.3 %");
    }
}
