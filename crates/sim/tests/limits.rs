//! Physical limits that end a run, and models that depend on where their
//! frame is, against closed-form free fall.

use hybrid_core::systems::BouncingBall;
use hybrid_core::{HybridSystem, LimitViolation, Scalar, SimulationModel};
use nalgebra::{SVector, vector};
use sim::{Outcome, SimSettings, Simulator, Until, ZeroControl};

/// A bouncing ball whose "actuator" cannot move faster than `speed_limit`
/// (a limit with `grace`), on a floor that sinks by `drop` at every bounce
/// (its frame counts the bounces).
#[derive(Debug, Clone, Copy)]
struct LimitedBall {
    ball: BouncingBall,
    speed_limit: f64,
    grace: f64,
    drop: f64,
    floor: f64,
}

impl LimitedBall {
    fn new(speed_limit: f64, grace: f64, drop: f64) -> Self {
        Self { ball: BouncingBall { gravity: 9.81, restitution: 1.0 }, speed_limit, grace, drop, floor: 0.0 }
    }
}

impl HybridSystem<2, 1> for LimitedBall {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        self.ball.flow(x, u)
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0] - self.floor
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        self.ball.reset(x)
    }
}

impl SimulationModel<2, 1> for LimitedBall {
    type Force = hybrid_core::NoForce;
    /// Bounces so far.
    type Frame = u32;

    fn next_frame(&self, frame: &u32, _x_minus: &SVector<f64, 2>) -> u32 {
        frame + 1
    }

    fn limit_groups(&self) -> &'static [&'static str] {
        &["speed"]
    }

    fn limit_violation(
        &self,
        _group: usize,
        x: &SVector<f64, 2>,
        _u: &SVector<f64, 1>,
        _: &Self::Force,
    ) -> Option<LimitViolation> {
        (x[1].abs() > self.speed_limit).then_some(LimitViolation {
            limit: "ball faster than its limit",
            quantity: "|v|",
            value: x[1].abs(),
            bound: self.speed_limit,
            unit: "m/s",
            grace: self.grace,
        })
    }

    fn in_frame(&self, frame: &u32) -> Option<Self> {
        (self.drop != 0.0).then_some(Self { floor: -self.drop * *frame as f64, ..*self })
    }
}

fn settings() -> SimSettings {
    SimSettings { max_time_without_event: f64::INFINITY, ..Default::default() }
}

/// The first 1 ms sample after `t`.
fn sample_after(t: f64) -> f64 {
    (t / 1e-3).floor() * 1e-3 + 1e-3
}

#[test]
fn a_speed_beyond_the_limit_ends_the_run_at_the_first_sample_past_its_grace() {
    let g = 9.81;
    // dropped from 2 m: |v| = g t passes 3 m/s at t = 3 / g, before the floor
    for grace in [0.0, 0.02, 0.1] {
        let ball = LimitedBall::new(3.0, grace, 0.0);
        let run = Simulator::new(&ball, settings()).unwrap().run(&mut ZeroControl, &vector![2.0, 0.0], 1.0, &[]);
        let first = sample_after(3.0 / g);
        let Outcome::Violated { time, since, violation } = run.outcome.clone() else { panic!("{:?}", run.outcome) };
        assert!((since - first).abs() < 1e-9, "grace {grace}: began at {since}, expected {first}");
        // the first sample more than the grace after it (or the first, with none)
        let end = if grace == 0.0 { first } else { first + grace + 1e-3 };
        assert!((time - end).abs() < 1e-6, "grace {grace}: ended at {time}, expected {end}");
        assert_eq!(violation.limit, "ball faster than its limit");
        assert!((violation.value - g * time).abs() < 1e-9 && violation.bound == 3.0);
        assert!(!run.outcome.survived());
        let reason = run.outcome.reason().unwrap();
        assert!(reason.contains("ball faster than its limit") && reason.contains("|v|"), "{reason}");
        assert_eq!(run.outcome.violation(), Some(&violation));
    }
}

#[test]
fn a_violation_shorter_than_its_grace_survives_and_the_limits_can_be_turned_off() {
    // dropped from 0.5 m the ball reaches sqrt(2 g 0.5) = 3.13 m/s at the floor: above 3 m/s for
    // 2 (3.13 - 3) / g = 27 ms around each bounce
    let over = 2.0 * ((2.0 * 9.81 * 0.5f64).sqrt() - 3.0) / 9.81;
    assert!((0.02..0.03).contains(&over));
    let x0 = vector![0.5, 0.0];
    let ball = LimitedBall::new(3.0, 0.04, 0.0);
    let run = Simulator::new(&ball, settings()).unwrap().run(&mut ZeroControl, &x0, 2.0, &[]);
    assert_eq!(run.outcome, Outcome::Completed);
    assert!(run.events.len() >= 3);
    let short = LimitedBall::new(3.0, 0.01, 0.0);
    let run = Simulator::new(&short, settings()).unwrap().run(&mut ZeroControl, &x0, 2.0, &[]);
    assert!(matches!(run.outcome, Outcome::Violated { .. }), "{:?}", run.outcome);
    let off = SimSettings { physical_limits: false, ..settings() };
    let run = Simulator::new(&short, off).unwrap().run(&mut ZeroControl, &x0, 2.0, &[]);
    assert_eq!(run.outcome, Outcome::Completed);
}

#[test]
fn a_run_resumed_from_a_checkpoint_inside_a_violation_ends_where_the_plain_run_does() {
    let ball = LimitedBall::new(3.0, 0.05, 0.0);
    let sim = Simulator::new(&ball, settings()).unwrap();
    let start = sim::Start { state: vector![2.0, 0.0], time_since_event: 0.0 };
    let plain = sim.run_from(&mut ZeroControl, start, Until::time(1.0), &[]);
    // the violation begins at 0.306 s: checkpoint inside it
    let sim::Reached::Checkpoint(c) = sim.checkpoint(&mut ZeroControl, start, 0.33) else { panic!("ended early") };
    let resumed = sim.resume(&mut ZeroControl, c, Until::time(1.0), &[]).unwrap();
    assert_eq!(resumed.outcome, plain.outcome);
    assert_eq!(resumed.final_time, plain.final_time);
}

#[test]
fn a_model_that_depends_on_its_frame_is_simulated_in_the_frame_of_each_event() {
    let (g, drop) = (9.81, 0.3);
    // an elastic ball dropped from 1 m onto a floor that sinks by 0.3 m at every bounce
    let ball = LimitedBall::new(f64::INFINITY, 0.0, drop);
    let run = Simulator::new(&ball, settings()).unwrap().run(&mut ZeroControl, &vector![1.0, 0.0], 5.0, &[]);
    // free fall: from height y with velocity v to the floor at f after t, y + v t - g t^2 / 2 = f
    let mut expected = Vec::new();
    let (mut t, mut y, mut v, mut floor) = (0.0f64, 1.0f64, 0.0f64, 0.0f64);
    while expected.len() < 4 {
        let dt = (v + (v * v + 2.0 * g * (y - floor)).sqrt()) / g;
        t += dt;
        expected.push(t);
        v = -(v - g * dt);
        y = floor;
        floor -= drop;
    }
    assert!(run.events.len() >= 4, "{} events", run.events.len());
    for (k, (e, t)) in run.events.iter().zip(&expected).enumerate() {
        assert!((e.time - t).abs() < 1e-8, "bounce {k} at {} expected {t}", e.time);
        assert_eq!(e.frame, k as u32 + 1);
    }
    // the same ball on a fixed floor bounces at the fixed-floor times
    let fixed = LimitedBall::new(f64::INFINITY, 0.0, 0.0);
    let run = Simulator::new(&fixed, settings()).unwrap().run(&mut ZeroControl, &vector![1.0, 0.0], 3.0, &[]);
    let t1 = (2.0 / g).sqrt();
    assert!((run.events[1].time - 3.0 * t1).abs() < 1e-8);
}

/// A stiff PD servo holding the biped at the posture `q_ref`, the stance
/// ankle too unless `free_ankle` (then its torque is zero and the centre of
/// pressure stays at the ankle).
struct Hold {
    q_ref: [f64; 5],
    free_ankle: bool,
}

impl sim::Policy<10, 5> for Hold {
    fn control(&mut self, _t: f64, x: &SVector<f64, 10>, _ctx: &sim::PolicyContext) -> SVector<f64, 5> {
        SVector::from_fn(|i, _| {
            if i == 0 && self.free_ankle { 0.0 } else { 2000.0 * (self.q_ref[i] - x[i]) - 100.0 * x[5 + i] }
        })
    }
}

/// Standing on a slightly flexed stance knee, the swing foot lifted and behind.
const STANCE: [f64; 5] = [0.0, 0.05, -0.05, -0.2, -0.6];

fn standing() -> SVector<f64, 10> {
    SVector::from_fn(|i, _| if i < 5 { STANCE[i] } else { 0.0 })
}

fn pulled(duration: f64, physical_limits: bool) -> sim::Run<10, 5, [f64; 2]> {
    let robot = biped5::Biped::default();
    let weight = robot.params.total_mass() * robot.params.gravity;
    // an upward pull on the hip of twice the robot's weight: the pinned foot must hold it down
    let pull = sim::Push { start: 0.1, duration, force: biped5::HipForce::new(0.0, 2.0 * weight) };
    let settings = SimSettings { physical_limits, ..SimSettings::default() };
    Simulator::new(&robot, settings).unwrap().run(
        &mut Hold { q_ref: STANCE, free_ankle: false },
        &standing(),
        0.4,
        &[pull],
    )
}

#[test]
fn a_pull_on_the_ground_longer_than_the_grace_fails_naming_it_and_a_shorter_one_survives() {
    let grace = biped5::MechanicalLimits::default().grace;
    // the pinned foot pulls on the ground while the robot is pulled up (the record says so)
    let pinned = pulled(0.04, false);
    assert_eq!(pinned.outcome, Outcome::Completed, "the pinned foot holds it");
    let fnorm = pinned.output("f_normal").unwrap();
    let during: Vec<f64> =
        pinned.times.iter().zip(&fnorm).filter(|(t, _)| (0.1..0.14).contains(*t)).map(|(_, f)| *f).collect();
    assert!(during.len() >= 39 && during.iter().all(|f| *f < 0.0), "{during:?}");
    assert!(pinned.times.iter().zip(&fnorm).all(|(t, f)| (0.1..0.14).contains(t) || *f > 0.0));
    // half the grace: it survives
    assert_eq!(pulled(0.5 * grace, true).outcome, Outcome::Completed);
    // twice the grace: the first sample more than the grace after the first pulling one
    let run = pulled(2.0 * grace, true);
    let Outcome::Violated { time, since, violation } = run.outcome.clone() else { panic!("{:?}", run.outcome) };
    assert!((since - 0.1).abs() < 1e-9, "began at {since}");
    assert!((time - (0.1 + grace + 1e-3)).abs() < 1e-9, "ended at {time}");
    assert_eq!(violation.limit, "stance foot pulling on the ground");
    assert!(violation.value > 0.0 && violation.bound == 0.0 && violation.unit == "N");
    assert!(run.outcome.reason().unwrap().contains("stance foot pulling on the ground"));
}

#[test]
fn a_knee_bent_backwards_beyond_its_stop_ends_the_run_at_once_with_that_reason() {
    let robot = biped5::Biped::default();
    let stop = robot.limits.knee_hyperextension;
    // the servo drives the stance knee backwards to -0.3 rad
    let mut q_ref = STANCE;
    q_ref[1] = -0.3;
    let run = |physical_limits| {
        let settings = SimSettings { physical_limits, ..SimSettings::default() };
        Simulator::new(&robot, settings).unwrap().run(&mut Hold { q_ref, free_ankle: true }, &standing(), 0.3, &[])
    };
    let free = run(false);
    let first = free.times.iter().zip(&free.states).find(|(_, x)| -x[1] > stop).map(|(t, _)| *t);
    let first = first.expect("the knee bends back beyond its stop without limits");
    let limited = run(true);
    let Outcome::Violated { time, since, violation } = limited.outcome.clone() else { panic!("{:?}", limited.outcome) };
    assert_eq!((time, since), (first, first), "{violation}");
    assert_eq!(violation.limit, "stance knee bent backwards");
    assert_eq!(violation.grace, 0.0);
    assert!(violation.value > stop && violation.bound == stop);
    assert!(limited.outcome.reason().unwrap().contains("stance knee bent backwards"));
}

/// A falling ball whose speed crosses two bands of 15 ms each, one after
/// the other: `|v|` in [3, 3 + 0.015 g] and in (3 + 0.015 g, 3 + 0.030 g],
/// each broken limit with a grace of 20 ms, in two groups or in one.
struct Bands {
    ball: BouncingBall,
    groups: usize,
}

impl HybridSystem<2, 1> for Bands {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        self.ball.flow(x, u)
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0]
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        self.ball.reset(x)
    }
}

impl SimulationModel<2, 1> for Bands {
    type Force = hybrid_core::NoForce;
    type Frame = ();
    fn limit_groups(&self) -> &'static [&'static str] {
        if self.groups == 2 { &["first band", "second band"] } else { &["both bands"] }
    }
    fn limit_violation(
        &self,
        group: usize,
        x: &SVector<f64, 2>,
        _: &SVector<f64, 1>,
        _: &Self::Force,
    ) -> Option<LimitViolation> {
        let edge = 3.0 + 0.015 * self.ball.gravity;
        let v = x[1].abs();
        let band = if (3.0..=edge).contains(&v) {
            Some(0)
        } else if v > edge && v <= 3.0 + 0.030 * self.ball.gravity {
            Some(1)
        } else {
            None
        };
        let mine = band.filter(|b| self.groups == 1 || *b == group)?;
        Some(LimitViolation {
            limit: ["first band", "second band"][mine],
            quantity: "|v|",
            value: v,
            bound: 3.0,
            unit: "m/s",
            grace: 0.02,
        })
    }
}

#[test]
fn violations_of_two_groups_last_each_on_its_own() {
    let ball = BouncingBall { gravity: 9.81, restitution: 1.0 };
    let run = |groups| {
        let model = Bands { ball, groups };
        Simulator::new(&model, settings()).unwrap().run(&mut ZeroControl, &vector![2.0, 0.0], 0.5, &[]).outcome
    };
    // each band lasts 15 ms: in two groups neither lasts longer than the grace
    assert_eq!(run(2), Outcome::Completed);
    // in one group the 30 ms count as one violation
    let Outcome::Violated { time, since, violation } = run(1) else { panic!("{:?}", run(1)) };
    assert!((since - sample_after(3.0 / 9.81)).abs() < 1e-9, "{since}");
    assert!((time - since - 0.021).abs() < 1e-9, "{time}");
    assert_eq!(violation.limit, "second band");
}
