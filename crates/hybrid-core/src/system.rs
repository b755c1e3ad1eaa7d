//! The hybrid system abstraction (paper eqs. 1-2): a flow, a guard, a reset
//! map, costs and constraints, written once over the scalar type.

use nalgebra::{SMatrix, SVector};

use crate::Scalar;
use crate::ad::{self, HessianBlocks, MAX_OUTPUTS, ScalarFunction, VectorFunction};

/// A hybrid dynamical system with `NX` states and `NU` controls,
///
/// ```text
/// xdot = f(x, u)         while g(x) > 0            (eq. 1)
/// x+   = H(x-)           when g crosses 0 downward (eq. 2)
/// ```
///
/// together with the optimal control data of the paper: a running cost rate
/// `c(x, u)`, an impact cost `phi(x-)`, a discount rate `beta` (eq. 3) and
/// inequality constraints `b <= 0` (eq. 4).
///
/// Everything a solver needs is derived from the generic methods; the
/// derivative hooks (`stage_*`, `path_*`) have exact automatic-differentiation
/// defaults and exist so that a model can supply faster analytic derivatives.
/// Every override must agree with the defaults: [`crate::numdiff`] checks
/// them against finite differences.
pub trait HybridSystem<const NX: usize, const NU: usize>: Sync {
    /// The flow `f(x, u)` (eq. 1).
    fn flow<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> SVector<S, NX>;

    /// The guard `g(x)`; an event happens when it crosses zero downward
    /// (and [`Self::guard_enabled`] holds).
    fn guard<S: Scalar>(&self, x: &SVector<S, NX>) -> S;

    /// The reset (impact) map `x+ = H(x-)` (eq. 2).
    fn reset<S: Scalar>(&self, x: &SVector<S, NX>) -> SVector<S, NX>;

    /// The running cost rate `c(x, u)` of eq. (3). Default: zero.
    fn running_cost<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
        let _ = (x, u);
        S::zero()
    }

    /// The flow and the running cost at one point together (an RK4 step with
    /// its cost quadrature needs both at every stage). Default:
    /// [`Self::flow`] and [`Self::running_cost`]; override it when the two
    /// share work (the biped's share the accelerations: its cost contains the
    /// ground force).
    fn flow_and_running_cost<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> (SVector<S, NX>, S) {
        (self.flow(x, u), self.running_cost(x, u))
    }

    /// The impact cost `phi(x-)` of eq. (9), charged at the pre-impact state. Default: zero.
    fn impact_cost<S: Scalar>(&self, x: &SVector<S, NX>) -> S {
        let _ = x;
        S::zero()
    }

    /// The discount rate `beta` [1/s] of eq. (3). Default: 0.
    fn discount_rate(&self) -> f64 {
        0.0
    }

    /// Whether a downward zero crossing of the guard at `x` is an event
    /// (for a walker: the swing foot is ahead of the stance foot). Default: always.
    ///
    /// A crossing at a disabled guard is not an event; if the state is then
    /// still past the surface (`g < 0`) when the guard becomes enabled, the
    /// `sim` simulator does not lose it silently: it ends the run with
    /// `Outcome::Penetration` or takes the event at the moment of enabling,
    /// as `SimulationModel::penetration` says (default: end the run).
    fn guard_enabled(&self, x: &SVector<f64, NX>) -> bool {
        let _ = x;
        true
    }

    /// Number of path constraints `b(x, u) <= 0` (eq. 4). Default: 0.
    fn num_path_constraints(&self) -> usize {
        0
    }

    /// Path constraints `b(x, u) <= 0`, imposed at `(x_k, u_k)` of every interval.
    fn path_constraints<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        let _ = (x, u, out);
    }

    /// Number of state constraints imposed at the interior nodes of a phase. Default: 0.
    fn num_node_constraints(&self) -> usize {
        0
    }

    /// State constraints `s(x) <= 0` imposed at the interior nodes of a phase
    /// (for a walker: the swing foot stays above the ground).
    fn node_constraints<S: Scalar>(&self, x: &SVector<S, NX>, out: &mut [S]) {
        let _ = (x, out);
    }

    /// Number of inequality constraints on the pre-impact state. Default: 0.
    fn num_impact_constraints(&self) -> usize {
        0
    }

    /// Inequalities `e(x-) <= 0` that make `x-` an admissible event state
    /// besides `g(x-) = 0` (eq. 12): for a walker, the foot moves down and is ahead.
    fn impact_constraints<S: Scalar>(&self, x: &SVector<S, NX>, out: &mut [S]) {
        let _ = (x, out);
    }

    /// Number of residuals when the running cost rate is a sum of squares,
    /// `c(x, u) = sum_i r_i(x, u)^2` (the residual form of Crocoddyl's cost
    /// models). Default: 0, not declared.
    fn num_cost_residuals(&self) -> usize {
        0
    }

    /// The residuals `r(x, u)` of a running cost rate `c = |r|^2` (see
    /// [`Self::num_cost_residuals`]); they must reproduce
    /// [`Self::running_cost`] ([`crate::numdiff::check_system`] checks it).
    fn cost_residuals<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        let _ = (x, u, out);
    }

    /// Flow, running cost and first derivatives (as
    /// [`Self::stage_first_order`]) together with the residuals of a running
    /// cost in residual form and their Jacobian rows, from which the solvers'
    /// Gauss-Newton modes build the cost Hessian `2 sum_i r_i,z r_i,z^T`
    /// (the residuals' own curvature dropped, as in Crocoddyl's residual
    /// costs). Only called when [`Self::num_cost_residuals`] > 0.
    ///
    /// Default: [`Self::stage_first_order`] and a `DualVec` pass over
    /// [`Self::cost_residuals`]. Override it when the residual Jacobians fall
    /// out of the first-order work (the biped's do).
    fn stage_first_order_residuals(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        out: &mut StageFirstOrder<NX, NU>,
        rows: &mut CostResidualRows<NX, NU>,
    ) where
        Self: Sized,
    {
        self.stage_first_order(x, u, out);
        let nr = self.num_cost_residuals();
        assert!(nr <= MAX_COST_RESIDUALS, "at most {MAX_COST_RESIDUALS} cost residuals");
        let mut jx = [0.0; MAX_COST_RESIDUALS * 16];
        let mut ju = [0.0; MAX_COST_RESIDUALS * 16];
        assert!(NX.max(NU) <= 16, "the default residual hook supports NX, NU <= 16");
        ad::jacobian(&Residuals { sys: self }, x, u, &mut rows.r[..nr], &mut jx[..nr * NX], &mut ju[..nr * NU]);
        rows.len = nr;
        for i in 0..nr {
            rows.rx[i] = SVector::from_column_slice(&jx[i * NX..(i + 1) * NX]);
            rows.ru[i] = SVector::from_column_slice(&ju[i * NU..(i + 1) * NU]);
        }
    }

    /// Flow, running cost and their first derivatives at one point.
    ///
    /// Default: two `DualVec` passes. Override with analytic derivatives for speed.
    fn stage_first_order(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, out: &mut StageFirstOrder<NX, NU>)
    where
        Self: Sized,
    {
        let fc = FlowAndCost { sys: self };
        let mut val = [0.0; MAX_OUTPUTS];
        let mut jx = [0.0; MAX_OUTPUTS * 16];
        let mut ju = [0.0; MAX_OUTPUTS * 16];
        assert!(
            (NX + 1) * NX.max(NU) <= MAX_OUTPUTS * 16,
            "the default first-order hook supports (NX + 1) * max(NX, NU) <= 1024"
        );
        ad::jacobian(&fc, x, u, &mut val, &mut jx, &mut ju);
        for i in 0..NX {
            out.f[i] = val[i];
            for j in 0..NX {
                out.fx[(i, j)] = jx[i * NX + j];
            }
            for j in 0..NU {
                out.fu[(i, j)] = ju[i * NU + j];
            }
        }
        out.c = val[NX];
        for j in 0..NX {
            out.cx[j] = jx[NX * NX + j];
        }
        for j in 0..NU {
            out.cu[j] = ju[NX * NU + j];
        }
    }

    /// Hessian of `mu . f(x, u) + w_cost c(x, u) + w_path . b(x, u)` over `(x, u)`.
    ///
    /// This contraction is all second-order solvers need (the `V_x F_xx`
    /// terms of eqs. 17-19 and the Lagrangian Hessian of an SQP). `w_path`
    /// may be empty (all path weights zero). Default: three num-dual passes.
    fn stage_hessian(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        weights: &StageWeights<'_, NX>,
        out: &mut HessianBlocks<NX, NU>,
    ) where
        Self: Sized,
    {
        let psi = WeightedStage { sys: self, weights };
        *out = ad::hessian(&psi, x, u).3;
    }

    /// Path constraints and their Jacobians: `jx[i * NX + j] = d b_i / d x_j`,
    /// `ju[i * NU + j] = d b_i / d u_j`. Default: num-dual.
    fn path_jacobian(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, b: &mut [f64], jx: &mut [f64], ju: &mut [f64])
    where
        Self: Sized,
    {
        ad::jacobian(&PathFn { sys: self }, x, u, b, jx, ju);
    }
}

/// Largest number of cost residuals ([`HybridSystem::num_cost_residuals`]).
pub const MAX_COST_RESIDUALS: usize = 16;

/// The residuals `r_i` of a running cost `c = |r|^2` at one point and their
/// Jacobian rows `(dr_i/dx, dr_i/du)`, `i < len`
/// ([`HybridSystem::stage_first_order_residuals`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CostResidualRows<const NX: usize, const NU: usize> {
    /// Number of residuals written.
    pub len: usize,
    /// The residuals.
    pub r: [f64; MAX_COST_RESIDUALS],
    /// `dr_i/dx`.
    pub rx: [SVector<f64, NX>; MAX_COST_RESIDUALS],
    /// `dr_i/du`.
    pub ru: [SVector<f64, NU>; MAX_COST_RESIDUALS],
}

impl<const NX: usize, const NU: usize> Default for CostResidualRows<NX, NU> {
    fn default() -> Self {
        Self {
            len: 0,
            r: [0.0; MAX_COST_RESIDUALS],
            rx: [SVector::zeros(); MAX_COST_RESIDUALS],
            ru: [SVector::zeros(); MAX_COST_RESIDUALS],
        }
    }
}

/// Weights of the contracted stage Hessian, see [`HybridSystem::stage_hessian`].
#[derive(Debug, Clone, Copy)]
pub struct StageWeights<'a, const NX: usize> {
    /// Weight of each flow component (an adjoint, e.g. `V_x` or a defect multiplier).
    pub flow: SVector<f64, NX>,
    /// Weight of the running cost rate.
    pub cost: f64,
    /// Weights of the path constraints (empty: all zero).
    pub path: &'a [f64],
}

impl<const NX: usize> StageWeights<'_, NX> {
    /// Weights that select only the path constraints.
    pub fn path_only(path: &[f64]) -> StageWeights<'_, NX> {
        StageWeights { flow: SVector::zeros(), cost: 0.0, path }
    }
}

/// Flow, running cost and first derivatives at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageFirstOrder<const NX: usize, const NU: usize> {
    /// f(x, u)
    pub f: SVector<f64, NX>,
    /// df/dx
    pub fx: SMatrix<f64, NX, NX>,
    /// df/du
    pub fu: SMatrix<f64, NX, NU>,
    /// c(x, u)
    pub c: f64,
    /// dc/dx
    pub cx: SVector<f64, NX>,
    /// dc/du
    pub cu: SVector<f64, NU>,
}

impl<const NX: usize, const NU: usize> Default for StageFirstOrder<NX, NU> {
    fn default() -> Self {
        Self {
            f: SVector::zeros(),
            fx: SMatrix::zeros(),
            fu: SMatrix::zeros(),
            c: 0.0,
            cx: SVector::zeros(),
            cu: SVector::zeros(),
        }
    }
}

struct FlowAndCost<'a, Sys> {
    sys: &'a Sys,
}

impl<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, NU> for FlowAndCost<'_, Sys> {
    fn len(&self) -> usize {
        NX + 1
    }
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        let f = self.sys.flow(x, u);
        out[..NX].copy_from_slice(f.as_slice());
        out[NX] = self.sys.running_cost(x, u);
    }
}

struct WeightedStage<'a, 'w, Sys, const NX: usize> {
    sys: &'a Sys,
    weights: &'a StageWeights<'w, NX>,
}

impl<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize> ScalarFunction<NX, NU>
    for WeightedStage<'_, '_, Sys, NX>
{
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
        let w = self.weights;
        let f = self.sys.flow(x, u);
        let mut s = S::zero();
        for i in 0..NX {
            if w.flow[i] != 0.0 {
                s += f[i] * w.flow[i];
            }
        }
        if w.cost != 0.0 {
            s += self.sys.running_cost(x, u) * w.cost;
        }
        if !w.path.is_empty() {
            let n = self.sys.num_path_constraints();
            let mut b = [S::zero(); MAX_OUTPUTS];
            self.sys.path_constraints(x, u, &mut b[..n]);
            for i in 0..n {
                if w.path[i] != 0.0 {
                    s += b[i] * w.path[i];
                }
            }
        }
        s
    }
}

struct Residuals<'a, Sys> {
    sys: &'a Sys,
}

impl<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, NU> for Residuals<'_, Sys> {
    fn len(&self) -> usize {
        self.sys.num_cost_residuals()
    }
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        self.sys.cost_residuals(x, u, out);
    }
}

struct PathFn<'a, Sys> {
    sys: &'a Sys,
}

impl<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, NU> for PathFn<'_, Sys> {
    fn len(&self) -> usize {
        self.sys.num_path_constraints()
    }
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        self.sys.path_constraints(x, u, out);
    }
}
