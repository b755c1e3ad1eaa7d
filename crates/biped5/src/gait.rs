//! The walking problem's bounds (docs/model.md section 7) and a documented initial
//! guess for periodic walking.

use nalgebra::SVector;
use serde::{Deserialize, Serialize};

use crate::{Biped, Error, model};

/// Every bound of the gait optimisation (docs/model.md section 7), defaults as there.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaitBounds {
    /// Lower joint limits \[rad\], default (-1, 0, -1.5, -1.5, -2.5).
    pub joint_lower: [f64; 5],
    /// Upper joint limits \[rad\], default (1, 2.5, 1.5, 1.5, 0).
    pub joint_upper: [f64; 5],
    /// `|qdot_i| <=` this [rad/s], default 10.
    pub velocity_limit: f64,
    /// `|u_i| <=` this [N m], default 300.
    pub torque_limit: f64,
    /// Shortest period \[s\], default 0.2.
    pub period_min: f64,
    /// Longest period \[s\], default 1.5.
    pub period_max: f64,
    /// Friction coefficient `mu`, default 0.8.
    pub friction: f64,
    /// `|x_cop| <=` this \[m\], default 0.1.
    pub cop_limit: f64,
    /// How the gait keeps the centre of pressure on the foot and the ground
    /// force in the friction cone. Default `constrained`.
    pub cop_and_friction: CopAndFriction,
}

/// How the walking task keeps the centre of pressure on the foot and the
/// ground force in the friction cone (docs/model.md section 7).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CopAndFriction {
    /// Hard constraints `|f_t| <= mu f_n` and `|u1| <= d f_n` at every
    /// interval (ours).
    #[default]
    Constrained,
    /// No constraints: the cost's penalties on the ankle torque (`W_u`'s
    /// 1e-2) and on the horizontal ground force (`w_r`) keep them, as the
    /// paper's section 3.3 writes. `f_n >= 0` stays a constraint.
    Penalised,
}

impl Default for GaitBounds {
    fn default() -> Self {
        Self {
            joint_lower: [-1.0, 0.0, -1.5, -1.5, -2.5],
            joint_upper: [1.0, 2.5, 1.5, 1.5, 0.0],
            velocity_limit: 10.0,
            torque_limit: 300.0,
            period_min: 0.2,
            period_max: 1.5,
            friction: 0.8,
            cop_limit: 0.1,
            cop_and_friction: CopAndFriction::Constrained,
        }
    }
}

impl GaitBounds {
    /// Refuses inverted, non-finite or non-positive bounds, naming the field.
    pub fn validate(&self) -> Result<(), Error> {
        const LO: [&str; 5] =
            ["joint_lower[0]", "joint_lower[1]", "joint_lower[2]", "joint_lower[3]", "joint_lower[4]"];
        for i in 0..5 {
            if !(self.joint_lower[i].is_finite()
                && self.joint_upper[i].is_finite()
                && self.joint_lower[i] <= self.joint_upper[i])
            {
                return Err(Error::InvalidParameter {
                    name: LO[i],
                    value: self.joint_lower[i],
                    reason: "joint bounds must be finite with joint_lower <= joint_upper",
                });
            }
        }
        let pos = hybrid_core::settings::positive;
        pos("velocity_limit", self.velocity_limit)?;
        pos("torque_limit", self.torque_limit)?;
        pos("period_min", self.period_min)?;
        pos("friction", self.friction)?;
        pos("cop_limit", self.cop_limit)?;
        if !(self.period_max.is_finite() && self.period_max >= self.period_min) {
            return Err(Error::InvalidParameter {
                name: "period_max",
                value: self.period_max,
                reason: "must be finite and >= period_min",
            });
        }
        Ok(())
    }

    /// State lower and upper bounds `(q, qdot)`.
    pub fn state_bounds(&self) -> (SVector<f64, 10>, SVector<f64, 10>) {
        let lo = SVector::from_fn(|i, _| if i < 5 { self.joint_lower[i] } else { -self.velocity_limit });
        let hi = SVector::from_fn(|i, _| if i < 5 { self.joint_upper[i] } else { self.velocity_limit });
        (lo, hi)
    }
}

/// An initial guess of a periodic gait on the uniform grid of `n` intervals.
#[derive(Debug, Clone, PartialEq)]
pub struct GaitGuess {
    /// Step period \[s\].
    pub period: f64,
    /// Step length \[m\].
    pub step_length: f64,
    /// Nodes `x_0..x_n` (post-impact to pre-impact).
    pub states: Vec<SVector<f64, 10>>,
    /// Controls on the intervals.
    pub controls: Vec<SVector<f64, 5>>,
}

/// Step length \[m\] the guess uses at speed `v` [m/s]: `0.2 + 0.22 v`
/// (0.27 m at 0.3 m/s, 0.31 m at 0.5 m/s, 0.40 m at 0.9 m/s, close to human
/// step lengths scaled to this robot's 0.77 m legs).
pub fn guess_step_length(speed: f64) -> f64 {
    0.2 + 0.22 * speed.abs()
}

fn leg_ik_stance(lc: f64, lt: f64, hip: [f64; 2]) -> (f64, f64) {
    // ankle at the origin, knee ahead of the ankle-hip line
    let d = (hip[0] * hip[0] + hip[1] * hip[1]).sqrt().min(lc + lt - 1e-9);
    let th_ah = (-hip[0]).atan2(hip[1]);
    let beta = ((lc * lc + d * d - lt * lt) / (2.0 * lc * d)).clamp(-1.0, 1.0).acos();
    let th1 = th_ah - beta;
    let knee = [-lc * th1.sin(), lc * th1.cos()];
    let th2 = (-(hip[0] - knee[0])).atan2(hip[1] - knee[1]);
    (th1, th2)
}

fn leg_ik_swing(lt: f64, lc: f64, hip: [f64; 2], foot: [f64; 2]) -> (f64, f64) {
    // hip-to-foot pointing down, knee ahead of the hip-foot line
    let v = [foot[0] - hip[0], foot[1] - hip[1]];
    let d = (v[0] * v[0] + v[1] * v[1]).sqrt().min(lc + lt - 1e-9);
    let psi = v[0].atan2(-v[1]);
    let gamma = ((lt * lt + d * d - lc * lc) / (2.0 * lt * d)).clamp(-1.0, 1.0).acos();
    let th4 = psi + gamma;
    let knee = [hip[0] + lt * th4.sin(), hip[1] - lt * th4.cos()];
    let th5 = (foot[0] - knee[0]).atan2(-(foot[1] - knee[1]));
    (th4, th5)
}

impl Biped {
    /// Joint angles of the guess at phase `s` in [0, 1] of a step of length `l`.
    ///
    /// The hip moves at constant speed from `-l/2` to `+l/2` ahead of the
    /// stance ankle at a constant height (96 % of the height of straight legs
    /// at double support, so the knees stay bent); the torso is upright; the
    /// swing foot travels from `-l` to `+l` on a cosine-eased path with an
    /// 8 cm sine bump of clearance. Both legs are solved by inverse
    /// kinematics with the knees ahead, so the first and last postures are
    /// mirror images (the relabelling maps one onto the other).
    pub fn guess_posture(&self, l: f64, s: f64) -> [f64; 5] {
        self.guess_posture_shaped(l, 0.08, s)
    }

    /// [`Biped::guess_posture`] with a swing-foot clearance bump of
    /// `clearance` \[m\] (0.08 there): a higher bump flexes the swing knee
    /// more, which starts the optimiser in another swing pattern.
    pub fn guess_posture_shaped(&self, l: f64, clearance: f64, s: f64) -> [f64; 5] {
        let lc = self.params.calf.length;
        let lt = self.params.thigh.length;
        let leg = lc + lt;
        let h = 0.96 * (leg * leg - 0.25 * l * l).max(0.01).sqrt();
        let hip = [-0.5 * l + l * s, h];
        let ease = 0.5 * (1.0 - (std::f64::consts::PI * s).cos());
        let foot = [-l + 2.0 * l * ease, clearance * (std::f64::consts::PI * s).sin()];
        let (th1, th2) = leg_ik_stance(lc, lt, hip);
        let (th4, th5) = leg_ik_swing(lt, lc, hip, foot);
        model::to_relative(&[th1, th2, 0.0, th4, th5])
    }

    /// The documented initial guess of a periodic walking gait at `speed`
    /// [m/s] on `n` intervals: the postures of [`Biped::guess_posture`],
    /// velocities by central differences of them in time, and controls by
    /// inverse dynamics `u = M qddot + h` at each interval's midpoint.
    pub fn gait_guess(&self, speed: f64, n: usize) -> GaitGuess {
        self.gait_guess_shaped(speed, n, guess_step_length(speed), 0.08)
    }

    /// [`Biped::gait_guess`] with a given step length `l` \[m\] (the period
    /// is `l / speed`) and swing-foot clearance \[m\]: the structured starts
    /// of a multi-start.
    pub fn gait_guess_shaped(&self, speed: f64, n: usize, l: f64, clearance: f64) -> GaitGuess {
        let period = (l / speed.abs().max(0.05)).clamp(0.25, 1.4);
        let q = |t: f64| self.guess_posture_shaped(l, clearance, t / period);
        let eps = 1e-5 * period;
        let qd = |t: f64| {
            let (a, b) = (q(t + eps), q(t - eps));
            std::array::from_fn::<f64, 5, _>(|i| (a[i] - b[i]) / (2.0 * eps))
        };
        let dt = period / n as f64;
        let states = (0..=n)
            .map(|k| {
                let t = k as f64 * dt;
                let (a, b) = (q(t), qd(t));
                SVector::from_fn(|i, _| if i < 5 { a[i] } else { b[i - 5] })
            })
            .collect();
        let controls = (0..n)
            .map(|k| {
                let t = (k as f64 + 0.5) * dt;
                let (a, b) = (q(t), qd(t));
                let (bp, bm) = (qd(t + eps), qd(t - eps));
                let qdd = SVector::<f64, 5>::from_fn(|i, _| (bp[i] - bm[i]) / (2.0 * eps));
                self.mass_matrix(&a) * qdd + self.bias(&a, &b)
            })
            .collect();
        GaitGuess { period, step_length: l, states, controls }
    }
}
