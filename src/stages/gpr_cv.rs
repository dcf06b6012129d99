//! `gpr_cv`: k-fold cross-validation of `gpr_train` (same parameters), with
//! the least-squares baseline scored on the same folds.
//!
//! Rows are shuffled with `derive_seed(pipeline seed, "gpr_cv:<seed>")` and
//! dealt round-robin into folds.

use anyhow::{bail, Context};
use rand::seq::SliceRandom;
use rand::SeedableRng;

use super::gpr_train::{
    check_gpr, fit_regressor, read_regression_data, rmse_nlpd, GprParams, LinearBaseline, TrainingData,
};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::seed::derive_seed;

crate::stage_params! {
    pub struct GprCvParams {
        ..regressor: GprParams;
        /// Number of folds (≥ 2). The fold assignment is seeded by `seed` too.
        folds: usize = 5, unit "";
    }
}

pub struct GprCv;

impl Stage for GprCv {
    const KIND: &'static str = "gpr_cv";
    const VERSION: u32 = 2;
    const DOC: &'static str =
        "k-fold cross-validation of GP regression vs least squares: per-fold, per-target RMSE/NLPD/LML";
    type Params = GprCvParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::many("train", "tables to cross-validate, concatenated row-wise")]
    }
    fn outputs(_: &GprCvParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset(
            "folds",
            "folds.parquet",
            "fold, target, train_rows, test_rows, lml, rmse, nlpd, rmse_linear, nlpd_linear",
        )]
    }
    fn check(p: &GprCvParams) -> Result<(), super::params::ParamError> {
        if p.folds < 2 {
            return Err(super::params::ParamError {
                key: Some("folds".into()),
                message: format!("invalid value {} for parameter `folds`: expected at least 2", p.folds),
            });
        }
        if p.regressor.episode_latent {
            return Err(super::params::ParamError {
                key: Some("episode_latent".into()),
                message: "gpr_cv scores rows of unseen folds, whose episodes have no fitted latent: \
                          episode_latent is a gpr_train parameter"
                    .into(),
            });
        }
        check_gpr(&p.regressor)
    }
    fn run(p: &GprCvParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let tp = &p.regressor;
        let TrainingData { features, x, ys, .. } = read_regression_data(ctx.input_list("train"), tp, false)?;
        if x.len() < 2 * p.folds {
            bail!("{} rows cannot make {} folds of at least two rows", x.len(), p.folds);
        }
        let mut idx: Vec<usize> = (0..x.len()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(ctx.seed, &format!("gpr_cv:{}", tp.seed)));
        idx.shuffle(&mut rng);
        let mut fold = vec![0; x.len()];
        for (k, i) in idx.iter().enumerate() {
            fold[*i] = k % p.folds;
        }
        let nt = tp.targets.len();
        let (mut c_fold, mut c_tgt, mut c_tr, mut c_te) = (vec![], vec![], vec![], vec![]);
        let mut c_vals: [Vec<f64>; 5] = Default::default();
        let pb = ctx.progress(p.folds as u64, "folds");
        for k in 0..p.folds {
            let tr: Vec<usize> = (0..x.len()).filter(|&i| fold[i] != k).collect();
            let te: Vec<usize> = (0..x.len()).filter(|&i| fold[i] == k).collect();
            let xtr: Vec<Vec<f64>> = tr.iter().map(|&i| x[i].clone()).collect();
            let xte: Vec<Vec<f64>> = te.iter().map(|&i| x[i].clone()).collect();
            let ytr: Vec<Vec<f64>> = ys.iter().map(|y| tr.iter().map(|&i| y[i]).collect()).collect();
            let seed = derive_seed(ctx.stream_seed("gpr_restarts"), &format!("fold{k}"));
            let (model, m) = fit_regressor(&tp, &features, &xtr, &ytr, seed).with_context(|| format!("fold {k}"))?;
            let preds: Vec<Vec<(f64, f64)>> = xte.iter().map(|z| model.predict(z)).collect();
            for (t, name) in tp.targets.iter().enumerate() {
                let yte: Vec<f64> = te.iter().map(|&i| ys[t][i]).collect();
                let pt: Vec<(f64, f64)> = preds.iter().map(|r| r[t]).collect();
                let (rmse, nlpd) = rmse_nlpd(&pt, &yte);
                let lin = LinearBaseline::fit(&xtr, &ytr[t])?;
                let pl: Vec<(f64, f64)> = xte.iter().map(|z| lin.predict(z)).collect();
                let (rl, nl) = rmse_nlpd(&pl, &yte);
                c_fold.push(k as i64);
                c_tgt.push(name.clone());
                c_tr.push(tr.len() as i64);
                c_te.push(te.len() as i64);
                for (c, v) in c_vals.iter_mut().zip([m[&format!("lml_{name}")], rmse, nlpd, rl, nl]) {
                    c.push(v);
                }
            }
            pb.inc(1);
        }
        pb.finish_and_clear();
        let mut metrics = Metrics::new();
        for (t, name) in tp.targets.iter().enumerate() {
            let pick = |c: &Vec<f64>| (0..p.folds).map(|k| c[k * nt + t]).sum::<f64>() / p.folds as f64;
            metrics.insert(format!("cv_lml_{name}_mean"), pick(&c_vals[0]));
            metrics.insert(format!("cv_rmse_{name}_mean"), pick(&c_vals[1]));
            metrics.insert(format!("cv_nlpd_{name}_mean"), pick(&c_vals[2]));
            metrics.insert(format!("cv_rmse_linear_{name}_mean"), pick(&c_vals[3]));
            metrics.insert(format!("cv_nlpd_linear_{name}_mean"), pick(&c_vals[4]));
        }
        let [lml, rmse, nlpd, rl, nl] = c_vals;
        let t = Table::new()
            .i64("fold", "", c_fold)
            .str("target", c_tgt)
            .i64("train_rows", "rows", c_tr)
            .i64("test_rows", "rows", c_te)
            .f64("lml", "nat", lml)
            .f64("rmse", "", rmse)
            .f64("nlpd", "nat", nlpd)
            .f64("rmse_linear", "", rl)
            .f64("nlpd_linear", "nat", nl);
        data::write_parquet(ctx.output("folds")?, &t, &ctx.file_meta())?;
        Ok(metrics)
    }
}
