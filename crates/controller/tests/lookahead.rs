//! The lookahead library controller on a bouncing ball, where every
//! prediction is known in closed form: a ball dropped from rest at height
//! `h` under a constant control `u` lands at `-sqrt(2 (g - u) h)` and leaves
//! the ground at `e` times that speed (RK4 is exact for a constant
//! acceleration, the impact is located to 1e-10 s).

use controller::{
    LibraryController, LocalModel, LocalModelController, LookaheadLibrary, Metric, SampleHold, Selection,
};
use hybrid_core::systems::BouncingBall;
use nalgebra::{SMatrix, SVector, vector};
use sim::{Policy, PolicyContext, SimSettings, Simulator};

const DT: f64 = 0.5;

/// A "gait" of one model: constant control `u`, orbit start `(0, v_start)`.
fn gait(u: f64, v_start: f64) -> (f64, Vec<LocalModel<2, 1>>) {
    (
        DT,
        vec![LocalModel {
            x: vector![0.0, v_start],
            u: vector![u],
            gain: SMatrix::zeros(),
            phase: 0.0,
            ..Default::default()
        }],
    )
}

fn take_off_speed(ball: &BouncingBall, u: f64, h: f64) -> f64 {
    ball.restitution * (2.0 * (ball.gravity - u) * h).sqrt()
}

fn settings() -> SimSettings {
    SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }
}

fn library(gaits: Vec<(f64, Vec<LocalModel<2, 1>>)>) -> LibraryController<2, 1> {
    LibraryController::new(gaits, Metric::Euclidean, Selection::Nearest).unwrap()
}

fn first_control(p: &mut impl Policy<2, 1>, x: &SVector<f64, 2>) -> f64 {
    p.control(0.0, x, &PolicyContext { time_since_event: 0.0, events: 0 })[0]
}

#[test]
fn the_lookahead_walks_the_gait_whose_step_ends_nearest_to_the_library() {
    let ball = BouncingBall::default();
    let (h, x0) = (1.0, vector![1.0, 0.0]);
    let v0 = take_off_speed(&ball, 0.0, h);
    let v5 = take_off_speed(&ball, 5.0, h);
    // gait 0 (u = 0) lands on its own orbit start; gait 1 (u = 5) has its
    // start nearest to x0 but lands far from it; gait 2 (u = 20 > g) never
    // lands within the prediction horizon
    let gaits = || vec![gait(0.0, v0), gait(5.0, 1.0), gait(20.0, 8.0)];
    let mut nearest = library(gaits()).per_step();
    assert_eq!(first_control(&mut nearest, &x0), 5.0, "the nearest orbit start is gait 1's");

    let mut la = LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap();
    assert_eq!(first_control(&mut la, &x0), 0.0, "the lookahead walks gait 0");
    let d = &la.decisions[0];
    assert_eq!((d.events, d.time_since_event, d.gait), (0, 0.0, Some(0)));
    assert!(d.scores[0] < 1e-12, "gait 0 lands on its own start: {}", d.scores[0]);
    // gait 1 lands at (0, v5): nearest start is gait 0's (0, v0)
    let expected = (v0 - v5).powi(2).min((1.0 - v5).powi(2)).min((8.0 - v5).powi(2));
    assert!((d.scores[1] - expected).abs() < 1e-6, "{} vs {expected}", d.scores[1]);
    assert_eq!(d.scores[2], f64::INFINITY, "no impact within the horizon");
}

#[test]
fn every_prediction_failing_leaves_the_librarys_own_choice() {
    let ball = BouncingBall::default();
    let x0 = vector![1.0, 0.0];
    let mut la = LookaheadLibrary::new(library(vec![gait(20.0, 0.1), gait(30.0, 5.0)]), ball, settings()).unwrap();
    assert_eq!(first_control(&mut la, &x0), 20.0, "the per-step nearest start (gait 0)");
    assert_eq!(la.decisions[0].gait, None);
    assert!(la.decisions[0].scores.iter().all(|s| *s == f64::INFINITY));
}

#[test]
fn a_one_gait_lookahead_is_the_single_gait_controller() {
    let ball = BouncingBall::default();
    let models = || {
        (0..20)
            .map(|k| LocalModel {
                x: vector![0.05 * k as f64, 3.0 - 0.4 * k as f64],
                u: vector![1.0 + 0.1 * k as f64],
                gain: SMatrix::from_row_slice(&[2.0, 0.5]),
                phase: 0.02 * k as f64,
                ..Default::default()
            })
            .collect::<Vec<_>>()
    };
    let sim = Simulator::new(&ball, settings()).unwrap();
    let x0 = vector![0.3, 1.0];
    let mut single = SampleHold::new(
        LocalModelController::with_options(models(), Metric::Euclidean, Selection::Nearest).unwrap(),
        0.02,
    );
    let a = sim.run(&mut single, &x0, 3.0, &[]);
    let mut la =
        LookaheadLibrary::new(library(vec![(0.02, models())]), ball, settings()).unwrap().redecide(Some(0.1)).unwrap();
    let b = sim.run(&mut la, &x0, 3.0, &[]);
    assert!(a.events.len() >= 3, "the test bounces: {}", a.events.len());
    assert_eq!(a.states, b.states);
    assert_eq!(a.controls, b.controls);
    assert!(la.decisions.len() > a.events.len(), "a decision at the start and at every event");
    assert!(la.decisions.iter().all(|d| d.gait.is_none_or(|g| g == 0)));
}

#[test]
fn it_decides_again_within_a_step_only_when_the_state_leaves_the_prediction() {
    let ball = BouncingBall::default();
    let x0 = vector![1.0, 0.0];
    let gaits = || vec![gait(0.0, take_off_speed(&ball, 0.0, 1.0)), gait(2.0, 2.0)];
    // predicted at the settings' 1 ms (k = 0) and at 50 ms (k = 10 steps per 0.5 s sample)
    for (plant_gravity, mid_step, k) in [
        (ball.gravity, false, 0),
        (ball.gravity + 1.0, true, 0),
        (ball.gravity, false, 10),
        (ball.gravity + 1.0, true, 10),
    ] {
        let plant = BouncingBall { gravity: plant_gravity, ..ball };
        let sim = Simulator::new(&plant, SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() })
            .unwrap();
        let mut la = LookaheadLibrary::new(library(gaits()), ball, settings())
            .unwrap()
            .redecide(Some(0.05))
            .unwrap()
            .steps_per_sample(k)
            .unwrap();
        let run = sim.run(&mut la, &x0, 2.0, &[]);
        assert!(run.events.len() >= 2);
        let within = la.decisions.iter().filter(|d| d.time_since_event > 0.0).count();
        assert_eq!(within > 0, mid_step, "gravity {plant_gravity}, k = {k}: {:?}", la.decisions);
        // one decision at the start and at every event, plus the mid-step ones
        assert_eq!(la.decisions.len(), run.events.len() + 1 + within);
    }
    assert!(LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().redecide(Some(0.0)).is_err());
    assert!(LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().switch_margin(0.5).is_err());
}

#[test]
fn a_step_check_rules_out_predictions_while_another_passes() {
    let ball = BouncingBall::default();
    let x0 = vector![1.0, 0.0];
    let v0 = take_off_speed(&ball, 0.0, 1.0);
    let gaits = || vec![gait(0.0, v0), gait(5.0, 1.0)];
    // gait 0 takes off at v0 = 3.54 m/s: the check admits slower take-offs only
    let slow: controller::StepCheck<2, 1, ()> = std::sync::Arc::new(|run| run.final_state[1] < 3.0);
    let mut la = LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().step_check(slow);
    assert_eq!(first_control(&mut la, &x0), 5.0);
    assert_eq!(la.decisions[0].gait, Some(1));
    assert_eq!(la.decisions[0].scores[0], f64::INFINITY);
    // a check nothing passes is ignored
    let none: controller::StepCheck<2, 1, ()> = std::sync::Arc::new(|_| false);
    let mut la = LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().step_check(none);
    assert_eq!(first_control(&mut la, &x0), 0.0);
}

#[test]
fn a_preferred_gait_is_walked_when_its_step_ends_near_enough_to_the_library() {
    let ball = BouncingBall::default();
    let x0 = vector![1.0, 0.0];
    let v0 = take_off_speed(&ball, 0.0, 1.0);
    let v5 = take_off_speed(&ball, 5.0, 1.0);
    let gaits = || vec![gait(0.0, v0), gait(5.0, 1.0)];
    // gait 1's step ends (v0 - v5)^2 = 1.13 (squared) from the library
    let score1 = (v0 - v5).powi(2);
    for (limit, walked) in [(0.5 * score1, 0.0), (2.0 * score1, 5.0)] {
        let mut la =
            LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().prefer(vec![1, 0], limit).unwrap();
        assert_eq!(first_control(&mut la, &x0), walked, "limit {limit}");
    }
    assert!(LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().prefer(vec![2], 1.0).is_err());
    assert!(LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().prefer(vec![0], -1.0).is_err());
}

#[test]
fn a_step_watch_stops_failing_predictions_and_leaves_the_decisions_alone() {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let ball = BouncingBall::default();
    let x0 = vector![1.0, 0.0];
    let v0 = take_off_speed(&ball, 0.0, 1.0);
    let gaits = || vec![gait(0.0, v0), gait(5.0, 1.0), gait(2.0, 2.0)];
    // the check: the ball never falls faster than `limit` in the step (it
    // lands at 4.43, 3.10 and 4.0 m/s under u = 0, 5, 2); the watch sees the
    // same at the newest sample, where a fast one has already failed
    for limit in [3.5, 1.0] {
        let check: controller::StepCheck<2, 1, ()> = Arc::new(move |run| run.states.iter().all(|x| x[1].abs() < limit));
        let stopped = Arc::new(AtomicUsize::new(0));
        let counter = stopped.clone();
        let watch: controller::StepCheck<2, 1, ()> = Arc::new(move |run| {
            let ok = run.states.last().is_none_or(|x| x[1].abs() < limit);
            if !ok {
                counter.fetch_add(1, Ordering::Relaxed);
            }
            ok
        });
        let mut plain = LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().step_check(check.clone());
        let mut watched =
            LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().step_check(check).step_watch(watch);
        assert_eq!(first_control(&mut plain, &x0), first_control(&mut watched, &x0), "limit {limit}");
        assert_eq!(plain.decisions, watched.decisions, "limit {limit}");
        // two steps fail at 3.5 (one passes), all three at 1.0 (then simulated again for their scores)
        assert_eq!(stopped.load(Ordering::Relaxed), if limit > 3.0 { 2 } else { 3 }, "limit {limit}");
    }
}

#[test]
fn predictions_at_steps_per_sample_of_the_grid_land_where_the_closed_form_does() {
    let ball = BouncingBall::default();
    let (h, x0) = (1.0, vector![1.0, 0.0]);
    let v0 = take_off_speed(&ball, 0.0, h);
    let v5 = take_off_speed(&ball, 5.0, h);
    let gaits = || vec![gait(0.0, v0), gait(5.0, 1.0)];
    // gait 1's control 5 leaves an acceleration g - 5
    let landing = (2.0 * h / (ball.gravity - 5.0)).sqrt();
    // gait 1 lands at (0, v5), nearest to gait 0's start (0, v0)
    let expected = (v0 - v5).powi(2).min((1.0 - v5).powi(2));
    // 0: the settings' 1 ms; 10 and 5: the 0.5 s grid step / k
    for (k, dt) in [(0, 1e-3), (10, DT / 10.0), (5, DT / 5.0)] {
        let la = LookaheadLibrary::new(library(gaits()), ball, settings())
            .unwrap()
            .redecide(Some(0.05))
            .unwrap()
            .steps_per_sample(k)
            .unwrap();
        let (score, passes, states) = la.predict(1, &x0, 0.0);
        assert!(passes);
        assert!((score - expected).abs() < 1e-9, "k = {k}: {score} vs {expected}");
        assert_eq!(
            states.len(),
            (landing / dt).ceil() as usize,
            "k = {k}: one recorded state per step before the impact"
        );
        assert!(la.predict(0, &x0, 0.0).0 < 1e-12, "k = {k}: gait 0 lands on its own start");
    }
    // 0.5 s (k = 1) is beyond the simulator's 0.1 s limit
    let refused = LookaheadLibrary::new(library(gaits()), ball, settings()).unwrap().steps_per_sample(1);
    assert!(refused.is_err_and(|e| e.to_string().contains("gait 0 at 1 steps per sample")));
}
