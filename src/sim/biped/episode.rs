//! The rapier world of one episode: body, terrain, the active controller's
//! FSM, touchdown and fall detection.
//!
//! An [`Episode`] owns every rapier set, so it is `Clone`: an oracle clones it
//! and simulates ahead. The physics pipeline is scratch space and is rebuilt
//! on clone. Torques are recomputed and re-added every step (rapier keeps
//! added torques until reset). Legs and torso never collide with each other:
//! the body is collision group 1, the terrain group 2.

use std::sync::Arc;

use rapier2d::prelude::*;

use super::gait::{torques, Fsm, GaitSet};
use super::model::{BodyState, LinkState, Side, HALF_EXTENTS, INERTIA, JOINTS, LINKS, MASS, TORSO};
use super::model::{FOOT_COM, L_FOOT, R_FOOT, SHIN_LEN, THIGH_LEN, TORSO_COM};
use super::terrain::Terrain;

/// Physics step (s): 1 kHz, as the gaits were tuned (kd·dt/I must stay < 2
/// for the foot, so 500 Hz is unstable).
pub const DT: f64 = 0.001;
/// Solver iterations per step (prototype setting).
pub const SOLVER_ITERATIONS: usize = 4;
/// Friction coefficient of every collider.
pub const FRICTION: f32 = 1.0;
/// Torso angle beyond which the biped counts as fallen (rad) (S).
pub const FALL_TORSO_ANGLE: f64 = 2.0;

/// Why an episode counts as fallen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum FallReason {
    /// A link other than a foot (index into the model's links) touched the terrain.
    Contact(usize),
    /// |torso angle| exceeded [`FALL_TORSO_ANGLE`].
    TorsoAngle,
}

/// What happened in one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepEvent {
    None,
    /// The swing foot of `side` touched down; the FSM is now in state 0
    /// (right) or 2 (left) and the new stance foot is `side`.
    Touchdown(Side),
    Fall(FallReason),
}

struct Pipeline(PhysicsPipeline);

impl Clone for Pipeline {
    fn clone(&self) -> Self {
        Pipeline(PhysicsPipeline::new())
    }
}

/// One simulated biped on one terrain.
#[derive(Clone)]
pub struct Episode {
    pipeline: Pipeline,
    params: IntegrationParameters,
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    links: [RigidBodyHandle; LINKS],
    /// The terrain's boxes, in [`Terrain::boxes`] order.
    terrain_colliders: Vec<ColliderHandle>,
    pub gaits: Arc<GaitSet>,
    pub terrain: Terrain,
    pub fsm: Fsm,
    /// Time in the current FSM state (s).
    pub t_state: f64,
    /// Simulated time (s).
    pub time: f64,
    pub fallen: Option<FallReason>,
    /// No control torques (for tests of the passive mechanics).
    pub passive: bool,
    /// Physics step (s), [`DT`] unless changed with [`Episode::with_dt`].
    pub dt: f64,
    /// Feet in contact with the terrain after the last step: [right, left].
    pub foot_contact: [bool; 2],
}

fn v2(x: f64, y: f64) -> Vector {
    Vector::new(x as f32, y as f32)
}

/// Half extents and centre of the collider of a terrain box (x0, x1, top):
/// 1 m deep below its top.
fn terrain_box((x0, x1, top): (f64, f64, f64)) -> (Vector, Vector) {
    let depth = 1.0;
    (v2((x1 - x0) / 2.0, depth / 2.0), v2((x0 + x1) / 2.0, top - depth / 2.0))
}

impl Episode {
    /// A biped in state `body` on `terrain`, its controller at `fsm` (just
    /// entered: the state timer starts at 0).
    pub fn new(gaits: Arc<GaitSet>, terrain: Terrain, body: &BodyState, fsm: Fsm) -> Episode {
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        let mut impulse_joints = ImpulseJointSet::new();
        let body_groups = InteractionGroups::new(Group::GROUP_1, Group::GROUP_2, InteractionTestMode::And);
        let ground_groups = InteractionGroups::new(Group::GROUP_2, Group::GROUP_1, InteractionTestMode::And);

        let ground = bodies.insert(RigidBodyBuilder::fixed());
        let mut terrain_colliders = Vec::new();
        for b in terrain.boxes() {
            let (half, centre) = terrain_box(b);
            let c = ColliderBuilder::cuboid(half.x, half.y)
                .translation(centre)
                .friction(FRICTION)
                .collision_groups(ground_groups)
                .user_data(0);
            terrain_colliders.push(colliders.insert_with_parent(c, ground, &mut bodies));
        }

        let mut links = [RigidBodyHandle::invalid(); LINKS];
        for (i, l) in body.links.iter().enumerate() {
            let rb = RigidBodyBuilder::dynamic()
                .translation(v2(l.x, l.y))
                .rotation(l.angle as f32)
                .linvel(v2(l.vx, l.vy))
                .angvel(l.omega as f32)
                .can_sleep(false);
            let h = bodies.insert(rb);
            let (hx, hy) = HALF_EXTENTS[i];
            let c = ColliderBuilder::cuboid(hx as f32, hy as f32)
                .mass_properties(MassProperties::new(Vector::ZERO, MASS[i] as f32, INERTIA[i] as f32))
                .friction(FRICTION)
                .collision_groups(body_groups)
                .user_data(i as u128 + 1);
            colliders.insert_with_parent(c, h, &mut bodies);
            links[i] = h;
        }
        // Anchors in each link's COM frame: (parent side, child side).
        let hip = (v2(-TORSO_COM.0, -TORSO_COM.1), v2(0.0, THIGH_LEN / 2.0));
        let knee = (v2(0.0, -THIGH_LEN / 2.0), v2(0.0, SHIN_LEN / 2.0));
        let ankle = (v2(0.0, -SHIN_LEN / 2.0), v2(-FOOT_COM.0, -FOOT_COM.1));
        for (j, &(p, c, lo, hi)) in JOINTS.iter().enumerate() {
            let (a1, a2) = [hip, knee, ankle][j % 3];
            let joint = RevoluteJointBuilder::new()
                .local_anchor1(a1)
                .local_anchor2(a2)
                .limits([lo as f32, hi as f32])
                .contacts_enabled(false);
            impulse_joints.insert(links[p], links[c], joint, true);
        }

        let mut params = IntegrationParameters::default();
        params.dt = DT as f32;
        params.num_solver_iterations = SOLVER_ITERATIONS;
        Episode {
            pipeline: Pipeline(PhysicsPipeline::new()),
            params,
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders,
            impulse_joints,
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            links,
            terrain_colliders,
            gaits,
            terrain,
            fsm,
            t_state: 0.0,
            time: 0.0,
            fallen: None,
            passive: false,
            dt: DT,
            foot_contact: [false; 2],
        }
    }

    /// The same episode stepped at `dt` seconds (the gaits were tuned at
    /// [`DT`]; other steps change their behaviour).
    pub fn with_dt(mut self, dt: f64) -> Episode {
        self.dt = dt;
        self.params.dt = dt as f32;
        self
    }

    /// Moves the terrain's boxes to those of `terrain`, which must have as
    /// many boxes (stairs at other heights, say). Only the colliders that
    /// change are touched. Meant for a stair far ahead of the body (see
    /// [`Episode::clear_of`]): until the body comes near it, the step does not
    /// depend on where the stair is.
    pub fn move_terrain(&mut self, terrain: Terrain) {
        let boxes = terrain.boxes();
        assert_eq!(boxes.len(), self.terrain_colliders.len(), "move_terrain: the box count must not change");
        for (b, h) in boxes.into_iter().zip(&self.terrain_colliders) {
            let (half, centre) = terrain_box(b);
            let c = &mut self.colliders[*h];
            if c.shape().as_cuboid().map(|q| q.half_extents) != Some(half) {
                c.set_shape(SharedShape::cuboid(half.x, half.y));
            }
            if c.position_wrt_parent().map(|p| p.translation) != Some(centre) {
                c.set_translation_wrt_parent(centre);
            }
        }
        self.terrain = terrain;
    }

    /// Every link's bounding box ends at least `margin` metres before `x`.
    pub fn clear_of(&self, x: f64, margin: f64) -> bool {
        self.links.iter().enumerate().all(|(i, h)| {
            let rb = &self.bodies[*h];
            let (hx, hy) = HALF_EXTENTS[i];
            let a = rb.rotation().angle() as f64;
            rb.translation().x as f64 + a.cos().abs() * hx + a.sin().abs() * hy < x - margin
        })
    }

    /// The body's state, read from rapier (each body's origin is its COM).
    pub fn body(&self) -> BodyState {
        let mut b = BodyState::default();
        for (i, h) in self.links.iter().enumerate() {
            let rb = &self.bodies[*h];
            let t = rb.translation();
            let v = rb.linvel();
            b.links[i] = LinkState {
                x: t.x as f64,
                y: t.y as f64,
                angle: rb.rotation().angle() as f64,
                vx: v.x as f64,
                vy: v.y as f64,
                omega: rb.angvel() as f64,
            };
        }
        b
    }

    /// Adds `dv` (m/s) to every link's horizontal velocity: a small push
    /// that moves no collider (for perturbation checks).
    pub fn push(&mut self, dv: f64) {
        crate::sim::stepping::push_x(&mut self.bodies, &self.links, dv);
    }

    /// Switches controller, keeping the FSM state (seed §2.2: transitions
    /// between the FSMs happen at foot placements, states 0 and 2).
    pub fn switch_gait(&mut self, gait: usize) {
        self.fsm.gait = gait;
    }

    /// Advances one physics step and the FSM.
    pub fn step(&mut self) -> StepEvent {
        if let Some(r) = self.fallen {
            return StepEvent::Fall(r);
        }
        let b = self.body();
        let tau = if self.passive { [0.0; 6] } else { torques(&self.gaits.gaits[self.fsm.gait], self.fsm, &b) };
        self.set_joint_torques(&tau);
        self.advance_physics();
        self.time += self.dt;
        self.t_state += self.dt;
        self.after_physics()
    }

    /// One rapier step with the torques set.
    fn advance_physics(&mut self) {
        self.pipeline.0.step(
            Vector::new(0.0, -9.81),
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
    }

    /// Replaces the torques on the links with joint torques `tau` (+τ on the
    /// child, −τ on the parent of each joint, index as [`JOINTS`]).
    ///
    /// The net torque of each link is summed in f32 in the order in which 12
    /// separate `add_torque` calls (joint by joint, child then parent) would
    /// accumulate it in rapier, so the torques are bit-identical to those
    /// calls; each body is borrowed mutably once instead of three or four
    /// times (every mutable borrow goes through rapier's change tracking).
    fn set_joint_torques(&mut self, tau: &[f64; 6]) {
        let mut net = [0.0f32; LINKS];
        for (j, &(p, c, _, _)) in JOINTS.iter().enumerate() {
            let t = tau[j] as f32;
            net[c] += t;
            net[p] += -t;
        }
        for (h, t) in self.links.iter().zip(net) {
            let rb = &mut self.bodies[*h];
            rb.reset_torques(false);
            rb.add_torque(t, true);
        }
    }

    /// Reads the contacts and the torso angle after a physics step, then
    /// advances the FSM.
    fn after_physics(&mut self) -> StepEvent {
        self.foot_contact = [false; 2];
        for pair in self.narrow_phase.contact_pairs() {
            if !pair.has_any_active_contact() {
                continue;
            }
            let u = self.colliders[pair.collider1].user_data.max(self.colliders[pair.collider2].user_data);
            if u == 0 {
                continue;
            }
            let link = (u - 1) as usize;
            match link {
                R_FOOT => self.foot_contact[0] = true,
                L_FOOT => self.foot_contact[1] = true,
                other => self.fallen = Some(FallReason::Contact(other)),
            }
        }
        if self.bodies[self.links[TORSO]].rotation().angle().abs() as f64 > FALL_TORSO_ANGLE {
            self.fallen = Some(FallReason::TorsoAngle);
        }
        if let Some(r) = self.fallen {
            return StepEvent::Fall(r);
        }

        let gait = &self.gaits.gaits[self.fsm.gait];
        if self.fsm.timed() {
            if self.t_state >= gait.dt - 1e-9 {
                self.fsm = self.fsm.next();
                self.t_state = 0.0;
            }
        } else {
            let swing = self.fsm.stance().other();
            let touching = match swing {
                Side::Right => self.foot_contact[0],
                Side::Left => self.foot_contact[1],
            };
            if touching {
                self.fsm = self.fsm.next();
                self.t_state = 0.0;
                return StepEvent::Touchdown(swing);
            }
        }
        StepEvent::None
    }

    /// Hip position (x, y).
    pub fn hip(&self) -> (f64, f64) {
        self.body().hip().0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::biped::model::Coords;

    fn start(gait: usize, state: u8) -> Episode {
        Episode::new(
            Arc::new(GaitSet::builtin()),
            Terrain::flat(),
            &Coords::simbicon_start().to_body(),
            Fsm { gait, state },
        )
    }

    #[test]
    fn world_reads_back_the_initial_state() {
        let b = Coords::simbicon_start().to_body();
        let e = start(0, 0);
        let r = e.body();
        for i in 0..LINKS {
            assert!((r.links[i].x - b.links[i].x).abs() < 1e-6);
            assert!((r.links[i].angle - b.links[i].angle).abs() < 1e-6);
            assert!((r.links[i].omega - b.links[i].omega).abs() < 1e-5);
        }
    }

    /// The one-borrow-per-body torque path gives the same bits as the
    /// 12 separate `add_torque` calls it replaced, step after step.
    #[test]
    fn net_link_torques_match_separate_add_torque_calls() {
        let mut a = start(0, 1);
        let mut b = start(0, 1);
        let mut events = 0;
        for _ in 0..1500 {
            let tau = torques(&a.gaits.gaits[a.fsm.gait], a.fsm, &a.body());
            assert!(tau.iter().all(|t| *t != 0.0), "{tau:?}");
            a.set_joint_torques(&tau);
            for h in &b.links {
                b.bodies[*h].reset_torques(false);
            }
            for (j, &(p, c, _, _)) in JOINTS.iter().enumerate() {
                let t = tau[j] as f32;
                b.bodies[b.links[c]].add_torque(t, true);
                b.bodies[b.links[p]].add_torque(-t, true);
            }
            for h in &a.links {
                assert_eq!(a.bodies[*h].user_torque().to_bits(), b.bodies[*h].user_torque().to_bits());
            }
            a.advance_physics();
            b.advance_physics();
            for e in [&mut a, &mut b] {
                e.time += e.dt;
                e.t_state += e.dt;
            }
            let (ea, eb) = (a.after_physics(), b.after_physics());
            assert_eq!(ea, eb);
            events += (ea != StepEvent::None) as usize;
            assert_eq!(a.body(), b.body());
        }
        assert!(events >= 4, "only {events} touchdowns in 1.5 s");
    }
}
