//! Stage two and the closed loop on the biped: the DDP
//! refinement's accepted steps decrease its merit and it converges; its local
//! models, run by the simulator from x_0, reproduce the optimal trajectory;
//! the default controller is a function of the state alone;
//! the closed-loop Floquet multipliers are inside the unit circle; and from a
//! perturbed start the walker returns to the orbit step by step.

use ddp::DdpStatus;
use e2e_tests::{Refined, refined_gait};
use experiments::closed_loop::{Controller, policy};
use nalgebra::SVector;
use sim::{PolicyContext, SimSettings, Simulator};
use std::sync::OnceLock;

fn nominal() -> &'static Refined {
    static G: OnceLock<Refined> = OnceLock::new();
    G.get_or_init(|| refined_gait(0.5))
}

#[test]
fn ddp_accepted_steps_decrease_the_merit_and_the_run_converges() {
    let r = nominal();
    assert_eq!(r.ddp.status, DdpStatus::Converged, "{:?}", r.ddp.final_record);
    let mut accepted = 0;
    for h in &r.ddp.history {
        assert!(h.merit.is_finite() && h.value.is_finite(), "iteration {}: {h:?}", h.iteration);
        if h.epsilon > 0.0 {
            accepted += 1;
            assert!(h.merit_after < h.merit, "iteration {} raised the merit: {h:?}", h.iteration);
        } else {
            assert_eq!(h.merit_after, h.merit, "iteration {}: no step, same merit", h.iteration);
        }
    }
    assert!(accepted >= 3, "the refinement must move the collocation gait: {accepted} accepted steps");
    let last = r.ddp.final_record.expect("a converged run has a record");
    // documented criterion (ddp crate docs): expected and actual improvement
    // below the tolerance; the trajectory is then periodic through the impact
    // up to the penalty's resolution
    assert!(last.periodicity < 1e-3, "|H(x_N) - x_0| = {}", last.periodicity);
    assert!(last.violation < 5e-3, "constraint violation {}", last.violation);
    // the refined value is below the collocation gait's discounted cost
    // evaluated on the DDP grid (iteration 0)
    assert!(last.value < r.ddp.history[0].value, "{} vs {}", last.value, r.ddp.history[0].value);
}

#[test]
fn closed_loop_floquet_multipliers_are_inside_the_unit_circle() {
    let f = &nominal().file.ddp.floquet_multipliers;
    assert_eq!(f.len(), 10);
    for m in f {
        let r = m[0].hypot(m[1]);
        assert!(r.is_finite() && r < 1.0, "multiplier {m:?} has modulus {r}");
    }
    assert!(f[0][0].hypot(f[0][1]) > 1e-3, "the closed loop is not trivially dead-beat");
}

#[test]
fn local_models_reproduce_the_nominal_trajectory_in_the_simulator() {
    // the paper's rule sampled on the DDP grid, and the default state-only
    // controller evaluated at every 1 ms step
    for c in [Controller::Proposed, Controller::PhaseInterpolated] {
        reproduces_the_nominal_trajectory(c);
    }
}

fn reproduces_the_nominal_trajectory(c: Controller) {
    let r = nominal();
    let g = &r.file;
    let cfg = &r.gait.cfg;
    let mut pol = policy(g, cfg, c).expect("valid models");
    let sim = Simulator::new(&r.gait.robot, SimSettings::default()).expect("valid settings");
    let n = g.ddp.controls.len();
    let period = n as f64 * g.ddp.dt;
    let x0 = SVector::from(g.ddp.states[0]);
    let run = sim.run(&mut *pol, &x0, 1.5 * period, &[]);
    assert!(run.outcome.survived(), "{c:?}: {:?}", run.outcome);
    let first = run.events.first().expect("one step ends in an impact");
    let dt_rel = (first.time - period).abs() / period;
    assert!(dt_rel < 0.02, "impact at {} s, nominal period {period} s", first.time);
    // states at the DDP grid times of the first step (nearest 1 ms sample)
    let (mut worst_q, mut worst_v): (f64, f64) = (0.0, 0.0);
    for k in 0..n {
        let t = k as f64 * g.ddp.dt;
        let i = run.times.partition_point(|s| *s < t).min(run.times.len() - 1);
        let i = if i > 0 && (run.times[i - 1] - t).abs() < (run.times[i] - t).abs() { i - 1 } else { i };
        assert!((run.times[i] - t).abs() <= 0.5e-3 + 1e-12);
        let e = run.states[i] - SVector::from(g.ddp.states[k]);
        worst_q = worst_q.max(e.fixed_rows::<5>(0).amax());
        worst_v = worst_v.max(e.fixed_rows::<5>(5).amax());
    }
    // the DDP trajectory is the RK4 discretisation at its grid step, the
    // simulator integrates at 1 ms: they agree to that discretisation error;
    // the state-only controller's feedback also acts between the grid points,
    // on the 1 ms trajectory's departure from the chord between two models
    let worst_v_allowed = if c == Controller::PhaseInterpolated { 0.2 } else { 0.15 };
    assert!(worst_q < 0.01, "{c:?}: largest angle deviation from the optimal trajectory {worst_q} rad");
    assert!(worst_v < worst_v_allowed, "{c:?}: largest velocity deviation from the optimal trajectory {worst_v} rad/s");
    // the nominal torques are what the controller applies at the start
    assert!((run.controls[0] - SVector::from(g.ddp.controls[0])).amax() < 1e-9);
    // and the impact returns close to x_0 (for the state-only controller up
    // to the alternation of its 1 ms cycle, see `returns_to_the_orbit`)
    let back = (SVector::from(first.x_plus) - x0).amax();
    assert!(back < if c == Controller::PhaseInterpolated { 0.06 } else { 0.05 }, "post-impact state {back} from x_0");
}

/// Runs 6 s from the perturbed `x_0` and checks that the post-impact states
/// approach the simulator's limit cycle on the impact section step by step.
fn returns_to_the_orbit(c: Controller, start_delta: &[(usize, f64)]) {
    let r = nominal();
    let g = &r.file;
    let mut pol = policy(g, &r.gait.cfg, c).expect("valid models");
    let sim = Simulator::new(&r.gait.robot, SimSettings::default()).expect("valid settings");
    let x0 = SVector::from(g.ddp.states[0]);
    let mut start = x0;
    for (i, d) in start_delta {
        start[*i] += d;
    }
    let run = sim.run(&mut *pol, &start, 6.0, &[]);
    assert!(run.outcome.survived(), "{c:?} from {start_delta:?}: {:?}", run.outcome);
    let section: Vec<SVector<f64, 10>> =
        std::iter::once(start).chain(run.events.iter().map(|e| SVector::from(e.x_plus))).collect();
    assert!(section.len() >= 8, "{} steps", section.len() - 1);
    // The limit cycle on the section, as its last two points: a controller
    // evaluated at every 1 ms step sees the impacts fall at alternating
    // fractions of the simulator's step (T = 633.57 ms), and its cycle on the
    // section alternates between two points 0.045 apart (in velocities); a
    // sampled controller, timed from each impact, does not.
    let (fa, fb) = (section[section.len() - 1], section[section.len() - 2]);
    // the simulator's limit cycle is the optimal orbit up to the DDP grid's
    // discretisation (dt = 6.3 ms there, 1 ms here), for the state-only
    // controller up to its action between grid points and that alternation
    let allowed = if c == Controller::PhaseInterpolated { 0.06 } else { 0.02 };
    for f in [fa, fb] {
        assert!((f - x0).amax() < allowed, "{c:?}: limit cycle {} from the optimal orbit", (f - x0).amax());
    }
    let d: Vec<f64> = section.iter().map(|x| (x - fa).norm().min((x - fb).norm())).collect();
    // from the first impact on (the perturbed start is off the impact section),
    // over every two steps (complex multipliers may let one step grow
    // slightly), over every four for the two-point cycle
    let lag = if c == Controller::PhaseInterpolated { 4 } else { 2 };
    for k in 1..6 {
        assert!(d[k + lag] < d[k], "{c:?} step {k}: distance {} -> {} ({d:?})", d[k], d[k + lag]);
    }
    assert!(d[section.len() - 3] < 0.01 * d[0], "{c:?}: distances {d:?}");
}

#[test]
fn from_a_perturbed_start_the_closed_loop_returns_to_the_orbit() {
    // the paper's controller (nearest model, Euclidean): a swing-shank velocity error
    returns_to_the_orbit(Controller::Proposed, &[(9, 0.3)]);
    // the scaled-metric and phase-window variants also from joint-angle errors, where
    // the Euclidean nearest model falls (RESULTS.md: it matches models of the wrong phase)
    for c in [Controller::PhaseInterpolated, Controller::ProposedScaled, Controller::ProposedPhase] {
        returns_to_the_orbit(c, &[(0, 0.03)]);
        returns_to_the_orbit(c, &[(5, 0.1)]);
        returns_to_the_orbit(c, &[(2, 0.03), (9, 0.3)]);
    }
}

#[test]
fn the_default_controller_is_a_function_of_the_state_alone() {
    let r = nominal();
    let g = &r.file;
    assert_eq!(Controller::DEFAULT, Controller::PhaseInterpolated);
    let mut pol = policy(g, &r.gait.cfg, Controller::DEFAULT).expect("valid models");
    // evaluated at every simulator step, never sampled on a clock
    assert_eq!(pol.next_sample(0.0), None);
    assert_eq!(pol.next_sample(0.3), None);
    for k in [0, 37, 99] {
        let x = SVector::from(g.ddp.states[k]);
        let a = pol.control(0.0, &x, &PolicyContext { time_since_event: 0.0, events: 0 });
        let b = pol.control(7.7, &x, &PolicyContext { time_since_event: 0.41, events: 12 });
        assert_eq!(a, b, "grid point {k}");
        // on the orbit's grid states it applies the optimal control
        assert!((a - SVector::from(g.ddp.controls[k])).amax() < 1e-9, "grid point {k}: {a} against the optimal");
    }
}
