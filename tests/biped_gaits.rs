//! The Bip7 simulator against physical sense and the measured gaits
//! (spec biped.md): each tuned gait holds 30 s on flat ground in its speed
//! band, the high step climbs a 20 cm stair, mirrored stances mirror the
//! motion, runs are deterministic and clones continue identically, and the
//! passive mechanics conserve energy.

use std::sync::Arc;

use gaitlab::sim::biped::dataset::{self as ds, normal_touchdowns, DatasetConfig, Reason, Reference, START_FSM_STATE};
use gaitlab::sim::biped::episode::DT;
use gaitlab::sim::biped::{Coords, Episode, Fsm, GaitSet, Side, StepEvent, Terrain};

fn gaits() -> Arc<GaitSet> {
    Arc::new(GaitSet::builtin())
}

/// Mean hip speed over [10, 30] s of a 30 s flat run, and whether it fell.
fn flat_speed(g: usize) -> (f64, bool) {
    let gs = gaits();
    let mut ep = ds::start_episode(&gs, g, DT);
    let mut x10 = None;
    let fall = ds::run_with(&mut ep, 30.0, |e, _| {
        if x10.is_none() && e.time >= 10.0 {
            x10 = Some((e.time, e.hip().0));
        }
        None
    });
    let (t0, x0) = x10.expect("touchdowns after 10 s");
    ((ep.hip().0 - x0) / (ep.time - t0), fall.is_some())
}

#[test]
fn walk_holds_30s_at_1_3_to_1_7_mps() {
    let (v, fell) = flat_speed(0);
    assert!(!fell, "walk fell");
    assert!((1.3..=1.7).contains(&v), "walk speed {v}");
}

#[test]
fn slow_walk_holds_30s_at_0_8_to_1_2_mps() {
    let (v, fell) = flat_speed(1);
    assert!(!fell, "slow walk fell");
    assert!((0.8..=1.2).contains(&v), "slow walk speed {v}");
}

#[test]
fn high_step_holds_30s_at_0_7_to_1_3_mps() {
    // 0.88 m/s before it was tuned for tall stairs (pipelines/gaits.toml), 1.17 after.
    let (v, fell) = flat_speed(2);
    assert!(!fell, "high step fell");
    assert!((0.7..=1.3).contains(&v), "high step speed {v}");
}

#[test]
fn high_step_climbs_a_20cm_stair() {
    let gs = gaits();
    let cfg = DatasetConfig::default();
    let reference = Reference::build(&gs, &cfg);
    let (tds, fall) = normal_touchdowns(&gs, 2, 10.0, 14.0, DT);
    assert!(fall.is_none());
    let td = tds.iter().find(|t| t.side == Side::Right).expect("a right touchdown");
    let body = td.body.shifted(-td.body.toe(Side::Right).0, 0.0);
    let mut ok = 0;
    for delta in [0.3, 0.7, 1.1] {
        let r = ds::stair_trial(&gs, &reference, &cfg, &body, delta, 0.20, 2);
        if r.reason == Reason::Success {
            assert!(r.climbed);
            ok += 1;
        }
    }
    assert!(ok >= 2, "high step climbed a 20 cm stair from only {ok} of 3 distances");
}

#[test]
fn mirrored_stance_gives_mirrored_motion() {
    let gs = gaits();
    let b = Coords::simbicon_start().to_body();
    let mut a = Episode::new(gs.clone(), Terrain::flat(), &b, Fsm { gait: 1, state: START_FSM_STATE });
    let mut m = Episode::new(gs, Terrain::flat(), &b.swapped(), Fsm { gait: 1, state: (START_FSM_STATE + 2) % 4 });
    // Slow walk. The bodies sit in the same rapier order in both worlds, so
    // the Gauss-Seidel solver (4 iterations) sees the legs in the opposite
    // order: the mirror is exact in the controller (unit test in gait.rs) and
    // approximate in the physics (mm over the first steps). Touchdowns are
    // grazing contacts, so a touchdown a few steps apart later amplifies
    // that to cm: compare the first three touchdowns (0.7 s).
    let (mut ta, mut tm) = (Vec::new(), Vec::new());
    for _ in 0..800 {
        if let StepEvent::Touchdown(s) = a.step() {
            ta.push((a.time, s, a.hip().0));
        }
        if let StepEvent::Touchdown(s) = m.step() {
            tm.push((m.time, s.other(), m.hip().0));
        }
    }
    assert!(ta.len() >= 3, "{ta:?}");
    assert_eq!(ta.len(), tm.len(), "{ta:?} vs {tm:?}");
    for (x, y) in ta.iter().zip(&tm) {
        assert_eq!(x.1, y.1, "{ta:?} vs {tm:?}");
        assert!((x.0 - y.0).abs() < 0.01, "{ta:?} vs {tm:?}");
        assert!((x.2 - y.2).abs() < 0.01, "hip x at touchdowns: {ta:?} vs {tm:?}");
    }
    let (ba, bm) = (a.body().swapped(), m.body());
    assert!((ba.links[0].angle - bm.links[0].angle).abs() < 0.05, "torso");
}

#[test]
fn same_start_gives_the_same_trajectory_and_clones_continue_identically() {
    let gs = gaits();
    let mut a = ds::start_episode(&gs, 1, DT);
    let mut b = ds::start_episode(&gs, 1, DT);
    for _ in 0..2000 {
        a.step();
        b.step();
    }
    assert_eq!(a.body(), b.body());
    let mut c = a.clone();
    for _ in 0..2000 {
        a.step();
        c.step();
    }
    assert_eq!(a.body(), c.body());
    assert_eq!(a.fsm, c.fsm);
    assert!(a.body() != b.body());
}

/// Angular momentum about the whole-body COM (kg m²/s).
fn angular_momentum(b: &gaitlab::sim::biped::BodyState) -> f64 {
    use gaitlab::sim::biped::model::{INERTIA, MASS};
    let (cx, cy, vx, vy) = b.com();
    b.links
        .iter()
        .enumerate()
        .map(|(i, l)| INERTIA[i] * l.omega + MASS[i] * ((l.x - cx) * (l.vy - vy) - (l.y - cy) * (l.vx - vx)))
        .sum()
}

#[test]
fn passive_free_fall_conserves_energy_and_momentum() {
    // High above the ground with no control: joint constraints do no work,
    // so KE + PE is conserved; gravity exerts no torque about the COM, so the
    // angular momentum about it is conserved; the COM falls on a parabola.
    let mut c = Coords::simbicon_start();
    c.hip.1 += 10.0;
    for j in c.joints.iter_mut() {
        j.1 *= 0.3;
    }
    let b0 = c.to_body();
    let mut ep = Episode::new(gaits(), Terrain::flat(), &b0, Fsm { gait: 0, state: 0 });
    ep.passive = true;
    let e0 = b0.kinetic_energy() + b0.potential_energy();
    let l0 = angular_momentum(&b0);
    let steps = 300;
    for _ in 0..steps {
        assert_eq!(ep.step(), StepEvent::None);
    }
    let b1 = ep.body();
    let t = steps as f64 * DT;
    let e1 = b1.kinetic_energy() + b1.potential_energy();
    let ke0 = b0.kinetic_energy();
    assert!((e1 - e0).abs() < 0.02 * ke0, "energy {e0} -> {e1} (kinetic {ke0})");
    let l1 = angular_momentum(&b1);
    assert!((l1 - l0).abs() < 0.02 * l0.abs().max(1.0), "angular momentum {l0} -> {l1}");
    let (c0, c1) = (b0.com(), b1.com());
    assert!((c1.0 - c0.0 - c0.2 * t).abs() < 0.005, "com x");
    assert!((c1.1 - c0.1 - c0.3 * t + 0.5 * 9.81 * t * t).abs() < 0.005, "com y");
    // The legs did move relative to each other (this is not a rigid body).
    assert!((b1.joint(4).0 - b0.joint(4).0).abs() > 0.05);
}
