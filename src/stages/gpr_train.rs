//! `gpr_train`: GP regression (GPML Alg. 2.1, type-II ML by eq. 5.9), one
//! independent GP per target column, as seed 000 fits its Poincaré-map
//! dynamics with the ARD squared-exponential + noise kernel (eq. 10).
//!
//! `train` is a list input: several tables are concatenated row-wise, so
//! later learning iterations can add data. An ordinary least-squares
//! baseline (intercept + features, Gaussian predictive variance) is fitted
//! on the same rows and scored on the same test rows, so the GP's RMSE and
//! NLPD have a reference. Default features: numeric, non-boolean columns
//! that are not targets, not in `exclude`, without a success_/outcome_/meta_
//! prefix. Inputs are standardised unless `standardize = false`; with
//! `normalize_y` each target is standardised too and the reported `lml_*` is
//! converted back to the original units.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use faer::Mat;
use serde::{Deserialize, Serialize};

use super::gpc_train::{default_features, feature_rows};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::gp::linalg::{chol_in_place, dot, solve_lower, solve_lower_t};
use crate::gp::regression::fit_gpr;
use crate::gp::{GprModel, GprTargetModel, HyperBounds, Inputs, Kernel, KernelKind, Standardizer};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GprKernel {
    SeArdNoise,
    SeIsoNoise,
}

crate::stage_params! {
    pub struct GprParams {
        /// Target columns; one GP each.
        targets: Vec<String>, unit "";
        /// Input columns; empty = every numeric, non-boolean column that is not a target, not in `exclude`, without a success_/outcome_/meta_ prefix.
        features: Vec<String> = Vec::new(), unit "";
        /// Columns never used as default features.
        exclude: Vec<String> = Vec::new(), unit "";
        /// `se_ard_noise` (seed 000 eq. 10: v0, α_d, v1) or `se_iso_noise`.
        kernel: GprKernel = GprKernel::SeArdNoise, unit "";
        /// Standardise each target before fitting (reported LML is in original units either way).
        normalize_y: bool = true, unit "";
        /// Maximise the log marginal likelihood over the hyperparameters.
        optimize: bool = true, unit "";
        /// Extra seeded random starts (best one wins).
        restarts: usize = 0, unit "";
        /// Standardise inputs with the training mean and standard deviation.
        standardize: bool = true, unit "";
        /// Initial length scale (ARD: every α_d = 1/ℓ²).
        length_scale: f64 = 1.0, unit "standardised input units";
        /// Initial signal variance v0 (on the normalised scale when `normalize_y`).
        signal_variance: f64 = 1.0, unit "target units²";
        /// Initial noise variance v1.
        noise_variance: f64 = 0.1, unit "target units²";
        /// Give each simulator episode a latent input (not in the seed): rows are grouped by table and `meta_rollout`, each group gets a scalar w with prior N(0, 1) as an extra GP input, fitted with the hyperparameters (MAP; see `gp::regression::fit_gpr_latent`). Disturbances that last an episode and change its dynamics (trunk mass, friction) then belong to the mean function instead of the noise; `rl_train` runs each model episode with the latent of a training episode drawn at random. Needs `se_ard_noise`. The paper's stepping GPs use it (chosen on tuning seeds: pipelines/tune_latent.toml); its walking GPs do not (slower and falls there).
        episode_latent: bool = false, unit "";
        /// Seed of the random restarts, mixed with the pipeline seed (also lets a
        /// matrix over `seed` repeat a learning chain per seed).
        seed: u64 = 0, unit "";
    }
}

pub struct GprTrain;

impl Stage for GprTrain {
    const KIND: &'static str = "gpr_train";
    // 3: episode_latent (models without it unchanged)
    const VERSION: u32 = 3;
    const DOC: &'static str =
        "GP regression, one GP per target (ARD SE + noise): model, test predictions, RMSE/NLPD vs least squares";
    type Params = GprParams;
    fn inputs() -> Vec<InputDecl> {
        vec![
            InputDecl::many("train", "training tables, concatenated row-wise"),
            InputDecl::optional("test", "test table"),
        ]
    }
    fn outputs(_: &GprParams) -> Vec<OutputDecl> {
        vec![
            OutputDecl::dataset(
                "model",
                "model.json",
                "the fitted regressors (hyperparameters, standardisation, training inputs, α)",
            ),
            OutputDecl::dataset(
                "predictions",
                "predictions.parquet",
                "test rows: row, target, observed, mean, variance (noise included)",
            ),
        ]
    }
    fn check(p: &GprParams) -> Result<(), super::params::ParamError> {
        check_gpr(p)
    }
    fn run(p: &GprParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let TrainingData { features, x, ys, episodes } =
            read_regression_data(ctx.input_list("train"), p, p.episode_latent)?;
        let test = match ctx.input_opt("test") {
            Some(tp) => Some(read_with(tp, &features, &p.targets)?),
            None => None,
        };
        let t0 = Instant::now();
        let seed = ctx.stream_seed(&format!("gpr_restarts/{}", p.seed));
        let (mut model, mut m) = fit_regressor(p, &features, &x, &ys, seed)?;
        if let Some(groups) = episodes {
            add_episode_latents(&mut model, &mut m, &ys, groups, seed)?;
        }
        m.insert("fit_seconds".into(), t0.elapsed().as_secs_f64());
        m.insert("train_rows".into(), x.len() as f64);
        model.save(ctx.output("model")?)?;
        let (mut rows, mut tgt, mut obs, mut mean, mut var) = (vec![], vec![], vec![], vec![], vec![]);
        if let Some((tx, tys)) = &test {
            let preds: Vec<Vec<(f64, f64)>> = tx.iter().map(|z| model.predict(z)).collect();
            for (t, name) in p.targets.iter().enumerate() {
                let pt: Vec<(f64, f64)> = preds.iter().map(|r| r[t]).collect();
                let (rmse, nlpd) = rmse_nlpd(&pt, &tys[t]);
                m.insert(format!("rmse_{name}"), rmse);
                m.insert(format!("nlpd_{name}"), nlpd);
                let lin = LinearBaseline::fit(&x, &ys[t])?;
                let pl: Vec<(f64, f64)> = tx.iter().map(|z| lin.predict(z)).collect();
                let (rl, nl) = rmse_nlpd(&pl, &tys[t]);
                m.insert(format!("rmse_linear_{name}"), rl);
                m.insert(format!("nlpd_linear_{name}"), nl);
                for (i, (mu, v)) in pt.iter().enumerate() {
                    rows.push(i as i64);
                    tgt.push(name.clone());
                    obs.push(tys[t][i]);
                    mean.push(*mu);
                    var.push(*v);
                }
            }
            m.insert("test_rows".into(), tx.len() as f64);
        }
        let t = Table::new()
            .i64("row", "", rows)
            .str("target", tgt)
            .f64("observed", "", obs)
            .f64("mean", "", mean)
            .f64("variance", "", var);
        data::write_parquet(ctx.output("predictions")?, &t, &ctx.file_meta())?;
        Ok(m)
    }
}

pub(crate) fn check_gpr(p: &GprParams) -> Result<(), super::params::ParamError> {
    let err = |key: &str, message: String| Err(super::params::ParamError { key: Some(key.into()), message });
    if p.targets.is_empty() {
        return err("targets", "invalid value [] for parameter `targets`: expected at least one column".into());
    }
    for (k, v) in
        [("length_scale", p.length_scale), ("signal_variance", p.signal_variance), ("noise_variance", p.noise_variance)]
    {
        if !(v > 0.0 && v.is_finite()) {
            return err(k, format!("invalid value {v} for parameter `{k}`: expected a positive number"));
        }
    }
    if let Some(t) = p.targets.iter().find(|t| p.features.contains(t)) {
        return err("features", format!("`{t}` is both a target and a feature"));
    }
    if p.episode_latent && p.kernel != GprKernel::SeArdNoise {
        return err("episode_latent", "episode latents need kernel = \"se_ard_noise\"".into());
    }
    Ok(())
}

/// Refits every target of `model` with one latent input per episode
/// ([`crate::gp::regression::fit_gpr_latent`], started from its fitted
/// kernel); metrics `latent_*` per target: LML (incl. the latents' prior),
/// noise variance, the latent column's α, the latents' spread, evaluations.
fn add_episode_latents(
    model: &mut GprModel,
    m: &mut Metrics,
    ys: &[Vec<f64>],
    groups: Vec<usize>,
    seed: u64,
) -> anyhow::Result<()> {
    use crate::gp::regression::{fit_gpr_latent, with_latent};
    let outputs = std::mem::take(&mut model.outputs);
    for (t, o) in outputs.into_iter().enumerate() {
        let yn: Vec<f64> = ys[t].iter().map(|v| (v - o.y_mean) / o.y_scale).collect();
        let (kernel, post, w, rep) = fit_gpr_latent(
            &model.x_train,
            &yn,
            &groups,
            &o.kernel,
            seed ^ (t as u64 + 1) << 32,
            &HyperBounds::default(),
        )
        .with_context(|| format!("fitting target `{}` with episode latents", o.name))?;
        let name = o.name.clone();
        let d = model.x_train.d;
        let n = yn.len();
        m.insert(format!("latent_alpha_{name}"), kernel.theta[1 + d].exp());
        m.insert(format!("latent_noise_variance_{name}"), kernel.noise_variance() * o.y_scale * o.y_scale);
        let mean = w.iter().sum::<f64>() / w.len().max(1) as f64;
        m.insert(
            format!("latent_sd_{name}"),
            (w.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / w.len().max(1) as f64).sqrt(),
        );
        m.insert(format!("latent_evaluations_{name}"), rep.evaluations as f64);
        let x_aug = with_latent(&model.x_train, &groups, &w);
        let tm = GprTargetModel::new(&name, kernel, &post, o.y_mean, o.y_scale, n).with_latent(w, x_aug);
        m.insert(format!("latent_lml_{name}"), tm.lml);
        model.outputs.push(tm);
    }
    model.groups = groups;
    m.insert("episodes".into(), model.episode_count() as f64);
    Ok(())
}

/// Features (resolved on the first table) and targets of several tables, concatenated.
/// The training rows of `gpr_train` and `gpr_cv`, all tables concatenated.
pub(crate) struct TrainingData {
    pub features: Vec<String>,
    pub x: Vec<Vec<f64>>,
    /// Per target, its column.
    pub ys: Vec<Vec<f64>>,
    /// With `episodes`: per row, its episode (one per table and
    /// `meta_rollout` value, numbered in order of first appearance).
    pub episodes: Option<Vec<usize>>,
}

/// Reads every training table once: features (`p.features`, or the first
/// table's numeric columns without targets and `exclude`), targets and,
/// with `episodes`, each row's episode.
pub(crate) fn read_regression_data(paths: &[PathBuf], p: &GprParams, episodes: bool) -> anyhow::Result<TrainingData> {
    let Some(first) = paths.first() else { bail!("input `train` lists no tables") };
    let mut features = p.features.clone();
    let mut x = Vec::new();
    let mut ys = vec![Vec::new(); p.targets.len()];
    let mut ids = data::EpisodeIds::default();
    let mut groups = Vec::new();
    for (t, path) in paths.iter().enumerate() {
        let df = data::read_table(path)?;
        if t == 0 && features.is_empty() {
            features = default_features(&df, &p.targets, &p.exclude);
            if features.is_empty() {
                bail!(
                    "{}: no feature columns left after removing targets and excluded columns; list `features`",
                    first.display()
                );
            }
        }
        let (xi, yi) = columns_of(&df, path, &features, &p.targets)?;
        x.extend(xi);
        for (a, b) in ys.iter_mut().zip(yi) {
            a.extend(b);
        }
        if episodes {
            let rollout = data::column_f64(&df, "meta_rollout", path)
                .context("episode_latent groups rows by episode: each training table needs `meta_rollout`")?;
            groups.extend(rollout.into_iter().map(|r| ids.id(t, r)));
        }
    }
    if x.len() < 2 {
        bail!("{} training row(s) in total; a GP needs at least two", x.len());
    }
    Ok(TrainingData { features, x, ys, episodes: episodes.then_some(groups) })
}

fn read_with(path: &Path, features: &[String], targets: &[String]) -> anyhow::Result<(Vec<Vec<f64>>, Vec<Vec<f64>>)> {
    columns_of(&data::read_table(path)?, path, features, targets)
}

/// Feature rows and target columns of one table read from `path`.
fn columns_of(
    df: &data::Frame,
    path: &Path,
    features: &[String],
    targets: &[String],
) -> anyhow::Result<(Vec<Vec<f64>>, Vec<Vec<f64>>)> {
    let x = feature_rows(df, path, features)?;
    let ys = targets.iter().map(|t| data::column_f64(df, t, path)).collect::<Result<Vec<_>, _>>()?;
    Ok((x, ys))
}

/// Fits every target; metrics lml_*, hyperparameters and evaluations per target.
pub(crate) fn fit_regressor(
    p: &GprParams,
    features: &[String],
    x: &[Vec<f64>],
    ys: &[Vec<f64>],
    seed: u64,
) -> anyhow::Result<(GprModel, Metrics)> {
    let d = features.len();
    let st = if p.standardize { Standardizer::fit(x) } else { Standardizer::identity(d) };
    let xs: Inputs = st.apply_all(x);
    let kind = match p.kernel {
        GprKernel::SeArdNoise => KernelKind::SeArdNoise,
        GprKernel::SeIsoNoise => KernelKind::SeIsoNoise,
    };
    let k0 = Kernel::new(kind, d, p.length_scale, p.signal_variance, p.noise_variance);
    let mut m = Metrics::new();
    let mut outputs = Vec::new();
    for (t, name) in p.targets.iter().enumerate() {
        let y = &ys[t];
        let n = y.len() as f64;
        let (mean, scale) = if p.normalize_y {
            let mu = y.iter().sum::<f64>() / n;
            let sd = (y.iter().map(|v| (v - mu) * (v - mu)).sum::<f64>() / n).sqrt();
            (mu, if sd > 0.0 { sd } else { 1.0 })
        } else {
            (0.0, 1.0)
        };
        let yn: Vec<f64> = y.iter().map(|v| (v - mean) / scale).collect();
        let (kernel, post, rep) =
            fit_gpr(&xs, &yn, &k0, p.optimize, p.restarts, seed ^ t as u64, &HyperBounds::default())
                .with_context(|| format!("fitting target `{name}`"))?;
        let tm = GprTargetModel::new(name, kernel.clone(), &post, mean, scale, y.len());
        m.insert(format!("lml_{name}"), tm.lml);
        m.insert(format!("signal_variance_{name}"), kernel.signal_variance() * scale * scale);
        m.insert(format!("noise_variance_{name}"), kernel.noise_variance() * scale * scale);
        m.insert(format!("length_scale_{name}"), kernel.length_scale());
        if kind == KernelKind::SeArdNoise {
            for (f, a) in features.iter().zip(&kernel.theta[1..1 + d]) {
                m.insert(format!("alpha_{f}_{name}"), a.exp());
            }
        }
        m.insert(format!("evaluations_{name}"), rep.evaluations as f64);
        m.insert(format!("jitter_{name}"), post.jitter);
        outputs.push(tm);
    }
    let model = GprModel {
        features: features.to_vec(),
        targets: p.targets.clone(),
        standardizer: st,
        x_train: xs,
        outputs,
        groups: Vec::new(),
    };
    Ok((model, m))
}

/// RMSE and mean negative log predictive density of Gaussian predictions.
pub(crate) fn rmse_nlpd(pred: &[(f64, f64)], y: &[f64]) -> (f64, f64) {
    let n = y.len().max(1) as f64;
    let mut se = 0.0;
    let mut nl = 0.0;
    for ((m, v), y) in pred.iter().zip(y) {
        let v = v.max(1e-300);
        se += (y - m) * (y - m);
        nl += 0.5 * (2.0 * std::f64::consts::PI * v).ln() + (y - m) * (y - m) / (2.0 * v);
    }
    ((se / n).sqrt(), nl / n)
}

/// Ordinary least squares with intercept; predictive variance σ²(1 + aᵀ(AᵀA)⁻¹a).
pub(crate) struct LinearBaseline {
    l: Mat<f64>,
    beta: Vec<f64>,
    sigma2: f64,
}

impl LinearBaseline {
    pub fn fit(x: &[Vec<f64>], y: &[f64]) -> anyhow::Result<Self> {
        let n = x.len();
        let p = x.first().map(|r| r.len()).unwrap_or(0) + 1;
        let row = |i: usize| std::iter::once(1.0).chain(x[i].iter().copied()).collect::<Vec<f64>>();
        let mut ata = Mat::<f64>::zeros(p, p);
        let mut aty = vec![0.0; p];
        for i in 0..n {
            let a = row(i);
            for c in 0..p {
                aty[c] += a[c] * y[i];
                for r in 0..p {
                    ata[(r, c)] += a[r] * a[c];
                }
            }
        }
        // A tiny ridge keeps collinear or constant features solvable.
        let tr = (0..p).map(|i| ata[(i, i)]).sum::<f64>() / p as f64;
        for i in 0..p {
            ata[(i, i)] += 1e-10 * tr.max(1.0);
        }
        chol_in_place(&mut ata, "least-squares normal equations")?;
        let mut beta = aty;
        solve_lower(&ata, &mut beta);
        solve_lower_t(&ata, &mut beta);
        let rss: f64 = (0..n).map(|i| (y[i] - dot(&row(i), &beta)).powi(2)).sum();
        let dof = n.saturating_sub(p).max(1) as f64;
        Ok(LinearBaseline { l: ata, beta, sigma2: (rss / dof).max(1e-300) })
    }

    pub fn predict(&self, z: &[f64]) -> (f64, f64) {
        let a: Vec<f64> = std::iter::once(1.0).chain(z.iter().copied()).collect();
        let mut v = a.clone();
        solve_lower(&self.l, &mut v);
        (dot(&a, &self.beta), self.sigma2 * (1.0 + dot(&v, &v)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_baseline_recovers_a_plane() {
        let x: Vec<Vec<f64>> = (0..20).map(|i| vec![i as f64, (i * i % 7) as f64]).collect();
        let y: Vec<f64> = x
            .iter()
            .map(|r| 1.5 + 2.0 * r[0] - 0.5 * r[1] + if r[0] as usize % 2 == 0 { 0.01 } else { -0.01 })
            .collect();
        let lin = LinearBaseline::fit(&x, &y).unwrap();
        let (m, v) = lin.predict(&[3.0, 2.0]);
        assert!((m - (1.5 + 6.0 - 1.0)).abs() < 0.02, "{m}");
        assert!(v > 0.0 && v < 1e-3);
        let (rmse, _) = rmse_nlpd(&[(1.0, 1.0), (3.0, 1.0)], &[2.0, 2.0]);
        assert!((rmse - 1.0).abs() < 1e-15);
    }
}
