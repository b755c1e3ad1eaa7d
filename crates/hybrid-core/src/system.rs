//! The hybrid system (paper eqs. 1-2: a flow, a guard, a reset map) apart
//! from the task posed on it (eqs. 3-4, 9, 12: costs and constraints), and
//! the optimal control problem the solvers see, written once over the scalar
//! type.
//!
//! * [`HybridSystem`]: the dynamics alone, what a simulator needs;
//! * [`Task`]: costs and constraints posed on a system, evaluated with the
//!   system at hand (a walker's running cost contains its ground force), so
//!   that one system serves many tasks;
//! * [`Problem`]: a system with a task, the usual [`OptimalControlProblem`];
//! * [`OptimalControlProblem`]: what the solvers take; implement it directly
//!   on a one-off model that owns its cost, or get it from a [`Problem`].

use nalgebra::{SMatrix, SVector};

use crate::Scalar;
use crate::ad::{self, HessianBlocks, MAX_OUTPUTS, ScalarFunction, VectorFunction};

/// A hybrid dynamical system with `NX` states and `NU` controls,
///
/// ```text
/// xdot = f(x, u)         while g(x) > 0            (eq. 1)
/// x+   = H(x-)           when g crosses 0 downward (eq. 2)
/// ```
pub trait HybridSystem<const NX: usize, const NU: usize>: Sync {
    /// The flow `f(x, u)` (eq. 1).
    fn flow<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> SVector<S, NX>;

    /// The guard `g(x)`; an event happens when it crosses zero downward
    /// (and [`Self::guard_enabled`] holds).
    fn guard<S: Scalar>(&self, x: &SVector<S, NX>) -> S;

    /// The reset (impact) map `x+ = H(x-)` (eq. 2).
    fn reset<S: Scalar>(&self, x: &SVector<S, NX>) -> SVector<S, NX>;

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
}

/// A [`HybridSystem`] with the optimal control data of the paper: a running
/// cost rate `c(x, u)`, an impact cost `phi(x-)`, a discount rate `beta`
/// (eq. 3) and inequality constraints `b <= 0` (eq. 4). The solvers
/// (`collocation`, `ddp`) take this trait.
///
/// Everything a solver needs is derived from the generic methods; the
/// derivative hooks (`stage_*`, `path_*`) have exact automatic-differentiation
/// defaults and exist so that a model can supply faster analytic derivatives.
/// Every override must agree with the defaults: [`crate::numdiff`] checks
/// them against finite differences. [`Task`] has the same methods, with the
/// system passed in; a [`Problem`] forwards these to its task.
pub trait OptimalControlProblem<const NX: usize, const NU: usize>: HybridSystem<NX, NU> {
    /// The running cost rate `c(x, u)` of eq. (3). Default: zero.
    fn running_cost<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
        let _ = (x, u);
        S::zero()
    }

    /// The flow and the running cost at one point together (an RK4 step with
    /// its cost quadrature needs both at every stage). Default:
    /// [`HybridSystem::flow`] and [`Self::running_cost`]; override it when the two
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
        ad_residual_rows(self, x, u, rows);
    }

    /// Flow, running cost and their first derivatives at one point.
    ///
    /// Default: two `DualVec` passes. Override with analytic derivatives for speed.
    fn stage_first_order(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, out: &mut StageFirstOrder<NX, NU>)
    where
        Self: Sized,
    {
        ad_first_order(self, x, u, out);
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
        *out = ad::hessian(&WeightedStage { sys: self, weights }, x, u).3;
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

/// Largest number of cost residuals ([`OptimalControlProblem::num_cost_residuals`]).
pub const MAX_COST_RESIDUALS: usize = 16;

/// The residuals `r_i` of a running cost `c = |r|^2` at one point and their
/// Jacobian rows `(dr_i/dx, dr_i/du)`, `i < len`
/// ([`OptimalControlProblem::stage_first_order_residuals`]).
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

/// Weights of the contracted stage Hessian, see [`OptimalControlProblem::stage_hessian`].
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

impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, NU>
    for FlowAndCost<'_, Sys>
{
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

impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> ScalarFunction<NX, NU>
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

impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, NU>
    for Residuals<'_, Sys>
{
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

impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, NU> for PathFn<'_, Sys> {
    fn len(&self) -> usize {
        self.sys.num_path_constraints()
    }
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        self.sys.path_constraints(x, u, out);
    }
}

/// The exact residual rows of [`OptimalControlProblem::cost_residuals`] (a `DualVec` pass).
fn ad_residual_rows<P: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    p: &P,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    rows: &mut CostResidualRows<NX, NU>,
) {
    let nr = p.num_cost_residuals();
    assert!(nr <= MAX_COST_RESIDUALS, "at most {MAX_COST_RESIDUALS} cost residuals");
    let mut jx = [0.0; MAX_COST_RESIDUALS * 16];
    let mut ju = [0.0; MAX_COST_RESIDUALS * 16];
    assert!(NX.max(NU) <= 16, "the default residual hook supports NX, NU <= 16");
    ad::jacobian(&Residuals { sys: p }, x, u, &mut rows.r[..nr], &mut jx[..nr * NX], &mut ju[..nr * NU]);
    rows.len = nr;
    for i in 0..nr {
        rows.rx[i] = SVector::from_column_slice(&jx[i * NX..(i + 1) * NX]);
        rows.ru[i] = SVector::from_column_slice(&ju[i * NU..(i + 1) * NU]);
    }
}

/// The exact flow, running cost and first derivatives (two `DualVec` passes).
fn ad_first_order<P: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    p: &P,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    out: &mut StageFirstOrder<NX, NU>,
) {
    let fc = FlowAndCost { sys: p };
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

/// Costs and constraints posed on a hybrid system `Sys` (eqs. 3-4, 9, 12):
/// the task apart from the model, so that one system serves many tasks (a
/// walker walking at several speeds, or standing). Method for method the
/// [`OptimalControlProblem`] ones, with the system passed in (a walker's
/// running cost and contact constraints need its ground force) and the same
/// defaults; a [`Problem`] joins a system and a task into an
/// [`OptimalControlProblem`].
pub trait Task<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize>: Sync {
    /// The running cost rate `c(x, u)` of eq. (3). Default: zero.
    fn running_cost<S: Scalar>(&self, sys: &Sys, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
        let _ = (sys, x, u);
        S::zero()
    }

    /// The flow and the running cost together, see
    /// [`OptimalControlProblem::flow_and_running_cost`].
    fn flow_and_running_cost<S: Scalar>(
        &self,
        sys: &Sys,
        x: &SVector<S, NX>,
        u: &SVector<S, NU>,
    ) -> (SVector<S, NX>, S) {
        (sys.flow(x, u), self.running_cost(sys, x, u))
    }

    /// The impact cost `phi(x-)` of eq. (9). Default: zero.
    fn impact_cost<S: Scalar>(&self, sys: &Sys, x: &SVector<S, NX>) -> S {
        let _ = (sys, x);
        S::zero()
    }

    /// The discount rate `beta` [1/s] of eq. (3). Default: 0.
    fn discount_rate(&self) -> f64 {
        0.0
    }

    /// Number of path constraints (eq. 4). Default: 0.
    fn num_path_constraints(&self) -> usize {
        0
    }

    /// Path constraints `b(x, u) <= 0`, see [`OptimalControlProblem::path_constraints`].
    fn path_constraints<S: Scalar>(&self, sys: &Sys, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        let _ = (sys, x, u, out);
    }

    /// Number of interior-node state constraints. Default: 0.
    fn num_node_constraints(&self) -> usize {
        0
    }

    /// State constraints `s(x) <= 0`, see [`OptimalControlProblem::node_constraints`].
    fn node_constraints<S: Scalar>(&self, sys: &Sys, x: &SVector<S, NX>, out: &mut [S]) {
        let _ = (sys, x, out);
    }

    /// Number of pre-impact inequalities. Default: 0.
    fn num_impact_constraints(&self) -> usize {
        0
    }

    /// Inequalities `e(x-) <= 0`, see [`OptimalControlProblem::impact_constraints`].
    fn impact_constraints<S: Scalar>(&self, sys: &Sys, x: &SVector<S, NX>, out: &mut [S]) {
        let _ = (sys, x, out);
    }

    /// Number of running-cost residuals, see [`OptimalControlProblem::num_cost_residuals`]. Default: 0.
    fn num_cost_residuals(&self) -> usize {
        0
    }

    /// The residuals `r(x, u)` of `c = |r|^2`, see [`OptimalControlProblem::cost_residuals`].
    fn cost_residuals<S: Scalar>(&self, sys: &Sys, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
        let _ = (sys, x, u, out);
    }

    /// See [`OptimalControlProblem::stage_first_order_residuals`]. Default:
    /// [`Self::stage_first_order`] and a `DualVec` pass over the residuals.
    fn stage_first_order_residuals(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        out: &mut StageFirstOrder<NX, NU>,
        rows: &mut CostResidualRows<NX, NU>,
    ) where
        Self: Sized,
    {
        self.stage_first_order(sys, x, u, out);
        ad_residual_rows(&Posed { sys, task: self }, x, u, rows);
    }

    /// See [`OptimalControlProblem::stage_first_order`]. Default: two `DualVec` passes.
    fn stage_first_order(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        out: &mut StageFirstOrder<NX, NU>,
    ) where
        Self: Sized,
    {
        ad_first_order(&Posed { sys, task: self }, x, u, out);
    }

    /// See [`OptimalControlProblem::stage_hessian`]. Default: three num-dual passes.
    fn stage_hessian(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        weights: &StageWeights<'_, NX>,
        out: &mut HessianBlocks<NX, NU>,
    ) where
        Self: Sized,
    {
        *out = ad::hessian(&WeightedStage { sys: &Posed { sys, task: self }, weights }, x, u).3;
    }

    /// See [`OptimalControlProblem::path_jacobian`]. Default: num-dual.
    #[allow(clippy::too_many_arguments)]
    fn path_jacobian(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        b: &mut [f64],
        jx: &mut [f64],
        ju: &mut [f64],
    ) where
        Self: Sized,
    {
        ad::jacobian(&PathFn { sys: &Posed { sys, task: self } }, x, u, b, jx, ju);
    }
}

/// A task with its system borrowed, as an [`OptimalControlProblem`] whose
/// derivative hooks are the exact defaults (the [`Task`] defaults run on it).
struct Posed<'a, Sys, T> {
    sys: &'a Sys,
    task: &'a T,
}

/// The [`HybridSystem`] of a type that holds a system in `$sys`: its flow,
/// guard, reset and guard test.
macro_rules! forward_system {
    ($ty:ty, $sys:ident) => {
        impl<Sys: HybridSystem<NX, NU>, T: Sync, const NX: usize, const NU: usize> HybridSystem<NX, NU> for $ty {
            fn flow<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> SVector<S, NX> {
                self.$sys.flow(x, u)
            }
            fn guard<S: Scalar>(&self, x: &SVector<S, NX>) -> S {
                self.$sys.guard(x)
            }
            fn reset<S: Scalar>(&self, x: &SVector<S, NX>) -> SVector<S, NX> {
                self.$sys.reset(x)
            }
            fn guard_enabled(&self, x: &SVector<f64, NX>) -> bool {
                self.$sys.guard_enabled(x)
            }
        }
    };
}

forward_system!(Posed<'_, Sys, T>, sys);

macro_rules! forward_task_values {
    ($sys:ident, $task:ident) => {
        fn running_cost<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
            self.$task.running_cost(&self.$sys, x, u)
        }
        fn flow_and_running_cost<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> (SVector<S, NX>, S) {
            self.$task.flow_and_running_cost(&self.$sys, x, u)
        }
        fn impact_cost<S: Scalar>(&self, x: &SVector<S, NX>) -> S {
            self.$task.impact_cost(&self.$sys, x)
        }
        fn discount_rate(&self) -> f64 {
            self.$task.discount_rate()
        }
        fn num_path_constraints(&self) -> usize {
            self.$task.num_path_constraints()
        }
        fn path_constraints<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
            self.$task.path_constraints(&self.$sys, x, u, out)
        }
        fn num_node_constraints(&self) -> usize {
            self.$task.num_node_constraints()
        }
        fn node_constraints<S: Scalar>(&self, x: &SVector<S, NX>, out: &mut [S]) {
            self.$task.node_constraints(&self.$sys, x, out)
        }
        fn num_impact_constraints(&self) -> usize {
            self.$task.num_impact_constraints()
        }
        fn impact_constraints<S: Scalar>(&self, x: &SVector<S, NX>, out: &mut [S]) {
            self.$task.impact_constraints(&self.$sys, x, out)
        }
        fn num_cost_residuals(&self) -> usize {
            self.$task.num_cost_residuals()
        }
        fn cost_residuals<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]) {
            self.$task.cost_residuals(&self.$sys, x, u, out)
        }
    };
}

impl<Sys: HybridSystem<NX, NU>, T: Task<Sys, NX, NU>, const NX: usize, const NU: usize> OptimalControlProblem<NX, NU>
    for Posed<'_, Sys, T>
{
    forward_task_values!(sys, task);
}

/// A hybrid system with a task posed on it: the [`OptimalControlProblem`]
/// the solvers take, every cost and constraint (and derivative hook) the
/// task's, every flow, guard and reset the system's; a simulator drives it
/// as its system.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Problem<Sys, T> {
    /// The hybrid system.
    pub system: Sys,
    /// The task posed on it.
    pub task: T,
}

impl<Sys, T> Problem<Sys, T> {
    /// The task `task` posed on `system`.
    pub fn new(system: Sys, task: T) -> Self {
        Self { system, task }
    }
}

forward_system!(Problem<Sys, T>, system);

impl<Sys: HybridSystem<NX, NU>, T: Task<Sys, NX, NU>, const NX: usize, const NU: usize> OptimalControlProblem<NX, NU>
    for Problem<Sys, T>
{
    forward_task_values!(system, task);

    fn stage_first_order_residuals(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        out: &mut StageFirstOrder<NX, NU>,
        rows: &mut CostResidualRows<NX, NU>,
    ) {
        self.task.stage_first_order_residuals(&self.system, x, u, out, rows);
    }
    fn stage_first_order(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, out: &mut StageFirstOrder<NX, NU>) {
        self.task.stage_first_order(&self.system, x, u, out);
    }
    fn stage_hessian(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        weights: &StageWeights<'_, NX>,
        out: &mut HessianBlocks<NX, NU>,
    ) {
        self.task.stage_hessian(&self.system, x, u, weights, out);
    }
    fn path_jacobian(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>, b: &mut [f64], jx: &mut [f64], ju: &mut [f64]) {
        self.task.path_jacobian(&self.system, x, u, b, jx, ju);
    }
}
