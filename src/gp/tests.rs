//! Cross-module checks: scikit-learn agreement, thread-count independence,
//! separable data, model round trips.

use super::*;
use crate::gp::kernel::tests::random_inputs;

fn labels(x: &Inputs) -> Vec<f64> {
    (0..x.n).map(|i| if (2.0 * x.row(i)[0]).sin() + 0.6 * x.row(i)[1] > 0.0 { 1.0 } else { -1.0 }).collect()
}

#[test]
fn results_do_not_depend_on_thread_count() {
    let x = random_inputs(150, 4, 21);
    let y = labels(&x);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut out = Vec::new();
            for method in [Method::Laplace, Method::Ep] {
                let mut cfg =
                    GpcConfig::new(method, Likelihood::Probit, Kernel::new(KernelKind::SeIso, 4, 1.0, 1.0, 0.0));
                cfg.opt.max_iterations = 5;
                let fit = fit_gpc(&x, &y, &cfg).unwrap();
                out.push(fit.lml.to_bits());
                out.extend(fit.kernel.theta.iter().map(|t| t.to_bits()));
                out.extend(fit.beta.iter().map(|t| t.to_bits()));
            }
            let k = Kernel::new(KernelKind::SeArdNoise, 4, 1.0, 1.0, 0.1);
            let yr: Vec<f64> = (0..x.n).map(|i| x.row(i)[0] - x.row(i)[2]).collect();
            let (p, g) = regression::gpr_lml(&k, &x, &yr, true).unwrap();
            out.push(p.lml.to_bits());
            out.extend(g.unwrap().iter().map(|t| t.to_bits()));
            out
        })
    };
    assert_eq!(run(1), run(2));
}

#[test]
fn separable_data_ends_at_a_bound_without_nan() {
    // Two well-separated clusters: EP's signal variance wants to grow without limit.
    let n = 40;
    let data: Vec<f64> = (0..n)
        .flat_map(|i| {
            let s = if i < n / 2 { -3.0 } else { 3.0 };
            [s + 0.01 * i as f64, 0.02 * (i % 7) as f64]
        })
        .collect();
    let x = Inputs { n, d: 2, data };
    let y: Vec<f64> = (0..n).map(|i| if i < n / 2 { -1.0 } else { 1.0 }).collect();
    for method in [Method::Ep, Method::Laplace] {
        let cfg = GpcConfig::new(method, Likelihood::Probit, Kernel::new(KernelKind::SeIso, 2, 1.0, 1.0, 0.0));
        let fit = fit_gpc(&x, &y, &cfg).unwrap();
        assert!(fit.lml.is_finite() && fit.kernel.theta.iter().all(|t| t.is_finite()), "{method:?}");
        let (_, hi) = cfg.bounds.for_kernel(&cfg.kernel, 2);
        assert!(fit.kernel.theta.iter().zip(&hi).all(|(t, h)| t <= h), "{method:?}: within bounds");
        eprintln!(
            "separable {method:?}: sf² {:.3e}, ℓ {:.3}, lml {:.4}, stop {:?}",
            fit.kernel.signal_variance(),
            fit.kernel.length_scale(),
            fit.lml,
            fit.report.stop
        );
        assert!(fit.lml > -10.0, "{method:?}: lml {} (chance is 40 ln ½ ≈ −27.7)", fit.lml);
        if method == Method::Ep {
            // EP's LML keeps rising with sf² here: the fit must end at the bound itself.
            assert!(
                (fit.kernel.theta[1] - hi[1]).abs() < 1e-9,
                "EP sf² {} not at its bound",
                fit.kernel.signal_variance()
            );
        }
    }
}

#[test]
fn logit_with_ep_is_rejected() {
    let x = random_inputs(10, 2, 1);
    let y = labels(&x);
    let cfg = GpcConfig::new(Method::Ep, Likelihood::Logit, Kernel::new(KernelKind::SeIso, 2, 1.0, 1.0, 0.0));
    let e = fit_gpc(&x, &y, &cfg).unwrap_err();
    assert!(e.to_string().contains("probit"), "{e}");
}

#[test]
fn gpc_model_round_trip_predicts_the_same() {
    let raw: Vec<Vec<f64>> =
        (0..50).map(|i| vec![(i as f64 * 0.37).sin() * 5.0 + 10.0, (i as f64 * 0.11).cos()]).collect();
    let y: Vec<f64> = raw.iter().map(|r| if r[0] > 10.0 { 1.0 } else { -1.0 }).collect();
    let st = Standardizer::fit(&raw);
    let x = st.apply_all(&raw);
    for (method, lik) in [(Method::Laplace, Likelihood::Logit), (Method::Ep, Likelihood::Probit)] {
        let mut cfg = GpcConfig::new(method, lik, Kernel::new(KernelKind::SeArd, 2, 1.0, 1.0, 0.0));
        cfg.opt.max_iterations = 10;
        let fit = fit_gpc(&x, &y, &cfg).unwrap();
        let m = GpcModel::from_fit("lab", method, lik, vec!["a".into(), "b".into()], st.clone(), x.clone(), &fit);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.json");
        m.save(&path).unwrap();
        let back = GpcModel::load(&path).unwrap();
        let test = vec![vec![12.0, 0.3], vec![8.0, -0.5], vec![10.1, 0.0]];
        let (p1, p2) = (m.predict_proba(&test), back.predict_proba(&test));
        for (a, b) in p1.iter().zip(&p2) {
            assert!((a - b).abs() < 1e-10, "{method:?}");
        }
        assert!(p1[0] > 0.5 && p1[1] < 0.5);
        // Many rows at once (batched solves over blocks, the last one partial)
        // give bit for bit what one row at a time gives.
        let all = m.predict_latent(&raw);
        for (i, row) in raw.iter().enumerate() {
            assert_eq!(m.predict_latent(std::slice::from_ref(row))[0], all[i], "{method:?} row {i}");
        }
        // Training accuracy on this easy problem.
        let pt = m.predict_proba(&raw);
        let acc = pt.iter().zip(&y).filter(|(p, y)| (**p > 0.5) == (**y > 0.0)).count();
        assert!(acc >= 48, "{method:?}: {acc}/50");
    }
}

#[test]
fn gpr_model_round_trip_and_noise_in_variance() {
    let raw: Vec<Vec<f64>> = (0..40).map(|i| vec![i as f64 * 0.1, (i as f64).sqrt()]).collect();
    let ya: Vec<f64> = raw.iter().map(|r| 3.0 * r[0].sin() + 100.0).collect();
    let st = Standardizer::fit(&raw);
    let x = st.apply_all(&raw);
    let (mean, sd) = (100.0, 2.0);
    let yn: Vec<f64> = ya.iter().map(|v| (v - mean) / sd).collect();
    let k0 = Kernel::new(KernelKind::SeArdNoise, 2, 1.0, 1.0, 0.01);
    let (k, post, _) = regression::fit_gpr(&x, &yn, &k0, true, 0, 1, &HyperBounds::default()).unwrap();
    let t = GprTargetModel::new("ya", k.clone(), &post, mean, sd, 40);
    let m = GprModel {
        features: vec!["a".into(), "b".into()],
        targets: vec!["ya".into()],
        standardizer: st,
        x_train: x,
        outputs: vec![t],
        groups: Vec::new(),
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("g.json");
    m.save(&path).unwrap();
    let back = GprModel::load(&path).unwrap();
    let p = back.predict(&raw[5]);
    assert!((p[0].0 - ya[5]).abs() < 0.1, "{p:?} vs {}", ya[5]);
    assert!(p[0].1 >= sd * sd * k.noise_variance(), "variance includes noise");
}

// scikit-learn 1.9.1, numpy 2.4.6; labels ++-+--++-+++--+++---+--+
// (length_scale, signal_variance, lml, dlml/dln_ell, dlml/dln_sf2, [p(+1) at 3 test points], [latent mean there])
const SKLEARN_REFERENCE: [(f64, f64, f64, f64, f64, [f64; 3], [f64; 3]); 3] = [
    (
        1.0,
        1.0,
        -17.31561645198542,
        -0.8980088639246308,
        -0.44554856679243277,
        [0.5067563706965252, 0.4986409544153938, 0.5936155829931238],
        [0.029538541911307892, -0.006220821555531128, 0.4154483391664059],
    ),
    (
        0.6,
        4.0,
        -17.663693665302645,
        -0.374967498154678,
        -0.8204268842645808,
        [0.5015418137186858, 0.5266983905650164, 0.7050267669979462],
        [0.007952058781215576, 0.15484742487502146, 1.1017301609480872],
    ),
    (
        2.5,
        0.5,
        -17.19417695643815,
        0.004325738385133547,
        -0.3580451047669296,
        [0.5108268450728559, 0.5022495533301488, 0.5664734903042756],
        [0.04500269848920306, 0.009541486655797113, 0.27938651685154703],
    ),
];

/// The data of `tools/sklearn_reference.py`: exact binary fractions, labels as printed there.
fn sklearn_data() -> (Inputs, Vec<f64>) {
    let n = 24;
    let data: Vec<f64> = (0..n)
        .flat_map(|i| [((i * 37) % 23) as f64 / 23.0 * 4.0 - 2.0, ((i * 11) % 17) as f64 / 17.0 * 2.0 - 1.0])
        .collect();
    let y = "++-+--++-+++--+++---+--+".chars().map(|c| if c == '+' { 1.0 } else { -1.0 }).collect();
    (Inputs { n, d: 2, data }, y)
}

#[test]
fn laplace_logit_agrees_with_scikit_learn() {
    let (x, y) = sklearn_data();
    let xt = [[0.3, -0.2], [1.7, 0.9], [-1.2, 0.4]];
    for (ell, sf2, lml, g_ell, g_sf2, probs, means) in SKLEARN_REFERENCE {
        let kern = Kernel::new(KernelKind::SeIso, 2, ell, sf2, 0.0);
        let k = kern.gram(&x);
        let p = laplace::laplace_mode(&k, &y, Likelihood::Logit, None, laplace::NewtonOptions::default()).unwrap();
        assert!((p.lml - lml).abs() < 1e-8, "ℓ={ell} sf²={sf2}: lml {} vs sklearn {lml}", p.lml);
        let g = laplace::laplace_gradient(&kern, &x, &k, &p);
        assert!(
            (g[0] - g_ell).abs() < 1e-7 && (g[1] - g_sf2).abs() < 1e-7,
            "gradient {g:?} vs sklearn ({g_ell}, {g_sf2})"
        );
        for (t, row) in xt.iter().enumerate() {
            let ks = kern.cross(&x, row);
            let (m, v) = laplace::laplace_predict_latent(&ks, kern.prior_variance(), &p.dlogp, &p.sqrt_w, &p.l);
            assert!((m - means[t]).abs() < 1e-8, "latent mean {m} vs {}", means[t]);
            // sklearn integrates the logistic with a 5-term erf expansion; ours is
            // quadrature accurate to ~1e-12, so agreement is to the expansion's accuracy.
            let pr = Likelihood::Logit.predictive_probability(m, v);
            assert!((pr - probs[t]).abs() < 1e-4, "p {pr} vs sklearn {}", probs[t]);
        }
    }
}

#[test]
fn reused_buffers_give_the_same_bits_whatever_they_held() {
    use crate::gp::linalg::Scratch;
    use faer::Mat;
    let x = random_inputs(150, 3, 23); // n > 128: several row blocks in L⁻ᵀL⁻¹
    let y = labels(&x);
    let n = x.n;
    let junk = || Mat::<f64>::from_fn(n, n, |i, j| ((i * 31 + j * 7) % 13) as f64 - 6.5);
    let dirty = || Scratch {
        factor: Some(junk()),
        gram: Some(junk()),
        l_inv: Some(junk()),
        inverse: Some(junk()),
        sq_dist: None,
    };
    let bits = |v: &[f64]| v.iter().map(|t| t.to_bits()).collect::<Vec<_>>();
    let kern = Kernel::new(KernelKind::SeArd, 3, 0.9, 4.0, 0.0);
    let k = kern.gram(&x);
    let mbits = |m: &Mat<f64>| (0..n).flat_map(|j| bits(m.col_as_slice(j))).collect::<Vec<_>>();
    assert_eq!(mbits(&kern.gram_in(&x, Some(junk()))), mbits(&k));
    // Laplace gradient and mode sensitivities.
    let p = laplace::laplace_mode(&k, &y, Likelihood::Logit, None, laplace::NewtonOptions::default()).unwrap();
    let (g0, da0) = laplace::laplace_gradient_and_sensitivity(&kern, &x, &k, &p);
    let (g1, da1) = laplace::laplace_gradient_and_sensitivity_in(&kern, &x, &k, &p, &mut dirty());
    assert_eq!(bits(&g0), bits(&g1));
    assert_eq!(da0, da1);
    // EP sites, log Z and gradient, with junk L and L⁻¹ buffers and a junk R buffer.
    let e0 = ep::ep_fit(&k, &y, None, ep::EpOptions::default()).unwrap();
    let e1 = ep::ep_fit_in(&k, &y, None, ep::EpOptions::default(), (Some(junk()), Some(junk()))).unwrap();
    assert_eq!(e0.log_z.to_bits(), e1.log_z.to_bits());
    assert_eq!((bits(&e0.tau), bits(&e0.nu), mbits(&e0.l)), (bits(&e1.tau), bits(&e1.nu), mbits(&e1.l)));
    let eg0 = ep::ep_gradient(&kern, &x, &k, &e0);
    let eg1 = ep::ep_gradient_in(&kern, &x, &k, &e1, &mut dirty());
    assert_eq!(bits(&eg0), bits(&eg1));
    // A warm start (accepted: the converged sites) factors into the junk buffers.
    let w0 = ep::ep_fit(&k, &y, Some((&e0.tau, &e0.nu)), ep::EpOptions::default()).unwrap();
    let w1 =
        ep::ep_fit_in(&k, &y, Some((&e0.tau, &e0.nu)), ep::EpOptions::default(), (Some(junk()), Some(junk()))).unwrap();
    assert_eq!((w0.log_z.to_bits(), bits(&w0.b), mbits(&w0.l)), (w1.log_z.to_bits(), bits(&w1.b), mbits(&w1.l)));
}
