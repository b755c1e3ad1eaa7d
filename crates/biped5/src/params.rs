//! Parameters of the robot (Table 1), of the cost (Table 2) and of the
//! contact, each a serde struct whose `Default` is the paper's value.

use serde::{Deserialize, Serialize};

use crate::Error;

/// One rigid link of the robot (Table 1).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Link {
    /// Mass \[kg\].
    pub mass: f64,
    /// Moment of inertia about the link's own centre of mass [kg m^2].
    pub inertia: f64,
    /// Length \[m\].
    pub length: f64,
    /// Distance of the centre of mass from the proximal joint \[m\] (the knee
    /// for a calf, the hip for a thigh and for the torso; docs/model.md section 2).
    pub com: f64,
}

/// The robot's physical parameters; `Default` is Table 1 with g = 9.81 m/s^2.
///
/// Deserialisation fills every absent key (a whole link or one field of it)
/// from Table 1, and refuses unknown keys.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "RawParams")]
pub struct BipedParams {
    /// Calf (shank): default 6.90 kg, 0.15 kg m^2, 0.38 m, COM 0.24 m from the knee.
    pub calf: Link,
    /// Thigh: default 5.68 kg, 0.10 kg m^2, 0.39 m, COM 0.19 m from the hip.
    pub thigh: Link,
    /// Torso: default 50.00 kg, 1.50 kg m^2, 0.80 m, COM 0.29 m above the hip.
    pub torso: Link,
    /// Gravity [m/s^2], default 9.81.
    pub gravity: f64,
}

impl Default for BipedParams {
    fn default() -> Self {
        Self {
            calf: Link { mass: 6.90, inertia: 0.15, length: 0.38, com: 0.24 },
            thigh: Link { mass: 5.68, inertia: 0.10, length: 0.39, com: 0.19 },
            torso: Link { mass: 50.00, inertia: 1.50, length: 0.80, com: 0.29 },
            gravity: 9.81,
        }
    }
}

/// A link as written in a file: every field optional.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLink {
    mass: Option<f64>,
    inertia: Option<f64>,
    length: Option<f64>,
    com: Option<f64>,
}

impl RawLink {
    fn over(self, d: Link) -> Link {
        Link {
            mass: self.mass.unwrap_or(d.mass),
            inertia: self.inertia.unwrap_or(d.inertia),
            length: self.length.unwrap_or(d.length),
            com: self.com.unwrap_or(d.com),
        }
    }
}

/// [`BipedParams`] as written in a file.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawParams {
    calf: Option<RawLink>,
    thigh: Option<RawLink>,
    torso: Option<RawLink>,
    gravity: Option<f64>,
}

impl From<RawParams> for BipedParams {
    fn from(r: RawParams) -> Self {
        let d = BipedParams::default();
        let link = |raw: Option<RawLink>, def: Link| raw.map_or(def, |l| l.over(def));
        Self {
            calf: link(r.calf, d.calf),
            thigh: link(r.thigh, d.thigh),
            torso: link(r.torso, d.torso),
            gravity: r.gravity.unwrap_or(d.gravity),
        }
    }
}

fn check(name: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<(), Error> {
    hybrid_core::settings::require(name, value, value.is_finite() && ok, reason).map_err(Error::from)
}

impl BipedParams {
    /// Total mass \[kg\] (75.16 for Table 1).
    pub fn total_mass(&self) -> f64 {
        2.0 * self.calf.mass + 2.0 * self.thigh.mass + self.torso.mass
    }

    /// Refuses non-finite, non-positive or geometrically impossible values,
    /// naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        for (prefix, l) in [("calf", &self.calf), ("thigh", &self.thigh), ("torso", &self.torso)] {
            let names: [&'static str; 4] = match prefix {
                "calf" => ["calf.mass", "calf.inertia", "calf.length", "calf.com"],
                "thigh" => ["thigh.mass", "thigh.inertia", "thigh.length", "thigh.com"],
                _ => ["torso.mass", "torso.inertia", "torso.length", "torso.com"],
            };
            check(names[0], l.mass, l.mass > 0.0, "must be a positive number of kg")?;
            check(names[1], l.inertia, l.inertia > 0.0, "must be a positive number of kg m^2")?;
            check(names[2], l.length, l.length > 0.0, "must be a positive number of m")?;
            check(names[3], l.com, l.com >= 0.0 && l.com <= l.length, "must lie on the link, in [0, length] m")?;
        }
        check("gravity", self.gravity, self.gravity > 0.0, "must be a positive number of m/s^2")
    }
}

/// Weights of the running and impact costs (Table 2, docs/model.md section 6).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CostWeights {
    /// Diagonal of `W_u`, default (1e-2, 1e-3, 1e-3, 1e-3, 1e-3).
    pub torque: [f64; 5],
    /// `w_v`, hip speed error, default 1e2.
    pub speed: f64,
    /// `w_r`, horizontal ground reaction force, default 1e-6.
    pub ground_force: f64,
    /// `w_c`, swing foot clearance below `h_d`, default 1e4.
    pub clearance: f64,
    /// `h_d` \[m\], desired clearance, default 0.05.
    pub clearance_height: f64,
    /// `w_t`, torso angular velocity, default 10.
    pub torso_rate: f64,
    /// `w_I`, swing foot horizontal velocity at impact, default 1e-1.
    pub impact: f64,
    /// `beta` [1/s], discount rate, default 0.5.
    pub discount: f64,
    /// `v_d` [m/s], desired walking speed, default 0.5.
    pub desired_speed: f64,
}

impl Default for CostWeights {
    fn default() -> Self {
        Self {
            torque: [1e-2, 1e-3, 1e-3, 1e-3, 1e-3],
            speed: 1e2,
            ground_force: 1e-6,
            clearance: 1e4,
            clearance_height: 0.05,
            torso_rate: 10.0,
            impact: 1e-1,
            discount: 0.5,
            desired_speed: 0.5,
        }
    }
}

impl CostWeights {
    /// Refuses negative or non-finite weights, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        for (i, w) in self.torque.iter().enumerate() {
            const NAMES: [&str; 5] = ["torque[0]", "torque[1]", "torque[2]", "torque[3]", "torque[4]"];
            check(NAMES[i], *w, *w > 0.0, "torque weights must be positive")?;
        }
        check("speed", self.speed, self.speed >= 0.0, "must be >= 0")?;
        check("ground_force", self.ground_force, self.ground_force >= 0.0, "must be >= 0")?;
        check("clearance", self.clearance, self.clearance >= 0.0, "must be >= 0")?;
        check("clearance_height", self.clearance_height, self.clearance_height >= 0.0, "must be >= 0 m")?;
        check("torso_rate", self.torso_rate, self.torso_rate >= 0.0, "must be >= 0")?;
        check("impact", self.impact, self.impact >= 0.0, "must be >= 0")?;
        check(
            "discount",
            self.discount,
            self.discount > 0.0,
            "must be > 0 1/s (the infinite-horizon cost needs discounting)",
        )?;
        check("desired_speed", self.desired_speed, self.desired_speed.abs() < 5.0, "must be a speed in (-5, 5) m/s")
    }
}

/// Contact limits of the stance foot (docs/model.md section 7).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactParams {
    /// Static friction coefficient `mu`, default 0.8.
    pub friction: f64,
    /// Half length of the foot support region \[m\]: `|x_cop| <= this`, default 0.1.
    pub cop_limit: f64,
}

impl Default for ContactParams {
    fn default() -> Self {
        Self { friction: 0.8, cop_limit: 0.1 }
    }
}

impl ContactParams {
    /// Refuses non-positive or non-finite values, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        check("friction", self.friction, self.friction > 0.0, "must be > 0")?;
        check("cop_limit", self.cop_limit, self.cop_limit > 0.0, "must be > 0 m")
    }
}

/// The robot's mechanical limits (docs/model.md section 10): what the
/// machine can do, apart from the bounds the gait is optimised within
/// (section 7). A simulation that enforces them ends a run that breaks one
/// (`sim::SimSettings::physical_limits`).
///
/// The paper gives no numbers (its robot is modelled on a Sarcos hydraulic
/// humanoid). The joint ranges are those of a human-size hydraulic humanoid,
/// Boston Dynamics' DRC Atlas (its public model: ankle pitch -1.0 to 0.7
/// rad, knee 0 to 2.356 rad, hip pitch -1.61 to 0.66 rad), whose knee range
/// is also the human knee's 135 degrees; a straight knee is on its stop, and
/// since the model has no stop, a knee may bend backwards by the stop's give
/// ([`Self::knee_hyperextension`]) before it counts as broken. The actuator
/// speed limit is twice the gait's planning bound of 10 rad/s. A stance
/// contact that is infeasible (the pinned foot pulling, slipping, or its
/// centre of pressure off the foot) and a joint faster than its actuator
/// count only once they last longer than [`Self::grace`]: a briefer
/// violation moves the robot by a negligible amount; a joint past its stop
/// counts at once.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MechanicalLimits {
    /// Dorsiflexion of the stance ankle \[rad\]: the calf leaning forward over
    /// the flat foot, from the ground normal (`alpha - q1`), default 1.0.
    pub ankle_dorsiflexion: f64,
    /// Plantarflexion of the stance ankle \[rad\] (`q1 - alpha`), default 0.7.
    pub ankle_plantarflexion: f64,
    /// Knee flexion \[rad\] (stance `q2`, swing `-q5`), default 2.356 (135 degrees).
    pub knee_flexion: f64,
    /// How far a straight knee may bend backwards \[rad\] (stance `-q2`, swing
    /// `q5`), the give of its stop, default 0.087 (5 degrees).
    pub knee_hyperextension: f64,
    /// Hip flexion \[rad\]: the thigh forward of the torso (stance `-q3`, swing
    /// `q4`), default 1.61.
    pub hip_flexion: f64,
    /// Hip extension \[rad\] (stance `q3`, swing `-q4`), default 0.66.
    pub hip_extension: f64,
    /// Largest joint speed of the actuators, `|qdot_i|` [rad/s], default 20.
    pub joint_speed: f64,
    /// How long an infeasible stance contact or a joint beyond its speed
    /// limit may last before it counts \[s\], default 0.02.
    pub grace: f64,
}

impl Default for MechanicalLimits {
    fn default() -> Self {
        Self {
            ankle_dorsiflexion: 1.0,
            ankle_plantarflexion: 0.7,
            knee_flexion: 2.356,
            knee_hyperextension: 0.087,
            hip_flexion: 1.61,
            hip_extension: 0.66,
            joint_speed: 20.0,
            grace: 0.02,
        }
    }
}

impl MechanicalLimits {
    /// Refuses negative or NaN values, naming the field (infinity: no limit).
    pub fn validate(&self) -> Result<(), Error> {
        let angle = |name: &'static str, v: f64| {
            hybrid_core::settings::require(name, v, v >= 0.0, "must be an angle >= 0 rad (inf: none)")
        };
        angle("ankle_dorsiflexion", self.ankle_dorsiflexion)?;
        angle("ankle_plantarflexion", self.ankle_plantarflexion)?;
        angle("knee_flexion", self.knee_flexion)?;
        angle("knee_hyperextension", self.knee_hyperextension)?;
        angle("hip_flexion", self.hip_flexion)?;
        angle("hip_extension", self.hip_extension)?;
        hybrid_core::settings::require(
            "joint_speed",
            self.joint_speed,
            self.joint_speed > 0.0,
            "must be a speed > 0 rad/s (inf: none)",
        )?;
        check("grace", self.grace, self.grace >= 0.0, "must be a time >= 0 s")
    }
}
