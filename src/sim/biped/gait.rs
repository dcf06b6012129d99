//! SIMBICON gaits as data and the control law (spec `biped.md`, "SIMBICON
//! control"; Yin, Loken & van de Panne 2007, cited as [2] in seed 001).
//!
//! A gait is a 4-state FSM: states 0 and 2 end after `dt` s, states 1 and 3
//! at swing-foot touchdown; states 0–1 stand on the right foot, 2–3 on the
//! left (seed Fig. 2: state 0 begins at right-foot touchdown). The swing hip
//! tracks a world-frame target with the balance feedback
//! θd = θd0 + cd·d + cv·v (seed §2.1); the torso is held by a virtual PD
//! torque realised through the stance hip (τ_stance = −τ_torso − τ_swing), so
//! no external torque ever acts on the body.

use serde::{Deserialize, Serialize};

use super::model::{BodyState, Side, JOINTS, TORSO};
use super::BipedError;

/// PD gains on every joint and on the torso (S).
pub const KP: f64 = 300.0;
pub const KD: f64 = 30.0;
/// Torque limit (N m) on every joint (S).
pub const TORQUE_LIMIT: f64 = 1000.0;
/// Clamp of the swing-hip world target (rad) (S).
pub const SWING_HIP_RANGE: (f64, f64) = (-0.4, 1.6);

/// Targets and balance gains of one FSM state (and its mirror).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StateParams {
    /// Balance gain on d = hip x − stance heel x (rad/m).
    pub cd: f64,
    /// Balance gain on the hip's horizontal velocity (rad s/m).
    pub cv: f64,
    /// Torso target, world frame (rad).
    pub torso: f64,
    /// Swing-hip target, world frame (rad), before feedback.
    pub swing_hip: f64,
    pub swing_knee: f64,
    pub swing_ankle: f64,
    pub stance_knee: f64,
    pub stance_ankle: f64,
}

/// One controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gait {
    pub name: String,
    /// Duration of states 0 and 2 (s).
    pub dt: f64,
    pub state0: StateParams,
    pub state1: StateParams,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct GaitFile {
    gait: Vec<Gait>,
}

/// The gait file shipped with the crate (`pipelines/gaits.toml`), compiled in
/// for tests and tools. The stages `stairs_dataset` and `supervisor_eval`
/// read the gait file as an input instead (see [`GaitSet::load`]), so that
/// editing it makes exactly their outputs stale.
pub const GAITS_TOML: &str = include_str!("../../../pipelines/gaits.toml");

/// A controller name is non-empty and made of ASCII letters, digits and `_`
/// (it names columns: `success_<name>`).
pub fn valid_name(name: &str) -> bool {
    !name.is_empty() && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// The controllers, in priority order (in `pipelines/gaits.toml`: walk, slow walk, high step, tall step).
#[derive(Debug, Clone, PartialEq)]
pub struct GaitSet {
    pub gaits: Vec<Gait>,
}

impl GaitSet {
    /// Parses a gait file; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<GaitSet, BipedError> {
        let f: GaitFile = toml::from_str(text)
            .map_err(|e| BipedError::GaitFile { path: origin.to_string(), message: e.to_string() })?;
        let bad = |message: String| BipedError::GaitFile { path: origin.to_string(), message };
        if f.gait.is_empty() {
            return Err(bad("no [[gait]] tables: at least one controller is needed".into()));
        }
        for (i, g) in f.gait.iter().enumerate() {
            if !valid_name(&g.name) {
                return Err(bad(format!(
                    "gait {}: name `{}` must be non-empty snake_case (letters, digits, `_`): it names columns",
                    i + 1,
                    g.name
                )));
            }
            if f.gait[..i].iter().any(|h| h.name == g.name) {
                return Err(bad(format!("gait `{}` is defined twice", g.name)));
            }
            if !(g.dt > 0.0 && g.dt.is_finite()) {
                return Err(BipedError::GaitFile {
                    path: origin.to_string(),
                    message: format!("gait `{}`: dt = {} must be a positive number of seconds", g.name, g.dt),
                });
            }
        }
        Ok(GaitSet { gaits: f.gait })
    }

    /// Reads and parses a gait file; errors name the file.
    pub fn load(path: &std::path::Path) -> Result<GaitSet, BipedError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| BipedError::GaitFile { path: origin.clone(), message: format!("cannot read it: {e}") })?;
        GaitSet::parse(&text, &origin)
    }

    /// The built-in gaits.
    pub fn builtin() -> GaitSet {
        GaitSet::parse(GAITS_TOML, "pipelines/gaits.toml").expect("the shipped gait file parses")
    }

    pub fn index(&self, name: &str) -> Result<usize, BipedError> {
        self.gaits.iter().position(|g| g.name == name).ok_or_else(|| BipedError::UnknownGait {
            name: name.to_string(),
            known: self.gaits.iter().map(|g| g.name.clone()).collect::<Vec<_>>().join(", "),
        })
    }
}

/// Position in a gait's FSM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fsm {
    /// Index of the active gait in the [`GaitSet`].
    pub gait: usize,
    /// FSM state 0..4.
    pub state: u8,
}

impl Fsm {
    pub fn stance(&self) -> Side {
        if self.state < 2 {
            Side::Right
        } else {
            Side::Left
        }
    }
    /// True in the timed states 0 and 2.
    pub fn timed(&self) -> bool {
        self.state % 2 == 0
    }
    pub fn next(&self) -> Fsm {
        Fsm { gait: self.gait, state: (self.state + 1) % 4 }
    }
}

fn pd(target: f64, angle: f64, rate: f64) -> f64 {
    KP * (target - angle) - KD * rate
}

fn clamp_torque(t: f64) -> f64 {
    t.clamp(-TORQUE_LIMIT, TORQUE_LIMIT)
}

/// Joint torques (index as [`JOINTS`]; +τ on the child, −τ on the parent) for
/// the gait in FSM state `fsm.state` at body state `b`.
pub fn torques(gait: &Gait, fsm: Fsm, b: &BodyState) -> [f64; 6] {
    let p = if fsm.timed() { &gait.state0 } else { &gait.state1 };
    let stance = fsm.stance();
    let swing = stance.other();
    // Joint indices: hip, knee, ankle of a side.
    let j = |s: Side| match s {
        Side::Right => (0usize, 1usize, 2usize),
        Side::Left => (3, 4, 5),
    };
    let (st_hip, st_knee, st_ankle) = j(stance);
    let (sw_hip, sw_knee, sw_ankle) = j(swing);
    let mut tau = [0.0; 6];
    let rel = |k: usize| b.joint(k);
    let (a, w) = rel(st_knee);
    tau[st_knee] = pd(p.stance_knee, a, w);
    let (a, w) = rel(st_ankle);
    tau[st_ankle] = pd(p.stance_ankle, a, w);
    let (a, w) = rel(sw_knee);
    tau[sw_knee] = pd(p.swing_knee, a, w);
    let (a, w) = rel(sw_ankle);
    tau[sw_ankle] = pd(p.swing_ankle, a, w);

    // Balance feedback (seed §2.1): the hip stands in for the COM.
    let (hip, hip_v) = b.hip();
    let d = hip.0 - b.heel(stance).0;
    let target = (p.swing_hip + p.cd * d + p.cv * hip_v.0).clamp(SWING_HIP_RANGE.0, SWING_HIP_RANGE.1);
    let thigh = &b.links[JOINTS[sw_hip].1];
    tau[sw_hip] = clamp_torque(pd(target, thigh.angle, thigh.omega));
    let torso = &b.links[TORSO];
    let tau_torso = pd(p.torso, torso.angle, torso.omega);
    tau[st_hip] = clamp_torque(-tau_torso - tau[sw_hip]);
    for t in tau.iter_mut() {
        *t = clamp_torque(*t);
    }
    tau
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::biped::model::Coords;

    #[test]
    fn builtin_gaits_parse_in_priority_order() {
        let g = GaitSet::builtin();
        let names: Vec<&str> = g.gaits.iter().map(|g| g.name.as_str()).collect();
        assert_eq!(names, ["walk", "slow_walk", "high_step", "tall_step"]);
        assert_eq!(g.gaits[2].state0.swing_knee, -2.280);
        assert!(g.index("run").is_err());
    }

    #[test]
    fn bad_gait_file_names_the_problem() {
        let e = GaitSet::parse("[[gait]]\nname = \"x\"\ndt = -1\n", "g.toml").unwrap_err().to_string();
        assert!(e.contains("g.toml"), "{e}");
        let bad = GAITS_TOML.replace("dt = 0.258", "dt = -0.1");
        let e = GaitSet::parse(&bad, "g.toml").unwrap_err().to_string();
        assert!(e.contains("walk") && e.contains("dt"), "{e}");
    }

    #[test]
    fn gait_files_need_distinct_usable_names_and_load_names_the_file() {
        let e = GaitSet::parse("", "g.toml").unwrap_err().to_string();
        assert!(e.contains("g.toml"), "{e}");
        let twice = format!("{GAITS_TOML}\n{}", &GAITS_TOML[GAITS_TOML.find("\n[[gait]]\n").unwrap()..]);
        let e = GaitSet::parse(&twice, "g.toml").unwrap_err().to_string();
        assert!(e.contains("`walk` is defined twice"), "{e}");
        let e = GaitSet::parse(&GAITS_TOML.replace("name = \"walk\"", "name = \"a walk\""), "g.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("a walk"), "{e}");
        let e = GaitSet::load(std::path::Path::new("no/such/gaits.toml")).unwrap_err().to_string();
        assert!(e.contains("no/such/gaits.toml"), "{e}");
    }

    #[test]
    fn mirrored_state_gives_mirrored_torques() {
        let g = GaitSet::builtin();
        let b = Coords::simbicon_start().to_body();
        for s in 0..2u8 {
            let t = torques(&g.gaits[0], Fsm { gait: 0, state: s }, &b);
            let m = torques(&g.gaits[0], Fsm { gait: 0, state: s + 2 }, &b.swapped());
            for k in 0..3 {
                assert!((t[k] - m[k + 3]).abs() < 1e-9 && (t[k + 3] - m[k]).abs() < 1e-9, "state {s} joint {k}");
            }
        }
    }

    #[test]
    fn torso_torque_is_internal() {
        // The torso receives −τ_hip(r) − τ_hip(l) = τ_torso (virtual PD), so
        // with the torso at its target and at rest the two hip torques cancel.
        let g = GaitSet::builtin();
        let mut c = Coords::simbicon_start();
        c.torso = (g.gaits[0].state0.torso, 0.0);
        let b = c.to_body();
        let t = torques(&g.gaits[0], Fsm { gait: 0, state: 0 }, &b);
        assert!((t[0] + t[3]).abs() < 1e-9, "{} {}", t[0], t[3]);
    }
}
