//! Rollouts and evaluation must not depend on the rayon thread count.

use gaitlab::rl::disturbance::Disturbance;
use gaitlab::rl::rollout::{evaluate, run_rollouts, Noise};
use gaitlab::rl::task::Task;

fn pool(n: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new().num_threads(n).build().expect("thread pool")
}

#[test]
fn stepping_rollouts_identical_for_1_and_2_threads() {
    let run = |n| {
        pool(n).install(|| {
            run_rollouts(Task::Stepping, 3, 6, None, Noise::Auto, 0.03, &Disturbance::none(Task::Stepping), 42, &|| {})
        })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.len(), 18);
    assert_eq!(a, b);
    // Rollouts differ from each other (own seeds), so equality above is not trivial.
    assert_ne!(a[0].x, a[6].x);
}

#[test]
fn walking_rollouts_and_evaluation_identical_for_1_and_2_threads() {
    let none = Disturbance::none(Task::Walking);
    let run = |n| pool(n).install(|| run_rollouts(Task::Walking, 2, 5, None, Noise::Gaussian, 0.03, &none, 7, &|| {}));
    assert_eq!(run(1), run(2));
    let ev = |n| pool(n).install(|| evaluate(Task::Walking, None, 3, 4, &none, 9));
    assert_eq!(ev(1), ev(2));
}

#[test]
fn disturbed_rollouts_and_evaluation_identical_for_1_and_2_threads() {
    let d = Disturbance::for_task(Task::Stepping);
    let run = |n| pool(n).install(|| run_rollouts(Task::Stepping, 3, 6, None, Noise::Auto, 0.03, &d, 42, &|| {}));
    let (a, b) = (run(1), run(2));
    assert_eq!(a, b);
    let ev = |n| pool(n).install(|| evaluate(Task::Stepping, None, 4, 8, &d, 9));
    let (e1, e2) = (ev(1), ev(2));
    assert_eq!(e1, e2);
    // and the disturbance does something: same episodes undisturbed differ
    let clean = evaluate(Task::Stepping, None, 4, 8, &Disturbance::none(Task::Stepping), 9);
    assert_ne!(e1, clean);
    assert!(e1.iter().map(|r| r.pushes).sum::<usize>() > 0);
}
