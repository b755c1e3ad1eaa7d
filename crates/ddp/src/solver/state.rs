//! What a phase carries from one iteration to the next ([`PhaseData`]),
//! the nominal trajectory, and the regularisation's update.

use std::time::Instant;

use nalgebra::SVector;

use super::context::{Node, Terminal, Wrap};
use crate::{DdpIteration, DdpProfile, DdpSettings};

/// The nominal trajectory `(x_bar, u_bar)` and its one-step costs.
pub(super) struct Nominal<const NX: usize, const NU: usize> {
    pub(super) xs: Vec<SVector<f64, NX>>,
    pub(super) us: Vec<SVector<f64, NU>>,
    pub(super) costs: Vec<f64>,
}

/// A closed-loop rollout: states, controls, one-step costs.
pub(super) type Rollout<const NX: usize, const NU: usize> = (Vec<SVector<f64, NX>>, Vec<SVector<f64, NU>>, Vec<f64>);

/// The per-node data and what a phase carries from one iteration to the next.
pub(super) struct PhaseData<const NX: usize, const NU: usize> {
    pub(super) nodes: Vec<Node<NX, NU>>,
    pub(super) term: Terminal<NX>,
    /// The value model at the start of the period the merit uses.
    pub(super) wrap: Wrap<NX>,
    /// The wrap the next sweep starts from while it is not at its fixed point.
    pub(super) pending: Option<Wrap<NX>>,
    /// Levenberg-Marquardt regularisation of `Q_uu` and its factor.
    pub(super) mu: f64,
    pub(super) mu_delta: f64,
    pub(super) history: Vec<DdpIteration>,
    pub(super) profile: DdpProfile,
    pub(super) iteration: usize,
    /// Sweeps of this iteration's backward pass.
    pub(super) last_sweeps: usize,
    pub(super) need_derivatives: bool,
    pub(super) just_closed: bool,
    pub(super) rolled_out: bool,
    /// The next backward pass sweeps to the wrap's fixed point: the last
    /// step changed the merit by less than the tolerance, and only the wrap
    /// was still moving.
    pub(super) settle_wrap: bool,
}

impl<const NX: usize, const NU: usize> PhaseData<NX, NU> {
    /// Stamps `rec` with the time since `t0`, appends it to the history and
    /// returns it (for the observer).
    pub(super) fn record(&mut self, mut rec: DdpIteration, t0: Instant) -> DdpIteration {
        rec.seconds = t0.elapsed().as_secs_f64();
        self.history.push(rec);
        rec
    }

    /// The rollout becomes the nominal trajectory of the next iteration.
    pub(super) fn adopt(&mut self, nominal: &mut Nominal<NX, NU>, (xs, us, costs): Rollout<NX, NU>) {
        *nominal = Nominal { xs, us, costs };
        self.need_derivatives = true;
        self.iteration += 1;
    }
}

/// Whether the regularisation grows (a failed factorisation or line search)
/// or shrinks (an accepted step).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Regularization {
    Increase,
    Decrease,
}

/// The Levenberg-Marquardt update of `mu` (the factor itself grows or
/// shrinks geometrically); `false` when it exceeds `regularization_max`.
pub(super) fn update_regularization<const NX: usize, const NU: usize>(
    data: &mut PhaseData<NX, NU>,
    set: &DdpSettings,
    how: Regularization,
) -> bool {
    let f = set.regularization_factor;
    match how {
        Regularization::Increase => {
            data.mu_delta = (data.mu_delta * f).max(f);
            data.mu = (data.mu * data.mu_delta).max(set.regularization_min);
        }
        Regularization::Decrease => {
            data.mu_delta = (data.mu_delta / f).min(1.0 / f);
            data.mu = if data.mu * data.mu_delta > set.regularization_min { data.mu * data.mu_delta } else { 0.0 };
        }
    }
    data.mu <= set.regularization_max
}
