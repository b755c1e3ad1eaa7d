//! # ddp
//!
//! Discounted infinite-horizon differential dynamic programming for periodic
//! tasks of hybrid systems (Liu and Atkeson, section 2.3, eqs. 13-28),
//! generic over any [`hybrid_core::OptimalControlProblem`].
//!
//! The period is a grid of `N` steps of `dt` (one RK4 step with the control
//! held, [`hybrid_core::Rk4`]) ending at an impact `x_N -> H(x_N)`, after which
//! the period repeats. DDP keeps a quadratic model of the value function at
//! every grid point and improves the trajectory by
//!
//! * the discounted backward pass, eqs. (14)-(23) with `lambda = exp(-beta dt)`,
//!   including the second-order dynamics terms `V_x F_xx`, `V_x F_xu`,
//!   `V_x F_uu` (computed as one contracted Hessian per step, see
//!   [`hybrid_core::Rk4::hessian`]), or without them
//!   ([`DdpSettings::second_order`] = false: Gauss-Newton). The Gauss-Newton
//!   mode also takes the one-step cost's Hessian in Gauss-Newton form
//!   ([`hybrid_core::Rk4::linearize_gauss_newton`]: the RK4 stage points
//!   taken as linear in `(x, u)`, and for a running cost declared as a sum of
//!   squares, [`hybrid_core::OptimalControlProblem::cost_residuals`], the residuals'
//!   own curvature dropped, as Crocoddyl's residual costs do), so it needs no
//!   second derivatives at all;
//! * the pass through the impact map, eqs. (24)-(26), with the impact cost;
//! * the periodic wrap: the value after the impact is the value at the start
//!   of the period (infinite-horizon value iteration around the cycle). Each
//!   backward sweep is followed by a jump to the fixed point for that sweep's
//!   gains through the closed-loop monodromy (a linear solve for `V_x`, a
//!   discrete Lyapunov equation for `V_xx`; [`DdpSettings::wrap_acceleration`],
//!   not in the paper), which reaches the fixed point in 3-6 sweeps where
//!   plain value iteration takes 8-15. The first iteration sweeps to the fixed
//!   point; later ones take one sweep each and carry the wrap to the next
//!   iteration ([`DdpSettings::sweeps_per_iteration`]), so the wrap converges
//!   with the trajectory (convergence requires both). Once a step changes
//!   the merit by less than [`DdpSettings::tolerance`] while the wrap still
//!   moves, the next iteration sweeps to the fixed point, and an iteration
//!   whose wrap is there and whose model expects less than the tolerance
//!   stops without a line search (which would measure only round-off). The
//!   full second-order phase starts its sweeps from the Gauss-Newton phase's
//!   wrap, the pass that gives the local models from the full phase's: the
//!   same fixed point in fewer sweeps;
//! * through the impact, the iterations pull the value back with `H_x`
//!   (eqs. 25-26: the derivative of the merit they minimise) and the local
//!   models of the result with [`DdpSettings::impact_jacobian`] (default the
//!   saltation matrix, see there);
//! * the initial-state update, eq. (27), and the forward pass with the linear
//!   feedback law, eq. (28), under an adaptive line search on `epsilon` with
//!   an expected-improvement acceptance test and Levenberg-Marquardt
//!   regularisation of `Q_uu` on an adaptive schedule;
//! * quadratic penalties on the constraints (4), (10)-(12): path constraints,
//!   state and control bounds, node constraints, the guard at the end of the
//!   period, the impact admissibility constraints and the periodicity
//!   `H(x_N) = x_0`, and proximal penalties on the deviation from the
//!   starting trajectory (off in the iterations by default, on in the pass
//!   that gives the local models).
//!
//! The result holds the local models `(x_bar_k, u_bar_k, K_k, V_x, V_xx)` of
//! eq. (29) and the Floquet multipliers of the closed loop ([`floquet_multipliers`]).
//!
//! Because the first forward pass already applies the feedback of a backward
//! pass along the starting trajectory, an open-loop unstable starting gait is
//! stabilised from the first iteration (classical DDP rather than a
//! multiple-shooting variant: the paper's algorithm, and the gains are needed
//! as the output anyway).
//!
//! A discounted periodic DDP through an impact, start to end: `cargo run
//! --release -p ddp --example bouncing_ball_ddp` (`examples/bouncing_ball_ddp.rs`);
//! a walker from collocation through DDP to a controller and a push: `cargo
//! run --release -p experiments --example compass_gait`.

mod floquet;
mod solver;

pub use floquet::{floquet_multipliers, monodromy};
pub use solver::solve_periodic;

use hybrid_core::{InvalidSetting, settings};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

/// Errors for misuse (a run that does not converge returns a status).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A setting is out of range.
    #[error("invalid DDP setting {0}")]
    InvalidSetting(#[from] InvalidSetting),
    /// Inconsistent problem data.
    #[error("invalid DDP problem: {0}")]
    Problem(String),
}

/// Weights of the quadratic penalties (docs/model.md section 8).
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Penalties {
    /// Path constraints `b(x, u) <= 0` (per unit^2 of violation). Default 1e-2.
    pub path: f64,
    /// State bounds, every node. Default 1e3.
    pub state_bounds: f64,
    /// Control bounds. Default 1e-1.
    pub control_bounds: f64,
    /// Node constraints `s(x) <= 0` on the interior nodes. Default 1e4.
    pub node: f64,
    /// Guard at the end of the period, `g(x_N)^2`. Default 1e2.
    pub guard: f64,
    /// Impact admissibility constraints `e(x_N) <= 0`. Default 1e4.
    pub impact: f64,
    /// Periodicity `|H(x_N) - x_0|^2`. Default 1e5.
    pub periodicity: f64,
    /// Deviation of the states from the starting trajectory: a proximal
    /// term, which pulls each phase's fixed point towards the trajectory the
    /// phase started from (a phase started anew then goes on from where the
    /// last one stopped). Default 0: the iterations solve the stated
    /// problem. In the feedback-model pass, whose start is the solution, it
    /// adds only `deviation_state * I` to each node's `Q_xx`.
    pub deviation_state: f64,
    /// Deviation of the controls from the starting trajectory (proximal, as
    /// [`Self::deviation_state`]). Default 0.
    pub deviation_control: f64,
}

impl Default for Penalties {
    fn default() -> Self {
        Self {
            path: 1e-2,
            state_bounds: 1e3,
            control_bounds: 1e-1,
            node: 1e4,
            guard: 1e2,
            impact: 1e4,
            periodicity: 1e5,
            deviation_state: 0.0,
            deviation_control: 0.0,
        }
    }
}

impl Penalties {
    /// No penalty at all: the unconstrained problem of eqs. (13)-(28) alone
    /// (for problems whose answer is known without constraints).
    pub fn none() -> Self {
        Self {
            path: 0.0,
            state_bounds: 0.0,
            control_bounds: 0.0,
            node: 0.0,
            guard: 0.0,
            impact: 0.0,
            periodicity: 0.0,
            deviation_state: 0.0,
            deviation_control: 0.0,
        }
    }
}

/// Settings of the DDP solver.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpSettings {
    /// Maximum iterations. 0 takes no step: the result holds the local models
    /// along the start itself (one derivative pass and the backward sweeps to
    /// the wrap's fixed point). Default 200.
    pub max_iterations: usize,
    /// Converged when the expected and the actual relative improvement fall
    /// below this. Default 1e-9.
    pub tolerance: f64,
    /// Include the second-order dynamics terms `V_x F_zz` (false: Gauss-Newton). Default true.
    pub second_order: bool,
    /// Start in the Gauss-Newton mode and switch to the full second-order pass
    /// once it has converged (see [`solve_periodic`]). Default true.
    pub gauss_newton_warmup: bool,
    /// Iteration cap of the full second-order phase after a converged
    /// Gauss-Newton warm-up; if it does not converge within it, the
    /// Gauss-Newton solution is returned with a [`DdpSolution::phase_note`].
    /// Default 60 (at 0.3 m/s the biped's full phase takes 44 iterations with one sweep per iteration).
    pub full_phase_max_iterations: usize,
    /// Penalty weights of the final backward pass that gives the local models
    /// (the feedback law); `None` keeps the solver's. Default: the solver's
    /// with periodicity and guard weights of 1e2 (the periodicity penalty
    /// enters `V_xx` at the wrap, and the iterations' 1e5 would dominate the
    /// feedback gains) and deviation weights of 1e-3 (states) and 1e-6
    /// (controls), which at the solution regularise each node's `Q_xx` and
    /// `Q_uu`: without them the biped's controllers survive 138 of 170 pushes
    /// of the basin figure instead of 163 (RESULTS.md, stage 2).
    pub feedback_penalties: Option<Penalties>,
    /// The Jacobian that pulls the value back through the impact in the
    /// backward pass that gives the local models of the result (the feedback
    /// law). Default [`ImpactJacobian::Saltation`]: a labelled deviation from
    /// eqs. (25)-(26), which use `H_x` ([`ImpactJacobian::Reset`]). On the
    /// biped at 0.5 m/s under the physical survival test (RESULTS.md, "What
    /// each departure buys", `configs/literal-impact-jacobian.toml`) the
    /// event-triggered models survive forward pushes up to 41.0 N s against
    /// 37.0 N s with `H_x` and 10.0 degrees uphill against 9.5, at 0.04% to
    /// 0.7% more torque (normal walking 4722 against 4720, 3 degrees 7383
    /// against 7329); they do not save torque on inclines.
    /// The iterations themselves always use `H_x`, the derivative of the
    /// merit they minimise (the grid's impact is at step N whatever the
    /// state): with the saltation matrix their expected improvement is not the
    /// merit's, and with one sweep per iteration they cycle without
    /// converging (measured on the biped: a 6-iteration cycle up to the
    /// 200-iteration limit, against convergence in 20 with `H_x`).
    pub impact_jacobian: ImpactJacobian,
    /// Maximum backward sweeps around the cycle per iteration. Default 60.
    pub max_sweeps: usize,
    /// Backward sweeps per iteration after a run's first (whose sweeps go on
    /// to the wrap's fixed point, up to `max_sweeps`); 0 means up to
    /// `max_sweeps` in every iteration. An iteration whose sweeps stop short
    /// of the fixed point takes its gains, expected improvement and merit
    /// from the wrap it started from, and the next iteration starts from the
    /// fixed point of the last sweep's gains (the acceleration, see
    /// `wrap_acceleration`): the wrap converges along with the trajectory,
    /// and the run is converged only once a sweep changes the wrap by less
    /// than `sweep_tolerance` (the final local models always come from the
    /// fixed point). Default 1.
    pub sweeps_per_iteration: usize,
    /// In later sweeps of an iteration, reuse each step's contracted
    /// second-order term `lambda V_x . F_zz` of the previous sweep once the
    /// value gradient at the start changed by less than this (relative) in the
    /// previous sweep: the term is then exact to that accuracy and the sweep
    /// costs only the Riccati recursion. 0 recomputes it in every sweep.
    /// Default 1e-4.
    pub reuse_hessian_below: f64,
    /// Sweeps stop when the value model at the start changes by less than this (relative). Default 1e-9.
    pub sweep_tolerance: f64,
    /// After each sweep that has not converged, jump to the fixed point of
    /// the wrap for that sweep's gains (a linear solve for `V_x`, a discrete
    /// Lyapunov equation for `V_xx`, through the closed-loop monodromy; see
    /// the crate docs) instead of starting the next sweep from the swept
    /// value: the same fixed point in 3-6 sweeps instead of 8-15 on the
    /// biped. It stays on while the sweeps it starts contract. False is
    /// plain value iteration around the cycle. Default true.
    pub wrap_acceleration: bool,
    /// Initial Levenberg-Marquardt regularisation of `Q_uu`. Default 1e-6.
    pub regularization_initial: f64,
    /// Smallest regularisation (below it, zero). Default 1e-9.
    pub regularization_min: f64,
    /// Largest regularisation before giving up. Default 1e10.
    pub regularization_max: f64,
    /// Convergence is declared only while the regularisation is at most this:
    /// a heavily regularised pass expects little improvement because its
    /// steps are short, not because the trajectory is optimal. Default 1.
    pub converged_regularization_max: f64,
    /// Growth factor of the regularisation schedule. Default 2.
    pub regularization_factor: f64,
    /// Smallest line-search step `epsilon`. Default 1e-4.
    pub min_step: f64,
    /// Accept a step when the actual improvement is at least this fraction of the expected one. Default 1e-4.
    pub acceptance: f64,
    /// Take the value after the impact from the value at the start of the
    /// period (the periodic wrap of the infinite-horizon problem). False
    /// gives finite-horizon DDP over one period with the impact cost and the
    /// terminal penalties as terminal cost. Default true.
    pub periodic_wrap: bool,
    /// How the start of the period is updated. Default [`InitialState::Fixed`]
    /// (see [`InitialState`] for why).
    pub initial_state: InitialState,
    /// The start moves (by either rule) in iterations whose policy step is
    /// expected to improve the merit by less than this (relative): the policy
    /// for the current start is converged first. Default 1e-6.
    pub initial_state_threshold: f64,
    /// Closing stops when `|H(x_N) - x_0|_inf` is below this. Default 1e-9.
    pub periodicity_tolerance: f64,
    /// Penalty weights.
    pub penalties: Penalties,
    /// Evaluate the step derivatives in parallel (rayon). Default false: on
    /// the 2-core development machine a 100-step Gauss-Newton derivative
    /// pass (about 0.55 ms) does not pay for waking the second thread (a
    /// Gauss-Newton solve took 23.6 ms serial against 28.9 ms in parallel,
    /// criterion medians of 2026-12-16, BENCHMARKS.md); set it for longer
    /// grids or more cores. The library build runs its gaits in parallel
    /// instead.
    pub parallel: bool,
}

impl Default for DdpSettings {
    fn default() -> Self {
        Self {
            max_iterations: 200,
            tolerance: 1e-9,
            second_order: true,
            gauss_newton_warmup: true,
            full_phase_max_iterations: 60,
            feedback_penalties: Some(Penalties {
                periodicity: 1e2,
                guard: 1e2,
                deviation_state: 1e-3,
                deviation_control: 1e-6,
                ..Penalties::default()
            }),
            impact_jacobian: ImpactJacobian::Saltation,
            max_sweeps: 60,
            sweeps_per_iteration: 1,
            reuse_hessian_below: 1e-4,
            sweep_tolerance: 1e-9,
            wrap_acceleration: true,
            regularization_initial: 1e-6,
            regularization_min: 1e-9,
            regularization_max: 1e10,
            converged_regularization_max: 1.0,
            regularization_factor: 2.0,
            min_step: 1e-4,
            acceptance: 1e-4,
            periodic_wrap: true,
            initial_state: InitialState::Fixed,
            initial_state_threshold: 1e-6,
            periodicity_tolerance: 1e-9,
            penalties: Penalties::default(),
            parallel: false,
        }
    }
}

impl DdpSettings {
    /// Checks ranges, naming the setting.
    pub fn validate(&self) -> Result<(), Error> {
        let (pos, nonneg) = (settings::positive, settings::non_negative);
        settings::at_least_one("max_sweeps", self.max_sweeps)?;
        pos("tolerance", self.tolerance)?;
        nonneg("reuse_hessian_below", self.reuse_hessian_below)?;
        pos("sweep_tolerance", self.sweep_tolerance)?;
        pos("initial_state_threshold", self.initial_state_threshold)?;
        pos("periodicity_tolerance", self.periodicity_tolerance)?;
        nonneg("regularization_initial", self.regularization_initial)?;
        pos("regularization_min", self.regularization_min)?;
        pos("regularization_max", self.regularization_max)?;
        pos("converged_regularization_max", self.converged_regularization_max)?;
        if !(self.regularization_factor > 1.0) {
            return Err(InvalidSetting {
                name: "regularization_factor",
                value: self.regularization_factor,
                reason: "must be > 1",
            }
            .into());
        }
        if !(self.min_step > 0.0 && self.min_step <= 1.0) {
            return Err(InvalidSetting { name: "min_step", value: self.min_step, reason: "must be in (0, 1]" }.into());
        }
        if !(self.acceptance > 0.0 && self.acceptance < 1.0) {
            return Err(
                InvalidSetting { name: "acceptance", value: self.acceptance, reason: "must be in (0, 1)" }.into()
            );
        }
        let p = &self.penalties;
        for (n, v) in [
            ("penalties.path", p.path),
            ("penalties.state_bounds", p.state_bounds),
            ("penalties.control_bounds", p.control_bounds),
            ("penalties.node", p.node),
            ("penalties.guard", p.guard),
            ("penalties.impact", p.impact),
            ("penalties.periodicity", p.periodicity),
            ("penalties.deviation_state", p.deviation_state),
            ("penalties.deviation_control", p.deviation_control),
        ] {
            nonneg(n, v)?;
        }
        Ok(())
    }
}

/// How the value after the impact is pulled back to the pre-impact state.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImpactJacobian {
    /// `H_x`, eqs. (25)-(26): the impact happens at the end of step N
    /// whatever the state (a time-triggered impact).
    Reset,
    /// The saltation matrix `H_x + (f+ - H_x f-) g_x / (g_x f-)`: the impact
    /// happens when the guard is reached (an event-triggered impact, as in
    /// the simulator and the real robot), so a perturbed state that lands
    /// early or late is valued by where it actually lands.
    Saltation,
}

/// How the start of the period `x_0` is updated between iterations.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InitialState {
    /// Keep the starting trajectory's `x_0` (for a gait from the periodic
    /// trajectory optimisation: its optimal start). Periodicity comes from the
    /// penalty. The default: on the biped it converges (37 iterations at
    /// 0.5 m/s) where the other two rules do not within 200.
    Fixed,
    /// Eq. (27): a Newton step `x_0 <- x_0 - eps V_xx(0)^{-1} V_x(0)` on the
    /// value, with the periodicity penalty's own dependence on `x_0` added to
    /// the model, taken with the line search. With the periodicity penalty
    /// this was seen to cycle on the biped (the value rises after each move of
    /// the start). On the linear system with a linear reset of
    /// `tests/known_answers.rs` it lowers the periodic cost of a start off
    /// the guard from 36.9 (start fixed) to 6.5 in 400 iterations, without
    /// converging; so does [`InitialState::Close`].
    Newton,
    /// Close the orbit: once the policy has converged for the current start,
    /// the next start is `H(x_N)` and the trajectory is rolled out from it
    /// under the local feedback law (eq. 28 with `eps = 0`), which converges
    /// to the closed loop's periodic orbit whenever it is stable (its Floquet
    /// multipliers are inside the unit circle).
    Close,
}

/// The periodic problem: grid, bounds and the starting trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodicProblem<const NX: usize, const NU: usize> {
    /// Step of the grid \[s\] (the period is `N dt`).
    pub dt: f64,
    /// Starting states `x_0..x_N` (`x_N` the pre-impact state).
    pub states: Vec<SVector<f64, NX>>,
    /// Starting controls `u_0..u_{N-1}`.
    pub controls: Vec<SVector<f64, NU>>,
    /// State bounds at every node.
    pub state_lower: SVector<f64, NX>,
    /// State bounds at every node.
    pub state_upper: SVector<f64, NX>,
    /// Control bounds.
    pub control_lower: SVector<f64, NU>,
    /// Control bounds.
    pub control_upper: SVector<f64, NU>,
}

/// How a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DdpStatus {
    /// The expected and actual improvements fell below the tolerance.
    Converged,
    /// The iteration limit was reached.
    MaxIterations,
    /// No step was accepted even at the largest regularisation.
    LineSearchFailed,
    /// No step was accepted and the regularisation needed to make the
    /// backward pass well posed is above `converged_regularization_max`:
    /// the run stalled away from a verified optimum.
    Stalled,
    /// The starting trajectory evaluated to a non-finite cost.
    NonFinite,
    /// The observer asked to stop.
    Stopped,
}

impl std::fmt::Display for DdpStatus {
    /// The snake-case name, as in the artifacts (`line_search_failed`).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Converged => "converged",
            Self::MaxIterations => "max_iterations",
            Self::LineSearchFailed => "line_search_failed",
            Self::Stalled => "stalled",
            Self::NonFinite => "non_finite",
            Self::Stopped => "stopped",
        })
    }
}

impl DdpStatus {
    /// A one-line explanation.
    pub fn describe(&self) -> &'static str {
        match self {
            Self::Converged => "converged: expected and actual improvements below the tolerance",
            Self::MaxIterations => "stopped at the iteration limit before convergence",
            Self::LineSearchFailed => "no acceptable step even at the largest regularisation",
            Self::Stalled => {
                "stalled: no acceptable step, and only a heavily regularised backward pass (not a verified optimum)"
            }
            Self::NonFinite => "the starting trajectory has a non-finite cost",
            Self::Stopped => "stopped by the observer",
        }
    }
}

/// One iteration of the history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DdpIteration {
    /// Iteration (0: the starting trajectory).
    pub iteration: usize,
    /// Penalised periodic cost of the trajectory: one period's penalised
    /// discounted cost times `1/(1 - lambda^N)`.
    pub cost: f64,
    /// Value `V(x_0)` of the backward pass on this trajectory (Fig. 2b).
    pub value: f64,
    /// The merit the line search decreases: one period's penalised cost plus
    /// the value model of the next period after the impact (= `value` when the
    /// sweeps have converged).
    pub merit: f64,
    /// The merit after this iteration's accepted step, with the same value
    /// model (`< merit` for every accepted step; `= merit` when none was taken).
    pub merit_after: f64,
    /// Improvement the quadratic model expected from the accepted step.
    pub expected: f64,
    /// Accepted line-search step.
    pub epsilon: f64,
    /// Regularisation of `Q_uu`.
    pub regularization: f64,
    /// Backward sweeps around the cycle.
    pub sweeps: usize,
    /// `|H(x_N) - x_0|_inf`.
    pub periodicity: f64,
    /// Largest constraint violation (path, bounds, guard, impact).
    pub violation: f64,
    /// Time since the start \[s\].
    pub seconds: f64,
}

/// A local model of eq. (29): `u = u_bar - K (x - x_bar)` with the value's expansion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalModel<const NX: usize, const NU: usize> {
    /// State on the optimal trajectory, `x_bar_k`.
    pub x: SVector<f64, NX>,
    /// Control on the optimal trajectory, `u_bar_k`.
    pub u: SVector<f64, NU>,
    /// Feedback gain `K_k` (eq. 29).
    pub gain: SMatrix<f64, NU, NX>,
    /// Value gradient `V_x` at `x_bar_k`.
    pub v_x: SVector<f64, NX>,
    /// Value Hessian `V_xx` at `x_bar_k`.
    pub v_xx: SMatrix<f64, NX, NX>,
    /// Time since the impact at which the model applies, `k dt` \[s\].
    pub phase: f64,
}

impl<const NX: usize, const NU: usize> Default for LocalModel<NX, NU> {
    /// All zeros (for models built by hand, e.g. in tests).
    fn default() -> Self {
        Self {
            x: SVector::zeros(),
            u: SVector::zeros(),
            gain: SMatrix::zeros(),
            v_x: SVector::zeros(),
            v_xx: SMatrix::zeros(),
            phase: 0.0,
        }
    }
}

impl<const NX: usize, const NU: usize> LocalModel<NX, NU> {
    /// The model's control at `x`: `u_bar - K (x - x_bar)` (eq. 29).
    pub fn control(&self, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        self.u - self.gain * (x - self.x)
    }
}

/// Time spent in each part \[s\].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct DdpProfile {
    /// Step derivatives and penalty derivatives (parallel).
    pub derivatives: f64,
    /// Backward sweeps (contracted Hessians included).
    pub backward: f64,
    /// Forward passes of the line search, each with its merit.
    pub forward: f64,
    /// Derivative passes along a trajectory (N steps each).
    #[serde(default)]
    pub derivative_passes: usize,
    /// Backward sweeps around the cycle.
    #[serde(default)]
    pub sweeps: usize,
    /// Line-search rollouts (a forward pass and its merit).
    #[serde(default)]
    pub rollouts: usize,
}

impl DdpProfile {
    /// The sum of two profiles (two phases of a run).
    pub fn add(&self, other: &Self) -> Self {
        Self {
            derivatives: self.derivatives + other.derivatives,
            backward: self.backward + other.backward,
            forward: self.forward + other.forward,
            derivative_passes: self.derivative_passes + other.derivative_passes,
            sweeps: self.sweeps + other.sweeps,
            rollouts: self.rollouts + other.rollouts,
        }
    }

    /// One iteration as the issue defines it, one derivative pass, one
    /// backward sweep and one rollout, from the mean time of each \[s\].
    pub fn iteration_parts(&self) -> (f64, f64, f64) {
        let per = |t: f64, k: usize| if k > 0 { t / k as f64 } else { 0.0 };
        (
            per(self.derivatives, self.derivative_passes),
            per(self.backward, self.sweeps),
            per(self.forward, self.rollouts),
        )
    }
}

/// The result of a run.
#[derive(Debug, Clone)]
pub struct DdpSolution<const NX: usize, const NU: usize> {
    /// How the run ended.
    pub status: DdpStatus,
    /// States `x_0..x_N`.
    pub states: Vec<SVector<f64, NX>>,
    /// Controls `u_0..u_{N-1}`.
    pub controls: Vec<SVector<f64, NU>>,
    /// Local models at `k = 0..N-1`, one per grid step: model `k` holds its
    /// control over `[k dt, (k + 1) dt)` after the impact.
    pub models: Vec<LocalModel<NX, NU>>,
    /// The grid step \[s\] of the states, controls and models (the
    /// problem's).
    pub dt: f64,
    /// Value gradient and Hessian at the pre-impact state `x_N`.
    pub terminal: (SVector<f64, NX>, SMatrix<f64, NX, NX>),
    /// History, one record per iteration.
    pub history: Vec<DdpIteration>,
    /// Iterations taken.
    pub iterations: usize,
    /// Wall-clock time \[s\].
    pub seconds: f64,
    /// Where the time went.
    pub profile: DdpProfile,
    /// A note on the phases (see [`solve_periodic`]).
    pub phase_note: Option<String>,
    /// The history record of the returned trajectory (the last record, unless
    /// a warm-up phase's solution was kept; see [`solve_periodic`]).
    pub final_record: Option<DdpIteration>,
}
