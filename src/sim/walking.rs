//! Sagittal-plane walking of the small humanoid (seed 000, Figs. 10, 11).
//!
//! Same bodies as [`super::stepping`] seen from the side (x forward, trunk
//! 0.10 m deep, feet 0.10 m long, shifted 0.01 m forward of the ankle); both
//! hips at the same point; the legs do not collide with each other.
//!
//! Pattern (spec "Walking"): φ̇ = 2π·1.5 Hz; hip pitch θ_L = (A0w + u(k)) sin φ,
//! θ_R = −θ_L (positive = leg forward); ankle pitch = −hip pitch; foot lift
//! 0.025·max(0, cos φ) on the left, 0.025·max(0, −cos φ) on the right (the
//! swinging leg lifts). The lift is 25 mm, not the prototype's 15 mm: with
//! 15 mm the swing foot scuffed and the robot fell from u = 0.14 on (0.10 m/s
//! at best); with 25 mm, measured (seed 1, sections 10–40, constant u):
//! u = 0 → 0.017 m/s, 0.02 → 0.035, 0.16 → 0.168, 0.18 → 0.191, 0.20 →
//! 0.223, 0.22 falls. Hip and ankle motors are capped at 1.5 N·m: without a
//! cap speed just grows with amplitude and nothing can fall.
//!
//! **The nominal pattern is deliberately poor**: A0w = 0.02 rad (the spec's
//! prototype used 0.10), so the robot marks time almost on the spot and the
//! learner has to discover larger amplitudes. Actions are clamped to
//! u ∈ [0, 0.28] rad, past the first falling constant u ≈ 0.22 rad: the
//! fastest action is not the clamp, and a learner that pushes its
//! amplitude too far falls (the episode ends with the fall reward).
//!
//! Section at φ = kπ (once per step). State x = (trunk pitch (rad), pitch rate
//! (rad/s), forward COM velocity (m/s)). Reward = forward COM progress over the
//! section (m) − 0.1·pitch²; a fall (trunk centre below 0.2 m or |pitch| > 1
//! rad) gives −1 and ends the episode. Speed = progress / section duration.

use rand::{Rng, SeedableRng};
use rapier2d::prelude::*;

use std::f64::consts::PI;

use super::stepping::{
    add_box, add_leg, com, new_world, push_x, set_angle_target, set_lin_target, Leg, DT, FALL_HEIGHT,
};

#[derive(Debug, Clone, PartialEq)]
pub struct WalkingConfig {
    /// Pattern frequency (Hz); one section per half cycle.
    pub freq_hz: f64,
    /// Nominal hip pitch amplitude A0w (rad).
    pub a0: f64,
    /// Foot lift (m).
    pub lift_m: f64,
    /// Hip and ankle torque limit (N·m).
    pub torque_limit: f64,
    /// Actions are clamped to [u_min, u_max] (rad).
    pub u_min: f64,
    pub u_max: f64,
    /// Scale of the seeded start perturbation (initial forward velocity, m/s).
    pub start_velocity_m_s: f64,
    /// Weight of the pitch² penalty in the reward.
    pub pitch_weight: f64,
    pub fall_reward: f64,
    /// Trunk mass (kg); a disturbance parameter (model variation).
    pub trunk_mass_kg: f64,
    /// Friction coefficient of ground and feet; a disturbance parameter.
    pub friction: f64,
}

impl Default for WalkingConfig {
    fn default() -> Self {
        Self {
            freq_hz: 1.5,
            a0: 0.02,
            lift_m: 0.025,
            torque_limit: 1.5,
            u_min: 0.0,
            u_max: 0.28,
            start_velocity_m_s: 0.02,
            pitch_weight: 0.1,
            fall_reward: -1.0,
            trunk_mass_kg: 3.0,
            friction: 1.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkingState {
    /// Trunk pitch (rad, positive = leaning back, counter-clockwise with x forward).
    pub pitch: f64,
    pub pitch_rate: f64,
    /// Forward COM velocity (m/s).
    pub velocity: f64,
}

impl WalkingState {
    pub fn to_vec(&self) -> Vec<f64> {
        vec![self.pitch, self.pitch_rate, self.velocity]
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WalkingStep {
    pub next: WalkingState,
    pub reward: f64,
    pub fell: bool,
    /// COM forward progress over the section (m).
    pub progress: f64,
    /// Mean forward speed over the section (m/s).
    pub speed: f64,
    pub u: f64,
}

pub struct WalkingSim {
    pub cfg: WalkingConfig,
    w: PhysicsWorld,
    trunk: RigidBodyHandle,
    legs: [Leg; 2], // [left, right]
    bodies: Vec<RigidBodyHandle>,
    phase: f64,
    state: WalkingState,
    done: bool,
    section_index: u64,
}

impl WalkingSim {
    /// Builds the robot, settles 0.5 s, gives a seeded forward push, ramps the
    /// amplitude and lift in over one cycle (to φ = 2π, a section) and returns.
    pub fn new(cfg: WalkingConfig, seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut sim = Self::build(cfg);
        for _ in 0..500 {
            sim.apply_pattern(0.0, 0.0);
            sim.w.step();
        }
        let v0 = sim.cfg.start_velocity_m_s * (2.0 * rng.random::<f64>() - 1.0);
        push_x(&mut sim.w.bodies, &sim.bodies, v0);
        let dphi = 2.0 * PI * sim.cfg.freq_hz * DT;
        let steps = (2.0 * PI / dphi).round() as usize;
        for i in 0..steps {
            let s = i as f64 / steps as f64;
            sim.apply_pattern(sim.cfg.a0 * s, s);
            sim.w.step();
            sim.phase = (i + 1) as f64 * dphi;
        }
        sim.section_index = 2;
        sim.state = sim.measure();
        sim
    }

    fn build(cfg: WalkingConfig) -> Self {
        let mut w = new_world(cfg.friction);
        let trunk = add_box(&mut w, (0.0, 0.34), (0.05, 0.12), cfg.trunk_mass_kg, cfg.friction);
        let tl = Some(cfg.torque_limit);
        let left = add_leg(&mut w, trunk, 0.0, (0.05, 0.01), 0.01, tl, cfg.friction);
        let right = add_leg(&mut w, trunk, 0.0, (0.05, 0.01), 0.01, tl, cfg.friction);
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
            state: WalkingState { pitch: 0.0, pitch_rate: 0.0, velocity: 0.0 },
            done: false,
            section_index: 0,
        }
    }

    /// A robot with no pattern, for tests: the COM track over `seconds`.
    pub fn standing(seconds: f64) -> (Self, Vec<[f64; 2]>) {
        let mut sim = Self::build(WalkingConfig::default());
        let n = (seconds / DT).round() as usize;
        let mut track = Vec::with_capacity(n);
        for _ in 0..n {
            sim.apply_pattern(0.0, 0.0);
            sim.w.step();
            track.push(sim.com().0);
        }
        (sim, track)
    }

    pub fn state(&self) -> WalkingState {
        self.state
    }

    pub fn is_done(&self) -> bool {
        self.done
    }

    pub fn com(&self) -> ([f64; 2], [f64; 2]) {
        com(&self.w, &self.bodies)
    }

    pub fn trunk_height(&self) -> f64 {
        self.w.bodies[self.trunk].translation().y as f64
    }

    fn measure(&self) -> WalkingState {
        let t = &self.w.bodies[self.trunk];
        WalkingState { pitch: t.rotation().angle() as f64, pitch_rate: t.angvel() as f64, velocity: self.com().1[0] }
    }

    fn apply_pattern(&mut self, amp: f64, lift_scale: f64) {
        let th = amp * self.phase.sin();
        let c = self.phase.cos();
        let lift = self.cfg.lift_m * lift_scale;
        let legs = self.legs;
        for (leg, (hip, l)) in legs.iter().zip([(th, lift * c.max(0.0)), (-th, lift * (-c).max(0.0))]) {
            set_angle_target(&mut self.w, leg.hip, hip);
            set_angle_target(&mut self.w, leg.ankle, -hip);
            set_lin_target(&mut self.w, leg.knee, l);
        }
    }

    /// A fore-aft push: `dv` (m/s, + = forward) added to every body's velocity.
    pub fn push(&mut self, dv: f64) {
        push_x(&mut self.w.bodies, &self.bodies, dv);
    }

    /// Applies u(k) (clamped) for one step, to the next section φ = (k+1)π.
    pub fn step(&mut self, u: f64) -> WalkingStep {
        let u = u.clamp(self.cfg.u_min, self.cfg.u_max);
        if self.done {
            return WalkingStep { next: self.state, reward: 0.0, fell: true, progress: 0.0, speed: 0.0, u };
        }
        let amp = self.cfg.a0 + u;
        let dphi = 2.0 * PI * self.cfg.freq_hz * DT;
        let end = (self.section_index + 1) as f64 * PI;
        let x0 = self.com().0[0];
        let mut t = 0.0;
        let mut fell = false;
        while self.phase < end - 0.5 * dphi {
            self.apply_pattern(amp, 1.0);
            self.w.step();
            self.phase += dphi;
            t += DT;
            let pitch = self.w.bodies[self.trunk].rotation().angle() as f64;
            if self.trunk_height() < FALL_HEIGHT || pitch.abs() > 1.0 {
                fell = true;
                break;
            }
        }
        self.section_index += 1;
        let next = self.measure();
        self.state = next;
        let progress = self.com().0[0] - x0;
        let speed = if t > 0.0 { progress / t } else { 0.0 };
        let reward = if fell {
            self.done = true;
            self.cfg.fall_reward
        } else {
            progress - self.cfg.pitch_weight * next.pitch * next.pitch
        };
        WalkingStep { next, reward, fell, progress, speed, u }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_for_a_seed() {
        let us = [0.05, 0.06, 0.07, 0.08, 0.1, 0.1];
        let run = |seed| {
            let mut s = WalkingSim::new(WalkingConfig::default(), seed);
            us.iter().map(|&u| s.step(u)).collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn stands_still_without_pattern() {
        let (sim, track) = WalkingSim::standing(2.0);
        let (mid, last) = (track[track.len() / 2], track[track.len() - 1]);
        assert!((last[0] - mid[0]).abs() < 1e-3, "com drifted: {mid:?} → {last:?}");
        assert!((last[1] - mid[1]).abs() < 1e-3, "com height changed: {mid:?} → {last:?}");
        assert!(sim.trunk_height() > 0.32);
    }

    #[test]
    fn larger_amplitude_walks_faster_and_nominal_barely_moves() {
        let speed = |u: f64| {
            let mut s = WalkingSim::new(WalkingConfig::default(), 1);
            let steps: Vec<_> = (0..20).map(|_| s.step(u)).collect();
            assert!(steps.iter().all(|s| !s.fell), "u = {u} fell");
            steps[5..].iter().map(|s| s.speed).sum::<f64>() / 15.0
        };
        let (v0, v1) = (speed(0.0), speed(0.12));
        assert!(v0.abs() < 0.05, "nominal should barely move, walks {v0} m/s");
        assert!(v1 > v0 + 0.08, "u = 0.12 should walk clearly faster: {v1} vs {v0}");
    }
}
