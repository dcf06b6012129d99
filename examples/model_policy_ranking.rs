//! Dev diagnostic (an example, not a test: it prints, it asserts nothing):
//! how a GP model ranks policies.
//! It runs each policy on the model environment `rl_train` builds
//! ([`model_env`] with its default parameters; optionally per-episode offsets)
//! and prints the mean model return over 400 episodes with common random
//! numbers. It also runs the hand-made law's family: constants and linear
//! gains on θ_roll (stepping) or velocity (walking). If the model's best gain
//! is not the simulator's best (compare `policy_search` on the same gains),
//! the model, not the optimiser, limits what the actor-critic can learn.
//!
//! ```text
//! GP_TASK=stepping GP_MODEL=datasets/step_e3kb4_gp3@100/model.json \
//!   GP_DATA=datasets/step_data1@100/transitions.parquet,datasets/step_e3kb4_data2@100/transitions.parquet,datasets/step_e3kb4_data3@100/transitions.parquet \
//!   GP_POLICIES=datasets/step_e3kb4_rl3@100/policy.json [GP_OFFSETS=1] [GP_ABS=1] \
//!   cargo run --release --example model_policy_ranking
//! ```
//! `GP_OFFSETS=1` adds `rl_train`'s per-episode offsets (`GP_OFFSETS=2`: twice their sd); `GP_NOISE=s`
//! scales the model's noise sd as `rl_train`'s `model_noise`; `GP_ABS=1` scores
//! −|θ_roll − θ_d| instead of the squared error (stepping).

use gaitlab::rl::controller::{Memory, Policy};
use gaitlab::rl::task::Task;
use gaitlab::stages::rl_train::{model_env, RlTrainParams};
use rand::{Rng, SeedableRng};

fn var(name: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| panic!("set {name} (see the file's doc)"))
}

fn main() {
    let task = if var("GP_TASK") == "walking" { Task::Walking } else { Task::Stepping };
    let model = gaitlab::rl::model::load_model(std::path::Path::new(&var("GP_MODEL"))).unwrap();
    let data: Vec<std::path::PathBuf> = var("GP_DATA").split(',').map(Into::into).collect();
    // rl_train's defaults for the task, with its offsets if asked (scaled by GP_OFFSETS).
    let raw: gaitlab::pipeline::params::RawParams = [
        ("task".to_string(), toml::Value::String(task.name().into())),
        ("episode_offsets".to_string(), toml::Value::Boolean(std::env::var("GP_OFFSETS").is_ok())),
    ]
    .into_iter()
    .collect();
    let p = <RlTrainParams as gaitlab::pipeline::params::Params>::from_raw(&raw).unwrap();
    let (mut env, d) = model_env(model.as_ref(), &data, &p).unwrap();
    if let Ok(scale) = std::env::var("GP_OFFSETS") {
        let scale: f64 = scale.parse().expect("GP_OFFSETS is a number");
        let sd: Vec<f64> = env.episode_sd.iter().map(|v| v * scale).collect();
        println!("per-episode offset sd per target: {sd:?}");
        env = env.with_episode_offsets(sd);
    }
    if let Ok(s) = std::env::var("GP_NOISE") {
        env = env.with_noise_scale(s.parse().expect("GP_NOISE is a number"));
    }
    let names = env.state_names.clone();
    let (t_lo, t_hi) = task.u_range();
    let (u_lo, u_hi) = env.u_range;
    let abs = std::env::var("GP_ABS").is_ok();
    let all = task.state_names();
    // (mean return, episodes that left the data box)
    let score = |f: &dyn Fn(&[f64], &mut Memory) -> f64| {
        let (mut total, mut exits) = (0.0, 0);
        for e in 0..400u64 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e * 7919 + 1);
            let mut x = d.starts[rng.random_range(0..d.starts.len())].clone();
            let off = env.draw_episode(&mut rng);
            let mut memory = Memory::default();
            for _ in 0..40 {
                let full: Vec<f64> =
                    all.iter().map(|n| names.iter().position(|m| m == n).map_or(0.0, |i| x[i])).collect();
                let (xn, r, done) = env.step_in_episode(&x, f(&full, &mut memory), &off, &mut rng);
                total += if abs && !done { -(-r).max(0.0).sqrt() } else { r };
                if done {
                    exits += 1;
                    break;
                }
                x = xn;
            }
        }
        (total / 400.0, exits)
    };
    println!("action range on the model: [{u_lo:.4}, {u_hi:.4}]");
    // Local slopes of each target's mean at the data's mean start state and mean action.
    let x0: Vec<f64> =
        (0..names.len()).map(|i| d.starts.iter().map(|s| s[i]).sum::<f64>() / d.starts.len() as f64).collect();
    let u0 = d.actions.iter().sum::<f64>() / d.actions.len() as f64;
    let mean_at = |x: &[f64], u: f64| model.predict(&env.z(x, u)).iter().map(|p| p.0).collect::<Vec<_>>();
    let h = 1e-4;
    for (t, target) in model.targets().iter().enumerate() {
        let mut slopes: Vec<String> = (0..names.len())
            .map(|i| {
                let (mut a, mut b) = (x0.clone(), x0.clone());
                a[i] += h;
                b[i] -= h;
                format!("∂/∂{} {:.3}", names[i], (mean_at(&a, u0)[t] - mean_at(&b, u0)[t]) / (2.0 * h))
            })
            .collect();
        slopes.push(format!("∂/∂u {:.3}", (mean_at(&x0, u0 + h)[t] - mean_at(&x0, u0 - h)[t]) / (2.0 * h)));
        println!("{target} at the mean state {x0:.4?}, u = {u0:.4}: {}", slopes.join(", "));
    }
    for p in std::env::var("GP_POLICIES").unwrap_or_default().split(',').filter(|s| !s.is_empty()) {
        let pol: Policy = serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        let (ret, exits) = score(&|x, m| pol.act(x, m));
        println!("{p}: return {ret:.6}, {exits} exits");
    }
    match task {
        Task::Stepping => {
            let theta_d = gaitlab::sim::stepping::SteppingConfig::default().theta_d;
            for u0 in [-0.045, -0.0375, -0.03] {
                for k in [-2.0, -1.5, -1.0, -0.75, -0.5, 0.0, 0.5] {
                    let (ret, exits) = score(&|x, _| (u0 + k * (x[0] - theta_d)).clamp(t_lo, t_hi));
                    println!("u = {u0} + {k} (θ_roll − θ_d): return {ret:.6}, {exits} exits");
                }
            }
        }
        Task::Walking => {
            let iv = names.iter().position(|m| m == "velocity_m_s").unwrap();
            let v_ref = d.starts.iter().map(|s| s[iv]).sum::<f64>() / d.starts.len() as f64;
            for u0 in [0.16, 0.18, 0.2] {
                for k in [0.0, 0.5, 1.0] {
                    let (ret, exits) = score(&|x, _| (u0 + k * (x[2] - v_ref)).clamp(t_lo, t_hi));
                    println!("u = {u0} + {k} (v − {v_ref:.3}): return {ret:.6}, {exits} exits");
                }
            }
        }
    }
}
