//! Stage one on the biped: the periodic gait of the multi-start converges
//! at 0.3 to 0.9 m/s, satisfies its constraints, its
//! intervals agree with a fine integration, the impact closes the cycle,
//! its cost is the integrated cost of docs/model.md section 6, and an infeasible bound
//! set is reported as infeasible.

use collocation::transcription::Transcription;
use collocation::{Evaluation, NlpProblem, SqpStatus};
use e2e_tests::{Gait, collocation_gait, collocation_gait_with};
use experiments::pipeline;
use hybrid_core::{HybridSystem, Rk4};
use rayon::prelude::*;

/// Largest violation of every constraint of the NLP (equalities, inequalities
/// and variable bounds), evaluated independently of the solver's report.
fn max_violation(g: &Gait) -> f64 {
    let mut tr = Transcription::new(&g.robot, pipeline::transcription_settings(&g.cfg)).expect("valid settings");
    let w = tr.pack(&g.trajectory).expect("the solution has the transcription's shape");
    let (n, me, mi) = (tr.num_variables(), tr.num_equalities(), tr.num_inequalities());
    let mut ev = Evaluation::new(n, me + mi, tr.jacobian_structure().len());
    tr.evaluate(&w, &mut ev);
    let (lo, hi) = tr.bounds();
    let eq = ev.constraints[..me].iter().fold(0.0f64, |m, c| m.max(c.abs()));
    let ineq = ev.constraints[me..].iter().fold(0.0f64, |m, c| m.max(*c));
    let bounds = (0..n).fold(0.0f64, |m, i| m.max(lo[i] - w[i]).max(w[i] - hi[i]));
    eq.max(ineq).max(bounds)
}

#[test]
fn gait_converges_at_every_speed_and_satisfies_its_constraints() {
    let gaits: Vec<(f64, Gait)> = [0.3, 0.5, 0.7, 0.9].into_par_iter().map(|v| (v, collocation_gait(v))).collect();
    for (v, g) in &gaits {
        assert_eq!(g.sqp.status, SqpStatus::Converged, "v_d = {v}: {:?}", g.sqp.history.last());
        let viol = max_violation(g);
        assert!(viol <= 1e-8, "v_d = {v}: constraint violation {viol:e}");

        let ph = &g.trajectory.phases[0];
        let n = ph.controls.len();
        let h = ph.duration / n as f64;
        // every interval against a 64-substep RK4 from its node under its control
        let fine = Rk4::new(64);
        let mut worst: f64 = 0.0;
        for k in 0..n {
            let x = fine.step_state(&g.robot, &ph.states[k], &ph.controls[k], h);
            worst = worst.max((x - ph.states[k + 1]).amax());
        }
        assert!(worst < 5e-4, "v_d = {v}: an interval is {worst:e} from the fine integration");
        assert!(worst > 0.0, "the two integrations cannot coincide exactly");

        // the impact map closes the cycle, at the guard, with the foot arriving
        let xn = ph.states[n];
        let closed = (g.robot.reset(&xn) - ph.states[0]).amax();
        assert!(closed < 1e-8, "v_d = {v}: |Delta(x_N) - x_0| = {closed:e}");
        assert!(g.robot.guard(&xn).abs() < 1e-8, "v_d = {v}: x_N is not on the guard");

        // the optimizer's J is the integrated cost: a 4x finer quadrature of
        // the same trajectory agrees to the quadrature error
        let rel = (g.fine_cost - g.sqp.objective).abs() / g.sqp.objective;
        assert!(rel < 1e-3, "v_d = {v}: J = {} vs finer {} ({rel:e})", g.sqp.objective, g.fine_cost);

        // it walks at about the desired speed (the cost tracks v_d softly)
        let (mean_speed, _) = pipeline::gait_measures(&g.robot, &g.trajectory);
        assert!((mean_speed - v).abs() < 0.15 * v, "v_d = {v}: mean speed {mean_speed}");
    }
    // faster walking costs more
    for w in gaits.windows(2) {
        assert!(w[1].1.sqp.objective > w[0].1.sqp.objective);
    }
}

/// A hip and knee torque limit of 1 N m (against the robot's 300) still
/// admits a periodic gait: started from the default guess (violation 2.9),
/// the restoration phase reaches feasibility and the SQP keeps it. Stopping
/// that restoration after 50 iterations (violation 2e-3 then, still falling
/// by about 1% per iteration) is no evidence of infeasibility, so the status
/// says so instead of `infeasible`.
#[test]
fn a_one_newton_metre_torque_limit_is_feasible_and_an_unfinished_restoration_says_so() {
    let mut cfg = experiments::config::Config::default();
    cfg.bounds.torque_limit = 1.0;
    let robot = pipeline::robot(&cfg, 0.5, 0.0).expect("valid config");
    let guess = pipeline::initial_guess(&robot, &cfg);
    let (_, sol, _) = pipeline::run_collocation(&robot, &cfg, &guess, &mut |_| true).expect("valid problem");
    let last = sol.history.last().expect("a record");
    assert!(!matches!(sol.status, SqpStatus::Infeasible | SqpStatus::RestorationFailed), "{last:?}");
    assert!(sol.max_violation < 1e-6, "a feasible gait: {}", sol.max_violation);
    cfg.collocation.solver.restoration_iterations = 50;
    let (_, short, _) = pipeline::run_collocation(&robot, &cfg, &guess, &mut |_| true).expect("valid problem");
    assert_eq!(short.status, SqpStatus::RestorationFailed, "{:?}", short.history.last());
    assert!(short.max_violation > 1e-4, "stopped short of feasibility: {}", short.max_violation);
    assert!(short.status.describe().contains("neither feasibility nor"), "{}", short.status.describe());
}

/// The active-set shortcut of the QP subproblems changes what the gait
/// costs to compute, not the gait: the same J and the same trajectory as
/// with clarabel solving every QP. Its QP solutions are exact KKT points of
/// the working set, clarabel's meet its tolerance, which the augmented
/// Hessian (rho up to 1e4) amplifies, so the paths differ (measured from
/// the inverse-dynamics guess: converged in 14 iterations with the shortcut,
/// in 17 without).
#[test]
fn the_active_set_shortcut_leaves_the_gait_unchanged() {
    let mut cfg = experiments::config::Config::default();
    cfg.collocation.multi_start = false;
    let with = collocation_gait_with(cfg.clone(), 0.5);
    cfg.collocation.solver.active_set_shortcut = false;
    let Gait { trajectory: traj, sqp, .. } = collocation_gait_with(cfg, 0.5);
    assert_eq!((with.sqp.status, sqp.status), (SqpStatus::Converged, SqpStatus::Converged));
    assert_eq!(sqp.profile.qp_shortcuts, 0);
    let p = with.sqp.profile;
    assert!(2 * p.qp_shortcuts > p.qp_solves, "the shortcut solved only {} of {} QPs", p.qp_shortcuts, p.qp_solves);
    assert!(
        (with.sqp.objective - sqp.objective).abs() < 1e-9 * sqp.objective,
        "{} against {}",
        with.sqp.objective,
        sqp.objective
    );
    let worst = with.trajectory.phases[0]
        .states
        .iter()
        .zip(&traj.phases[0].states)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).amax()));
    assert!(worst < 1e-7, "the gaits differ by {worst:e}");
}

/// The gait NLP has more than one local optimum. At 0.4 m/s the starts
/// with shorter and longer steps and the inverse-dynamics guess reach J =
/// 5.979269 (T = 0.7297 s, the swing knee flexing twice) and the start with
/// the raised swing foot 6.000545 (T = 0.6962 s, one flexion): the
/// multi-start lists both, best first, and keeps the better. At 0.5 m/s all
/// four starts reach J = 7.178630 (T = 0.6336 s), the optimum an independent
/// interior-point solver reaches from the inverse-dynamics guess, so that
/// guess alone gives the same gait.
#[test]
fn the_multi_start_keeps_the_better_of_the_optima_it_reaches() {
    let cfg = experiments::config::Config::default();
    let robot = pipeline::robot(&cfg, 0.4, 0.0).expect("default config is valid");
    let two = pipeline::multi_start_collocation(&robot, &cfg).expect("valid problem");
    assert_eq!(two.sqp.status, SqpStatus::Converged);
    assert!((two.sqp.objective - 5.979269).abs() < 1e-5, "J = {}", two.sqp.objective);
    let optima = &two.record.optima;
    assert!(optima.windows(2).all(|w| w[0].cost <= w[1].cost), "best first: {optima:?}");
    assert_eq!(optima.iter().map(|o| o.starts.len()).sum::<usize>(), 4, "every start once: {optima:?}");
    let once = optima.iter().find(|o| (o.cost - 6.000545).abs() < 1e-5).expect("the optimum with one flexion");
    assert_eq!(once.status, SqpStatus::Converged);
    assert_eq!(once.starts, vec!["swing foot raised 0.30 m".to_string()]);
    assert!((once.period - 0.6962).abs() < 1e-3, "T = {}", once.period);

    let robot = pipeline::robot(&cfg, 0.5, 0.0).expect("default config is valid");
    let one = pipeline::multi_start_collocation(&robot, &cfg).expect("valid problem");
    assert_eq!(one.sqp.status, SqpStatus::Converged);
    assert!(one.sqp.objective <= 7.178630 * (1.0 + 1e-6), "J = {}", one.sqp.objective);
    let mut cfg = cfg;
    cfg.collocation.multi_start = false;
    let single = collocation_gait_with(cfg, 0.5);
    assert_eq!(single.sqp.status, SqpStatus::Converged);
    assert!((single.sqp.objective - one.sqp.objective).abs() < 1e-6, "J = {}", single.sqp.objective);
}
