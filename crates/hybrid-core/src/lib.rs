//! # hybrid-core
//!
//! The abstraction every solver of this workspace is written against: a
//! hybrid dynamical system (Liu and Atkeson, eqs. 1-2), [`HybridSystem`],
//!
//! ```text
//! xdot = f(x, u)      while the guard g(x) > 0
//! x+   = H(x-)        when g crosses zero downward
//! ```
//!
//! and, apart from it, the [`Task`] posed on it: a running cost rate
//! `c(x, u)`, an impact cost `phi(x-)`, a discount rate `beta` and
//! inequality constraints. A [`Problem`] is a system with a task; the
//! solvers take any [`OptimalControlProblem`] (a [`Problem`], or a one-off
//! model that implements it directly). All of it is written once over the
//! scalar type ([`Scalar`]: `f64` or a `num-dual` dual number), plus
//!
//! * [`Rk4`]: the discretisation `F(x, u, dt)` (control held over the
//!   interval) and the discounted one-step cost `l(x, u, dt)` integrated by
//!   the same stages, with exact first derivatives and exact contracted second
//!   derivatives `w . F_zz` (what DDP's eqs. 17-19 and an SQP Lagrangian need);
//! * [`events`]: exact derivatives of the guard, the reset map and the impact cost;
//! * [`ad`]: the automatic-differentiation passes behind the defaults;
//! * [`linalg`]: small dense LDL^T solvers for every scalar;
//! * [`numdiff`]: the finite-difference checker every model's tests call;
//! * [`SimulationModel`]: optional hooks (external forces, failure detection,
//!   physical limits, event reports, recorded outputs) for the `sim` crate;
//! * [`systems`]: two tiny hybrid systems (a bouncing ball, a linear system
//!   with a linear reset) that prove the abstraction is not tied to the biped.
//!
//! ```
//! use hybrid_core::{Rk4, systems::Ball};
//! use nalgebra::vector;
//!
//! let ball = Ball::default();
//! let rk4 = Rk4::new(4);
//! let mut data = rk4.create_data::<2, 1>();
//! rk4.linearize(&ball, &vector![1.0, 0.0], &vector![0.0], 0.1, &mut data);
//! // free fall is a quadratic, which RK4 integrates exactly
//! assert!((data.x_next[0] - (1.0 - 0.5 * ball.system.gravity * 0.01)).abs() < 1e-12);
//! assert!((data.fx[(0, 1)] - 0.1).abs() < 1e-12);
//! ```

pub mod ad;
pub mod events;
pub mod linalg;
pub mod numdiff;
mod policy;
mod rk4;
mod scalar;
pub mod settings;
mod simulation;
mod system;
pub mod systems;

pub use ad::HessianBlocks;
pub use policy::{Policy, PolicyContext};
pub use rk4::{Rk4, StepData, StepHessian, StepSecondDerivatives};
pub use scalar::Scalar;
pub use settings::InvalidSetting;
pub use simulation::{EventReport, LimitViolation, NoForce, Penetration, SimulationModel};
pub use system::{
    CostResidualRows, HybridSystem, MAX_COST_RESIDUALS, OptimalControlProblem, Problem, StageFirstOrder, StageWeights,
    Task,
};

/// Re-exported so that downstream crates name the same versions.
pub use nalgebra;
pub use num_dual;

/// Errors of this crate's constructors and settings.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A parameter or setting is outside its allowed range.
    #[error("invalid parameter {0}")]
    InvalidSetting(#[from] InvalidSetting),
}
