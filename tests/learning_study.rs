//! The learning study through the binary, at a size CI affords: on disturbed
//! stepping, one iteration of the GP-model learner (200 simulator
//! transitions, learner seed 0) against the best constant action chosen in
//! hindsight on exactly the evaluation episodes it is compared on; and the
//! paper's stepping learner against the hand-made feedback law. One pipeline
//! file; each test runs the stages its comparison needs.

mod common;
use common::{line, Ws};

const PIPELINE: &str = r#"
name = "study"
seed = 2008

[stages.const]
kind = "policy_search"
params = { task = "stepping", policy_kind = "best_constant", disturbed = true, episodes = 10 }

[stages.const_eval]
kind = "policy_eval"
inputs = { policy = "const.policy" }
params = { task = "stepping", policy_kind = "best_constant", disturbed = true, episodes = 10 }

[stages.data1]
kind = "stepping_rollouts"
params = { rollouts = 5, sections = 40, disturbed = true, iteration = 1 }

[stages.gp1]
kind = "gpr_train"
inputs = { train = ["data1.data"] }
params = { targets = ["next_roll_rad", "next_phase_rad"], features = ["roll_rad", "phase_rad", "u_rad"] }

[stages.rl1]
kind = "rl_train"
inputs = { model = "gp1.model", data = ["data1.data"] }
params = { task = "stepping", iteration = 1 }

[stages.eval1]
kind = "policy_eval"
inputs = { policy = "rl1.policy" }
params = { task = "stepping", policy_kind = "gp_model", iteration = 1, disturbed = true, episodes = 10 }

# The paper's stepping learner (GP with a latent per episode, noise-free model rollouts,
# the model's best PI law as the start, memory) and the hand-made linear feedback law,
# whose u0 comes from the best constant searched on the tuning episodes (the default).
[stages.const_tuning]
kind = "policy_search"
params = { task = "stepping", policy_kind = "best_constant", disturbed = true }

[stages.feedback]
kind = "policy_search"
inputs = { constant = "const_tuning.policy" }
params = { task = "stepping", policy_kind = "feedback", disturbed = true }

[stages.feedback_eval]
kind = "policy_eval"
inputs = { policy = "feedback.policy" }
params = { task = "stepping", policy_kind = "feedback", disturbed = true, episodes = 10 }

[stages.pi_gp1]
kind = "gpr_train"
inputs = { train = ["data1.data"] }
params = { targets = ["next_roll_rad", "next_phase_rad"], features = ["roll_rad", "phase_rad", "u_rad"], episode_latent = true }

[stages.pi_rl1]
kind = "rl_train"
inputs = { model = "pi_gp1.model", data = ["data1.data"] }
params = { task = "stepping", iteration = 1, start = "model_pi", episodes = 3000, beta = 0.04, integral = true, model_noise = 0.0, sigma_max = 0.01 }

[stages.pi_eval1]
kind = "policy_eval"
inputs = { policy = "pi_rl1.policy" }
params = { task = "stepping", policy_kind = "gp_model", iteration = 1, disturbed = true, episodes = 10 }
"#;

#[test]
fn gp_model_learner_beats_the_best_constant_action_under_disturbances() {
    let ws = Ws::new(PIPELINE);
    let lines = ws.run_json(&["eval1", "const_eval"]);
    let metric = |stage: &str| line(&lines, stage)["metrics"]["mean_abs_roll_error_deg"].as_f64().unwrap();
    let (learned, constant) = (metric("eval1"), metric("const_eval"));
    let used = line(&lines, "eval1")["metrics"]["sim_transitions"].as_f64().unwrap();
    eprintln!("learned {learned:.3}°, best constant {constant:.3}°, {used} simulator transitions");
    assert_eq!(used, 200.0);
    assert!(learned < constant, "learned {learned}° should beat the best constant action {constant}°");
    // the constant really is the best of its grid on these episodes: its search score is its evaluation
    let searched = line(&lines, "const")["metrics"]["best_constant_metric"].as_f64().unwrap();
    assert!((searched - constant).abs() < 1e-12, "search {searched} vs evaluation {constant}");
}

/// On the same 10 disturbed evaluation episodes, feedback on the section
/// state alone cannot cancel the per-episode trunk mass and friction; the
/// learner's integral term can.
#[test]
fn the_paper_stepping_learner_beats_hand_made_feedback_under_disturbances() {
    let ws = Ws::new(PIPELINE);
    let lines = ws.run_json(&["pi_eval1", "feedback_eval"]);
    let metric = |stage: &str| line(&lines, stage)["metrics"]["mean_abs_roll_error_deg"].as_f64().unwrap();
    let (learned, feedback) = (metric("pi_eval1"), metric("feedback_eval"));
    let rl = &line(&lines, "pi_rl1")["metrics"];
    eprintln!("learned {learned:.3}°, hand feedback {feedback:.3}°, rl metrics {rl}");
    assert!(learned < feedback, "learned {learned}° should beat the hand-made feedback law {feedback}°");
    // the model chose a negative integral gain to start from (the PI law's sign)
    assert!(rl["start_integral_gain"].as_f64().unwrap() < 0.0, "{rl}");
}
