//! Two tiny hybrid systems, each with a task, used to test the solvers on
//! something other than the biped, and as starting points for users.

use nalgebra::{SMatrix, SVector};

use crate::{HybridSystem, NoForce, Problem, Scalar, SimulationModel, Task};

/// A ball bouncing on the ground with an actuated vertical acceleration.
///
/// State `x = (height y \[m\], velocity v [m/s])`, control `u` [m/s^2]:
/// `ydot = v`, `vdot = u - g`. The guard is the height; the reset is
/// `(y, v) -> (y, -e v)` with restitution `e`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BouncingBall {
    /// Gravity [m/s^2].
    pub gravity: f64,
    /// Coefficient of restitution in (0, 1].
    pub restitution: f64,
}

impl Default for BouncingBall {
    fn default() -> Self {
        Self { gravity: 9.81, restitution: 0.8 }
    }
}

/// The bouncing ball's task: the running cost `r u^2` with a discount
/// `beta`, the impact cost `w_i v^2`, and the ball arriving moving down.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BallTask {
    /// Control weight `r`.
    pub control_weight: f64,
    /// Impact cost weight `w_i`.
    pub impact_weight: f64,
    /// Discount rate [1/s].
    pub discount: f64,
}

impl Default for BallTask {
    fn default() -> Self {
        Self { control_weight: 1.0, impact_weight: 0.0, discount: 0.0 }
    }
}

/// The bouncing ball with its task.
pub type Ball = Problem<BouncingBall, BallTask>;

impl HybridSystem<2, 1> for BouncingBall {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        SVector::from([x[1], u[0] - self.gravity])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0]
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        SVector::from([x[0], x[1] * (-self.restitution)])
    }
}

impl Task<BouncingBall, 2, 1> for BallTask {
    fn running_cost<S: Scalar>(&self, _: &BouncingBall, _x: &SVector<S, 2>, u: &SVector<S, 1>) -> S {
        u[0] * u[0] * self.control_weight
    }
    fn impact_cost<S: Scalar>(&self, _: &BouncingBall, x: &SVector<S, 2>) -> S {
        x[1] * x[1] * self.impact_weight
    }
    fn discount_rate(&self) -> f64 {
        self.discount
    }
    fn num_impact_constraints(&self) -> usize {
        1
    }
    /// The ball arrives moving down: `v <= 0`.
    fn impact_constraints<S: Scalar>(&self, _: &BouncingBall, x: &SVector<S, 2>, out: &mut [S]) {
        out[0] = x[1];
    }
}

impl SimulationModel<2, 1> for BouncingBall {
    type Force = NoForce;
    type Frame = ();
}

/// A linear system with a linear reset: `xdot = A x + B u`, guard
/// `g(x) = n . x - d`, reset `x+ = R x-`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearReset<const NX: usize, const NU: usize> {
    /// System matrix.
    pub a: SMatrix<f64, NX, NX>,
    /// Input matrix.
    pub b: SMatrix<f64, NX, NU>,
    /// Reset matrix.
    pub reset: SMatrix<f64, NX, NX>,
    /// Guard normal.
    pub guard_normal: SVector<f64, NX>,
    /// Guard offset.
    pub guard_offset: f64,
}

/// A quadratic task on any system: `c = x^T Q x + u^T R u`, `phi = x^T P x`
/// at the pre-impact state, discount `beta`.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticCost<const NX: usize, const NU: usize> {
    /// State weight (symmetric).
    pub q: SMatrix<f64, NX, NX>,
    /// Control weight (symmetric positive definite).
    pub r: SMatrix<f64, NU, NU>,
    /// Impact cost weight (symmetric).
    pub p: SMatrix<f64, NX, NX>,
    /// Discount rate [1/s].
    pub discount: f64,
}

impl<const NX: usize, const NU: usize> HybridSystem<NX, NU> for LinearReset<NX, NU> {
    fn flow<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> SVector<S, NX> {
        SVector::from_fn(|i, _| {
            let mut s = S::zero();
            for j in 0..NX {
                s += x[j] * self.a[(i, j)];
            }
            for j in 0..NU {
                s += u[j] * self.b[(i, j)];
            }
            s
        })
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, NX>) -> S {
        let mut s = S::from(-self.guard_offset);
        for j in 0..NX {
            s += x[j] * self.guard_normal[j];
        }
        s
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, NX>) -> SVector<S, NX> {
        SVector::from_fn(|i, _| {
            let mut s = S::zero();
            for j in 0..NX {
                s += x[j] * self.reset[(i, j)];
            }
            s
        })
    }
}

impl<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize> Task<Sys, NX, NU> for QuadraticCost<NX, NU> {
    fn running_cost<S: Scalar>(&self, _: &Sys, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
        quad(&self.q, x) + quad(&self.r, u)
    }
    fn impact_cost<S: Scalar>(&self, _: &Sys, x: &SVector<S, NX>) -> S {
        quad(&self.p, x)
    }
    fn discount_rate(&self) -> f64 {
        self.discount
    }
}

fn quad<S: Scalar, const N: usize>(m: &SMatrix<f64, N, N>, v: &SVector<S, N>) -> S {
    let mut s = S::zero();
    for i in 0..N {
        for j in 0..N {
            if m[(i, j)] != 0.0 {
                s += v[i] * v[j] * m[(i, j)];
            }
        }
    }
    s
}

impl<const NX: usize, const NU: usize> SimulationModel<NX, NU> for LinearReset<NX, NU> {
    type Force = NoForce;
    type Frame = ();
}

/// The linear system with its quadratic task.
pub type LinearQuadratic<const NX: usize, const NU: usize> = Problem<LinearReset<NX, NU>, QuadraticCost<NX, NU>>;
