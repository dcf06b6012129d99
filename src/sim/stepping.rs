//! Frontal-plane stepping of the small humanoid (seed 000, Figs. 9, 12, 13).
//!
//! Why a full rigid-body model and not a pendulum: the section map
//! θ_roll(k) → θ_roll(k+1) of a real rocking robot is set by foot edges,
//! contact and leg lifting, and is V-shaped in u (spec `stepping.md`, (M));
//! that nonlinearity is what the GP has to learn.
//!
//! Model (spec "Prototype body"): trunk 0.14 × 0.24 m, 3.0 kg, centre 0.34 m
//! high; thighs and shanks 0.024 × 0.10 m (0.5 / 0.4 kg); feet 0.07 × 0.02 m
//! (0.2 kg) centred at x = ±0.045 m (x lateral, +x = right). Hip and ankle
//! roll revolute joints with force-based PD motors (200 N·m/rad, 5 N·m·s/rad);
//! prismatic knees along the leg (limits [−0.001, 0.06] m) lift the feet.
//! Friction 1.0, dt 1 ms, 8 solver iterations. Robot parts collide only with
//! the ground.
//!
//! Pattern: φ̇ = 2π f; hip roll θ_h = (A0 + u(k)) sin φ moves the trunk to the
//! right for θ_h > 0 (the hip joints get −θ_h, the ankles +θ_h, so the feet
//! stay flat); the left foot lifts by `lift`·max(0, sin(φ − 0.6)), the right
//! by `lift`·max(0, −sin(φ − 0.6)).
//!
//! θ_roll = angle from vertical of the line from the stance foot's centre to
//! the whole-body COM, positive outward (away from the other foot); the
//! stance foot is the one on the COM's side of the feet midpoint. The
//! Poincaré section is θ̇_roll changing sign from + to − (the sway top),
//! counted only at least π/4 of phase after the previous one; no section
//! within a full cycle is a "missed sway" (a stumble). State at the section
//! x = (θ_roll, ψ) with ψ = φ − π/2 (right stance) or φ − 3π/2 (left),
//! wrapped to (−π, π].
//!
//! Setting (spec recommendation, kept): f = 1.3 Hz, 15 mm lift,
//! θ_d = −5.5°, A0 = 0.15 rad; nominal u = 0 sways to about −4.1°, i.e.
//! clearly off target. Reward r = −(θ_roll(k+1) − θ_d)² (rad²); a fall
//! (trunk centre below 0.2 m) gives −100 and ends the episode; a missed sway
//! adds −1.
//!
//! Determinism: rapier without the `parallel` feature, fixed dt, bodies never
//! sleep; the seed only sets the start perturbation. Same seed and actions →
//! bit-identical states.

use rand::{Rng, SeedableRng};
use rapier2d::prelude::*;

use std::f64::consts::PI;

/// Physical and pattern constants. `Default` is the documented setting.
#[derive(Debug, Clone, PartialEq)]
pub struct SteppingConfig {
    /// Pattern frequency (Hz).
    pub freq_hz: f64,
    /// Nominal hip roll amplitude A0 (rad).
    pub a0: f64,
    /// Foot lift height (m).
    pub lift_m: f64,
    /// Phase lag of the foot lift behind the sway (rad).
    pub lift_lag: f64,
    /// Desired θ_roll at the section (rad).
    pub theta_d: f64,
    /// Actions are clamped to [u_min, u_max] (rad); u ≥ +0.10 falls.
    pub u_min: f64,
    pub u_max: f64,
    /// Scale of the seeded start perturbation (initial lateral trunk velocity, m/s).
    pub start_velocity_m_s: f64,
    /// Reward added for a missed sway.
    pub missed_penalty: f64,
    /// Reward for a fall (ends the episode).
    pub fall_reward: f64,
    /// Trunk mass (kg); a disturbance parameter (model variation).
    pub trunk_mass_kg: f64,
    /// Friction coefficient of ground and feet; a disturbance parameter.
    pub friction: f64,
}

impl Default for SteppingConfig {
    fn default() -> Self {
        Self {
            freq_hz: 1.3,
            a0: 0.15,
            lift_m: 0.015,
            lift_lag: 0.6,
            theta_d: (-5.5f64).to_radians(),
            u_min: -0.15,
            u_max: 0.05,
            start_velocity_m_s: 0.03,
            missed_penalty: -1.0,
            fall_reward: -100.0,
            trunk_mass_kg: 3.0,
            friction: 1.0,
        }
    }
}

/// State at a Poincaré section.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteppingState {
    /// θ_roll (rad), positive outward.
    pub roll: f64,
    /// ψ: phase at the section minus its nominal value (rad).
    pub phase: f64,
    /// +1 right stance, −1 left stance.
    pub side: i8,
}

impl SteppingState {
    pub fn to_vec(&self) -> Vec<f64> {
        vec![self.roll, self.phase]
    }
}

/// One section-to-section transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SteppingStep {
    pub next: SteppingState,
    pub reward: f64,
    pub fell: bool,
    /// No section within a full cycle (a stumble).
    pub missed: bool,
    /// The action actually applied (after clamping).
    pub u: f64,
}

pub(crate) const DT: f64 = 1e-3;
pub(crate) const FALL_HEIGHT: f64 = 0.2;

/// Ground plus robot-collision groups shared by the two simulators.
pub(crate) fn new_world(friction: f64) -> PhysicsWorld {
    let mut w = PhysicsWorld::new();
    w.integration_parameters.dt = DT as f32;
    w.integration_parameters.num_solver_iterations = 8;
    let ground = ColliderBuilder::cuboid(20.0, 0.05)
        .translation(Vector::new(0.0, -0.05))
        .friction(friction as f32)
        .collision_groups(InteractionGroups::new(Group::GROUP_1, Group::ALL, InteractionTestMode::And))
        .build();
    w.insert_collider(ground, None);
    w
}

/// A dynamic box of the robot (collides with the ground only).
pub(crate) fn add_box(
    w: &mut PhysicsWorld,
    centre: (f64, f64),
    half: (f64, f64),
    mass: f64,
    friction: f64,
) -> RigidBodyHandle {
    let body =
        RigidBodyBuilder::dynamic().translation(Vector::new(centre.0 as f32, centre.1 as f32)).can_sleep(false).build();
    let h = w.insert_body(body);
    let col = ColliderBuilder::cuboid(half.0 as f32, half.1 as f32)
        .mass(mass as f32)
        .friction(friction as f32)
        .collision_groups(InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And))
        .build();
    w.insert_collider(col, Some(h));
    h
}

/// Adds `dv` (m/s) to the horizontal velocity of every body: a push through the COM.
pub(crate) fn push_x(set: &mut RigidBodySet, bodies: &[RigidBodyHandle], dv: f64) {
    for &h in bodies {
        let b = &mut set[h];
        let lv = b.linvel();
        b.set_linvel(Vector::new(lv.x + dv as f32, lv.y), true);
    }
}

/// Mass-weighted COM position and velocity of the given bodies.
pub(crate) fn com(w: &PhysicsWorld, bodies: &[RigidBodyHandle]) -> ([f64; 2], [f64; 2]) {
    let (mut m, mut p, mut v) = (0.0, [0.0; 2], [0.0; 2]);
    for &h in bodies {
        let b = &w.bodies[h];
        let mi = b.mass() as f64;
        let c = b.center_of_mass();
        let lv = b.linvel();
        m += mi;
        p[0] += mi * c.x as f64;
        p[1] += mi * c.y as f64;
        v[0] += mi * lv.x as f64;
        v[1] += mi * lv.y as f64;
    }
    ([p[0] / m, p[1] / m], [v[0] / m, v[1] / m])
}

pub(crate) fn set_angle_target(w: &mut PhysicsWorld, j: ImpulseJointHandle, target: f64) {
    if let Some(joint) = w.impulse_joints.get_mut(j, false) {
        let m = joint.data.motor(JointAxis::AngX).copied();
        if let Some(m) = m {
            joint.data.set_motor_position(JointAxis::AngX, target as f32, m.stiffness, m.damping);
        }
    }
}

pub(crate) fn set_lin_target(w: &mut PhysicsWorld, j: ImpulseJointHandle, target: f64) {
    if let Some(joint) = w.impulse_joints.get_mut(j, false) {
        let m = joint.data.motor(JointAxis::LinX).copied();
        if let Some(m) = m {
            joint.data.set_motor_position(JointAxis::LinX, target as f32, m.stiffness, m.damping);
        }
    }
}

pub(crate) fn wrap_pi(a: f64) -> f64 {
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// One leg's bodies and joints.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Leg {
    pub thigh: RigidBodyHandle,
    pub shank: RigidBodyHandle,
    pub foot: RigidBodyHandle,
    pub hip: ImpulseJointHandle,
    pub knee: ImpulseJointHandle,
    pub ankle: ImpulseJointHandle,
}

/// Builds a leg hanging from `trunk` with the hip at lateral/forward offset
/// `x`; `foot_half` is the foot's half size; `torque_limit` caps hip and ankle.
pub(crate) fn add_leg(
    w: &mut PhysicsWorld,
    trunk: RigidBodyHandle,
    x: f64,
    foot_half: (f64, f64),
    foot_dx: f64,
    torque_limit: Option<f64>,
    friction: f64,
) -> Leg {
    let thigh = add_box(w, (x, 0.17), (0.012, 0.05), 0.5, friction);
    let shank = add_box(w, (x, 0.07), (0.012, 0.05), 0.4, friction);
    let foot = add_box(w, (x + foot_dx, 0.01), foot_half, 0.2, friction);
    let (kp, kd) = (200.0f32, 5.0f32);
    let mut hip = RevoluteJointBuilder::new()
        .local_anchor1(Vector::new(x as f32, -0.12))
        .local_anchor2(Vector::new(0.0, 0.05))
        .motor_model(MotorModel::ForceBased)
        .motor_position(0.0, kp, kd);
    let mut ankle = RevoluteJointBuilder::new()
        .local_anchor1(Vector::new(0.0, -0.05))
        .local_anchor2(Vector::new(-foot_dx as f32, 0.01))
        .motor_model(MotorModel::ForceBased)
        .motor_position(0.0, kp, kd);
    if let Some(t) = torque_limit {
        hip = hip.motor_max_force(t as f32);
        ankle = ankle.motor_max_force(t as f32);
    }
    let knee = PrismaticJointBuilder::new(Vector::Y)
        .local_anchor1(Vector::new(0.0, -0.05))
        .local_anchor2(Vector::new(0.0, 0.05))
        .limits([-0.001, 0.06])
        .motor_model(MotorModel::ForceBased)
        .motor_position(0.0, 5000.0, 50.0);
    let hip = w.insert_impulse_joint(trunk, thigh, hip);
    let knee = w.insert_impulse_joint(thigh, shank, knee);
    let ankle = w.insert_impulse_joint(shank, foot, ankle);
    Leg { thigh, shank, foot, hip, knee, ankle }
}

/// The frontal-plane stepping simulator, sampled at the Poincaré section.
pub struct SteppingSim {
    pub cfg: SteppingConfig,
    w: PhysicsWorld,
    trunk: RigidBodyHandle,
    legs: [Leg; 2], // [left (x < 0), right (x > 0)]
    bodies: Vec<RigidBodyHandle>,
    phase: f64,
    amp: f64,
    state: SteppingState,
    done: bool,
    /// θ̇ sign tracking between physics steps.
    prev_rate: f64,
    prev_side: i8,
    since_section: f64,
}

impl SteppingSim {
    /// The robot standing at rest in its initial pose, before any settling.
    fn build(cfg: SteppingConfig) -> Self {
        let mut w = new_world(cfg.friction);
        let trunk = add_box(&mut w, (0.0, 0.34), (0.07, 0.12), cfg.trunk_mass_kg, cfg.friction);
        let left = add_leg(&mut w, trunk, -0.045, (0.035, 0.01), 0.0, None, cfg.friction);
        let right = add_leg(&mut w, trunk, 0.045, (0.035, 0.01), 0.0, None, cfg.friction);
        let mut bodies = vec![trunk];
        for l in [&left, &right] {
            bodies.extend([l.thigh, l.shank, l.foot]);
        }
        Self {
            cfg,
            w,
            trunk,
            legs: [left, right],
            bodies,
            phase: 0.0,
            amp: 0.0,
            state: SteppingState { roll: 0.0, phase: 0.0, side: 1 },
            done: false,
            prev_rate: 0.0,
            prev_side: 0,
            since_section: 0.0,
        }
    }

    /// Builds the robot, settles 0.5 s (pattern off), ramps amplitude and lift
    /// in over one cycle with a seeded lateral push, and runs to the first section.
    pub fn new(cfg: SteppingConfig, seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut sim = Self::build(cfg);
        for _ in 0..500 {
            sim.apply_pattern(0.0, 0.0);
            sim.w.step();
        }
        let v0 = sim.cfg.start_velocity_m_s * (2.0 * rng.random::<f64>() - 1.0);
        push_x(&mut sim.w.bodies, &sim.bodies, v0);
        // One-cycle ramp of amplitude and lift, phase from 0 to 2π.
        let dphi = 2.0 * PI * sim.cfg.freq_hz * DT;
        while sim.phase < 2.0 * PI {
            let s = sim.phase / (2.0 * PI);
            sim.apply_pattern(sim.cfg.a0 * s, s);
            sim.w.step();
            sim.phase += dphi;
        }
        sim.amp = sim.cfg.a0;
        sim.since_section = 0.0;
        sim.prev_side = 0;
        let first = sim.run_to_section(sim.cfg.a0);
        sim.state = first.0;
        sim.done = first.1 || first.2;
        sim
    }

    /// A stationary robot with no pattern at all (for tests): settles only.
    pub fn standing(seconds: f64) -> (Self, Vec<[f64; 2]>) {
        let mut cfg = SteppingConfig::default();
        cfg.a0 = 0.0;
        cfg.lift_m = 0.0;
        cfg.start_velocity_m_s = 0.0;
        let mut sim = Self::build(cfg);
        let mut track = Vec::new();
        let n = (seconds / DT).round() as usize;
        for _ in 0..n {
            sim.apply_pattern(0.0, 0.0);
            sim.w.step();
            track.push(sim.com().0);
        }
        (sim, track)
    }

    /// State at the current section.
    pub fn state(&self) -> SteppingState {
        self.state
    }

    /// True once the robot fell (further steps return the same terminal state).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Whole-body COM position and velocity.
    pub fn com(&self) -> ([f64; 2], [f64; 2]) {
        com(&self.w, &self.bodies)
    }

    /// Trunk centre height (m).
    pub fn trunk_height(&self) -> f64 {
        self.w.bodies[self.trunk].translation().y as f64
    }

    /// A lateral push: `dv` (m/s, + = right) added to every body's velocity.
    pub fn push(&mut self, dv: f64) {
        push_x(&mut self.w.bodies, &self.bodies, dv);
    }

    /// Applies u(k) (clamped to [u_min, u_max]) until the next section.
    pub fn step(&mut self, u: f64) -> SteppingStep {
        let u = u.clamp(self.cfg.u_min, self.cfg.u_max);
        if self.done {
            return SteppingStep { next: self.state, reward: 0.0, fell: true, missed: false, u };
        }
        let (next, fell, missed) = self.run_to_section(self.cfg.a0 + u);
        self.state = next;
        let reward = if fell {
            self.done = true;
            self.cfg.fall_reward
        } else {
            let e = next.roll - self.cfg.theta_d;
            -e * e + if missed { self.cfg.missed_penalty } else { 0.0 }
        };
        SteppingStep { next, reward, fell, missed, u }
    }

    fn apply_pattern(&mut self, amp: f64, lift_scale: f64) {
        let th = amp * self.phase.sin();
        let s = (self.phase - self.cfg.lift_lag).sin();
        let lift = self.cfg.lift_m * lift_scale;
        let targets = [lift * s.max(0.0), lift * (-s).max(0.0)];
        for (leg, t) in self.legs.clone().iter().zip(targets) {
            set_angle_target(&mut self.w, leg.hip, -th);
            set_angle_target(&mut self.w, leg.ankle, th);
            set_lin_target(&mut self.w, leg.knee, t);
        }
    }

    /// (θ_roll, θ̇_roll, stance side) from the current physics state.
    fn roll(&self) -> (f64, f64, i8) {
        let (c, v) = self.com();
        let fl = self.w.bodies[self.legs[0].foot].translation();
        let fr = self.w.bodies[self.legs[1].foot].translation();
        let mid = 0.5 * (fl.x + fr.x) as f64;
        let side: i8 = if c[0] >= mid { 1 } else { -1 };
        let foot = &self.w.bodies[self.legs[if side > 0 { 1 } else { 0 }].foot];
        let (p, fv) = (foot.translation(), foot.linvel());
        let s = side as f64;
        let dx = c[0] - p.x as f64;
        let dy = c[1] - p.y as f64;
        let vx = v[0] - fv.x as f64;
        let vy = v[1] - fv.y as f64;
        let theta = (s * dx).atan2(dy);
        let rate = s * (vx * dy - vy * dx) / (dx * dx + dy * dy);
        (theta, rate, side)
    }

    /// Runs the pattern with amplitude `amp` until the next section, a fall,
    /// or a missed sway (a full cycle without a section). Returns (state, fell, missed).
    fn run_to_section(&mut self, amp: f64) -> (SteppingState, bool, bool) {
        self.amp = amp;
        let dphi = 2.0 * PI * self.cfg.freq_hz * DT;
        let mut advanced = 0.0;
        loop {
            self.apply_pattern(self.amp, 1.0);
            self.w.step();
            self.phase += dphi;
            self.since_section += dphi;
            advanced += dphi;
            if self.trunk_height() < FALL_HEIGHT {
                let (theta, _, side) = self.roll();
                return (SteppingState { roll: theta, phase: 0.0, side }, true, false);
            }
            let (theta, rate, side) = self.roll();
            let crossed = self.prev_side == side && self.prev_rate > 0.0 && rate <= 0.0;
            self.prev_rate = rate;
            self.prev_side = side;
            if crossed && self.since_section >= PI / 4.0 {
                self.since_section = 0.0;
                let nominal = if side > 0 { PI / 2.0 } else { 1.5 * PI };
                let psi = wrap_pi(self.phase - nominal);
                return (SteppingState { roll: theta, phase: psi, side }, false, false);
            }
            if advanced >= 2.0 * PI {
                let nominal = if side > 0 { PI / 2.0 } else { 1.5 * PI };
                return (SteppingState { roll: theta, phase: wrap_pi(self.phase - nominal), side }, false, true);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, us: &[f64]) -> Vec<SteppingStep> {
        let mut sim = SteppingSim::new(SteppingConfig::default(), seed);
        us.iter().map(|&u| sim.step(u)).collect()
    }

    #[test]
    fn deterministic_for_a_seed() {
        let us: Vec<f64> = (0..8).map(|k| -0.01 * k as f64).collect();
        let a = run(3, &us);
        let b = run(3, &us);
        assert_eq!(a, b);
        let c = run(4, &us);
        assert_ne!(a, c, "a different seed should perturb the start");
    }

    #[test]
    fn stands_still_without_pattern() {
        let (sim, track) = SteppingSim::standing(2.0);
        let last = track[track.len() - 1];
        let mid = track[track.len() / 2];
        assert!((last[0] - mid[0]).abs() < 1e-3, "com drifted sideways: {mid:?} → {last:?}");
        assert!((last[1] - mid[1]).abs() < 1e-3, "com height changed: {mid:?} → {last:?}");
        assert!(last[0].abs() < 2e-3, "com not centred: {last:?}");
        assert!(sim.trunk_height() > 0.32, "trunk sagged to {}", sim.trunk_height());
    }

    #[test]
    fn sections_alternate_sides_and_nominal_is_off_target() {
        let steps = run(1, &[0.0; 12]);
        assert!(steps.iter().all(|s| !s.fell && !s.missed), "{steps:?}");
        for w in steps.windows(2) {
            assert_eq!(w[0].next.side, -w[1].next.side, "sections should alternate: {steps:?}");
        }
        let mean: f64 = steps[4..].iter().map(|s| s.next.roll).sum::<f64>() / (steps.len() - 4) as f64;
        let off = (mean - SteppingConfig::default().theta_d).to_degrees().abs();
        assert!(off >= 1.0, "nominal should be clearly off target, is {off}° off (roll {}°)", mean.to_degrees());
    }

    #[test]
    fn left_right_mirror_symmetry() {
        // The pattern is mirror symmetric, so right- and left-stance sections of a
        // steady sway must have (nearly) the same outward roll.
        let steps = run(2, &[-0.07; 16]);
        let (mut r, mut l) = (vec![], vec![]);
        for s in &steps[6..] {
            if s.next.side > 0 {
                r.push(s.next.roll)
            } else {
                l.push(s.next.roll)
            }
        }
        let mr = r.iter().sum::<f64>() / r.len() as f64;
        let ml = l.iter().sum::<f64>() / l.len() as f64;
        assert!((mr - ml).to_degrees().abs() < 0.3, "right {}° vs left {}°", mr.to_degrees(), ml.to_degrees());
    }
}
