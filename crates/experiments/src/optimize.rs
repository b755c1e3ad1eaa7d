//! `cargo xtask optimize`: stage one (collocation) and stage two (DDP), the
//! gait file and Fig. 2.

use biped5::{NU, NX};
use std::path::Path;

use crate::artifact::{self, GaitFile};
use crate::config::Config;
use collocation::transcription::PeriodicTrajectory;

use crate::animation::animate_runs;
use crate::closed_loop::{self, Controller};
use crate::pipeline::{self, BipedRun};
use crate::{Reporter, goal_failed};

/// Refuses a target gait outside the ranges the model and the guesses are
/// made for: `speed` in (0.05, 3) m/s, `slope_deg` in (-45, 45) degrees;
/// `names` are the caller's names for the two (flags, arguments).
pub fn check_target(speed: f64, slope_deg: f64, names: [&str; 2]) -> crate::Result<()> {
    if !(speed.is_finite() && speed > 0.05 && speed < 3.0) {
        return Err(crate::bad_input(format!("{} must be in (0.05, 3) m/s, got {speed}", names[0])));
    }
    if !(slope_deg.is_finite() && slope_deg.abs() < 45.0) {
        return Err(crate::bad_input(format!("{} must be in (-45, 45) degrees, got {slope_deg}", names[1])));
    }
    Ok(())
}

/// Runs both stages for `cfg` at `speed` on `slope_deg`, prints progress per
/// `out`, and returns the gait (not written).
pub fn optimize_gait(cfg: &Config, speed: f64, slope_deg: f64, rep: &dyn Reporter) -> crate::Result<GaitFile> {
    optimize_gait_from(cfg, speed, slope_deg, None, rep)
}

/// [`optimize_gait`] with one more collocation start, `guess` (its label
/// and trajectory, e.g. a neighbouring gait for continuation): with
/// `collocation.multi_start` it joins the structured starts and the best is
/// kept, without it the SQP runs from `guess` alone. `None`: the structured
/// starts only.
pub fn optimize_gait_from(
    cfg: &Config,
    speed: f64,
    slope_deg: f64,
    guess: Option<(String, PeriodicTrajectory<NX, NU>)>,
    rep: &dyn Reporter,
) -> crate::Result<GaitFile> {
    let v = rep.wants_lines();
    let robot = pipeline::robot(cfg, speed, slope_deg)?;
    let (traj, sqp, fine_cost, stage_one) = match guess {
        Some((_, guess)) if !cfg.collocation.multi_start => {
            let (t, s, f) = single_start(&robot, cfg, &guess, rep)?;
            (t, s, f, None)
        }
        given => {
            if v {
                rep.line(&format!(
                    "stage 1: periodic gait by sparse SQP (N = {}, {} RK4 substeps, v_d = {speed} m/s, slope {slope_deg} deg), {}",
                    cfg.collocation.intervals,
                    cfg.collocation.substeps,
                    if cfg.collocation.multi_start {
                        "multi-start from structured guesses in parallel"
                    } else {
                        "from the inverse-dynamics guess"
                    }
                ));
            }
            let one = pipeline::multi_start_collocation_with(&robot, cfg, given)?;
            if v {
                rep.line(&format!(
                    "  {:>12} {:>9} {:>9} {:>5} {:>9} {:<26} {:<16} starts",
                    "J", "T [s]", "step [m]", "its", "violation", "swing pattern", "status"
                ));
                for o in &one.record.optima {
                    rep.line(&format!(
                        "  {:>12.6} {:>9.5} {:>9.4} {:>5} {:>9.1e} {:<26} {:<16} {}",
                        o.cost,
                        o.period,
                        o.step_length,
                        o.iterations,
                        o.max_violation,
                        o.swing_pattern,
                        o.status,
                        o.starts.join("; ")
                    ));
                }
                rep.line(&format!(
                    "  kept the best, from the start \"{}\" ({:.3} s wall for every start)",
                    one.record.start, one.record.seconds
                ));
            }
            (one.traj, one.sqp, one.fine_cost, Some(one.record))
        }
    };
    let (mean_speed, step_length) = pipeline::gait_measures(&robot, &traj);
    let max_u = traj.phases[0].controls.iter().fold(0.0f64, |m, u| m.max(u.amax()));
    let active = pipeline::active_constraints(&robot, cfg, &traj);
    if v {
        rep.line(&format!(
            "stage 1: {} after {} iterations in {:.3} s",
            sqp.status.describe(),
            sqp.iterations,
            sqp.seconds
        ));
        rep.line(&format!(
            "  period T = {:.4} s, step length = {:.4} m, mean speed = {:.4} m/s, J = {:.6} (with 4x finer quadrature {:.6}), max |u| = {:.1} N m, max violation {:.1e}",
            traj.period(),
            step_length,
            mean_speed,
            sqp.objective,
            fine_cost,
            max_u,
            sqp.max_violation
        ));
        rep.line(&format!(
            "  time: evaluation {:.3} s, Hessian {:.3} s, convexification {:.3} s, QP {:.3} s ({} QP solves, {} of them by the active-set shortcut, the rest by clarabel)",
            sqp.profile.evaluation,
            sqp.profile.hessian,
            sqp.profile.convexification,
            sqp.profile.qp,
            sqp.profile.qp_solves,
            sqp.profile.qp_shortcuts
        ));
        if active.is_empty() {
            rep.line("  active constraints: none");
        } else {
            rep.line(&format!("  active constraints ({}): {}", active.len(), active.join("; ")));
        }
    }
    if matches!(sqp.status, collocation::SqpStatus::Infeasible | collocation::SqpStatus::RestorationFailed) {
        if v {
            rep.line(&format!("stage 2 skipped: stage 1 found no feasible gait to refine ({})", sqp.status.describe()));
        }
        let mut g = pipeline::gait_file_without_ddp(&robot, cfg, &traj, &sqp);
        record_stage_one(&mut g, stage_one.as_ref());
        g.ddp.status = None;
        g.ddp.note = Some("stage two skipped: the periodic gait problem of stage one is infeasible".into());
        return Ok(g);
    }
    // stage two
    let (xs, us, dt) = pipeline::interpolate(&robot, &traj, cfg.ddp.grid)?;
    let problem = pipeline::ddp_problem(cfg, xs, us, dt);
    if v {
        rep.line(&format!(
            "stage 2: discounted DDP on {} grid points (dt = {:.5} s, {} backward pass)",
            cfg.ddp.grid,
            dt,
            if cfg.ddp.solver.second_order { "full second-order" } else { "Gauss-Newton" }
        ));
        rep.line(&format!(
            "{:>4} {:>14} {:>14} {:>10} {:>7} {:>9} {:>6} {:>9} {:>9} {:>8}",
            "iter", "value V(x0)", "cost", "expected", "eps", "mu", "sweeps", "period.", "violation", "time [s]"
        ));
    }
    let mut dobs = |r: &ddp::DdpIteration| {
        if v {
            rep.line(&format!(
                "{:>4} {:>14.8e} {:>14.8e} {:>10.2e} {:>7.4} {:>9.1e} {:>6} {:>9.1e} {:>9.1e} {:>8.3}",
                r.iteration,
                r.value,
                r.cost,
                r.expected,
                r.epsilon,
                r.regularization,
                r.sweeps,
                r.periodicity,
                r.violation,
                r.seconds
            ));
        }
        true
    };
    let d = pipeline::run_ddp(&robot, cfg, &problem, &mut dobs)?;
    let floquet = ddp::floquet_multipliers(&robot, &d.models, &d.states[d.states.len() - 1], dt);
    let mut g = pipeline::gait_file(&robot, cfg, &traj, &sqp, &d, &floquet);
    record_stage_one(&mut g, stage_one.as_ref());
    if v {
        let its = d.iterations.max(1) as f64;
        let p = &d.profile;
        let (pd, pb, pf) = p.iteration_parts();
        rep.line(&format!(
            "stage 2: {} after {} iterations in {:.3} s ({:.2} ms per iteration: derivatives {:.3} s in {} passes, \
             backward {:.3} s in {} sweeps, forward {:.3} s in {} rollouts; one pass + one sweep + one rollout = \
             {:.3} + {:.3} + {:.3} = {:.3} ms)",
            d.status.describe(),
            d.iterations,
            d.seconds,
            1e3 * d.seconds / its,
            p.derivatives,
            p.derivative_passes,
            p.backward,
            p.sweeps,
            p.forward,
            p.rollouts,
            1e3 * pd,
            1e3 * pb,
            1e3 * pf,
            1e3 * (pd + pb + pf)
        ));
        if let Some(note) = &d.phase_note {
            rep.line(&format!("  note: {note}"));
        }
        let last = d.final_record.as_ref();
        rep.line(&format!(
            "  V(x0) = {:.6}, periodicity |H(x_N) - x_0| = {:.1e}, constraint violation {:.1e}, max |u| = {:.1} N m",
            last.map_or(f64::NAN, |h| h.value),
            last.map_or(f64::NAN, |h| h.periodicity),
            last.map_or(f64::NAN, |h| h.violation),
            g.max_torque
        ));
        let mods: Vec<String> = floquet.iter().map(|c| format!("{:.4}", c.norm())).collect();
        rep.line(&format!(
            "  closed-loop Floquet multipliers |lambda| (Poincare map on the impact section): {} -> {}",
            mods.join(", "),
            if floquet.iter().all(|c| c.norm() < 1.0) { "locally stable" } else { "NOT stable" }
        ));
    }
    Ok(g)
}

/// The multi-start's record in the gait file: the starts, every local
/// optimum, and the wall time of the whole stage as `collocation.seconds`.
fn record_stage_one(g: &mut GaitFile, one: Option<&pipeline::MultiStartRecord>) {
    if let Some(one) = one {
        g.collocation.seconds = one.seconds;
        g.collocation.start = one.start.clone();
        g.collocation.local_optima = one.optima.clone();
    }
}

/// Stage one from one given guess, printing the iteration table when `v`.
fn single_start(
    robot: &biped5::WalkingProblem,
    cfg: &Config,
    guess: &PeriodicTrajectory<NX, NU>,
    rep: &dyn Reporter,
) -> crate::Result<(PeriodicTrajectory<NX, NU>, collocation::SqpSolution, f64)> {
    let speed = robot.task.cost().desired_speed;
    let slope_deg = robot.system.slope().to_degrees();
    let v = rep.wants_lines();
    if v {
        rep.line(&format!(
            "stage 1: periodic gait by sparse SQP (N = {}, {} RK4 substeps, v_d = {speed} m/s, slope {slope_deg} deg); guess T = {:.3} s",
            cfg.collocation.intervals,
            cfg.collocation.substeps,
            guess.period()
        ));
        rep.line(&format!(
            "{:>4} {:>13} {:>10} {:>10} {:>10} {:>9} {:>7} {:>4} {:>8}",
            "iter", "cost J", "violation", "stationar.", "step", "alpha", "QP its", "mode", "time [s]"
        ));
    }
    let mut obs = |r: &collocation::IterationRecord| {
        if v {
            let mode = if r.elastic {
                "E"
            } else if r.augmentation >= 0.0 && r.iteration > 0 {
                "X"
            } else {
                "M"
            };
            rep.line(&format!(
                "{:>4} {:>13.6e} {:>10.2e} {:>10.2e} {:>10.2e} {:>9.2e} {:>7} {:>4} {:>8.3}",
                r.iteration,
                r.objective,
                r.violation,
                r.stationarity,
                r.step,
                r.alpha,
                r.qp_iterations,
                format!("{mode}{}", if r.second_order_correction { "s" } else { "" }),
                r.seconds
            ));
        }
        true
    };
    pipeline::run_collocation(robot, cfg, guess, &mut obs)
}

/// Writes the gait file, its CSV and Fig. 2 into `out`; the error for exit 1
/// if a stage did not converge (the artifact is written first).
pub fn write_gait(g: &GaitFile, cfg: &Config, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    artifact::write_json(&out.join("gait.json"), g)?;
    if g.ddp.controls.is_empty() {
        if rep.wants_lines() {
            rep.line(&format!("wrote {}/gait.json (stage one only)", out.display()));
        }
        return Err(goal_failed(format!(
            "stage 1 ended {}: {}; no gait to refine or evaluate (the partial gait was written)",
            g.collocation.status,
            if g.collocation.status == collocation::SqpStatus::Infeasible {
                "the bounds admit no periodic gait"
            } else if g.collocation.status == collocation::SqpStatus::RestorationFailed {
                "stopped short of feasibility, not shown infeasible (raise collocation.solver.restoration_iterations)"
            } else {
                "see the table above"
            }
        )));
    }
    let rows: Vec<Vec<f64>> = (0..g.ddp.states.len())
        .map(|k| {
            let mut r = vec![k as f64 * g.ddp.dt];
            r.extend_from_slice(&g.ddp.states[k]);
            let u = if k < g.ddp.controls.len() { g.ddp.controls[k] } else { [f64::NAN; 5] };
            r.extend_from_slice(&u);
            r
        })
        .collect();
    artifact::write_csv(
        &out.join("gait.csv"),
        &["t", "q1", "q2", "q3", "q4", "q5", "qd1", "qd2", "qd3", "qd4", "qd5", "u1", "u2", "u3", "u4", "u5"],
        &rows,
    )?;
    let robot = crate::pipeline::robot(cfg, g.speed, g.slope_degrees)?;
    crate::figures::fig2(&robot.system, g, out)?;
    // the closed loop of the default controller, and of the paper's Euclidean rule, for 4 s
    let runs: Vec<(Controller, BipedRun)> = [Controller::PhaseInterpolated, Controller::Proposed]
        .into_iter()
        .map(|c| closed_loop::simulate(cfg, g, c, g.slope_degrees, &[], 4.0, true).map(|r| (c, r)))
        .collect::<crate::Result<_>>()?;
    animate_runs(
        &closed_loop::Setup::new(cfg, g).plant(g.slope_degrees)?,
        &runs,
        &format!("optimal gait at {} m/s under the local-model controller", g.speed),
        None,
        &out.join("gait.svg"),
    )?;
    if rep.wants_lines() {
        rep.line(&format!(
            "wrote {}/gait.json, gait.csv, fig2a..fig2d (.svg, .png), gait.svg (animation)",
            out.display()
        ));
    }
    if g.collocation.status != collocation::SqpStatus::Converged {
        return Err(goal_failed(format!(
            "stage 1 did not converge ({}); the partial gait was written",
            g.collocation.status
        )));
    }
    if g.ddp.status != Some(ddp::DdpStatus::Converged) {
        return Err(goal_failed(format!(
            "stage 2 (DDP) did not converge ({}); the partial gait was written",
            g.ddp.status.map_or("not run".to_string(), |s| s.to_string())
        )));
    }
    Ok(())
}

/// The gait of the paper's method taken literally ([`Config::paper_literal`]
/// of `cfg`) at `speed` on `slope_deg`, written to [`artifact::LITERAL_GAIT`] in `out`
/// for the experiments' `paper-literal` row; `None` (nothing written) when
/// `cfg` already is that method.
pub fn write_literal_gait(
    cfg: &Config,
    speed: f64,
    slope_deg: f64,
    out: &Path,
    rep: &dyn Reporter,
) -> crate::Result<Option<GaitFile>> {
    if cfg.is_paper_literal() {
        return Ok(None);
    }
    let literal = cfg.paper_literal();
    let g = optimize_gait(&literal, speed, slope_deg, &crate::Quiet)?;
    artifact::write_json(&out.join(artifact::LITERAL_GAIT), &g)?;
    if rep.wants_lines() {
        rep.line(&format!(
            "the paper's method taken literally (configs/paper-literal.toml): stage 1 {} (J = {:.6}, T = {:.4} s), stage 2 {} (V = {}); wrote {}/{}",
            g.collocation.status,
            g.collocation.cost,
            g.period,
            g.ddp.status.map_or("not run".to_string(), |s| s.to_string()),
            g.ddp.value.map_or("-".to_string(), |v| format!("{v:.6}")),
            out.display(),
            artifact::LITERAL_GAIT
        ));
    }
    Ok(Some(g))
}
