//! GP classification with hyperparameter optimisation, n = 1000, d = 19, on a
//! seeded synthetic table that `tools/sklearn_bench.py` rebuilds bit for bit
//! (a 64-bit LCG, identical integer arithmetic in both languages), so the
//! timings and log marginal likelihoods compare like with like.
//!
//! `cargo bench --bench gp` runs Laplace (logit, as scikit-learn) and EP
//! (probit). `GP_BENCH_REPORT=1` also prints one fit's LML, evaluations and
//! time per method and the GFLOP/s of one n = 1000 Cholesky;
//! `GP_BENCH_LARGE=1` additionally times one n = 7000 fit;
//! `GP_BENCH_ONLY_REPORT=1` skips the criterion measurements.

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use gaitlab::gp::{fit_gpc, linalg, GpcConfig, Inputs, Kernel, KernelKind, Likelihood, Method};

/// The bench table: x uniform in [−2, 2]^d from an LCG, y = sign of a
/// nonlinear score with LCG noise.
pub fn bench_table(n: usize, d: usize) -> (Inputs, Vec<f64>) {
    let mut state: u64 = 20081;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut data = Vec::with_capacity(n * d);
    let mut y = Vec::with_capacity(n);
    for _ in 0..n {
        let row: Vec<f64> = (0..d).map(|_| next() * 4.0 - 2.0).collect();
        let noise = next() - 0.5;
        let s = row[0] + 0.8 * row[1] * row[2] - 0.5 * row[3] + 1.5 * noise;
        y.push(if s > 0.0 { 1.0 } else { -1.0 });
        data.extend(row);
    }
    (Inputs { n, d, data }, y)
}

fn config(method: Method, d: usize) -> GpcConfig {
    let lik = if method == Method::Ep { Likelihood::Probit } else { Likelihood::Logit };
    GpcConfig::new(method, lik, Kernel::new(KernelKind::SeIso, d, 1.0, 1.0, 0.0))
}

fn report(x: &Inputs, y: &[f64]) {
    for method in [Method::Laplace, Method::Ep] {
        let t0 = Instant::now();
        let fit = fit_gpc(x, y, &config(method, x.d)).expect("bench fit");
        eprintln!(
            "report n={} {:?}: {:.3} s, lml {:.6}, ℓ {:.4}, sf² {:.4}, evaluations {}, inner {}, stop {}",
            x.n,
            method,
            t0.elapsed().as_secs_f64(),
            fit.lml,
            fit.kernel.length_scale(),
            fit.kernel.signal_variance(),
            fit.report.evaluations,
            fit.inner_iterations,
            fit.report.stop.as_str()
        );
    }
    let kern = Kernel::new(KernelKind::SeIso, x.d, 1.0, 1.0, 0.0);
    let k = kern.gram(x);
    let reps = 20;
    let t0 = Instant::now();
    for _ in 0..reps {
        let mut a = k.clone();
        for i in 0..x.n {
            a[(i, i)] += 1.0;
        }
        linalg::chol_in_place(&mut a, "bench").expect("spd");
    }
    let secs = t0.elapsed().as_secs_f64() / reps as f64;
    let flops = (x.n as f64).powi(3) / 3.0;
    eprintln!(
        "report cholesky n={}: {:.3e} flop, {:.2} ms (incl. copy), {:.2} GFLOP/s",
        x.n,
        flops,
        secs * 1e3,
        flops / secs / 1e9
    );
}

fn bench(c: &mut Criterion) {
    let (x, y) = bench_table(1000, 19);
    if std::env::var_os("GP_BENCH_REPORT").is_some() {
        report(&x, &y);
    }
    if std::env::var_os("GP_BENCH_LARGE").is_some() {
        let (xl, yl) = bench_table(7000, 19);
        for method in [Method::Laplace, Method::Ep] {
            let mut cfg = config(method, 19);
            cfg.opt.max_iterations = 1;
            let t0 = Instant::now();
            let fit = fit_gpc(&xl, &yl, &cfg).expect("large fit");
            eprintln!(
                "report n=7000 {:?}: {:.1} s for {} evaluations (1 L-BFGS iteration), lml {:.4}",
                method,
                t0.elapsed().as_secs_f64(),
                fit.report.evaluations,
                fit.lml
            );
        }
    }
    if std::env::var_os("GP_BENCH_ONLY_REPORT").is_some() {
        return;
    }
    let mut g = c.benchmark_group("gpc_fit_n1000_d19");
    g.sample_size(10);
    g.bench_function("laplace_logit_optimised", |b| {
        b.iter(|| fit_gpc(&x, &y, &config(Method::Laplace, 19)).expect("fit").lml)
    });
    g.bench_function("ep_probit_optimised", |b| b.iter(|| fit_gpc(&x, &y, &config(Method::Ep, 19)).expect("fit").lml));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
