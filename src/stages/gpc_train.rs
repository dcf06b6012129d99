//! `gpc_train`: fits a GP classifier (Laplace or EP, GPML ch. 3) to one
//! binary label column and reports the numbers seed 001 reports (accuracy,
//! log marginal likelihood, information in bits, Brier score, fitted
//! hyperparameters, fit time).
//!
//! **Default features.** Every numeric column except the label, except
//! boolean columns (in the stair data those are the other controllers'
//! labels), except columns whose name starts with `success_`, `outcome_` or
//! `meta_` (labels, outcomes and bookkeeping, which would leak the answer),
//! and except those listed in `exclude`. Listing `features` overrides all of
//! this. Inputs are standardised (train mean and standard deviation) unless
//! `standardize = false`; hyperparameters refer to the standardised inputs.

use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context};
use rand::seq::index::sample;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Frame, Table};
use crate::gp::{self, GpcConfig, GpcModel, Inputs, Kernel, KernelKind, Likelihood, Method, Standardizer};
use crate::seed::derive_seed;

/// Column-name prefixes never used as default features.
pub const EXCLUDED_PREFIXES: [&str; 3] = ["success_", "outcome_", "meta_"];

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GpcKernel {
    SeIso,
    SeArd,
}

crate::stage_params! {
    pub struct GpcParams {
        /// Label column: ±1, 0/1 or boolean (+1 = true = 1).
        label: String, unit "";
        /// Feature columns; empty = every numeric, non-boolean column except the label, `exclude` and names starting with success_, outcome_ or meta_.
        features: Vec<String> = Vec::new(), unit "";
        /// Columns never used as default features.
        exclude: Vec<String> = Vec::new(), unit "";
        /// Approximate inference: `laplace` (GPML Alg. 3.1) or `ep` (Alg. 3.5, probit only).
        method: Method = Method::Laplace, unit "";
        /// Likelihood: `probit` (cumulative Gaussian) or `logit` (logistic; Laplace only).
        likelihood: Likelihood = Likelihood::Probit, unit "";
        /// Covariance: `se_iso` (one length scale) or `se_ard` (one per feature, all starting at `length_scale`).
        kernel: GpcKernel = GpcKernel::SeIso, unit "";
        /// Length scale ℓ: the start of the search, or the value used when `optimize = false`; none = √(feature count) with `standardize` (see `gp::default_length_scale`), else 1.
        length_scale: Option<f64> = None, unit "standardised input units";
        /// Signal variance sf² (a variance, not sf): start or fixed value.
        signal_variance: f64 = 1.0, unit "latent units²";
        /// Maximise the approximate log marginal likelihood over the hyperparameters (projected L-BFGS).
        optimize: bool = true, unit "";
        /// Extra seeded random starts of the search (best one wins).
        restarts: usize = 0, unit "";
        /// Standardise features with the training mean and standard deviation.
        standardize: bool = true, unit "";
        /// Use at most this many training rows (a seeded random subset); none = all.
        max_train: Option<usize> = None, unit "rows";
    }
}

pub struct GpcTrain;

impl Stage for GpcTrain {
    const KIND: &'static str = "gpc_train";
    // v8: the Laplace gradient from the lower triangle of R (other last digits).
    const VERSION: u32 = 8;
    const DOC: &'static str =
        "GP classifier (Laplace or EP) on one binary label: model, predictions, accuracy/LML/bits/Brier";
    type Params = GpcParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::one("train", "training table"),
            InputDecl::optional("test", "test table (same feature columns)"),
        ]
    }
    fn outputs(_: &GpcParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset(
                "model",
                "model.json",
                "the fitted classifier (hyperparameters, standardisation, training inputs, predictive weights)",
            ),
            OutputDecl::dataset(
                "predictions",
                "predictions.parquet",
                "row, split, label, latent_mean, latent_variance, probability",
            ),
        ]
    }
    fn check(p: &GpcParams) -> Result<(), super::params::ParamError> {
        check_common(p)
    }
    fn run(p: &GpcParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let train_path = ctx.input("train")?;
        let train_df = data::read_table(train_path)?;
        let features = resolve_features(&train_df, train_path, p)?;
        let mut x = feature_rows(&train_df, train_path, &features)?;
        let mut y = labels(&train_df, train_path, &p.label)?;
        let mut rows: Vec<usize> = (0..x.len()).collect();
        if let Some(cap) = p.max_train {
            if cap < x.len() {
                let mut rng =
                    rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(ctx.seed, &format!("{}:max_train", ctx.stage)));
                let mut keep = sample(&mut rng, x.len(), cap).into_vec();
                keep.sort_unstable();
                x = keep.iter().map(|&i| x[i].clone()).collect();
                y = keep.iter().map(|&i| y[i]).collect();
                rows = keep;
                check_two_classes(&y, train_path, &p.label).context("after applying `max_train`")?;
            }
        }
        let test = match ctx.input_opt("test") {
            Some(tp) => {
                let df = data::read_table(tp)?;
                Some((feature_rows(&df, tp, &features)?, labels_any(&df, tp, &p.label)?))
            }
            None => None,
        };
        let t0 = Instant::now();
        let (model, fit) = fit_classifier(p, &features, &x, &y, ctx.stream_seed("gpc_restarts"))
            .with_context(|| format!("fitting `{}` on {}", p.label, train_path.display()))?;
        let fit_seconds = t0.elapsed().as_secs_f64();
        model.save(ctx.output("model")?)?;

        let train_lat = model.predict_latent(&x);
        let train_prob: Vec<f64> =
            train_lat.iter().map(|(m, v)| model.likelihood.predictive_probability(*m, *v)).collect();
        let mut m = Metrics::new();
        m.insert("lml".into(), fit.lml);
        m.insert("length_scale".into(), fit.kernel.length_scale());
        m.insert("signal_variance".into(), fit.kernel.signal_variance());
        m.insert("fit_seconds".into(), fit_seconds);
        m.insert("evaluations".into(), fit.report.evaluations as f64);
        m.insert("inner_iterations".into(), fit.inner_iterations as f64);
        m.insert("jitter".into(), fit.jitter);
        m.insert("train_rows".into(), x.len() as f64);
        m.insert("train_accuracy".into(), scores(&train_prob, &y).accuracy);
        let (mut p_row, mut p_split, mut p_label, mut p_mean, mut p_var, mut p_prob) =
            (vec![], vec![], vec![], vec![], vec![], vec![]);
        for (i, ((lm, lv), pr)) in train_lat.iter().zip(&train_prob).enumerate() {
            p_row.push(rows[i] as i64);
            p_split.push("train".to_string());
            p_label.push(y[i]);
            p_mean.push(*lm);
            p_var.push(*lv);
            p_prob.push(*pr);
        }
        if let Some((tx, ty)) = &test {
            let lat = model.predict_latent(tx);
            let prob: Vec<f64> = lat.iter().map(|(m, v)| model.likelihood.predictive_probability(*m, *v)).collect();
            insert_test_scores(&mut m, &prob, ty);
            for (i, ((lm, lv), pr)) in lat.iter().zip(&prob).enumerate() {
                p_row.push(i as i64);
                p_split.push("test".to_string());
                p_label.push(ty[i]);
                p_mean.push(*lm);
                p_var.push(*lv);
                p_prob.push(*pr);
            }
        }
        let t = Table::new()
            .i64("row", "", p_row)
            .str("split", p_split)
            .f64("label", "", p_label)
            .f64("latent_mean", "1", p_mean)
            .f64("latent_variance", "1", p_var)
            .f64("probability", "1", p_prob);
        data::write_parquet(ctx.output("predictions")?, &t, &ctx.file_meta())?;
        Ok(m)
    }
}

pub(crate) fn check_common(p: &GpcParams) -> Result<(), super::params::ParamError> {
    let err = |key: &str, message: String| Err(super::params::ParamError { key: Some(key.into()), message });
    if p.method == Method::Ep && p.likelihood == Likelihood::Logit {
        return err("likelihood", "method `ep` requires `likelihood = \"probit\"` (EP moments are closed-form only for the probit); use `laplace` for `logit`".into());
    }
    if let Some(ell) = p.length_scale.filter(|l| !(*l > 0.0 && l.is_finite())) {
        return err(
            "length_scale",
            format!("invalid value {ell} for parameter `length_scale`: expected a positive number"),
        );
    }
    if !(p.signal_variance > 0.0 && p.signal_variance.is_finite()) {
        return err(
            "signal_variance",
            format!("invalid value {} for parameter `signal_variance`: expected a positive number", p.signal_variance),
        );
    }
    if p.max_train.is_some_and(|m| m < 2) {
        return err("max_train", "invalid value for parameter `max_train`: expected at least 2 rows".into());
    }
    if p.features.iter().any(|f| f == &p.label) {
        return err("features", format!("the label `{}` cannot also be a feature", p.label));
    }
    Ok(())
}

/// Fits and wraps the model for the given raw rows.
pub(crate) fn fit_classifier(
    p: &GpcParams,
    features: &[String],
    x: &[Vec<f64>],
    y: &[f64],
    seed: u64,
) -> anyhow::Result<(GpcModel, gp::GpcFit)> {
    let d = features.len();
    let st = if p.standardize { Standardizer::fit(x) } else { Standardizer::identity(d) };
    let xs: Inputs = st.apply_all(x);
    let kind = match p.kernel {
        GpcKernel::SeIso => KernelKind::SeIso,
        GpcKernel::SeArd => KernelKind::SeArd,
    };
    let ell = p.length_scale.unwrap_or(if p.standardize { gp::default_length_scale(d) } else { 1.0 });
    let mut cfg = GpcConfig::new(p.method, p.likelihood, Kernel::new(kind, d, ell, p.signal_variance, 0.0));
    cfg.optimize = p.optimize;
    cfg.restarts = p.restarts;
    cfg.seed = seed;
    let fit = gp::fit_gpc(&xs, y, &cfg)?;
    let model = GpcModel::from_fit(&p.label, p.method, p.likelihood, features.to_vec(), st, xs, &fit);
    Ok((model, fit))
}

/// The feature list: the given one, or the documented default.
pub(crate) fn resolve_features(df: &Frame, path: &Path, p: &GpcParams) -> anyhow::Result<Vec<String>> {
    if !df.has_column(&p.label) {
        bail!("{}: missing label column `{}` (columns: {})", path.display(), p.label, df.column_names().join(", "));
    }
    let f =
        if p.features.is_empty() { default_features(df, &[p.label.clone()], &p.exclude) } else { p.features.clone() };
    if f.is_empty() {
        bail!("{}: no feature columns (every numeric column is the label, boolean, excluded or prefixed success_/outcome_/meta_); list `features`", path.display());
    }
    Ok(f)
}

/// Numeric, non-boolean columns not in `skip`, not in `exclude`, without an excluded prefix.
pub(crate) fn default_features(df: &Frame, skip: &[String], exclude: &[String]) -> Vec<String> {
    df.schema()
        .filter(|(_, dt)| data::is_number(dt))
        .map(|(n, _)| n.to_string())
        .filter(|n| !skip.contains(n) && !exclude.contains(n) && !EXCLUDED_PREFIXES.iter().any(|p| n.starts_with(p)))
        .collect()
}

/// Row-major feature values; errors name file, column and row.
pub(crate) fn feature_rows(df: &Frame, path: &Path, features: &[String]) -> anyhow::Result<Vec<Vec<f64>>> {
    let n = df.height();
    if n < 2 {
        bail!("{}: {n} row(s); a GP needs at least two", path.display());
    }
    let cols: Vec<Vec<f64>> = features.iter().map(|f| data::column_f64(df, f, path)).collect::<Result<_, _>>()?;
    Ok((0..n).map(|i| cols.iter().map(|c| c[i]).collect()).collect())
}

/// Label values mapped to ±1 without the two-class check (for test tables).
pub(crate) fn labels_any(df: &Frame, path: &Path, label: &str) -> anyhow::Result<Vec<f64>> {
    let v = data::column_f64(df, label, path)?;
    let pm = v.iter().all(|x| *x == 1.0 || *x == -1.0);
    let zo = v.iter().all(|x| *x == 1.0 || *x == 0.0);
    if !pm && !zo {
        let mut distinct: Vec<f64> = Vec::new();
        for x in &v {
            if !distinct.contains(x) {
                distinct.push(*x);
            }
        }
        distinct.sort_by(f64::total_cmp);
        let row = v.iter().position(|x| !(*x == 1.0 || *x == -1.0 || *x == 0.0)).unwrap_or(0);
        bail!(
            "{}: label column `{label}` must hold two classes as ±1, 0/1 or booleans; found values {:?} (first unexpected at row {row})",
            path.display(),
            &distinct[..distinct.len().min(8)]
        );
    }
    Ok(v.iter().map(|x| if *x == 1.0 { 1.0 } else { -1.0 }).collect())
}

/// Labels as ±1 with both classes present.
pub(crate) fn labels(df: &Frame, path: &Path, label: &str) -> anyhow::Result<Vec<f64>> {
    let y = labels_any(df, path, label)?;
    check_two_classes(&y, path, label)?;
    Ok(y)
}

fn check_two_classes(y: &[f64], path: &Path, label: &str) -> anyhow::Result<()> {
    let pos = y.iter().filter(|v| **v > 0.0).count();
    if pos == 0 || pos == y.len() {
        bail!(
            "{}: label column `{label}` has one class only (all {} of {} rows are {}); a classifier needs both",
            path.display(),
            y.len(),
            y.len(),
            if pos == 0 { "negative" } else { "positive" }
        );
    }
    Ok(())
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Scores {
    pub accuracy: f64,
    /// Mean log₂ p(y_i) + 1 (GPML's "information in bits").
    pub info_bits: f64,
    pub brier: f64,
}

/// `test_rows`, `test_accuracy`, `test_info_bits`, `test_brier` of predictions on a test table
/// (`gpc_train`'s test input, `gpc_eval`'s table).
pub(crate) fn insert_test_scores(m: &mut Metrics, prob: &[f64], y: &[f64]) {
    let s = scores(prob, y);
    m.insert("test_rows".into(), y.len() as f64);
    m.insert("test_accuracy".into(), s.accuracy);
    m.insert("test_info_bits".into(), s.info_bits);
    m.insert("test_brier".into(), s.brier);
}

pub(crate) fn scores(prob: &[f64], y: &[f64]) -> Scores {
    let n = prob.len().max(1) as f64;
    let mut acc = 0.0;
    let mut bits = 0.0;
    let mut brier = 0.0;
    for (p, y) in prob.iter().zip(y) {
        let t = if *y > 0.0 { 1.0 } else { 0.0 };
        if (*p > 0.5) == (*y > 0.0) {
            acc += 1.0;
        }
        let py = if *y > 0.0 { *p } else { 1.0 - p };
        bits += py.max(1e-300).log2() + 1.0;
        brier += (p - t) * (p - t);
    }
    Scores { accuracy: acc / n, info_bits: bits / n, brier: brier / n }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_of_perfect_and_chance_predictions() {
        let s = scores(&[1.0, 0.0], &[1.0, -1.0]);
        assert_eq!((s.accuracy, s.info_bits, s.brier), (1.0, 1.0, 0.0));
        let s = scores(&[0.5, 0.5], &[1.0, -1.0]);
        assert_eq!((s.info_bits, s.brier), (0.0, 0.25));
    }
}
