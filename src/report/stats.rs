//! Summaries the figures and tables are drawn from: reliability bins
//! (calibration), grid cells over two variables (success regions), and
//! per-step mean and spread (seed 000 Fig. 13); and the intervals and
//! paired test of the supervisor evaluation (Wilson score interval, Student t
//! interval of a mean, exact McNemar / sign test). Each is deterministic:
//! inputs are visited in order and results come out sorted.

/// One bin of a reliability diagram.
#[derive(Debug, Clone, PartialEq)]
pub struct Bin {
    pub lo: f64,
    pub hi: f64,
    pub count: usize,
    /// Mean predicted probability of the rows in the bin.
    pub mean_p: f64,
    /// Observed frequency of the positive class in the bin.
    pub freq: f64,
}

/// Equal-width bins of predicted probability on [0, 1] (p = 1 goes in the
/// last bin); empty bins are left out.
pub fn reliability(p: &[f64], y: &[bool], bins: usize) -> Vec<Bin> {
    let bins = bins.max(1);
    let mut sum_p = vec![0.0; bins];
    let mut pos = vec![0usize; bins];
    let mut n = vec![0usize; bins];
    for (&pi, &yi) in p.iter().zip(y) {
        let b = ((pi.clamp(0.0, 1.0) * bins as f64) as usize).min(bins - 1);
        sum_p[b] += pi;
        n[b] += 1;
        pos[b] += yi as usize;
    }
    (0..bins)
        .filter(|&b| n[b] > 0)
        .map(|b| Bin {
            lo: b as f64 / bins as f64,
            hi: (b + 1) as f64 / bins as f64,
            count: n[b],
            mean_p: sum_p[b] / n[b] as f64,
            freq: pos[b] as f64 / n[b] as f64,
        })
        .collect()
}

/// Expected calibration error: Σ_b (n_b / n) |freq_b − mean_p_b|.
pub fn ece(bins: &[Bin]) -> f64 {
    let n: usize = bins.iter().map(|b| b.count).sum();
    if n == 0 {
        return f64::NAN;
    }
    bins.iter().map(|b| b.count as f64 * (b.freq - b.mean_p).abs()).sum::<f64>() / n as f64
}

/// How values of one variable map to grid cells: the distinct values
/// themselves when there are few (the stair data is gridded), else `bins`
/// equal-width bins over the range.
#[derive(Debug, Clone, PartialEq)]
pub enum Axis {
    Distinct(Vec<f64>),
    Bins { lo: f64, hi: f64, n: usize },
}

impl Axis {
    /// Distinct values if there are at most `max_distinct`, else `bins` bins.
    pub fn from_values(v: &[f64], max_distinct: usize, bins: usize) -> Axis {
        let mut d: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        d.sort_by(f64::total_cmp);
        d.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0));
        if d.len() <= max_distinct || d.len() < 2 {
            Axis::Distinct(d)
        } else {
            Axis::Bins { lo: d[0], hi: d[d.len() - 1], n: bins.max(1) }
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Axis::Distinct(d) => d.len(),
            Axis::Bins { n, .. } => *n,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Cell centres, ascending.
    pub fn centres(&self) -> Vec<f64> {
        match self {
            Axis::Distinct(d) => d.clone(),
            Axis::Bins { lo, hi, n } => (0..*n).map(|i| lo + (hi - lo) * (i as f64 + 0.5) / *n as f64).collect(),
        }
    }

    /// Cell edges (len + 1 values), for drawing: midpoints between distinct
    /// values, extended by half a spacing at the ends.
    pub fn edges(&self) -> Vec<f64> {
        match self {
            Axis::Distinct(d) if d.len() == 1 => vec![d[0] - 0.5, d[0] + 0.5],
            Axis::Distinct(d) if d.is_empty() => vec![],
            Axis::Distinct(d) => {
                let mut e = vec![d[0] - 0.5 * (d[1] - d[0])];
                e.extend(d.windows(2).map(|w| 0.5 * (w[0] + w[1])));
                let m = d.len();
                e.push(d[m - 1] + 0.5 * (d[m - 1] - d[m - 2]));
                e
            }
            Axis::Bins { lo, hi, n } => (0..=*n).map(|i| lo + (hi - lo) * i as f64 / *n as f64).collect(),
        }
    }

    /// The cell of value `x`, or `None` outside the axis.
    pub fn cell(&self, x: f64) -> Option<usize> {
        if !x.is_finite() {
            return None;
        }
        match self {
            Axis::Distinct(d) => {
                // nearest distinct value, within half a spacing
                let e = self.edges();
                if d.is_empty() || x < e[0] || x > e[e.len() - 1] {
                    return None;
                }
                Some(e[1..e.len() - 1].iter().take_while(|&&b| x >= b).count())
            }
            Axis::Bins { lo, hi, n } => {
                if x < *lo || x > *hi {
                    return None;
                }
                if hi <= lo {
                    return Some(0);
                }
                Some((((x - lo) / (hi - lo) * *n as f64) as usize).min(n - 1))
            }
        }
    }
}

/// The fraction of `flag` per cell of (`ax`, `ay`): `z[i][j]` for x cell i,
/// y cell j; `None` for empty cells.
pub fn grid_fraction(x: &[f64], y: &[f64], flag: &[bool], ax: &Axis, ay: &Axis) -> Vec<Vec<Option<f64>>> {
    let (nx, ny) = (ax.len(), ay.len());
    let mut pos = vec![vec![0usize; ny]; nx];
    let mut n = vec![vec![0usize; ny]; nx];
    for ((&xi, &yi), &f) in x.iter().zip(y).zip(flag) {
        if let (Some(i), Some(j)) = (ax.cell(xi), ay.cell(yi)) {
            n[i][j] += 1;
            pos[i][j] += f as usize;
        }
    }
    (0..nx).map(|i| (0..ny).map(|j| (n[i][j] > 0).then(|| pos[i][j] as f64 / n[i][j] as f64)).collect()).collect()
}

/// The mean of `v` per cell of (`ax`, `ay`), like [`grid_fraction`] (a gridded surface).
pub fn grid_mean(x: &[f64], y: &[f64], v: &[f64], ax: &Axis, ay: &Axis) -> Vec<Vec<Option<f64>>> {
    let (nx, ny) = (ax.len(), ay.len());
    let mut sum = vec![vec![0.0; ny]; nx];
    let mut n = vec![vec![0usize; ny]; nx];
    for ((&xi, &yi), &vi) in x.iter().zip(y).zip(v) {
        if let (Some(i), Some(j)) = (ax.cell(xi), ay.cell(yi)) {
            n[i][j] += 1;
            sum[i][j] += vi;
        }
    }
    (0..nx).map(|i| (0..ny).map(|j| (n[i][j] > 0).then(|| sum[i][j] / n[i][j] as f64)).collect()).collect()
}

/// Mean and sample standard deviation (0 for one value, NaN for none).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = if v.len() > 1 { v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
    (m, var.sqrt())
}

/// The 0.975 quantile of Student's t with `df` degrees of freedom: exact
/// table values to df = 30, the Cornish–Fisher expansion beyond (error < 1e-4).
pub fn t975(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281, 2.2010, 2.1788, 2.1604,
        2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860, 2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518,
        2.0484, 2.0452, 2.0423,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        _ => {
            let (z, d) = (1.959964f64, df as f64);
            z + (z.powi(3) + z) / (4.0 * d) + (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / (96.0 * d * d)
        }
    }
}

/// Half-width of the 95 % t-interval of the mean of `v` (NaN for fewer than two values).
pub fn t_half_width(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return f64::NAN;
    }
    let (m, _, hi) = mean_ci95(v);
    hi - m
}

/// One step of a per-step summary.
#[derive(Debug, Clone, PartialEq)]
pub struct StepStat {
    pub k: i64,
    pub mean: f64,
    pub std: f64,
    pub n: usize,
}

/// Mean and spread over seeds of `v` at each step `k`, ascending in k.
pub fn per_step(k: &[i64], v: &[f64]) -> Vec<StepStat> {
    let mut by: std::collections::BTreeMap<i64, Vec<f64>> = std::collections::BTreeMap::new();
    for (&ki, &vi) in k.iter().zip(v) {
        by.entry(ki).or_default().push(vi);
    }
    by.into_iter()
        .map(|(k, vals)| {
            let (mean, std) = mean_std(&vals);
            StepStat { k, mean, std, n: vals.len() }
        })
        .collect()
}

/// z of a two-sided 95 % normal interval.
pub const Z95: f64 = 1.959963984540054;

/// The Wilson score interval for `k` successes in `n` trials at normal
/// quantile `z`: (p̂ + z²/2n ± z √(p̂(1−p̂)/n + z²/4n²)) / (1 + z²/n).
/// (NaN, NaN) for n = 0.
pub fn wilson(k: usize, n: usize, z: f64) -> (f64, f64) {
    if n == 0 {
        return (f64::NAN, f64::NAN);
    }
    let (k, n) = (k as f64, n as f64);
    let z2 = z * z;
    let centre = (k + z2 / 2.0) / (n + z2);
    let half = z / (n + z2) * (k * (n - k) / n + z2 / 4.0).sqrt();
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Mean and its 95 % Student t interval, mean ± t(0.975, n−1)·s/√n (s the
/// sample standard deviation); the interval is (mean, mean) for one value
/// and NaN for none.
pub fn mean_ci95(v: &[f64]) -> (f64, f64, f64) {
    let (m, s) = mean_std(v);
    if v.len() < 2 {
        return (m, m, m);
    }
    let half = t975(v.len() - 1) * s / (v.len() as f64).sqrt();
    (m, m - half, m + half)
}

/// The exact two-sided binomial test of b against c discordant pairs with
/// p = 1/2 (McNemar's exact test, or the sign test): min(1, 2·P(X ≤ min(b, c)))
/// for X ~ Binomial(b + c, 1/2); 1 when there are no discordant pairs.
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    let ln_half_n = n as f64 * 0.5f64.ln();
    // ln C(n, i), built up term by term.
    let mut ln_c = 0.0;
    let mut tail = 0.0;
    for i in 0..=b.min(c) {
        if i > 0 {
            ln_c += ((n - i + 1) as f64).ln() - (i as f64).ln();
        }
        tail += (ln_c + ln_half_n).exp();
    }
    (2.0 * tail).min(1.0)
}

#[cfg(test)]
mod tests {

    #[test]
    fn t_quantiles_match_tables_and_tend_to_the_normal() {
        assert_eq!(t975(9), 2.2622);
        assert!((t975(40) - 2.0211).abs() < 1e-3, "{}", t975(40));
        assert!((t975(120) - 1.9799).abs() < 1e-3, "{}", t975(120));
        assert!((t975(100_000) - 1.95998).abs() < 1e-4);
        // n = 4, sd = 1.2910 (values 1..4): 3.1824 · 1.2910 / 2
        let h = t_half_width(&[1.0, 2.0, 3.0, 4.0]);
        assert!((h - 3.1824 * (5.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-12, "{h}");
        assert!(t_half_width(&[1.0]).is_nan());
    }

    use super::*;

    #[test]
    fn wilson_interval_against_closed_forms() {
        // k = 0: [0, z²/(n + z²)]; k = n: [n/(n + z²), 1].
        let z2 = Z95 * Z95;
        let (lo, hi) = wilson(0, 10, Z95);
        assert_eq!(lo, 0.0);
        assert!((hi - z2 / (10.0 + z2)).abs() < 1e-12 && (hi - 0.277_53).abs() < 1e-5, "{hi}");
        let (lo, hi) = wilson(10, 10, Z95);
        assert!((lo - 10.0 / (10.0 + z2)).abs() < 1e-12 && hi == 1.0, "{lo}");
        // k = n/2: symmetric about 1/2, half-width z√(n + z²)/(2(n + z²)).
        let (lo, hi) = wilson(50, 100, Z95);
        let half = Z95 * (100.0 + z2).sqrt() / (2.0 * (100.0 + z2));
        assert!((lo - (0.5 - half)).abs() < 1e-12 && (hi - (0.5 + half)).abs() < 1e-12);
        // A textbook value (Newcombe 1998, 81/263): 0.2553 – 0.3662.
        let (lo, hi) = wilson(81, 263, Z95);
        assert!((lo - 0.2553).abs() < 1e-4 && (hi - 0.3662).abs() < 1e-4, "{lo} {hi}");
        assert!(wilson(0, 0, Z95).0.is_nan());
    }

    #[test]
    fn t_quantiles_and_the_mean_interval() {
        assert!((t975(1) - 12.706).abs() < 1e-3);
        assert!((t975(30) - 2.042).abs() < 1e-3 && (t975(31) - 2.0395).abs() < 1e-4, "{}", t975(31));
        assert!((t975(120) - 1.9799).abs() < 1e-4 && (t975(100_000) - Z95).abs() < 1e-4);
        // 1, 2, 3: mean 2, s = 1, half-width t(2) / √3.
        let (m, lo, hi) = mean_ci95(&[1.0, 2.0, 3.0]);
        assert_eq!(m, 2.0);
        assert!((hi - m - 4.3027 / 3f64.sqrt()).abs() < 1e-12 && (m - lo - (hi - m)).abs() < 1e-12);
        assert_eq!(mean_ci95(&[4.0]), (4.0, 4.0, 4.0));
    }

    #[test]
    fn exact_mcnemar_by_hand() {
        // 0 against 6: 2 · 2⁻⁶; 1 against 9: 2 · (1 + 10) / 2¹⁰; 10 against 10: P(X ≤ 10) > 1/2, capped at 1.
        assert!((mcnemar_exact(0, 6) - 0.03125).abs() < 1e-15);
        assert!((mcnemar_exact(9, 1) - 22.0 / 1024.0).abs() < 1e-15);
        assert_eq!(mcnemar_exact(10, 10), 1.0);
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        // 2 against 8: 2 · (1 + 10 + 45) / 1024.
        assert!((mcnemar_exact(2, 8) - 112.0 / 1024.0).abs() < 1e-13);
        // Large counts stay finite: 400 against 600 is far below 1e-9.
        let p = mcnemar_exact(400, 600);
        assert!(p > 0.0 && p < 1e-9, "{p}");
    }

    #[test]
    fn reliability_bins_by_hand() {
        let p = [0.05, 0.15, 0.12, 0.95, 1.0, 0.55];
        let y = [false, true, false, true, true, false];
        let b = reliability(&p, &y, 10);
        assert_eq!(b.len(), 4);
        assert_eq!((b[0].count, b[0].freq), (1, 0.0));
        assert_eq!(b[1].count, 2);
        assert!((b[1].mean_p - 0.135).abs() < 1e-12 && (b[1].freq - 0.5).abs() < 1e-12);
        assert_eq!((b[2].lo, b[2].count, b[2].freq), (0.5, 1, 0.0));
        // p = 1 lands in the last bin
        assert_eq!((b[3].lo, b[3].count, b[3].freq), (0.9, 2, 1.0));
        // ECE = (1·0.05 + 2·0.365 + 1·0.55 + 2·0.025) / 6
        let want = (0.05 + 2.0 * 0.365 + 0.55 + 2.0 * 0.025) / 6.0;
        assert!((ece(&b) - want).abs() < 1e-12, "{}", ece(&b));
    }

    #[test]
    fn perfectly_calibrated_predictions_have_zero_ece() {
        // one bin, frequency 1/4 = mean probability
        let p = vec![0.25; 40];
        let y: Vec<bool> = (0..40).map(|i| i % 4 == 0).collect();
        let b = reliability(&p, &y, 4);
        assert_eq!(b.len(), 1);
        assert!(ece(&b).abs() < 1e-12);
    }

    #[test]
    fn axis_distinct_and_bins() {
        let a = Axis::from_values(&[0.3, 0.1, 0.2, 0.1, 0.3], 5, 4);
        assert_eq!(a, Axis::Distinct(vec![0.1, 0.2, 0.3]));
        assert_eq!(a.cell(0.1), Some(0));
        assert_eq!(a.cell(0.16), Some(1));
        assert_eq!(a.cell(0.34), Some(2));
        assert_eq!(a.cell(0.36), None);
        let e = a.edges();
        assert!((e[0] - 0.05).abs() < 1e-12 && (e[3] - 0.35).abs() < 1e-12);
        let b = Axis::from_values(&[0.0, 0.1, 0.2, 0.3, 0.4, 1.0], 3, 4);
        assert_eq!(b, Axis::Bins { lo: 0.0, hi: 1.0, n: 4 });
        assert_eq!((b.cell(0.0), b.cell(0.26), b.cell(1.0), b.cell(1.1)), (Some(0), Some(1), Some(3), None));
        assert_eq!(b.centres(), vec![0.125, 0.375, 0.625, 0.875]);
    }

    #[test]
    fn grid_fraction_counts_per_cell() {
        let ax = Axis::Distinct(vec![0.0, 1.0]);
        let ay = Axis::Distinct(vec![0.0, 1.0]);
        let x = [0.0, 0.0, 1.0, 1.0, 0.0];
        let y = [0.0, 0.0, 0.0, 0.0, 1.0];
        let f = [true, false, true, true, false];
        let z = grid_fraction(&x, &y, &f, &ax, &ay);
        assert_eq!(z, vec![vec![Some(0.5), Some(0.0)], vec![Some(1.0), None]]);
        let v = [1.0, 3.0, 5.0, 5.0, -1.0];
        assert_eq!(grid_mean(&x, &y, &v, &ax, &ay), vec![vec![Some(2.0), Some(-1.0)], vec![Some(5.0), None]]);
    }

    #[test]
    fn per_step_mean_and_sample_std() {
        let k = [2, 1, 1, 2];
        let v = [4.0, 1.0, 3.0, 4.0];
        let s = per_step(&k, &v);
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].k, s[0].mean, s[0].n), (1, 2.0, 2));
        assert!((s[0].std - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!((s[1].mean, s[1].std), (4.0, 0.0));
    }
}
