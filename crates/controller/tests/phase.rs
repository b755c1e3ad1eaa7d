//! The state-only controller (`PhaseInterpolated`), the diagnosis of the
//! nearest-model rule, and the clock-timed PD servo, on hand-computed cases.

use std::sync::Arc;

use controller::{LocalModel, PdServo, PhaseCoordinate, PhaseInterpolated, ReferenceTiming, selection_diagnosis};
use hybrid_core::systems::BouncingBall;
use nalgebra::{SMatrix, SVector, vector};
use sim::{Policy, PolicyContext, SimSettings, Simulator};

fn two_models() -> Vec<LocalModel<2, 1>> {
    vec![
        LocalModel {
            x: vector![0.0, 0.0],
            u: vector![1.0],
            gain: SMatrix::from([[0.0], [2.0]]),
            phase: 0.0,
            ..Default::default()
        },
        LocalModel {
            x: vector![1.0, 0.0],
            u: vector![3.0],
            gain: SMatrix::from([[0.0], [4.0]]),
            phase: 0.1,
            ..Default::default()
        },
    ]
}

fn first_component() -> PhaseCoordinate<2> {
    Arc::new(|x: &SVector<f64, 2>| x[0])
}

#[test]
fn the_control_is_the_models_interpolated_at_the_states_phase() {
    let mut c = PhaseInterpolated::new(two_models(), first_component()).unwrap();
    // s = 0.25: x_bar = (0.25, 0), K = (0, 2.5), u_bar held at model 0's 1.0;
    // x - x_bar = (0, 0.5), so u = 1 - 2.5 * 0.5
    assert_eq!(c.bracket(0.25), (0, 0.25));
    assert!((c.control_at(&vector![0.25, 0.5])[0] - (-0.25)).abs() < 1e-12);
    // the same with the feedforward interpolated too: u_bar = 1.5
    let mut ci = PhaseInterpolated::new(two_models(), first_component()).unwrap().held_feedforward(false);
    assert!((ci.control_at(&vector![0.25, 0.5])[0] - 0.25).abs() < 1e-12);
    // outside the models' range the end models hold: s = 2 uses model 1
    // (x_bar = (1, 0), u = 3 - 4 * 0.5)
    assert!((c.control_at(&vector![2.0, 0.5])[0] - 1.0).abs() < 1e-12);
    assert_eq!(c.last_model, 1);
    // and s = -1 model 0 (u = 1 - 2 * 0.5)
    assert!((c.control_at(&vector![-1.0, 0.5])[0] - 0.0).abs() < 1e-12);
    // with the orbit's end state (2, 1) x_bar moves on from model 1 towards it:
    // s = 1.5 is half way, x_bar = (1.5, 0.5), so u = 3 - 4 * (0.9 - 0.5)
    let mut e = PhaseInterpolated::new(two_models(), first_component()).unwrap().ending_at(vector![2.0, 1.0]).unwrap();
    assert!((e.control_at(&vector![1.5, 0.9])[0] - 1.4).abs() < 1e-12);
    // beyond the end state it holds there: x_bar = (2, 1), u = 3 - 4 * (0.5 - 1)
    assert!((e.control_at(&vector![3.0, 0.5])[0] - 5.0).abs() < 1e-12);
    let early_end = PhaseInterpolated::new(two_models(), first_component()).unwrap().ending_at(vector![0.5, 0.0]);
    assert!(early_end.is_err());
}

#[test]
fn the_same_state_gets_the_same_torque_whatever_the_time() {
    let mut c = PhaseInterpolated::new(two_models(), first_component()).unwrap();
    let x = vector![0.6, -0.3];
    let early = PolicyContext { time_since_event: 0.01, events: 0 };
    let late = PolicyContext { time_since_event: 0.55, events: 7 };
    let a = c.control(0.01, &x, &early);
    let b = c.control(12.3, &x, &late);
    assert_eq!(a, b);
    // and it is not a constant: another phase gives another torque
    assert_ne!(c.control(0.01, &vector![0.1, -0.3], &early), a);
    // it asks to be evaluated at every simulator step, never sampled by time
    assert_eq!(Policy::<2, 1>::next_sample(&c, 0.02), None);
}

#[test]
fn a_phase_coordinate_that_does_not_increase_is_refused_by_name() {
    let mut m = two_models();
    m.push(LocalModel { x: vector![0.5, 0.0], ..m[0] });
    let e = PhaseInterpolated::new(m, first_component()).unwrap_err().to_string();
    assert!(e.contains("model 2"), "{e}");
    let nan: PhaseCoordinate<2> = Arc::new(|_| f64::NAN);
    assert!(PhaseInterpolated::new(two_models(), nan).is_err());
    assert!(PhaseInterpolated::<2, 1>::new(Vec::new(), first_component()).is_err());
}

#[test]
fn the_diagnosis_finds_the_closest_models_far_apart_along_the_orbit() {
    // six models one apart on a line, then a seventh back near the first
    let mut m: Vec<LocalModel<2, 1>> = (0..6)
        .map(|k| LocalModel {
            x: vector![k as f64, 0.0],
            u: vector![0.0],
            gain: SMatrix::zeros(),
            phase: 0.0,
            ..Default::default()
        })
        .collect();
    m.push(LocalModel { x: vector![0.3, 0.0], ..m[0] });
    let d = selection_diagnosis(&m, &SVector::repeat(1.0), 3).unwrap();
    // consecutive distances 1, 1, 1, 1, 1, 4.7: the median is 1
    assert!((d.median_consecutive - 1.0).abs() < 1e-12);
    // pairs more than 3 apart: (0, 4) 4, (0, 5) 5, (0, 6) 0.3, (1, 5) 4, (1, 6) 0.7, (2, 6) 1.7
    assert!((d.closest_far - 0.3).abs() < 1e-12);
    assert_eq!(d.closest_far_pair, (0, 6));
    // weights scale the metric: the second component does not matter here, the first halves
    let w = selection_diagnosis(&m, &vector![0.5, 7.0], 3).unwrap();
    assert!((w.closest_far - 0.15).abs() < 1e-12 && (w.median_consecutive - 0.5).abs() < 1e-12);
    assert!(selection_diagnosis(&m[..4], &SVector::repeat(1.0), 3).is_err());
    assert!(selection_diagnosis(&m, &vector![1.0, 0.0], 3).is_err());
}

/// The ball thrown up from the ground at `v0` with restitution 1 bounces
/// with period `2 v0 / g`: `y = v0 t - g t^2 / 2`, `v = v0 - g t`.
fn bounce_reference(ball: &BouncingBall, v0: f64, n: usize) -> (f64, Vec<SVector<f64, 2>>) {
    let period = 2.0 * v0 / ball.gravity;
    let dt = period / n as f64;
    let states = (0..=n)
        .map(|k| {
            let t = k as f64 * dt;
            vector![v0 * t - 0.5 * ball.gravity * t * t, v0 - ball.gravity * t]
        })
        .collect();
    (dt, states)
}

#[test]
fn the_clock_timed_pd_tracks_its_reference_exactly_when_started_on_it() {
    let ball = BouncingBall { restitution: 1.0, ..BouncingBall::default() };
    let v0 = 3.0;
    let (dt, states) = bounce_reference(&ball, v0, 400);
    let period = dt * 400.0;
    let mut pd = PdServo::<1, 2, 1> {
        dt,
        states: states.clone(),
        controls: vec![vector![0.0]; 400],
        kp: 1000.0,
        kd: 10.0,
        feedforward: true,
        timing: ReferenceTiming::Clock { period },
    };
    // on its reference the servo commands the reference torque (zero) at any
    // time since the impact: its reference is timed by the clock alone
    let far = PolicyContext { time_since_event: 0.123, events: 5 };
    for k in [0, 57, 399] {
        let t = 3.0 * period + k as f64 * dt;
        assert!(pd.control(t, &states[k], &far)[0].abs() < 1e-6, "k = {k}");
    }
    // in the simulation, a position servo alone (Kd = 0): at the wrap t = P
    // the reference velocity jumps from -v0 to v0 with the bounce, and an
    // impact located a rounding error before P would meet the pre-impact one
    pd.kd = 0.0;
    let start = vector![0.0, v0];
    let sim =
        Simulator::new(&ball, SimSettings { max_time_without_event: f64::INFINITY, ..SimSettings::default() }).unwrap();
    let run = sim.run(&mut pd, &start, 3.0 * period, &[]);
    assert!(run.outcome.survived());
    assert!(run.events.len() >= 2, "{} bounces in three periods", run.events.len());
    for e in &run.events {
        let k = (e.time / period).round();
        assert!((e.time - k * period).abs() < 1e-6, "bounce at {} s, period {period} s", e.time);
    }
    let mut worst: f64 = 0.0;
    for (t, x) in run.times.iter().zip(&run.states) {
        let tau = t.rem_euclid(period);
        let y = v0 * tau - 0.5 * ball.gravity * tau * tau;
        worst = worst.max((x[0] - y).abs());
    }
    // linear interpolation of the parabola on the reference grid is off by
    // g dt^2 / 8 = 7e-8 m; the servo's answer to that stays of that order
    assert!(worst < 1e-5, "largest height error {worst} m");
    assert!(run.peak_commanded_control < 0.05, "peak control {} on the reference", run.peak_commanded_control);
}
