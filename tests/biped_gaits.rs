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
fn high_step_holds_30s_at_0_7_to_1_1_mps() {
    let (v, fell) = flat_speed(2);
    assert!(!fell, "high step fell");
    assert!((0.7..=1.1).contains(&v), "high step speed {v}");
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
    let mut a = Episode::new(gs.clone(), Terrain::flat(), &b, Fsm { gait: 0, state: START_FSM_STATE });
    let mut m = Episode::new(gs, Terrain::flat(), &b.swapped(), Fsm { gait: 0, state: (START_FSM_STATE + 2) % 4 });
    // Solver order differs between the two worlds, so allow touchdowns a
    // step or two apart; the motion must stay mirrored.
    let (mut both, mut apart, mut out_of_phase) = (0, 0, 0);
    for _ in 0..1500 {
        match (a.step(), m.step()) {
            (StepEvent::Touchdown(sa), StepEvent::Touchdown(sm)) => {
                assert_eq!(sa, sm.other());
                both += 1;
            }
            (StepEvent::Touchdown(_), _) | (_, StepEvent::Touchdown(_)) => apart += 1,
            _ => {}
        }
        if a.fsm.state != (m.fsm.state + 2) % 4 {
            out_of_phase += 1;
        }
    }
    assert!(both + apart / 2 >= 2, "too few touchdowns: {both} together, {apart} apart");
    assert!(out_of_phase <= 10, "FSMs out of phase for {out_of_phase} steps");
    let (ba, bm) = (a.body().swapped(), m.body());
    for i in 0..7 {
        assert!((ba.links[i].x - bm.links[i].x).abs() < 0.01, "link {i} x {} vs {}", ba.links[i].x, bm.links[i].x);
        assert!((ba.links[i].angle - bm.links[i].angle).abs() < 0.02, "link {i} angle");
    }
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

#[test]
fn passive_free_fall_conserves_energy_and_shape() {
    // All links share one angular velocity and the COM-consistent linear
    // velocities of a rigid rotation, high above the ground: gravity is
    // uniform, so the body stays rigid and KE + PE is conserved.
    let mut c = Coords::simbicon_start();
    c.hip.1 += 10.0;
    c.torso.1 = 0.8;
    for j in c.joints.iter_mut() {
        j.1 = 0.0;
    }
    let b0 = c.to_body();
    let mut ep = Episode::new(gaits(), Terrain::flat(), &b0, Fsm { gait: 0, state: 0 });
    ep.passive = true;
    let e0 = b0.kinetic_energy() + b0.potential_energy();
    for _ in 0..500 {
        assert_eq!(ep.step(), StepEvent::None);
    }
    let b1 = ep.body();
    let e1 = b1.kinetic_energy() + b1.potential_energy();
    assert!((e1 - e0).abs() / e0.abs() < 0.01, "energy {e0} -> {e1}");
    for j in 0..6 {
        assert!((b1.joint(j).0 - b0.joint(j).0).abs() < 2e-3, "joint {j} moved");
    }
    // And it fell about ½ g t² = 1.226 m.
    let dy = b1.com().1 - b0.com().1 - b0.com().3 * 0.5;
    assert!((dy + 0.5 * 9.81 * 0.25).abs() < 0.02, "fell {dy}");
}
