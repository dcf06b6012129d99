//! GP classification with hyperparameter optimisation, n = 1000, d = 19, on a
//! seeded synthetic table that `tools/sklearn_bench.py` rebuilds bit for bit
//! (a 64-bit LCG, identical integer arithmetic in both languages), so the
//! timings and log marginal likelihoods compare like with like.
//!
//! `cargo bench --bench gp` runs Laplace (logit, as scikit-learn) and EP
//! (probit). `GP_BENCH_REPORT=1` also prints one fit's LML, evaluations and
//! time per method and the GFLOP/s of one n = 1000 Cholesky;
//! `GP_BENCH_LARGE=1` additionally times one n = 7000 fit;
//! `GP_BENCH_ONLY_REPORT=1` skips the criterion measurements;
//! `GP_BENCH_PROFILE=1` times the pieces of one evaluation (Gram matrix,
//! Newton mode, gradient parts, EP sweeps, bare Cholesky by parallelism).

use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use faer::Mat;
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

/// The fit `gpc_train` makes by default: ℓ starts at √d (`gp::default_length_scale`), sf² at 1.
/// `GP_BENCH_L0` overrides the start of ℓ (the bench measured ℓ₀ = 1 before).
fn config(method: Method, d: usize) -> GpcConfig {
    let lik = if method == Method::Ep { Likelihood::Probit } else { Likelihood::Logit };
    let l0 =
        std::env::var("GP_BENCH_L0").ok().and_then(|v| v.parse().ok()).unwrap_or(gaitlab::gp::default_length_scale(d));
    GpcConfig::new(method, lik, Kernel::new(KernelKind::SeIso, d, l0, 1.0, 0.0))
}

/// CPU seconds used by this process so far (all threads): on a shared,
/// oversubscribed machine a steadier measure of work than wall time.
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

fn report(x: &Inputs, y: &[f64]) {
    for method in [Method::Laplace, Method::Ep] {
        let t0 = Instant::now();
        let c0 = cpu_seconds();
        let fit = fit_gpc(x, y, &config(method, x.d)).expect("bench fit");
        eprintln!(
            "report n={} {:?}: {:.3} s (cpu {:.3} s), lml {:.6}, ℓ {:.6}, sf² {:.6}, evaluations {}, inner {}, stop {}",
            x.n,
            method,
            t0.elapsed().as_secs_f64(),
            cpu_seconds() - c0,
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
    let t0 = cpu_seconds();
    for _ in 0..reps {
        let mut a = k.clone();
        for i in 0..x.n {
            a[(i, i)] += 1.0;
        }
        linalg::chol_in_place(&mut a, "bench").expect("spd");
    }
    let secs = (cpu_seconds() - t0) / reps as f64;
    let flops = (x.n as f64).powi(3) / 3.0;
    eprintln!(
        "report cholesky n={}: {:.3e} flop, {:.2} ms cpu (incl. copy), {:.2} GFLOP/s",
        x.n,
        flops,
        secs * 1e3,
        flops / secs / 1e9
    );
}

/// Least CPU seconds (process-wide, see [`cpu_seconds`]) of `reps` runs of `f`.
fn time<R>(reps: usize, mut f: impl FnMut() -> R) -> f64 {
    (0..reps)
        .map(|_| {
            let t0 = cpu_seconds();
            std::hint::black_box(f());
            cpu_seconds() - t0
        })
        .fold(f64::INFINITY, f64::min)
}

/// The pieces of one marginal-likelihood evaluation near the optimum: what
/// each costs (least CPU time of a few runs; run with RAYON_NUM_THREADS=1), and how many inner iterations a warm start from a slightly
/// different θ (as between two optimiser steps) needs.
fn profile(x: &Inputs, y: &[f64]) {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt;
    use faer::Par;
    use gaitlab::gp::{ep, laplace};
    let n = x.n;
    let ms = |s: f64| s * 1e3;
    // Near the n = 1000 Laplace optimum (ℓ ≈ 8.1, sf² ≈ 296) and a step away from it.
    let kern = Kernel::new(KernelKind::SeIso, x.d, 8.1, 296.0, 0.0);
    let mut kern2 = kern.clone();
    kern2.theta[0] += 0.05;
    kern2.theta[1] -= 0.08;
    let reps = 5;
    let k = kern.gram(x);
    let k2 = kern2.gram(x);
    eprintln!("profile n={n}: gram {:.2} ms", ms(time(reps, || kern.gram(x))));
    // Bare Cholesky of B = I + W½KW½ (W = ¼ I), by parallelism, without copies in the timing.
    let sw = vec![0.5; n];
    let b = linalg::b_matrix(&k, &sw, 0.0);
    let flops = (n as f64).powi(3) / 3.0;
    for (name, par) in [("seq", Par::Seq), ("rayon", Par::rayon(0))] {
        let mut a = b.clone();
        let mut mem = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(n, par, Default::default()));
        let mut s = f64::INFINITY;
        for _ in 0..reps {
            a.copy_from(&b);
            let t0 = cpu_seconds();
            llt::factor::cholesky_in_place(
                a.as_mut(),
                Default::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .expect("spd");
            s = s.min(cpu_seconds() - t0);
        }
        eprintln!("profile n={n}: bare faer cholesky par={name}: {:.2} ms, {:.1} GFLOP/s", ms(s), flops / s / 1e9);
    }
    let s = time(reps, || {
        let mut a = linalg::b_matrix(&k, &sw, 0.0);
        linalg::chol_in_place(&mut a, "profile").expect("spd");
        a
    });
    eprintln!("profile n={n}: b_matrix + chol_in_place: {:.2} ms, {:.1} GFLOP/s", ms(s), flops / s / 1e9);
    let mut l = b.clone();
    linalg::chol_in_place(&mut l, "profile").expect("spd");
    eprintln!("profile n={n}: inverse_from_chol {:.2} ms", ms(time(reps, || linalg::inverse_from_chol(&l))));
    let mut li = Mat::<f64>::zeros(n, n);
    faer::linalg::triangular_inverse::invert_lower_triangular(li.as_mut(), l.as_ref(), Par::Seq);
    eprintln!(
        "profile n={n}: faer invert_lower_triangular {:.2} ms, L⁻ᵀL⁻¹ by row-block updates {:.2} ms, inverse_from_chol_fast {:.2} ms",
        ms(time(reps, || faer::linalg::triangular_inverse::invert_lower_triangular(li.as_mut(), l.as_ref(), linalg::par()))),
        ms(time(reps, || linalg::inverse_from_chol_inverse(&li))),
        ms(time(reps, || linalg::inverse_from_chol_fast(&l)))
    );
    let v = vec![0.1; n];
    eprintln!("profile n={n}: mat_t_vec {:.3} ms", ms(time(reps, || linalg::mat_t_vec(k.as_ref(), &v))));
    let b2 = Mat::<f64>::from_fn(n, 2, |i, j| ((i + j) as f64).sin());
    eprintln!(
        "profile n={n}: sym_lower_mul n × 2 {:.3} ms",
        ms(time(reps, || linalg::sym_lower_mul(k.as_ref(), b2.as_ref())))
    );
    // Laplace.
    let opts = laplace::NewtonOptions::default();
    let lik = Likelihood::Logit;
    let cold = laplace::laplace_mode(&k, y, lik, None, opts).expect("mode");
    let t_cold = time(reps, || laplace::laplace_mode(&k, y, lik, None, opts).expect("mode"));
    let warm_from = laplace::laplace_mode(&k2, y, lik, None, opts).expect("mode");
    let warm = laplace::laplace_mode(&k, y, lik, Some(&warm_from.a), opts).expect("mode");
    let t_warm = time(reps, || laplace::laplace_mode(&k, y, lik, Some(&warm_from.a), opts).expect("mode"));
    eprintln!(
        "profile n={n}: laplace_mode cold {:.2} ms ({} Newton), warm {:.2} ms ({} Newton), lml {:.9}",
        ms(t_cold),
        cold.newton_iterations,
        ms(t_warm),
        warm.newton_iterations,
        warm.lml
    );
    // The same warm solve with preconditioned conjugate-gradient Newton steps
    // (the neighbouring θ's factor as the first preconditioner).
    let inexact = laplace::NewtonOptions { inexact_min_n: 1, ..opts };
    let wi = laplace::laplace_mode_in(&k, y, lik, &[&warm_from.a], inexact, Some(warm_from.l.clone())).expect("mode");
    let t_wi = time(reps, || {
        laplace::laplace_mode_in(&k, y, lik, &[&warm_from.a], inexact, Some(warm_from.l.clone())).expect("mode")
    });
    eprintln!(
        "profile n={n}: laplace_mode warm, CG steps: {:.2} ms ({} Newton, {} factorisations; exact: {}), lml {:.9}",
        ms(t_wi),
        wi.newton_iterations,
        wi.factorisations,
        warm.factorisations,
        wi.lml
    );
    let r = linalg::inverse_from_chol(&cold.l);
    eprintln!(
        "profile n={n}: laplace_gradient {:.2} ms (of it contract {:.2} ms)",
        ms({
            // One scratch for all repetitions, as a fit reuses its buffers.
            let mut scratch = linalg::Scratch::default();
            time(reps, || laplace::laplace_gradient_and_sensitivity_in(&kern, x, &k, &cold, &mut scratch))
        }),
        ms(time(reps, || kern.contract_with_gram(
            x,
            Some(k.as_ref()),
            Some(r.as_ref()),
            &[&cold.a, &cold.dlogp],
            None
        )))
    );
    // EP.
    let eo = ep::EpOptions { site_tol: 1e-6, ..Default::default() };
    let e_cold = ep::ep_fit(&k, y, None, eo).expect("ep");
    let t_ecold = time(3, || ep::ep_fit(&k, y, None, eo).expect("ep"));
    let e_from = ep::ep_fit(&k2, y, None, eo).expect("ep");
    let e_warm = ep::ep_fit(&k, y, Some((&e_from.tau, &e_from.nu)), eo).expect("ep");
    let t_ewarm = time(reps, || ep::ep_fit(&k, y, Some((&e_from.tau, &e_from.nu)), eo).expect("ep"));
    eprintln!(
        "profile n={n}: ep_fit cold {:.2} ms ({} sweeps), warm {:.2} ms ({} sweeps), log Z {:.9}",
        ms(t_ecold),
        e_cold.sweeps,
        ms(t_ewarm),
        e_warm.sweeps,
        e_warm.log_z
    );
    eprintln!("profile n={n}: ep_gradient {:.2} ms", ms(time(reps, || ep::ep_gradient(&kern, x, &k, &e_cold))));
}

fn bench(c: &mut Criterion) {
    let (x, y) = bench_table(1000, 19);
    if std::env::var_os("GP_BENCH_PROFILE").is_some() {
        profile(&x, &y);
    }
    if std::env::var_os("GP_BENCH_REPORT").is_some() {
        report(&x, &y);
    }
    if std::env::var_os("GP_BENCH_LARGE").is_some() {
        let (xl, yl) = bench_table(7000, 19);
        for method in [Method::Laplace, Method::Ep] {
            let mut cfg = config(method, 19);
            cfg.opt.max_iterations = 1;
            let t0 = Instant::now();
            let c0 = cpu_seconds();
            let fit = fit_gpc(&xl, &yl, &cfg).expect("large fit");
            eprintln!(
                "report n=7000 {:?}: {:.1} s (cpu {:.1} s) for {} evaluations (1 L-BFGS iteration), inner {}, lml {:.4}",
                method,
                t0.elapsed().as_secs_f64(),
                cpu_seconds() - c0,
                fit.report.evaluations,
                fit.inner_iterations,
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
