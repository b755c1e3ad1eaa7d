//! The DDP iteration.

mod backward;
mod context;
mod iteration;
mod line_search;
mod state;

use std::time::Instant;

use context::Phase;
use hybrid_core::OptimalControlProblem;
use iteration::run_phase;

use crate::{DdpIteration, DdpSettings, DdpSolution, DdpStatus, Error, ImpactJacobian, PeriodicProblem};

/// Runs discounted periodic DDP on `problem` (see the crate docs).
/// `observer` sees each iteration's record and may return `false` to stop.
///
/// The phases, in order:
/// 1. with [`DdpSettings::gauss_newton_warmup`] (and `second_order`), the
///    Gauss-Newton phase, then, once it has converged, the full second-order
///    phase (at most [`DdpSettings::full_phase_max_iterations`]); if the full
///    phase does not converge, the Gauss-Newton solution is returned with the
///    full phase's status noted in [`DdpSolution::phase_note`]. Without the
///    warm-up, one phase in the configured mode;
/// 2. with [`DdpSettings::feedback_penalties`] (or a models' impact Jacobian
///    other than the reset's), the feedback-model pass: the local models
///    recomputed at the solution with those penalty weights (one backward
///    pass, no step).
pub fn solve_periodic<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    problem: &PeriodicProblem<NX, NU>,
    settings: &DdpSettings,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
) -> Result<DdpSolution<NX, NU>, Error> {
    settings.validate()?;
    let t0 = Instant::now();
    // the iterations minimise the merit, whose derivative through the impact
    // is H_x; the configured Jacobian is that of the local models (phase 2)
    let configured = Phase {
        second_order: settings.second_order,
        max_iterations: settings.max_iterations,
        penalties: settings.penalties,
        impact_jacobian: ImpactJacobian::Reset,
        first_iteration: 0,
    };
    let (mut sol, wrap) = if settings.second_order && settings.gauss_newton_warmup {
        let (gn, gn_wrap) =
            run_phase(sys, problem, settings, Phase { second_order: false, ..configured }, None, observer)?;
        if gn.status == DdpStatus::Converged {
            let start = PeriodicProblem { states: gn.states.clone(), controls: gn.controls.clone(), ..problem.clone() };
            let first_iteration = gn.history.last().map_or(0, |h| h.iteration + 1);
            let full_phase =
                Phase { max_iterations: settings.full_phase_max_iterations, first_iteration, ..configured };
            let (full, full_wrap) = run_phase(sys, &start, settings, full_phase, Some(gn_wrap), observer)?;
            let wrap = if full.status == DdpStatus::Converged { full_wrap } else { gn_wrap };
            (join_phases(gn, full, first_iteration), wrap)
        } else {
            (gn, gn_wrap)
        }
    } else {
        run_phase(sys, problem, settings, configured, None, observer)?
    };
    if settings.feedback_penalties.is_some() || settings.impact_jacobian != ImpactJacobian::Reset {
        let feedback = Phase {
            penalties: settings.feedback_penalties.unwrap_or(settings.penalties),
            max_iterations: 0,
            impact_jacobian: settings.impact_jacobian,
            ..configured
        };
        let at = PeriodicProblem { states: sol.states.clone(), controls: sol.controls.clone(), ..problem.clone() };
        let (m, _) = run_phase(sys, &at, settings, feedback, Some(wrap), &mut |_| true)?;
        sol.models = m.models;
        sol.terminal = m.terminal;
    }
    sol.iterations = sol.history.last().map_or(0, |h| h.iteration);
    sol.seconds = t0.elapsed().as_secs_f64();
    Ok(sol)
}

/// The solution of the Gauss-Newton phase `gn` followed by the full phase
/// `full` (which started at iteration `offset`): the full one if it
/// converged, else the Gauss-Newton one with a note; the joint history.
fn join_phases<const NX: usize, const NU: usize>(
    mut gn: DdpSolution<NX, NU>,
    full: DdpSolution<NX, NU>,
    offset: usize,
) -> DdpSolution<NX, NU> {
    let mut history = std::mem::take(&mut gn.history);
    history.extend(full.history.iter().copied());
    let profile = gn.profile.add(&full.profile);
    let full_status = full.status;
    let mut chosen = if full_status == DdpStatus::Converged { full } else { gn };
    if full_status != DdpStatus::Converged {
        chosen.phase_note = Some(format!(
            "the full second-order phase ended with status {full_status:?} after {} iterations; the solution \
             returned is the converged Gauss-Newton one of iteration {}",
            history.len().saturating_sub(offset),
            offset.saturating_sub(1)
        ));
    }
    chosen.history = history;
    chosen.profile = profile;
    chosen
}
