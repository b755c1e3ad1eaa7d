//! # biped5
//!
//! The five-link planar biped of Liu and Atkeson (Table 1) as a
//! [`hybrid_core::HybridSystem`], [`Biped`]: single-support dynamics (eqs.
//! 31-32), the swing-foot guard on a sloped ground line, the 7-DoF impact map
//! of Appendix A with its impulse and the relabelling `E` (eqs. 33-39), the
//! ground reaction force and centre of pressure. The task of walking,
//! [`WalkingTask`], is posed on it apart: the cost of section 3.3 (Table 2)
//! and the contact constraints of docs/model.md section 7;
//! [`WalkingProblem`] is the two together, what the solvers take.
//!
//! Coordinates (docs/model.md section 3): `x = (q, qdot)`, `q = (q1..q5)` relative
//! joint angles (stance ankle, stance knee, stance hip, swing hip, swing
//! knee); absolute segment angles `theta = T q` with `T` lower-triangular
//! ones; torques `u` act on their own relative coordinates (`B = I`).
//! The step frame has its origin at the stance ankle, x forward, y up.
//!
//! Choices where the paper is silent (the contract is docs/model.md):
//! * the swing-foot clearance term of the cost uses the same height as the
//!   guard (vertical offset above the ground line), which is `p2v` on flat
//!   ground; the hip speed and the `w_r f1h^2` term use world-horizontal
//!   components, literally as docs/model.md section 6 writes them;
//! * path constraints are written `b(x, u) <= 0` in this order:
//!   `-f_n`, `f_t - mu f_n`, `-f_t - mu f_n`, `u1 - d f_n`, `-u1 - d f_n`
//!   (`d` = [`ContactParams::cop_limit`]; the first alone with
//!   [`CopAndFriction::Penalised`], the paper's reading);
//! * impact constraints (`<= 0` at the pre-impact state): `gdot(x)` (the
//!   foot moves down through the ground line) and `-p2h` (the foot is ahead).
//!
//! The model is generic over the scalar ([`hybrid_core::Scalar`]); the
//! derivative hooks are analytic (a private expansion of the chain) and are checked against
//! num-dual and finite differences in the tests.
//!
//! ```
//! use biped5::Biped;
//! use hybrid_core::HybridSystem;
//! use nalgebra::SVector;
//!
//! let robot = Biped::default();
//! // standing straight, at rest, no torque: the robot starts to fall only by round-off
//! let x = SVector::<f64, 10>::zeros();
//! let xdot = robot.flow(&x, &SVector::zeros());
//! assert!(xdot.amax() < 1e-12);
//! assert!((robot.params.total_mass() - 75.16).abs() < 1e-12);
//! ```

mod expansion;
pub mod gait;
mod impact;
mod model;
pub mod params;
mod system;

use hybrid_core::settings::require;
use nalgebra::{SMatrix, SVector};

pub use gait::{CopAndFriction, GaitBounds, GaitGuess};
pub use impact::{ContactViolation, Impact};
use model::Chain;
pub use model::NQ;
pub use params::{BipedParams, ContactParams, CostWeights, Link, MechanicalLimits};
pub use system::{HipForce, WalkingProblem, WalkingTask};

/// State dimension.
pub const NX: usize = 10;
/// Control dimension.
pub const NU: usize = 5;

/// Errors of this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter is outside its allowed range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// The field's name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        reason: &'static str,
    },
}

impl From<hybrid_core::InvalidSetting> for Error {
    fn from(e: hybrid_core::InvalidSetting) -> Self {
        Self::InvalidParameter { name: e.name, value: e.value, reason: e.reason }
    }
}

/// The ground the biped walks on (docs/model.md section 5), in the world
/// frame whose origin is the first stance ankle.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Ground {
    /// The line `y = x tan(slope)` through every stance ankle (radians,
    /// uphill positive): the same slope under every step, from the start.
    Slope(f64),
    /// Flat ground that bends into a slope at the world position `onset`
    /// \[m\] ahead of the first stance ankle: `y = 0` before it,
    /// `y = (x - onset) tan(slope)` beyond. The robot walks onto the slope;
    /// the stance foot's ground is the part under its ankle.
    OntoSlope {
        /// Where the slope begins \[m\] (world x).
        onset: f64,
        /// The slope beyond it \[rad\], uphill positive.
        slope: f64,
    },
}

impl Ground {
    /// The ground's height \[m\] at the world position `x`.
    pub fn height(&self, x: f64) -> f64 {
        match *self {
            Ground::Slope(a) => x * a.tan(),
            Ground::OntoSlope { onset, slope } => (x - onset).max(0.0) * slope.tan(),
        }
    }

    /// The slope \[rad\] of the part of the ground at the world position `x`
    /// (the slope's own at the bend).
    pub fn slope_at(&self, x: f64) -> f64 {
        match *self {
            Ground::Slope(a) => a,
            Ground::OntoSlope { onset, slope } => {
                if x >= onset {
                    slope
                } else {
                    0.0
                }
            }
        }
    }
}

/// The five-link biped on a ground of slope `slope` (radians, uphill
/// positive; [`Ground`]), with its contact and mechanical limits: the
/// dynamics alone. The cost of walking is the [`WalkingTask`] posed on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Biped {
    /// Physical parameters (Table 1).
    pub params: BipedParams,
    /// Contact limits (the ground's friction, the foot's length).
    pub contact: ContactParams,
    /// The joints' ranges and speed limit, and how long a contact or speed
    /// violation may last (docs/model.md section 10).
    pub limits: MechanicalLimits,
    /// Every joint torque saturates at `|u_i| <=` this \[N m\] before it
    /// reaches the plant in a simulation (docs/model.md section 10; default the
    /// gait bound of section 7, 300 N m). See [`Biped::with_torque_limit`].
    torque_limit: f64,
    ground: Ground,
    /// The stance ankle's world position (the step frame's origin).
    origin: [f64; 2],
    /// The slope of the ground under the stance foot.
    slope: f64,
    tan_slope: f64,
    chain: Chain,
}

impl Default for Biped {
    fn default() -> Self {
        // The defaults are Table 1 and Table 2, which validate.
        Self::new(BipedParams::default(), ContactParams::default(), 0.0).expect("the default parameters are valid")
    }
}

/// Position and velocity of a point [m, m/s] in the step frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PointState {
    /// Position (horizontal, vertical).
    pub pos: [f64; 2],
    /// Velocity.
    pub vel: [f64; 2],
}

/// Named points of the robot at one state (docs/model.md section 3).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Kinematics {
    /// Hip, p3.
    pub hip: PointState,
    /// Swing foot, p2.
    pub swing_foot: PointState,
    /// Stance knee.
    pub stance_knee: PointState,
    /// Swing knee.
    pub swing_knee: PointState,
    /// Top of the torso.
    pub torso_top: PointState,
    /// Whole-robot centre of mass.
    pub com: PointState,
}

/// Stance-foot contact quantities at one state and control (docs/model.md section 4).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Contact {
    /// f1 in the world frame \[N\].
    pub force: [f64; 2],
    /// Normal component `f1 . n` \[N\].
    pub normal: f64,
    /// Tangential component `f1 . t` \[N\].
    pub tangential: f64,
    /// Centre of pressure along the ground, `u1 / f_n` \[m\] (non-finite if `f_n = 0`).
    pub cop: f64,
}

impl Biped {
    /// A biped with the given parameters on a ground of slope `slope` \[rad\].
    pub fn new(params: BipedParams, contact: ContactParams, slope: f64) -> Result<Self, Error> {
        params.validate()?;
        contact.validate()?;
        require("slope", slope, slope.is_finite() && slope.abs() < 1.2, "must be an angle in (-1.2, 1.2) rad")?;
        let torque_limit = GaitBounds::default().torque_limit;
        Ok(Self {
            chain: Chain::new(&params),
            params,
            contact,
            limits: MechanicalLimits::default(),
            torque_limit,
            ground: Ground::Slope(slope),
            origin: [0.0; 2],
            slope,
            tan_slope: slope.tan(),
        })
    }

    /// The same robot whose actuators saturate at `|u_i| <= limit` \[N m\]
    /// (infinity: no saturation).
    pub fn with_torque_limit(mut self, limit: f64) -> Result<Self, Error> {
        require("torque_limit", limit, limit > 0.0, "must be a positive number of N m (inf: none)")?;
        self.torque_limit = limit;
        Ok(self)
    }

    /// The same robot with the mechanical limits `limits`.
    pub fn with_limits(mut self, limits: MechanicalLimits) -> Result<Self, Error> {
        limits.validate()?;
        self.limits = limits;
        Ok(self)
    }

    /// The same robot on the ground `ground`, standing at its world origin.
    pub fn with_ground(&self, ground: Ground) -> Result<Self, Error> {
        let slope = match ground {
            Ground::Slope(a) => a,
            Ground::OntoSlope { onset, slope } => {
                require("onset", onset, onset.is_finite(), "must be a finite position in m")?;
                slope
            }
        };
        let b = self.with_slope(slope)?;
        let local = ground.slope_at(0.0);
        Ok(Self { ground, slope: local, tan_slope: local.tan(), ..b })
    }

    /// The ground.
    pub fn ground(&self) -> &Ground {
        &self.ground
    }

    /// The stance ankle's world position \[m\] (for [`Ground::Slope`] always
    /// the origin: that ground is the same under every step).
    pub fn origin(&self) -> [f64; 2] {
        self.origin
    }

    /// The same robot with its stance ankle at the world position `origin`
    /// (on the ground there): its ground under the stance foot and around it.
    pub fn at(&self, origin: [f64; 2]) -> Self {
        match self.ground {
            Ground::Slope(_) => self.clone(),
            Ground::OntoSlope { .. } => {
                let slope = self.ground.slope_at(origin[0]);
                Self { origin, slope, tan_slope: slope.tan(), ..self.clone() }
            }
        }
    }

    /// The actuators' torque limit \[N m\].
    pub fn torque_limit(&self) -> f64 {
        self.torque_limit
    }

    /// The same robot on another slope \[rad\] ([`Ground::Slope`]).
    pub fn with_slope(&self, slope: f64) -> Result<Self, Error> {
        Self::new(self.params, self.contact, slope).map(|b| Self {
            torque_limit: self.torque_limit,
            limits: self.limits,
            ..b
        })
    }

    /// The same robot with other contact limits.
    pub fn with_contact(&self, contact: ContactParams) -> Result<Self, Error> {
        contact.validate()?;
        Ok(Self { contact, ..self.clone() })
    }

    /// The slope of the ground under the stance foot \[rad\], uphill positive.
    pub fn slope(&self) -> f64 {
        self.slope
    }

    /// The chain constants.
    pub(crate) fn chain(&self) -> &Chain {
        &self.chain
    }

    /// Ground normal `n` and tangent `t` (docs/model.md section 4).
    pub fn ground_frame(&self) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.slope.sin_cos();
        ([-s, c], [c, s])
    }

    /// `M(q)` of eq. (31) in the relative coordinates.
    pub fn mass_matrix(&self, q: &[f64; 5]) -> SMatrix<f64, 5, 5> {
        let th = model::to_absolute(q);
        let m = self.chain.mass_matrix_abs(&th);
        // (T^T M T)_ij = sum_{k >= i} sum_{l >= j} M_kl, lower triangle mirrored
        let mut out = SMatrix::zeros();
        for i in 0..5 {
            for j in 0..=i {
                let mut s = 0.0;
                for k in i..5 {
                    for l in j..5 {
                        s += m[k][l];
                    }
                }
                out[(i, j)] = s;
                out[(j, i)] = s;
            }
        }
        out
    }

    /// `h(q, qdot)` of eq. (31): Coriolis, centrifugal and gravity terms.
    pub fn bias(&self, q: &[f64; 5], qdot: &[f64; 5]) -> SVector<f64, 5> {
        let th = model::to_absolute(q);
        let om = model::to_absolute(qdot);
        SVector::from(model::transpose_to_relative(&self.chain.bias_abs(&th, &om)))
    }

    /// Joint accelerations `qddot = M^{-1} (u - h)`.
    pub fn forward_dynamics(&self, x: &SVector<f64, 10>, u: &SVector<f64, 5>) -> SVector<f64, 5> {
        let f = hybrid_core::HybridSystem::flow(self, x, u);
        SVector::from_fn(|i, _| f[5 + i])
    }

    /// The hip's position `p3` in the step frame (the stance ankle at the
    /// origin), the same as `kinematics(x).hip.pos` without the other points
    /// and the velocities: the phase coordinate of the state-only controller.
    pub fn hip_position(&self, x: &SVector<f64, 10>) -> [f64; 2] {
        let th = model::to_absolute(&x.as_slice()[..5]);
        self.chain.point(&self.chain.hip, &th)
    }

    /// Positions and velocities of the named points.
    pub fn kinematics(&self, x: &SVector<f64, 10>) -> Kinematics {
        let (th, om) = model::absolute_state(x);
        let ch = &self.chain;
        let tr = model::Trig::new(&th);
        let pt = |l: &[f64; 5]| PointState { pos: model::point(l, &tr), vel: model::point_velocity(l, &tr, &om) };
        let com_l: [f64; 5] = std::array::from_fn(|k| ch.b[k] / ch.total_mass);
        Kinematics {
            hip: pt(&ch.hip),
            swing_foot: pt(&ch.swing_foot),
            stance_knee: pt(&ch.stance_knee),
            swing_knee: pt(&ch.swing_knee),
            torso_top: pt(&ch.torso_top),
            com: pt(&com_l),
        }
    }

    /// Positions of the joints for drawing: stance ankle, stance knee, hip,
    /// torso top, swing knee, swing foot.
    pub fn skeleton(&self, q: &[f64; 5]) -> [[f64; 2]; 6] {
        let th = model::to_absolute(q);
        let ch = &self.chain;
        [
            [0.0, 0.0],
            ch.point(&ch.stance_knee, &th),
            ch.point(&ch.hip, &th),
            ch.point(&ch.torso_top, &th),
            ch.point(&ch.swing_knee, &th),
            ch.point(&ch.swing_foot, &th),
        ]
    }

    /// Height of a point `p` of the step frame above the ground (vertical offset).
    pub fn height_above_ground(&self, p: &[f64; 2]) -> f64 {
        p[1] - self.ground_height(p[0])
    }

    /// The ground's height at the step frame's horizontal position `x`
    /// (relative to the stance ankle), for every scalar (the guard's).
    pub(crate) fn ground_height<S: hybrid_core::Scalar>(&self, x: S) -> S {
        match self.ground {
            Ground::Slope(_) => x * self.tan_slope,
            Ground::OntoSlope { onset, slope } => {
                let [x0, y0] = self.origin;
                let beyond = x + (x0 - onset);
                let h = if beyond.re() > 0.0 { beyond * slope.tan() } else { S::zero() };
                h - y0
            }
        }
    }

    /// Ground normal and tangent at the step frame's horizontal position `x`.
    pub(crate) fn ground_frame_at(&self, x: f64) -> ([f64; 2], [f64; 2]) {
        let (s, c) = self.ground.slope_at(self.origin[0] + x).sin_cos();
        ([-s, c], [c, s])
    }

    /// Ground reaction force, its ground-frame components and the CoP.
    pub fn contact(&self, x: &SVector<f64, 10>, u: &SVector<f64, 5>) -> Contact {
        let (th, om) = model::absolute_state(x);
        let tau = model::torques_to_absolute(u.as_slice());
        let tr = model::Trig::new(&th);
        let al = self.chain.accel_trig(&tr, &om, &tau);
        let f = self.chain.ground_force_trig(&tr, &om, &al);
        let (n, t) = self.ground_frame();
        let normal = f[0] * n[0] + f[1] * n[1];
        let tangential = f[0] * t[0] + f[1] * t[1];
        Contact { force: f, normal, tangential, cop: u[0] / normal }
    }

    /// Kinetic and potential energy \[J\] (potential zero at the stance ankle height).
    pub fn energy(&self, x: &SVector<f64, 10>) -> (f64, f64) {
        let (th, om) = model::absolute_state(x);
        let m = self.chain.mass_matrix_abs(&th);
        let mut kin = 0.0;
        for k in 0..5 {
            for l in 0..5 {
                kin += 0.5 * om[k] * m[k][l] * om[l];
            }
        }
        let mut pot = 0.0;
        for k in 0..5 {
            pot += self.chain.gravity * self.chain.b[k] * th[k].cos();
        }
        (kin, pot)
    }

    /// Generalised force `J_hip^T F` of a force `F` on the hip (docs/model.md section 10).
    pub fn hip_force_to_joints(&self, q: &[f64; 5], force: &[f64; 2]) -> SVector<f64, 5> {
        let th = model::to_absolute(q);
        let l = &self.chain.hip;
        let g: [f64; 5] = std::array::from_fn(|k| l[k] * (-th[k].cos() * force[0] - th[k].sin() * force[1]));
        SVector::from(model::transpose_to_relative(&g))
    }

    /// The relabelling `E` of docs/model.md section 5: `(q1+..+q5, -q5, -q4, -q3, -q2)`.
    pub fn relabel<S: hybrid_core::Scalar>(q: &[S]) -> [S; 5] {
        [q[0] + q[1] + q[2] + q[3] + q[4], -q[4], -q[3], -q[2], -q[1]]
    }

    /// Angular momentum [kg m^2/s] about `point` of the floating robot with
    /// joint velocities `qdot` and stance-ankle velocity `base_vel`.
    pub fn angular_momentum(&self, q: &[f64; 5], qdot: &[f64; 5], base_vel: &[f64; 2], point: &[f64; 2]) -> f64 {
        let th = model::to_absolute(q);
        let om = model::to_absolute(qdot);
        let ch = &self.chain;
        let mut l = 0.0;
        for i in 0..5 {
            let p = ch.point(&ch.com_rows[i], &th);
            let v = ch.point_velocity(&ch.com_rows[i], &th, &om);
            let (vx, vy) = (v[0] + base_vel[0], v[1] + base_vel[1]);
            let (rx, ry) = (p[0] - point[0], p[1] - point[1]);
            l += ch.masses[i] * (rx * vy - ry * vx) + ch.inertias[i] * om[i];
        }
        l
    }
}
