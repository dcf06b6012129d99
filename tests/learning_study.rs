//! The learning study through the binary, at a size CI affords: on disturbed
//! stepping, one iteration of the GP-model learner (200 simulator
//! transitions, learner seed 0) against the best constant action chosen in
//! hindsight on exactly the evaluation episodes it is compared on.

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
"#;

#[test]
fn gp_model_learner_beats_the_best_constant_action_under_disturbances() {
    let ws = Ws::new(PIPELINE);
    let lines = ws.run_json(&["all"]);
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
