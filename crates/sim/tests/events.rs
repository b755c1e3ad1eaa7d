//! Event location, pushes and fall detection.

use biped5::Biped;
use hybrid_core::systems::BouncingBall;
use hybrid_core::{HybridSystem, Scalar, SimulationModel};
use nalgebra::{SVector, vector};
use sim::{OpenLoop, Push, SimSettings, Simulator, Until, ZeroControl};

fn bounce_times(y0: f64, ball: &BouncingBall, n: usize) -> Vec<f64> {
    let t1 = (2.0 * y0 / ball.gravity).sqrt();
    let mut ts = vec![t1];
    let mut flight = 2.0 * ball.restitution * t1;
    for _ in 1..n {
        let last = *ts.last().unwrap();
        ts.push(last + flight);
        flight *= ball.restitution;
    }
    ts
}

#[test]
fn bouncing_ball_impact_times_match_the_analytic_ones() {
    let ball = BouncingBall::default();
    let sim =
        Simulator::new(&ball, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }).unwrap();
    let run = sim.run(&mut ZeroControl, &vector![1.0, 0.0], 2.5, &[]);
    let expected = bounce_times(1.0, &ball, 20);
    let expected: Vec<f64> = expected.into_iter().filter(|t| *t < 2.5).collect();
    assert_eq!(run.events.len(), expected.len());
    for (e, t) in run.events.iter().zip(&expected) {
        assert!((e.time - t).abs() < 1e-9, "event at {} expected {}", e.time, t);
        assert!(e.x_plus[1] > 0.0);
    }
}

#[test]
fn run_from_ends_right_after_the_requested_event() {
    let ball = BouncingBall::default();
    let sim =
        Simulator::new(&ball, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }).unwrap();
    let full = sim.run(&mut ZeroControl, &vector![1.0, 0.0], 2.5, &[]);
    let expected = bounce_times(1.0, &ball, 3);
    for n in 1..=3 {
        let run = sim.run_from(
            &mut ZeroControl,
            start(vector![1.0, 0.0], 0.0),
            Until { max_events: n, ..Until::time(2.5) },
            &[],
        );
        assert!(run.outcome.survived());
        assert_eq!(run.events.len(), n);
        assert!(
            (run.final_time - expected[n - 1]).abs() < 1e-9,
            "ended at {} expected {}",
            run.final_time,
            expected[n - 1]
        );
        assert_eq!(run.final_state, SVector::from(full.events[n - 1].x_plus));
    }
    // with fewer events than asked for it is the plain run
    let short = sim.run_from(&mut ZeroControl, start(vector![1.0, 0.0], 0.0), Until::next_event(0.3), &[]);
    assert!(short.events.is_empty() && (short.final_time - 0.3).abs() < 1e-12);
}

/// Logs the time since the event at every sample, sampled every 0.25 s.
struct SampleLog(Vec<f64>);

impl sim::Policy<2, 1> for SampleLog {
    fn control(&mut self, _t: f64, _x: &SVector<f64, 2>, ctx: &sim::PolicyContext) -> SVector<f64, 1> {
        self.0.push(ctx.time_since_event);
        SVector::zeros()
    }
    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        Some(((time_since_event / 0.25 + 1e-9).floor() + 1.0) * 0.25)
    }
}

#[test]
fn run_from_counts_time_and_samples_from_the_earlier_event() {
    let ball = BouncingBall::default();
    let sim = Simulator::new(&ball, SimSettings { max_time_without_event: 2.0, ..Default::default() }).unwrap();
    let mut log = SampleLog(Vec::new());
    // from 5 m the first bounce is 1.01 s away
    let run = sim.run_from(&mut log, start(vector![5.0, 0.0], 0.3), Until::next_event(0.9), &[]);
    assert!(run.events.is_empty());
    for (got, want) in log.0.iter().zip([0.3, 0.5, 0.75, 1.0]) {
        assert!((got - want).abs() < 1e-12, "{:?}", log.0);
    }
    assert_eq!(log.0.len(), 4, "{:?}", log.0);
    // the time without an event counts from the earlier event too
    let run = sim.run_from(&mut SampleLog(Vec::new()), start(vector![50.0, 0.0], 1.5), Until::next_event(1.0), &[]);
    assert!(!run.outcome.survived());
    assert!((run.final_time - 0.5).abs() < 1e-3 + 1e-9, "{:?}", run.outcome);
}

#[test]
fn events_next_to_a_step_boundary_are_taken_exactly_once() {
    let ball = BouncingBall::default();
    let settings = SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() };
    let sim = Simulator::new(&ball, settings).unwrap();
    for offset in [-1e-11, -1e-13, 0.0, 1e-13, 1e-11] {
        // first impact at 0.5 s + offset, which is on (or next to) the 500th step boundary
        let t1: f64 = 0.5 + offset;
        let y0 = 0.5 * ball.gravity * t1 * t1;
        let run = sim.run(&mut ZeroControl, &vector![y0, 0.0], 1.2, &[]);
        let expected = bounce_times(y0, &ball, 10).into_iter().filter(|t| *t < 1.2).count();
        assert_eq!(run.events.len(), expected, "offset {offset}");
        assert!((run.events[0].time - t1).abs() < 1e-9, "offset {offset}: {}", run.events[0].time);
        for e in &run.events {
            assert!(e.x_minus[1] < 0.0, "a second application would see an upward velocity");
        }
    }
}

/// A unit oscillator `p'' = -p` over a floor at `p = -depth`: started at
/// rest at `p = 1` it follows `cos t`, so a floor just above its lowest point
/// is passed below and back within `2 arccos(depth)` around `t = pi`. The
/// floor bounces it back at half the speed.
struct FloorOscillator {
    depth: f64,
}

impl HybridSystem<2, 1> for FloorOscillator {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, _u: &SVector<S, 1>) -> SVector<S, 2> {
        SVector::from([x[1], -x[0]])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0] + self.depth
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        SVector::from([x[0], x[1] * (-0.5)])
    }
}

impl SimulationModel<2, 1> for FloorOscillator {
    type Force = hybrid_core::NoForce;
    type Frame = ();
}

fn floor_run(depth: f64, dt: f64) -> sim::Run<2, 1, ()> {
    floor_run_from(depth, dt, 0.0)
}

/// The oscillator started at the phase `phase` of `cos t` (`p = cos(t + phase)`).
fn floor_run_from(depth: f64, dt: f64, phase: f64) -> sim::Run<2, 1, ()> {
    let sys = FloorOscillator { depth };
    let settings = SimSettings { dt, max_time_without_event: f64::INFINITY, ..Default::default() };
    let x0 = vector![phase.cos(), -phase.sin()];
    Simulator::new(&sys, settings).unwrap().run(&mut ZeroControl, &x0, 3.3, &[])
}

#[test]
fn generated_floors_are_reached_at_the_first_touch_whatever_the_step() {
    // dips of 2 ms to 0.6 s (half-widths 1e-3 to 0.3 rad, depths 5e-7 to
    // 0.045) against steps of 0.1 to 20 ms, from phases 0 to 1 rad: inside
    // one step or spanning several, the first touch at pi - w - phase (to
    // the RK4 error, below 1e-7 s here); a floor 1e-6 to 1e-2 beyond the
    // lowest point is never reached
    let config = proptest::test_runner::Config { cases: 300, failure_persistence: None, ..Default::default() };
    let seed = proptest::test_runner::TestRng::from_seed(proptest::test_runner::RngAlgorithm::ChaCha, &[7; 32]);
    let mut runner = proptest::test_runner::TestRunner::new_with_rng(config, seed);
    let cases = (1e-3..0.3f64, 1e-4..2e-2f64, 0.0..1.0f64, 1e-6..1e-2f64);
    runner
        .run(&cases, |(w, dt, phase, beyond)| {
            let run = floor_run_from(w.cos(), dt, phase);
            let expected = std::f64::consts::PI - w - phase;
            proptest::prop_assert!(!run.events.is_empty(), "no event: w {w}, dt {dt}, phase {phase}");
            let t = run.events[0].time;
            proptest::prop_assert!((t - expected).abs() < 1e-6, "event at {t}, expected {expected} (w {w}, dt {dt})");
            let missed = floor_run_from(1.0 + beyond, dt, phase);
            proptest::prop_assert!(missed.events.is_empty(), "a floor {beyond} beyond reach, dt {dt}");
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn a_guard_that_dips_below_the_surface_and_back_within_one_step_is_an_event() {
    // below the floor for 0.6 ms around t = pi, inside the 1 ms step from 3.141 s
    let half: f64 = 3e-4;
    let run = floor_run(half.cos(), 1e-3);
    let expected = std::f64::consts::PI - half;
    let step_start = (expected / 1e-3).floor() * 1e-3;
    assert!(expected + 2.0 * half < step_start + 1e-3, "the dip must lie inside one step");
    assert_eq!(run.events.len(), 1, "{:?}", run.outcome);
    assert!((run.events[0].time - expected).abs() < 1e-9, "event at {} expected {expected}", run.events[0].time);
    // the same crossing seen by steps short enough to end inside the dip
    let fine = floor_run(half.cos(), 1e-4);
    assert!((fine.events[0].time - run.events[0].time).abs() < 1e-9);
    // a floor 1e-9 below the lowest point is never reached
    assert!(floor_run(1.0 + 1e-9, 1e-3).events.is_empty());
}

#[test]
fn open_loop_thrust_holds_the_ball() {
    let ball = BouncingBall::default();
    let sim =
        Simulator::new(&ball, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }).unwrap();
    let mut ol = OpenLoop { dt: 0.1, controls: vec![vector![ball.gravity]; 10] };
    let run = sim.run(&mut ol, &vector![0.3, 0.0], 1.0, &[]);
    assert!(run.events.is_empty());
    assert!((run.final_state[0] - 0.3).abs() < 1e-12);
    assert!((run.torque_cost - ball.gravity * ball.gravity).abs() < 1e-9);
}

/// A point mass in the plane (no gravity), pushed: tests the push splitting.
struct Puck;
impl HybridSystem<4, 1> for Puck {
    fn flow<S: Scalar>(&self, x: &SVector<S, 4>, _u: &SVector<S, 1>) -> SVector<S, 4> {
        SVector::from([x[2], x[3], S::zero(), S::zero()])
    }
    fn guard<S: Scalar>(&self, _x: &SVector<S, 4>) -> S {
        S::one()
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 4>) -> SVector<S, 4> {
        *x
    }
}

impl SimulationModel<4, 1> for Puck {
    /// A force in the plane \[N\].
    type Force = nalgebra::Vector2<f64>;
    type Frame = ();

    fn forced_flow(&self, x: &SVector<f64, 4>, u: &SVector<f64, 1>, f: &nalgebra::Vector2<f64>) -> SVector<f64, 4> {
        let mut d = self.flow(x, u);
        d[2] += f[0] / 2.0; // mass 2 kg
        d[3] += f[1] / 2.0;
        d
    }
}

#[test]
fn a_push_changes_linear_momentum_by_its_impulse() {
    let sim =
        Simulator::new(&Puck, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }).unwrap();
    // start and end off the 1 ms grid
    let push = Push { start: 0.10037, duration: 0.01003, force: nalgebra::vector![3000.0, -500.0] };
    let run = sim.run(&mut ZeroControl, &SVector::zeros(), 0.3, &[push]);
    let p = [2.0 * run.final_state[2], 2.0 * run.final_state[3]];
    let j = [3000.0 * 0.01003, -500.0 * 0.01003];
    assert!((p[0] - j[0]).abs() < 1e-9 && (p[1] - j[1]).abs() < 1e-9, "{p:?} vs {j:?}");
}

/// The biped is pinned at the stance ankle, where the ground force has no
/// moment: with zero torques the angular momentum about the ankle changes by
/// the moment of gravity plus the moment of the push, `r_hip x F`. Over the
/// 10 ms push we integrate both with the trapezoidal rule on the 1 ms samples
/// (error O(dt^2) on a quantity of about 22 N s m; measured 1e-5 relative, we allow 5e-4).
#[test]
fn a_hip_push_changes_the_angular_momentum_about_the_ankle_by_its_moment() {
    let robot = Biped::default();
    let sim =
        Simulator::new(&robot, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }).unwrap();
    let x0 = SVector::<f64, 10>::from([-0.1, 0.3, -0.2, 0.3, -0.5, 0.5, 0.0, 0.0, 0.0, 0.0]);
    let push = Push::impulse(0.02, 0.01, biped5::HipForce::new(30.0, 0.0));
    let run = sim.run(&mut ZeroControl, &x0, 0.04, &[push]);
    let lz = |x: &SVector<f64, 10>| {
        let q: [f64; 5] = std::array::from_fn(|i| x[i]);
        let qd: [f64; 5] = std::array::from_fn(|i| x[5 + i]);
        robot.angular_momentum(&q, &qd, &[0.0, 0.0], &[0.0, 0.0])
    };
    let (k0, k1) = (20, 30);
    let m = robot.params.total_mass() * robot.params.gravity;
    let mut moment = 0.0;
    for k in k0..k1 {
        let mo = |i: usize| {
            let kin = robot.kinematics(&run.states[i]);
            // r_hip x (F, 0) = -y_hip F ; gravity: -x_com m g
            -kin.hip.pos[1] * 3000.0 - kin.com.pos[0] * m
        };
        moment += 0.5 * (mo(k) + mo(k + 1)) * 1e-3;
    }
    let dl = lz(&run.states[k1]) - lz(&run.states[k0]);
    eprintln!("dL = {dl:.4}, integrated moment = {moment:.4}");
    assert!((dl - moment).abs() < 5e-4 * moment.abs(), "dL {dl} vs {moment}");
    assert!(dl < -20.0, "a forward push pitches the robot forward (clockwise)");
}

#[test]
fn an_unactuated_biped_falls_and_says_why() {
    let robot = Biped::default();
    let sim = Simulator::new(&robot, SimSettings::default()).unwrap();
    let x0 = SVector::<f64, 10>::from([-0.1, 0.3, -0.2, 0.3, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let run = sim.run(&mut ZeroControl, &x0, 5.0, &[]);
    assert!(!run.outcome.survived());
    let reason = run.outcome.reason().unwrap();
    eprintln!("fell: {reason} at {:?}", run.final_time);
    // it collapses with the swing foot passing under the ground behind the
    // stance foot, then ahead of it: a penetration, or a named fall before
    assert!(
        reason.contains("knee")
            || reason.contains("hip")
            || reason.contains("torso")
            || reason.contains("under the ground"),
        "{reason}"
    );
    assert!(run.final_time < 2.0);
}

#[test]
fn inadmissible_impacts_are_recorded_with_their_names() {
    let robot = Biped::default();
    let sim = Simulator::new(&robot, SimSettings::default()).unwrap();
    // the state of biped5's test fixture, moved back 2 ms along its velocity
    let xi = SVector::<f64, 10>::from([
        -0.7526757359659695,
        0.44204226565267923,
        0.44751706838525607,
        0.6392578612827613,
        -1.001753275032747,
        -2.2275257401024167,
        1.7683372747622421,
        -1.9932040352393257,
        0.6375773106229579,
        -2.5495057936247596,
    ]);
    let mut x0 = xi;
    for i in 0..5 {
        x0[i] -= 0.002 * xi[5 + i];
    }
    assert!(robot.guard(&x0) > 0.0);
    let run = sim.run(&mut ZeroControl, &x0, 0.005, &[]);
    assert_eq!(run.events.len(), 1, "{:?}", run.outcome);
    let e = &run.events[0];
    let xm = SVector::<f64, 10>::from(e.x_minus);
    assert!(robot.guard(&xm).abs() < 1e-7);
    let expected: Vec<&str> = robot.impact(&xm).violations.iter().map(|v| v.name()).collect();
    assert!(!expected.is_empty());
    assert_eq!(e.violations, expected);
    assert_eq!(run.contact_violations().len(), expected.len());
    // the stance ankle moved to the old swing foot
    let p2 = robot.kinematics(&xm).swing_foot.pos;
    assert!((e.frame[0] - p2[0]).abs() < 1e-12);
}

#[test]
fn bad_settings_are_refused() {
    let ball = BouncingBall::default();
    let e = Simulator::new(&ball, SimSettings { dt: -1.0, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("dt"));
    let e = Simulator::new(&ball, SimSettings { event_tolerance: f64::NAN, ..Default::default() }).unwrap_err();
    assert!(e.to_string().contains("event_tolerance"));
}

/// The bouncing ball, counting its guard evaluations: values (`f64`) and,
/// apart, rates along the flow (a dual number, twice the size).
struct CountingBall {
    ball: BouncingBall,
    guards: std::sync::atomic::AtomicUsize,
    rates: std::sync::atomic::AtomicUsize,
}

impl HybridSystem<2, 1> for CountingBall {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        self.ball.flow(x, u)
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        let count = if std::mem::size_of::<S>() == std::mem::size_of::<f64>() { &self.guards } else { &self.rates };
        count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.ball.guard(x)
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        self.ball.reset(x)
    }
}

impl SimulationModel<2, 1> for CountingBall {
    type Force = hybrid_core::NoForce;
    type Frame = ();
}

#[test]
fn event_location_closes_its_bracket_in_a_few_guard_evaluations() {
    let counting = CountingBall { ball: BouncingBall::default(), guards: 0.into(), rates: 0.into() };
    let settings = SimSettings { max_time_without_event: f64::INFINITY, record: false, ..Default::default() };
    let sim = Simulator::new(&counting, settings).unwrap();
    let run = sim.run(&mut ZeroControl, &vector![1.0, 0.0], 2.5, &[]);
    let expected: Vec<f64> = bounce_times(1.0, &counting.ball, 20).into_iter().filter(|t| *t < 2.5).collect();
    assert_eq!(run.events.len(), expected.len());
    for (e, t) in run.events.iter().zip(&expected) {
        assert!((e.time - t).abs() < 1e-9, "event at {} expected {}", e.time, t);
    }
    // every one of the 2500 steps evaluates the guard once at its end; the
    // rest is event location (bisection from 1 ms to 1e-10 s would need 24 per event)
    let steps = 2500;
    let locate = counting.guards.load(std::sync::atomic::Ordering::Relaxed) - steps;
    assert!(locate <= 8 * run.events.len(), "{locate} guard evaluations for {} events", run.events.len());
    // the test for a dip within a step takes the guard's rate only where the
    // ball is within one step's fall of the ground (the step before each
    // impact, the step after it), never on the way up or at the apex
    let rates = counting.rates.load(std::sync::atomic::Ordering::Relaxed);
    assert!(rates <= 3 * run.events.len() + 1, "{rates} guard rates for {} events", run.events.len());
}

/// A toy walker whose "foot" height `y` falls at 1 m/s while its guard is
/// disabled until the phase `z` (rising at 1 /s) becomes positive: started
/// at `(0.2, -0.5)`, the foot crosses the ground at t = 0.2 s unseen, and at
/// t = 0.5 s, when the guard becomes enabled, it is 0.3 m below the ground.
#[derive(Clone, Copy)]
struct LateGuard {
    penetration: hybrid_core::Penetration,
}

impl HybridSystem<2, 1> for LateGuard {
    fn flow<S: Scalar>(&self, _x: &SVector<S, 2>, _u: &SVector<S, 1>) -> SVector<S, 2> {
        SVector::from([S::from(-1.0), S::one()])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0]
    }
    /// The foot is put back 0.1 m above the ground and the phase restarts.
    fn reset<S: Scalar>(&self, _x: &SVector<S, 2>) -> SVector<S, 2> {
        SVector::from([S::from(0.1), S::from(-0.05)])
    }
    fn guard_enabled(&self, x: &SVector<f64, 2>) -> bool {
        x[1] > 0.0
    }
}

impl SimulationModel<2, 1> for LateGuard {
    type Force = hybrid_core::NoForce;
    type Frame = ();

    fn penetration(&self) -> hybrid_core::Penetration {
        self.penetration
    }
}

fn late_guard_run(penetration: hybrid_core::Penetration) -> sim::Run<2, 1, ()> {
    let sys = LateGuard { penetration };
    let sim =
        Simulator::new(&sys, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }).unwrap();
    sim.run(&mut ZeroControl, &vector![0.2, -0.5], 0.7, &[])
}

#[test]
fn a_crossing_while_the_guard_is_disabled_ends_the_run_as_a_penetration() {
    let run = late_guard_run(hybrid_core::Penetration::Fail);
    assert!(run.events.is_empty());
    match run.outcome {
        sim::Outcome::Penetration { time, .. } => assert!((0.5..=0.501 + 1e-12).contains(&time), "found at {time} s"),
        ref o => panic!("expected a penetration, got {o:?}"),
    }
    assert!(!run.outcome.survived());
    assert!(run.outcome.reason().is_some_and(|r| r.contains("penetrated")));
}

#[test]
fn a_penetration_taken_as_the_event_is_located_where_the_guard_becomes_enabled() {
    let run = late_guard_run(hybrid_core::Penetration::Event);
    assert!(run.outcome.survived(), "{:?}", run.outcome);
    let e = run.events.first().expect("the penetration is an event");
    // the guard becomes enabled at z = 0, t = 0.5 s, with the foot at -0.3 m
    assert!((e.time - 0.5).abs() < 1e-9, "event at {} s", e.time);
    assert!((e.x_minus[0] + 0.3).abs() < 1e-9 && e.x_minus[1].abs() < 1e-9, "{:?}", e.x_minus);
    assert_eq!(e.x_plus, [0.1, -0.05]);
    // after the reset the guard is enabled at 0.55 s with the foot still
    // 0.05 m up, so the next crossing, at 0.6 s, is an ordinary event
    assert_eq!(run.events.len(), 2, "{:?}", run.events.iter().map(|e| e.time).collect::<Vec<_>>());
    assert!((run.events[1].time - 0.6).abs() < 1e-9, "second event at {} s", run.events[1].time);
    assert!(run.events[1].x_minus[0].abs() < 1e-9);
}

#[test]
fn a_ball_started_below_the_ground_is_a_penetration_and_one_bouncing_on_it_is_not() {
    let ball = BouncingBall::default();
    let sim =
        Simulator::new(&ball, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }).unwrap();
    let run = sim.run(&mut ZeroControl, &vector![-0.1, 0.0], 1.0, &[]);
    assert!(
        matches!(run.outcome, sim::Outcome::Penetration { time, .. } if (time - 1e-3).abs() < 1e-12),
        "{:?}",
        run.outcome
    );
    // thrown up from the ground itself: the start on the surface is not a penetration
    let run = sim.run(&mut ZeroControl, &vector![0.0, 2.0], 1.0, &[]);
    assert!(run.outcome.survived(), "{:?}", run.outcome);
    // flights of 2 v / g = 0.408 s shrinking by e = 0.8: bounces at 0.408, 0.734, 0.995 s
    let flight = 2.0 * 2.0 / ball.gravity;
    let expected = [flight, flight * 1.8, flight * (1.8 + 0.64)];
    assert_eq!(run.events.len(), 3, "bounces at {:?}", run.events.iter().map(|e| e.time).collect::<Vec<_>>());
    for (e, t) in run.events.iter().zip(expected) {
        assert!((e.time - t).abs() < 1e-9, "bounce at {} s, expected {t} s", e.time);
    }
}

fn start(state: SVector<f64, 2>, time_since_event: f64) -> sim::Start<2> {
    sim::Start { state, time_since_event }
}

#[test]
fn a_watched_run_is_the_plain_run_until_its_watch_says_stop() {
    let ball = BouncingBall::default();
    let settings = SimSettings { max_time_without_event: f64::INFINITY, record: true, ..Default::default() };
    let sim = Simulator::new(&ball, settings).unwrap();
    let x0 = start(vector![1.0, 0.0], 0.0);
    let full = sim.run_from(&mut ZeroControl, x0, Until::time(2.0), &[]);
    // stop at the first sample after the first bounce
    let bounce = full.events[0].time;
    let mut calls = 0;
    let run = sim.run_watched(&mut ZeroControl, x0, Until::time(2.0), &[], &mut |r| {
        calls += 1;
        *r.times.last().unwrap() < bounce
    });
    let k = full.times.iter().position(|t| *t >= bounce).unwrap();
    assert_eq!(run.outcome, sim::Outcome::Stopped { time: full.times[k] });
    assert_eq!(calls, k + 1, "the watch sees every recorded sample up to the stop");
    assert_eq!(run.times, full.times[..=k]);
    assert_eq!(run.states, full.states[..=k]);
    assert_eq!(run.final_state, full.states[k]);
    assert_eq!(run.events, full.events[..1]);
    assert!(!run.outcome.survived() && run.outcome.reason().is_some());
    // a watch that never stops changes nothing
    let same = sim.run_watched(&mut ZeroControl, x0, Until::time(2.0), &[], &mut |_| true);
    assert_eq!((same.times, same.states, same.outcome), (full.times.clone(), full.states.clone(), full.outcome));
    // without recording there is nothing to watch
    let quiet = Simulator::new(&ball, SimSettings { record: false, ..settings }).unwrap();
    let run = quiet.run_watched(&mut ZeroControl, x0, Until::time(2.0), &[], &mut |_| false);
    assert!(run.outcome.survived());
}

/// A ball kicked up at every bounce: `(y, v) -> (y, -e v + kick)`, so the
/// post-bounce speed obeys `w' = e w + kick` and tends to `kick / (1 - e)`
/// geometrically; a unit mass pushed by a vertical force.
#[derive(Clone, Copy)]
struct KickedBall {
    restitution: f64,
    kick: f64,
}

const G: f64 = 9.81;

impl HybridSystem<2, 1> for KickedBall {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        SVector::from([x[1], u[0] - G])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0]
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        SVector::from([x[0], x[1] * (-self.restitution) + self.kick])
    }
}

impl SimulationModel<2, 1> for KickedBall {
    type Force = nalgebra::Vector1<f64>;
    type Frame = ();

    fn forced_flow(&self, x: &SVector<f64, 2>, u: &SVector<f64, 1>, f: &nalgebra::Vector1<f64>) -> SVector<f64, 2> {
        let mut d = self.flow(x, u);
        d[1] += f[0];
        d
    }
}

/// The number of the first bounce (1-based) at which the last three
/// post-bounce speeds agree to `tol` and so do the two flights between them,
/// counting only bounces after `after` seconds, from the bounce map and the
/// ballistic flight times of a ball dropped from `y0` (the first bounce at
/// `after` or later is `first`, with speed `w`); also the smallest margin by
/// which any tested difference missed or met `tol` (to keep the case clear of ties).
fn first_repeated_bounce(ball: &KickedBall, y0: f64, tol: f64) -> (usize, f64) {
    let mut t = (2.0 * y0 / G).sqrt();
    let mut w = ball.restitution * (2.0 * G * y0).sqrt() + ball.kick;
    let (mut times, mut speeds) = (vec![t], vec![w]);
    let mut margin = f64::INFINITY;
    loop {
        t += 2.0 * w / G;
        w = ball.restitution * w + ball.kick;
        times.push(t);
        speeds.push(w);
        let n = times.len();
        if n >= 3 {
            let d = [
                (speeds[n - 1] - speeds[n - 2]).abs(),
                (speeds[n - 2] - speeds[n - 3]).abs(),
                ((times[n - 1] - times[n - 2]) - (times[n - 2] - times[n - 3])).abs(),
            ];
            margin = d.iter().fold(margin, |m, d| m.min((d - tol).abs()));
            if d.iter().all(|d| *d <= tol) {
                return (n, margin);
            }
        }
    }
}

#[test]
fn a_run_that_repeats_its_step_ends_periodic_at_the_bounce_the_map_predicts() {
    let ball = KickedBall { restitution: 0.5, kick: 2.0 };
    let settings = SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() };
    let sim = Simulator::new(&ball, settings).unwrap();
    let tol = 1e-4;
    let (n, margin) = first_repeated_bounce(&ball, 1.0, tol);
    assert!(n > 5 && margin > 1e-7, "the case is clear of ties: bounce {n}, margin {margin}");
    let x0 = start(vector![1.0, 0.0], 0.0);
    let full = sim.run_from(&mut ZeroControl, x0, Until::time(30.0), &[]);
    assert_eq!(full.outcome, sim::Outcome::Completed);
    let run = sim.run_from(&mut ZeroControl, x0, Until::time(30.0).or_periodic(tol), &[]);
    assert_eq!(run.events.len(), n);
    assert_eq!(run.outcome, sim::Outcome::Periodic { time: full.events[n - 1].time });
    assert!(run.outcome.survived() && run.outcome.reason().is_none());
    // until it ends it is the plain run
    assert_eq!(run.events, full.events[..n]);
    assert_eq!(run.states, full.states[..run.states.len()]);
    assert_eq!(run.final_state, SVector::from(full.events[n - 1].x_plus));
    // a run that ends first is not told apart
    let short = sim.run_from(&mut ZeroControl, x0, Until::time(2.0).or_periodic(tol), &[]);
    assert_eq!(short.outcome, sim::Outcome::Completed);
}

#[test]
fn the_periodic_test_waits_for_three_bounces_after_the_last_push() {
    let ball = KickedBall { restitution: 0.5, kick: 2.0 };
    let settings = SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() };
    let sim = Simulator::new(&ball, settings).unwrap();
    let x0 = start(vector![1.0, 0.0], 0.0);
    let until = Until::time(60.0).or_periodic(1e-4);
    let plain = sim.run_from(&mut ZeroControl, x0, until, &[]);
    let sim::Outcome::Periodic { time: settled } = plain.outcome else { panic!("{:?}", plain.outcome) };
    // a push of no force, over before the bounce the plain run ends at but
    // after the one before it: the orbit is the same, the test must wait
    let before = plain.events[plain.events.len() - 2].time;
    let push = Push::impulse(0.5 * (before + settled), 0.01, nalgebra::Vector1::new(0.0));
    let run = sim.run_from(&mut ZeroControl, x0, until, &[push]);
    let sim::Outcome::Periodic { time } = run.outcome else { panic!("{:?}", run.outcome) };
    let after: Vec<f64> = run.events.iter().map(|e| e.time).filter(|t| *t > push.start + push.duration).collect();
    assert_eq!(after.len(), 3, "it ends at the third bounce after the push: {after:?}");
    assert!(time == after[2] && time > settled);
}

/// A sampled policy with memory: it integrates the velocity at its samples
/// (every 0.05 s from each bounce) and pushes back against the integral.
#[derive(Debug, Clone, PartialEq)]
struct Integrating {
    sum: f64,
    samples: usize,
}

impl sim::Policy<2, 1> for Integrating {
    fn control(&mut self, _t: f64, x: &SVector<f64, 2>, _ctx: &sim::PolicyContext) -> SVector<f64, 1> {
        self.sum += 0.05 * x[1];
        self.samples += 1;
        SVector::from([-0.5 * self.sum])
    }
    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        Some(((time_since_event / 0.05 + 1e-9).floor() + 1.0) * 0.05)
    }
}

fn same_run(a: &sim::Run<2, 1, ()>, b: &sim::Run<2, 1, ()>) {
    assert_eq!((&a.times, &a.states, &a.controls, &a.outputs), (&b.times, &b.states, &b.controls, &b.outputs));
    assert_eq!(
        (&a.events, &a.outcome, a.final_time, a.final_state),
        (&b.events, &b.outcome, b.final_time, b.final_state)
    );
    assert_eq!(
        (a.torque_cost, a.peak_control, a.peak_commanded_control, a.saturated_time),
        (b.torque_cost, b.peak_control, b.peak_commanded_control, b.saturated_time)
    );
}

#[test]
fn runs_resumed_from_a_checkpoint_are_the_plain_runs_bit_for_bit() {
    let ball = KickedBall { restitution: 0.5, kick: 2.0 };
    let settings = SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() };
    let sim = Simulator::new(&ball, settings).unwrap();
    let x0 = start(vector![1.0, 0.0], 0.0);
    let until = Until::time(6.0);
    for time in [0.0, 1.2345, 2.5] {
        let mut walked = Integrating { sum: 0.0, samples: 0 };
        let sim::Reached::Checkpoint(checkpoint) = sim.checkpoint(&mut walked, x0, time) else {
            panic!("no failure before the checkpoint")
        };
        assert!(checkpoint.time() <= time && time - checkpoint.time() < settings.dt, "{}", checkpoint.time());
        for (at, impulse) in [(time, 1.0), (time + 0.3217, -0.7), (time + 1.0, 2.0)] {
            let pushes = [Push::impulse(at, 0.02, nalgebra::Vector1::new(impulse))];
            let mut plain_policy = Integrating { sum: 0.0, samples: 0 };
            let plain = sim.run_from(&mut plain_policy, x0, until, &pushes);
            let mut branch = walked.clone();
            let resumed = sim.resume(&mut branch, checkpoint.clone(), until, &pushes).expect("pushes after it");
            same_run(&resumed, &plain);
            assert_eq!(branch, plain_policy, "the policy's memory too");
            assert!(plain.events.len() > 3 && plain_policy.samples > 50);
        }
        // a push before it is refused
        let early = [Push::impulse(checkpoint.time() - 0.01, 0.02, nalgebra::Vector1::new(1.0))];
        if checkpoint.time() > 0.01 {
            let err = sim.resume(&mut walked.clone(), checkpoint.clone(), until, &early).expect_err("before");
            assert!(err.to_string().contains("before the checkpoint"), "{err}");
        }
    }
    // a run that ends before the checkpoint is that run
    let falls = Simulator::new(&ball, SimSettings { max_time_without_event: 0.3, ..Default::default() }).unwrap();
    let plain = falls.run_from(&mut Integrating { sum: 0.0, samples: 0 }, x0, until, &[]);
    assert!(matches!(plain.outcome, sim::Outcome::Failed { .. }), "{:?}", plain.outcome);
    let sim::Reached::Ended(ended) = falls.checkpoint(&mut Integrating { sum: 0.0, samples: 0 }, x0, 1.0) else {
        panic!("the run ends before the checkpoint")
    };
    same_run(&ended, &plain);
}

/// The kicked ball counting its flow evaluations and the simulator's calls
/// of the guard, the failure and the flow together, with one output.
struct CountingKicked {
    ball: KickedBall,
    flows: std::sync::atomic::AtomicUsize,
    fused: std::sync::atomic::AtomicUsize,
}

impl HybridSystem<2, 1> for CountingKicked {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        self.flows.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        self.ball.flow(x, u)
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        self.ball.guard(x)
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        self.ball.reset(x)
    }
}

impl SimulationModel<2, 1> for CountingKicked {
    type Force = nalgebra::Vector1<f64>;
    type Frame = ();

    fn forced_flow(&self, x: &SVector<f64, 2>, u: &SVector<f64, 1>, f: &nalgebra::Vector1<f64>) -> SVector<f64, 2> {
        let mut d = self.flow(x, u);
        d[1] += f[0];
        d
    }
    fn output_names(&self) -> &'static [&'static str] {
        &["speed"]
    }
    fn outputs(&self, x: &SVector<f64, 2>, _u: &SVector<f64, 1>, _f: &nalgebra::Vector1<f64>, out: &mut [f64]) {
        out[0] = x[1];
    }
    fn guard_failure_and_flow(
        &self,
        x: &SVector<f64, 2>,
        u: &SVector<f64, 1>,
        force: &nalgebra::Vector1<f64>,
        out: Option<&mut [f64]>,
    ) -> (f64, Option<&'static str>, SVector<f64, 2>) {
        self.fused.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if let Some(out) = out {
            self.outputs(x, u, force, out);
        }
        (self.guard(x), None, self.forced_flow(x, u, force))
    }
}

#[test]
fn a_step_starting_where_the_last_one_ended_takes_its_first_slope_from_the_end_of_that_step() {
    use std::sync::atomic::Ordering::Relaxed;
    let ball = KickedBall { restitution: 0.5, kick: 2.0 };
    for record in [false, true] {
        let counting = CountingKicked { ball, flows: 0.into(), fused: 0.into() };
        let settings = SimSettings { max_time_without_event: f64::INFINITY, record, ..Default::default() };
        let pushes = [Push::impulse(1.2345, 0.1, nalgebra::Vector1::new(1.0))];
        let x0 = start(vector![1.0, 0.0], 0.0);
        let mut policy = Integrating { sum: 0.0, samples: 0 };
        let run = Simulator::new(&counting, settings).unwrap().run_from(&mut policy, x0, Until::time(6.0), &pushes);
        let plain = Simulator::new(&ball, settings).unwrap().run_from(
            &mut Integrating { sum: 0.0, samples: 0 },
            x0,
            Until::time(6.0),
            &pushes,
        );
        // the same run as the ball's, which computes every first slope at its step
        assert_eq!((&run.times, &run.states, &run.events), (&plain.times, &plain.states, &plain.events));
        assert_eq!((run.final_state, run.torque_cost), (plain.final_state, plain.torque_cost));
        if record {
            let speeds: Vec<f64> = run.states.iter().map(|x| x[1]).collect();
            assert_eq!(run.outputs, speeds, "the outputs recorded from the end of the step before");
        }
        // 6000 steps: every step that ends before the next sample (every
        // 0.05 s from a bounce, so mostly within a step, which it splits)
        // and away from the push's ends and the bounces carries its flow to
        // the next, which takes it: four flows a step and a split, not five,
        // besides the event location's few steps
        let (steps, events, samples) = (6000, run.events.len(), policy.samples);
        let fused = counting.fused.load(Relaxed);
        assert!(fused + samples + 2 * events + 2 >= steps && fused < steps, "{fused} carried of {steps} steps");
        let flows = counting.flows.load(Relaxed);
        assert!(events > 5 && samples > 100, "{events} bounces, {samples} samples");
        assert!(flows <= 4 * (steps + samples) + 20 * events, "{flows} flows: {steps} steps, {samples} samples");
    }
}

/// Recording keeps the time series and nothing else changes: a run with a
/// sampled policy, a push and a periodic end, and the same run resumed from
/// a checkpoint, end at the same time in the same state after the same
/// events with the same cost, recorded or not (survival tests judge a
/// recorded run by both of their criteria on that).
#[test]
fn a_recorded_run_is_the_unrecorded_run_with_its_time_series() {
    let ball = KickedBall { restitution: 0.5, kick: 2.0 };
    let pushes = [Push::impulse(1.2345, 0.1, nalgebra::Vector1::new(1.0))];
    let x0 = start(vector![1.0, 0.0], 0.0);
    let until = Until::time(30.0).or_periodic(1e-6);
    let runs = [false, true].map(|record| {
        let settings = SimSettings { max_time_without_event: f64::INFINITY, record, ..Default::default() };
        let sim = Simulator::new(&ball, settings).unwrap();
        let whole = sim.run_from(&mut Damping, x0, until, &pushes);
        let mut policy = Damping;
        let resumed = match sim.checkpoint(&mut policy, x0, 1.0) {
            sim::Reached::Checkpoint(c) => sim.resume(&mut policy, c, until, &pushes).unwrap(),
            sim::Reached::Ended(_) => panic!("the ball bounces on past 1 s"),
        };
        (whole, resumed, record)
    });
    let summary = |r: &sim::Run<2, 1, ()>| {
        (r.outcome.clone(), r.final_time, r.final_state, r.events.clone(), r.torque_cost, r.peak_control)
    };
    let (plain, recorded) = (&runs[0], &runs[1]);
    assert!(matches!(plain.0.outcome, sim::Outcome::Periodic { .. }), "{:?}", plain.0.outcome);
    assert!(plain.0.events.len() > 10 && plain.0.times.is_empty() && recorded.0.times.len() > 1000);
    for (a, b) in [(&plain.0, &recorded.0), (&plain.1, &recorded.1), (&plain.0, &plain.1)] {
        assert_eq!(summary(a), summary(b));
    }
    assert_eq!(recorded.0.states, recorded.1.states);
}

/// Velocity feedback sampled every 0.05 s from a bounce: time-invariant.
#[derive(Clone, Copy)]
struct Damping;

impl sim::Policy<2, 1> for Damping {
    fn control(&mut self, _t: f64, x: &SVector<f64, 2>, _ctx: &sim::PolicyContext) -> SVector<f64, 1> {
        SVector::from([-0.3 * x[1]])
    }
    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        Some(((time_since_event / 0.05 + 1e-9).floor() + 1.0) * 0.05)
    }
}

#[test]
fn an_event_tolerance_below_the_clock_resolution_still_ends_each_location() {
    let ball = BouncingBall::default();
    let settings = SimSettings { event_tolerance: 1e-300, max_time_without_event: f64::INFINITY, ..Default::default() };
    let run = Simulator::new(&ball, settings).unwrap().run(&mut ZeroControl, &vector![1.0, 0.0], 1.2, &[]);
    let expected = bounce_times(1.0, &ball, 10);
    assert_eq!(run.events.len(), expected.iter().filter(|t| **t < 1.2).count());
    for (e, t) in run.events.iter().zip(&expected) {
        assert!((e.time - t).abs() < 1e-9, "event at {} expected {t}", e.time);
    }
    let half: f64 = 3e-4;
    let sys = FloorOscillator { depth: half.cos() };
    let run = Simulator::new(&sys, settings).unwrap().run(&mut ZeroControl, &vector![1.0, 0.0], 3.3, &[]);
    assert!((run.events[0].time - (std::f64::consts::PI - half)).abs() < 1e-9);
}

#[test]
fn a_penetration_event_is_located_with_a_tolerance_below_the_clock_resolution() {
    let sys = LateGuard { penetration: hybrid_core::Penetration::Event };
    let settings = SimSettings { event_tolerance: 1e-300, max_time_without_event: f64::INFINITY, ..Default::default() };
    let run = Simulator::new(&sys, settings).unwrap().run(&mut ZeroControl, &vector![0.2, -0.5], 0.7, &[]);
    assert!((run.events[0].time - 0.5).abs() < 1e-9, "event at {}", run.events[0].time);
}
