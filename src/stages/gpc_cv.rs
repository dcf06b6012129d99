//! `gpc_cv`: k-fold cross-validation of the `gpc_train` classifier.
//!
//! Folds are stratified by the label: rows of each class are shuffled with
//! `derive_seed(pipeline seed, "gpc_cv:<seed>")` and dealt round-robin, so
//! every fold has both classes whenever each class has at least `folds` rows.
//! Each fold fits a fresh model (same parameters, hyperparameter search
//! included) on the other folds and scores it on its own rows.

use std::time::Instant;

use anyhow::{bail, Context};
use rand::seq::SliceRandom;
use rand::SeedableRng;

use super::gpc_train::{check_common, feature_rows, fit_classifier, labels, resolve_features, scores, GpcParams};
use super::{InputDecl, Metrics, OutputDecl, Stage, StageCtx};
use crate::data::{self, Table};
use crate::seed::derive_seed;

crate::stage_params! {
    pub struct GpcCvParams {
        ..classifier: GpcParams;
        /// Number of folds (≥ 2).
        folds: usize = 5, unit "";
        /// Seed of the fold assignment, mixed with the pipeline seed.
        seed: u64 = 0, unit "";
    }
}

/// Stratified fold index per row.
pub(crate) fn stratified_folds(y: &[f64], folds: usize, seed: u64) -> Vec<usize> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut fold = vec![0; y.len()];
    let mut next = 0;
    for class in [1.0, -1.0] {
        let mut idx: Vec<usize> = (0..y.len()).filter(|&i| (y[i] > 0.0) == (class > 0.0)).collect();
        idx.shuffle(&mut rng);
        for i in idx {
            fold[i] = next % folds;
            next += 1;
        }
    }
    fold
}

pub struct GpcCv;

impl Stage for GpcCv {
    const KIND: &'static str = "gpc_cv";
    // v9: as gpc_train v8.
    const VERSION: u32 = 9;
    const DOC: &'static str =
        "k-fold cross-validation of the GP classifier: per-fold table, mean/std accuracy, bits, LML";
    type Params = GpcCvParams;
    fn inputs() -> Vec<InputDecl> {
        vec![InputDecl::one("train", "the table to cross-validate")]
    }
    fn outputs(_: &GpcCvParams) -> Vec<OutputDecl> {
        vec![OutputDecl::dataset(
            "folds",
            "folds.parquet",
            "fold, train_rows, test_rows, lml, accuracy, info_bits, brier, length_scale, signal_variance, evaluations",
        )]
    }
    fn check(p: &GpcCvParams) -> Result<(), super::params::ParamError> {
        if p.folds < 2 {
            return Err(super::params::ParamError {
                key: Some("folds".into()),
                message: format!("invalid value {} for parameter `folds`: expected at least 2", p.folds),
            });
        }
        check_common(&p.classifier)
    }
    fn run(p: &GpcCvParams, ctx: &StageCtx) -> anyhow::Result<Metrics> {
        let tp = &p.classifier;
        let path = ctx.input("train")?;
        let df = data::read_table(path)?;
        let features = resolve_features(&df, path, tp)?;
        let x = feature_rows(&df, path, &features)?;
        let y = labels(&df, path, &tp.label)?;
        if x.len() < p.folds {
            bail!("{}: {} rows cannot make {} folds", path.display(), x.len(), p.folds);
        }
        let fold = stratified_folds(&y, p.folds, derive_seed(ctx.seed, &format!("gpc_cv:{}", p.seed)));
        let pb = ctx.progress(p.folds as u64, "folds");
        let mut cols: [Vec<f64>; 10] = Default::default();
        for k in 0..p.folds {
            let (mut xtr, mut ytr, mut xte, mut yte) = (vec![], vec![], vec![], vec![]);
            for i in 0..x.len() {
                if fold[i] == k {
                    xte.push(x[i].clone());
                    yte.push(y[i]);
                } else {
                    xtr.push(x[i].clone());
                    ytr.push(y[i]);
                }
            }
            if let Some(cap) = tp.max_train.filter(|&c| c < xtr.len()) {
                // A seeded random subset of the fold's training rows, as `gpc_train` takes.
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(derive_seed(
                    ctx.stream_seed("gpc_cv:max_train"),
                    &format!("fold{k}"),
                ));
                let mut keep = rand::seq::index::sample(&mut rng, xtr.len(), cap).into_vec();
                keep.sort_unstable();
                xtr = keep.iter().map(|&i| xtr[i].clone()).collect();
                ytr = keep.iter().map(|&i| ytr[i]).collect();
            }
            let t0 = Instant::now();
            let seed = derive_seed(ctx.stream_seed("gpc_restarts"), &format!("fold{k}"));
            let (model, fit) = fit_classifier(tp, &features, &xtr, &ytr, seed)
                .with_context(|| format!("fold {k} of {}", path.display()))?;
            let secs = t0.elapsed().as_secs_f64();
            let s = scores(&model.predict_proba(&xte), &yte);
            let row = [
                xtr.len() as f64,
                xte.len() as f64,
                fit.lml,
                s.accuracy,
                s.info_bits,
                s.brier,
                fit.kernel.length_scale(),
                fit.kernel.signal_variance(),
                fit.report.evaluations as f64,
                secs,
            ];
            for (c, v) in cols.iter_mut().zip(row) {
                c.push(v);
            }
            pb.inc(1);
        }
        pb.finish_and_clear();
        use crate::report::stats::mean_std;
        let mean = |v: &[f64]| mean_std(v).0;
        let std = |v: &[f64]| mean_std(v).1;
        let metrics = Metrics::from([
            ("cv_accuracy_mean".into(), mean(&cols[3])),
            ("cv_accuracy_std".into(), std(&cols[3])),
            ("cv_info_bits_mean".into(), mean(&cols[4])),
            ("cv_brier_mean".into(), mean(&cols[5])),
            ("cv_lml_mean".into(), mean(&cols[2])),
            // Wall-clock time stays out of the table, whose bytes must not change between equal reruns.
            ("fit_seconds".into(), cols[9].iter().sum()),
        ]);
        let [tr, te, lml, acc, bits, brier, ell, sf2, ev, _secs] = cols;
        let t = Table::new()
            .i64("fold", "", (0..p.folds as i64).collect())
            .i64("train_rows", "rows", tr.iter().map(|v| *v as i64).collect())
            .i64("test_rows", "rows", te.iter().map(|v| *v as i64).collect())
            .f64("lml", "nat", lml)
            .f64("accuracy", "1", acc)
            .f64("info_bits", "bit", bits)
            .f64("brier", "1", brier)
            .f64("length_scale", "standardised input units", ell)
            .f64("signal_variance", "1", sf2)
            .i64("evaluations", "", ev.iter().map(|v| *v as i64).collect());
        data::write_parquet(ctx.output("folds")?, &t, &ctx.file_meta())?;
        Ok(metrics)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn folds_are_stratified_and_cover_every_row() {
        let y: Vec<f64> = (0..23).map(|i| if i % 3 == 0 { 1.0 } else { -1.0 }).collect();
        let f = stratified_folds(&y, 4, 7);
        for k in 0..4 {
            let pos = (0..23).filter(|&i| f[i] == k && y[i] > 0.0).count();
            assert!(pos == 2, "fold {k}: {pos} positives");
        }
        assert_eq!(f, stratified_folds(&y, 4, 7));
    }
}
