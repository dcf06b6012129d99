//! The Bip7 body (spec `biped.md`, "Body"): link masses, inertias and
//! geometry, joint limits, and the kinematic state of the seven links.
//!
//! Conventions: x forward, y up, angles counter-clockwise in radians, every
//! link at angle 0 in the upright pose (torso up, legs down, feet flat with
//! the toe at +x). So a positive hip angle swings the thigh forward and a
//! negative knee angle bends the knee the human way. Relative joint angles are
//! child minus parent.

use serde::{Deserialize, Serialize};

/// Link indices into [`BodyState::links`].
pub const TORSO: usize = 0;
pub const R_THIGH: usize = 1;
pub const R_SHIN: usize = 2;
pub const R_FOOT: usize = 3;
pub const L_THIGH: usize = 4;
pub const L_SHIN: usize = 5;
pub const L_FOOT: usize = 6;
pub const LINKS: usize = 7;

/// Link names, in index order (used for column names).
pub const LINK_NAMES: [&str; LINKS] = ["torso", "r_thigh", "r_shin", "r_foot", "l_thigh", "l_shin", "l_foot"];

/// Mass (kg) and inertia about the COM (kg m²) per link (S).
pub const MASS: [f64; LINKS] = [70.0, 5.0, 4.0, 1.0, 5.0, 4.0, 1.0];
pub const INERTIA: [f64; LINKS] = [1.475, 0.0885, 0.0696, 0.01, 0.0885, 0.0696, 0.01];

/// Collider half extents (half width, half height) in the link frame.
pub const HALF_EXTENTS: [(f64, f64); LINKS] =
    [(0.05, 0.24), (0.04, 0.225), (0.025, 0.225), (0.08, 0.02), (0.04, 0.225), (0.025, 0.225), (0.08, 0.02)];

pub const THIGH_LEN: f64 = 0.45;
pub const SHIN_LEN: f64 = 0.45;
/// Hip → torso COM, in the torso frame.
pub const TORSO_COM: (f64, f64) = (0.0, 0.24);
/// Ankle → foot COM, in the foot frame.
pub const FOOT_COM: (f64, f64) = (0.04, -0.02);
/// Heel and toe corners relative to the ankle, in the foot frame.
pub const HEEL: (f64, f64) = (-0.04, -0.04);
pub const TOE: (f64, f64) = (0.12, -0.04);

/// A leg.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Side {
    Right,
    Left,
}

impl Side {
    pub fn other(self) -> Side {
        match self {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        }
    }
    /// (thigh, shin, foot) link indices.
    pub fn links(self) -> (usize, usize, usize) {
        match self {
            Side::Right => (R_THIGH, R_SHIN, R_FOOT),
            Side::Left => (L_THIGH, L_SHIN, L_FOOT),
        }
    }
}

/// Joint index: (parent link, child link, lower limit, upper limit) in rad.
/// Hips [−1, 3], knees [−3, −0.02] (S, enforced here), ankles ±1.57 (G).
pub const JOINTS: [(usize, usize, f64, f64); 6] = [
    (TORSO, R_THIGH, -1.0, 3.0),
    (R_THIGH, R_SHIN, -3.0, -0.02),
    (R_SHIN, R_FOOT, -1.57, 1.57),
    (TORSO, L_THIGH, -1.0, 3.0),
    (L_THIGH, L_SHIN, -3.0, -0.02),
    (L_SHIN, L_FOOT, -1.57, 1.57),
];

/// Pose and velocity of one link's centre of mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LinkState {
    pub x: f64,
    pub y: f64,
    pub angle: f64,
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
}

/// The kinematic state of the whole body (world frame, per link COM).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct BodyState {
    pub links: [LinkState; LINKS],
}

pub fn rot(a: f64, (x, y): (f64, f64)) -> (f64, f64) {
    let (s, c) = a.sin_cos();
    (c * x - s * y, s * x + c * y)
}

/// Generalised coordinates: hip position and velocity, torso angle and rate,
/// and the six relative joint angles and rates (the original applet's order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coords {
    pub hip: (f64, f64),
    pub hip_v: (f64, f64),
    pub torso: (f64, f64),
    /// (angle, rate) of r-hip, r-knee, r-ankle, l-hip, l-knee, l-ankle.
    pub joints: [(f64, f64); 6],
}

impl Coords {
    /// The original SIMBICON start state (spec, "Body").
    pub fn simbicon_start() -> Coords {
        let s = [
            0.463, 0.98, 0.898, -0.229, 0.051, 0.276, -0.221, -1.430, -0.217, 0.086, 0.298, -3.268, -0.601, 3.167,
            0.360, 0.697, 0.241, 3.532,
        ];
        Coords {
            hip: (s[0], s[2]),
            hip_v: (s[1], s[3]),
            torso: (s[4], s[5]),
            joints: [(s[6], s[7]), (s[8], s[9]), (s[14], s[15]), (s[10], s[11]), (s[12], s[13]), (s[16], s[17])],
        }
    }

    /// Forward kinematics: the COM pose and velocity of every link.
    pub fn to_body(&self) -> BodyState {
        let mut b = BodyState::default();
        let (tq, tw) = self.torso;
        let set = |b: &mut BodyState, i: usize, joint: (f64, f64), jv: (f64, f64), a: f64, w: f64, com: (f64, f64)| {
            let r = rot(a, com);
            b.links[i] = LinkState {
                x: joint.0 + r.0,
                y: joint.1 + r.1,
                angle: a,
                vx: jv.0 - w * r.1,
                vy: jv.1 + w * r.0,
                omega: w,
            };
        };
        set(&mut b, TORSO, self.hip, self.hip_v, tq, tw, TORSO_COM);
        for (side, k) in [(Side::Right, 0), (Side::Left, 3)] {
            let (th, sh, ft) = side.links();
            let a_th = tq + self.joints[k].0;
            let w_th = tw + self.joints[k].1;
            set(&mut b, th, self.hip, self.hip_v, a_th, w_th, (0.0, -THIGH_LEN / 2.0));
            let r = rot(a_th, (0.0, -THIGH_LEN));
            let knee = (self.hip.0 + r.0, self.hip.1 + r.1);
            let knee_v = (self.hip_v.0 - w_th * r.1, self.hip_v.1 + w_th * r.0);
            let a_sh = a_th + self.joints[k + 1].0;
            let w_sh = w_th + self.joints[k + 1].1;
            set(&mut b, sh, knee, knee_v, a_sh, w_sh, (0.0, -SHIN_LEN / 2.0));
            let r = rot(a_sh, (0.0, -SHIN_LEN));
            let ankle = (knee.0 + r.0, knee.1 + r.1);
            let ankle_v = (knee_v.0 - w_sh * r.1, knee_v.1 + w_sh * r.0);
            set(&mut b, ft, ankle, ankle_v, a_sh + self.joints[k + 2].0, w_sh + self.joints[k + 2].1, FOOT_COM);
        }
        b
    }
}

impl BodyState {
    /// The hip joint position and velocity (from the torso).
    pub fn hip(&self) -> ((f64, f64), (f64, f64)) {
        let t = &self.links[TORSO];
        let r = rot(t.angle, (-TORSO_COM.0, -TORSO_COM.1));
        ((t.x + r.0, t.y + r.1), (t.vx - t.omega * r.1, t.vy + t.omega * r.0))
    }

    /// The ankle position of a foot.
    pub fn ankle(&self, side: Side) -> (f64, f64) {
        let f = &self.links[side.links().2];
        let r = rot(f.angle, (-FOOT_COM.0, -FOOT_COM.1));
        (f.x + r.0, f.y + r.1)
    }

    fn foot_point(&self, side: Side, p: (f64, f64)) -> (f64, f64) {
        let a = self.ankle(side);
        let r = rot(self.links[side.links().2].angle, p);
        (a.0 + r.0, a.1 + r.1)
    }
    pub fn heel(&self, side: Side) -> (f64, f64) {
        self.foot_point(side, HEEL)
    }
    pub fn toe(&self, side: Side) -> (f64, f64) {
        self.foot_point(side, TOE)
    }

    /// Whole-body centre of mass (x, y) and its velocity (vx, vy).
    pub fn com(&self) -> (f64, f64, f64, f64) {
        let m: f64 = MASS.iter().sum();
        let mut c = (0.0, 0.0, 0.0, 0.0);
        for (l, mi) in self.links.iter().zip(MASS) {
            c.0 += mi * l.x;
            c.1 += mi * l.y;
            c.2 += mi * l.vx;
            c.3 += mi * l.vy;
        }
        (c.0 / m, c.1 / m, c.2 / m, c.3 / m)
    }

    /// Kinetic energy (J).
    pub fn kinetic_energy(&self) -> f64 {
        self.links
            .iter()
            .enumerate()
            .map(|(i, l)| 0.5 * MASS[i] * (l.vx * l.vx + l.vy * l.vy) + 0.5 * INERTIA[i] * l.omega * l.omega)
            .sum()
    }

    /// Potential energy (J) with g = 9.81.
    pub fn potential_energy(&self) -> f64 {
        self.links.iter().zip(MASS).map(|(l, m)| m * 9.81 * l.y).sum()
    }

    /// The same body with left and right legs exchanged (planar: the legs
    /// share the plane, so this is the mirrored stance).
    pub fn swapped(&self) -> BodyState {
        let mut b = *self;
        for (r, l) in [(R_THIGH, L_THIGH), (R_SHIN, L_SHIN), (R_FOOT, L_FOOT)] {
            b.links.swap(r, l);
        }
        b
    }

    /// The same body moved by dx, dy.
    pub fn shifted(&self, dx: f64, dy: f64) -> BodyState {
        let mut b = *self;
        for l in b.links.iter_mut() {
            l.x += dx;
            l.y += dy;
        }
        b
    }

    /// Relative joint angle and rate of joint `j` (index into [`JOINTS`]).
    pub fn joint(&self, j: usize) -> (f64, f64) {
        let (p, c, _, _) = JOINTS[j];
        (self.links[c].angle - self.links[p].angle, self.links[c].omega - self.links[p].omega)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn forward_kinematics_closes_the_chain() {
        let b = Coords::simbicon_start().to_body();
        let (hip, hip_v) = b.hip();
        assert!((hip.0 - 0.463).abs() < 1e-12 && (hip.1 - 0.898).abs() < 1e-12);
        assert!((hip_v.0 - 0.98).abs() < 1e-12 && (hip_v.1 + 0.229).abs() < 1e-12);
        // Both feet start near the ground (y ≈ 0 at the lowest corner).
        for s in [Side::Right, Side::Left] {
            let low = b.heel(s).1.min(b.toe(s).1);
            assert!(low.abs() < 0.05, "{s:?} foot lowest point {low}");
        }
        // Relative joint angles read back.
        assert!((b.joint(0).0 + 0.221).abs() < 1e-12);
        assert!((b.joint(4).0 + 0.601).abs() < 1e-12);
        assert!((b.joint(5).1 - 3.532).abs() < 1e-12);
    }

    #[test]
    fn link_velocities_match_finite_differences_of_positions() {
        let c = Coords::simbicon_start();
        let h = 1e-6;
        let mut c2 = c;
        c2.hip.0 += h * c.hip_v.0;
        c2.hip.1 += h * c.hip_v.1;
        c2.torso.0 += h * c.torso.1;
        for j in 0..6 {
            c2.joints[j].0 += h * c.joints[j].1;
        }
        let (b, b2) = (c.to_body(), c2.to_body());
        for i in 0..LINKS {
            let fd = ((b2.links[i].x - b.links[i].x) / h, (b2.links[i].y - b.links[i].y) / h);
            assert!((fd.0 - b.links[i].vx).abs() < 1e-4 && (fd.1 - b.links[i].vy).abs() < 1e-4, "link {i}");
        }
    }

    #[test]
    fn swapping_twice_is_identity() {
        let b = Coords::simbicon_start().to_body();
        assert_eq!(b.swapped().swapped(), b);
        assert_ne!(b.swapped(), b);
        let (c, c2) = (b.com(), b.swapped().com());
        assert!((c.0 - c2.0).abs() < 1e-12 && (c.3 - c2.3).abs() < 1e-12);
    }
}
