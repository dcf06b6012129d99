//! The actor-critic on a known linear-Gaussian stepping model, where the
//! optimal action is known in closed form: θ' = a θ + b u + c + noise, so
//! u*(θ) = (θ_d − a θ − c) / b puts the next roll on target.

use gaitlab::rl::actor_critic::{state_box, train, AcParams, ModelStarts};
use gaitlab::rl::model::LinearGaussian;
use gaitlab::rl::ngnet::NgNet;
use gaitlab::rl::task::{ModelEnv, Task};
use gaitlab::sim::stepping::SteppingConfig;

#[test]
fn actor_critic_learns_the_closed_form_action_on_a_linear_model() {
    let (a, b, c) = (0.3, 0.3, -0.055);
    let theta_d = SteppingConfig::default().theta_d;
    let (model, starts) = linear_env_parts();
    let env = linear_env(&model);
    let mut p = AcParams::for_task(Task::Stepping);
    p.seed = 3;
    let (lo, hi) = state_box(&starts);
    let mut on = ModelStarts::new(&env, &starts);
    let (policy, curve) = train(&mut on, NgNet::new(lo, hi, p.grid), None, &p, None, |_| {}).unwrap();
    let first: f64 = curve[..100].iter().map(|e| e.ret).sum::<f64>() / 100.0;
    let last: f64 = curve[curve.len() - 100..].iter().map(|e| e.ret).sum::<f64>() / 100.0;
    assert!(last > first, "returns should improve: first {first}, last {last}");
    // Roll the deterministic policy on the mean model: it must reach θ_d.
    let mut theta = (-4.0f64).to_radians();
    let mut errs = vec![];
    for k in 0..40 {
        let u = policy.act(&[theta, 0.0], &mut gaitlab::rl::controller::Memory::default());
        theta = a * theta + b * u + c;
        if k >= 9 {
            errs.push((theta - theta_d).to_degrees().abs());
        }
    }
    let mean_err = errs.iter().sum::<f64>() / errs.len() as f64;
    let u_star = (theta_d - a * theta_d - c) / b;
    let u_fixed = policy.act(&[theta_d, 0.0], &mut gaitlab::rl::controller::Memory::default());
    eprintln!("mean error {mean_err}°, u(θ_d) {u_fixed}, optimum {u_star}, returns {first} → {last}");
    assert!(mean_err < 0.1, "mean |θ − θ_d| = {mean_err}° (u at θ_d {u_fixed}, optimum {u_star})");
    assert!((u_fixed - u_star).abs() < 0.005, "u at θ_d {u_fixed}, optimum {u_star}");
}

fn linear_env_parts() -> (LinearGaussian, Vec<Vec<f64>>) {
    let model = LinearGaussian {
        features: vec!["roll_rad".into(), "u_rad".into()],
        targets: vec!["next_roll_rad".into()],
        a: vec![vec![0.3, 0.3]],
        c: vec![-0.055],
        noise_var: vec![(0.05f64.to_radians()).powi(2)],
    };
    let starts = (0..50).map(|i| vec![(-6.5 + 3.0 * i as f64 / 49.0).to_radians()]).collect();
    (model, starts)
}

/// The stepping model environment over the roll range of the start states.
fn linear_env(model: &LinearGaussian) -> ModelEnv<'_> {
    ModelEnv::new(
        model,
        Task::Stepping,
        vec![(-6.5f64).to_radians()],
        vec![(-3.5f64).to_radians()],
        0.25,
        (-0.15, 0.0),
        Task::Stepping.model_exit_reward(),
    )
    .unwrap()
}

fn mean_return(c: &[gaitlab::rl::actor_critic::EpisodeStat]) -> f64 {
    c.iter().map(|e| e.ret).sum::<f64>() / c.len() as f64
}

#[test]
fn warm_start_continues_where_the_previous_iteration_ended() {
    let (model, starts) = linear_env_parts();
    let env = linear_env(&model);
    let mut p = AcParams::for_task(Task::Stepping);
    p.episodes = 400;
    p.average_last = 0.0;
    let (lo, hi) = state_box(&starts);
    let net = NgNet::new(lo.clone(), hi.clone(), p.grid);
    let mut on = ModelStarts::new(&env, &starts);
    let (first, c1) = train(&mut on, net.clone(), None, &p, None, |_| {}).unwrap();
    p.seed = 1;
    let (_, cold) = train(&mut on, net.clone(), None, &p, None, |_| {}).unwrap();
    let (_, warm) = train(&mut on, net.clone(), Some(&first), &p, None, |_| {}).unwrap();
    // a different grid (a wider box): the policy is carried over by least squares
    let wide = NgNet::new(lo.iter().map(|l| l - 0.01).collect(), hi.iter().map(|h| h + 0.01).collect(), p.grid);
    let (_, carried) = train(&mut on, wide, Some(&first), &p, None, |_| {}).unwrap();
    let (end1, cold0, warm0, carried0) =
        (mean_return(&c1[300..]), mean_return(&cold[..50]), mean_return(&warm[..50]), mean_return(&carried[..50]));
    eprintln!("iteration 1 end {end1}, cold start {cold0}, warm start {warm0}, carried onto a new grid {carried0}");
    assert!(warm0 > cold0, "warm start {warm0} should start above a cold start {cold0}");
    assert!(carried0 > cold0, "carried warm start {carried0} should start above a cold start {cold0}");
    let spread = (end1 - cold0).abs();
    assert!(
        (warm0 - end1).abs() < 0.35 * spread,
        "warm start {warm0} should start near where iteration 1 ended {end1}"
    );
    assert!((carried0 - end1).abs() < 0.35 * spread, "carried {carried0} vs {end1}");
}
