//! A second walker through the whole library: the compass gait (two rigid
//! legs, a hip mass, an ankle and a hip torque) goes model, periodic gait by
//! collocation, discounted DDP through the impact, the state-only
//! phase-interpolated controller of DDP's local models, and a simulated push.
//! Nothing here depends on the five-link biped.
//!
//! Run: `cargo run --release -p experiments --example compass_gait`.

use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{SqpSettings, SqpStatus};
use controller::PhaseInterpolated;
use ddp::{DdpSettings, DdpStatus, PeriodicProblem, solve_periodic};
use hybrid_core::numdiff::{CheckPoint, check_system};
use hybrid_core::{HybridSystem, Problem, Rk4, Scalar, SimulationModel, Task};
use nalgebra::{SVector, Vector2, vector};
use sim::{Push, SimSettings, Simulator};

/// x = (q1, q2, qdot1, qdot2): the stance and the swing leg's angles from the
/// vertical (forward positive; the hip is at l (sin q1, cos q1) from the
/// stance foot, the swing foot at l (sin q2, -cos q2) from the hip); u =
/// (ankle, hip) torques.
struct CompassGait {
    hip_mass: f64,
    leg_mass: f64,
    /// Foot to leg mass, and leg mass to hip [m].
    a: f64,
    b: f64,
}

/// The task posed on the walker: walk at `speed` [m/s] with little torque.
struct Walk {
    speed: f64,
}

impl CompassGait {
    fn l(&self) -> f64 {
        self.a + self.b
    }

    /// `M(q)` and `h(q, qdot)` of `M qddot + h = B u` (Lagrange, point masses).
    fn dynamics<S: Scalar>(&self, x: &SVector<S, 4>) -> ([[S; 2]; 2], [S; 2]) {
        let (m, mh, a, b, l, g) = (self.leg_mass, self.hip_mass, self.a, self.b, self.l(), 9.81);
        let (c12, s12) = ((x[0] + x[1]).cos(), (x[0] + x[1]).sin());
        let m11 = S::from(mh * l * l + m * a * a + m * l * l);
        let m12 = c12 * (m * l * b);
        let s = s12 * (m * l * b);
        let h1 = -(s * x[3] * x[3]) - x[0].sin() * (g * (mh * l + m * a + m * l));
        let h2 = -(s * x[2] * x[2]) + x[1].sin() * (g * m * b);
        ([[m11, m12], [m12, S::from(m * b * b)]], [h1, h2])
    }

    /// Positions and velocities of the hip, the stance leg's mass, the
    /// swing leg's mass and the swing foot, from the stance foot.
    fn points<S: Scalar>(&self, q: [S; 2], v: [S; 2]) -> [([S; 2], [S; 2]); 4] {
        let (a, b, l) = (self.a, self.b, self.l());
        let (s1, c1, s2, c2) = (q[0].sin(), q[0].cos(), q[1].sin(), q[1].cos());
        let hip = ([s1 * l, c1 * l], [c1 * v[0] * l, -(s1 * v[0]) * l]);
        let stance = ([s1 * a, c1 * a], [c1 * v[0] * a, -(s1 * v[0]) * a]);
        let at =
            |d: f64| ([hip.0[0] + s2 * d, hip.0[1] - c2 * d], [hip.1[0] + c2 * v[1] * d, hip.1[1] + s2 * v[1] * d]);
        [hip, stance, at(b), at(l)]
    }

    /// The two momenta an impact conserves, linear in the velocities: the
    /// whole robot's angular momentum about the new stance foot, and that of
    /// the leg that leaves the ground about the hip. `before`: in the
    /// pre-impact coordinates (the new stance foot is the swing foot);
    /// otherwise in the post-impact ones (it is the origin).
    fn momenta<S: Scalar>(&self, q: [S; 2], v: [S; 2], before: bool) -> [S; 2] {
        let cross = |r: [S; 2], p: [S; 2], w: [S; 2]| (r[0] - p[0]) * w[1] - (r[1] - p[1]) * w[0];
        let [hip, stance, swing, foot] = self.points(q, v);
        let pivot = if before { foot.0 } else { [S::zero(), S::zero()] };
        let whole = cross(hip.0, pivot, hip.1) * self.hip_mass
            + (cross(stance.0, pivot, stance.1) + cross(swing.0, pivot, swing.1)) * self.leg_mass;
        let leaving = if before { stance } else { swing };
        [whole, cross(leaving.0, hip.0, leaving.1) * self.leg_mass]
    }
}

impl HybridSystem<4, 2> for CompassGait {
    fn flow<S: Scalar>(&self, x: &SVector<S, 4>, u: &SVector<S, 2>) -> SVector<S, 4> {
        let ([[m11, m12], [_, m22]], [h1, h2]) = self.dynamics(x);
        let (r1, r2) = (u[1] - u[0] - h1, u[1] - h2);
        let det = m11 * m22 - m12 * m12;
        vector![x[2], x[3], (r1 * m22 - r2 * m12) / det, (r2 * m11 - r1 * m12) / det]
    }
    /// The swing foot's height.
    fn guard<S: Scalar>(&self, x: &SVector<S, 4>) -> S {
        (x[0].cos() - x[1].cos()) * self.l()
    }
    fn guard_enabled(&self, x: &SVector<f64, 4>) -> bool {
        x[0].sin() + x[1].sin() > 0.0
    }
    /// Both momenta of [`CompassGait::momenta`] are conserved through the
    /// impact (the impulse acts at the new stance foot; the old stance foot
    /// leaves freely); the legs swap.
    fn reset<S: Scalar>(&self, x: &SVector<S, 4>) -> SVector<S, 4> {
        let (qm, qp) = ([x[0], x[1]], [-x[1], -x[0]]);
        let before = self.momenta(qm, [x[2], x[3]], true);
        let (z, o) = (S::zero(), S::one());
        let (c1, c2) = (self.momenta(qp, [o, z], false), self.momenta(qp, [z, o], false));
        let det = c1[0] * c2[1] - c2[0] * c1[1];
        let v1 = (before[0] * c2[1] - c2[0] * before[1]) / det;
        let v2 = (c1[0] * before[1] - before[0] * c1[1]) / det;
        vector![qp[0], qp[1], v1, v2]
    }
}

impl Task<CompassGait, 4, 2> for Walk {
    fn running_cost<S: Scalar>(&self, walker: &CompassGait, x: &SVector<S, 4>, u: &SVector<S, 2>) -> S {
        let hip_speed = x[0].cos() * x[2] * walker.l() - self.speed;
        (u[0] * u[0] + u[1] * u[1]) * 1e-2 + hip_speed * hip_speed * 10.0
    }
    fn discount_rate(&self) -> f64 {
        0.5
    }
    /// Interior nodes: the swing leg ahead of the stance leg (`q1 - q2 <= 0`),
    /// so that the foot is above the ground whenever it is ahead.
    fn num_node_constraints(&self) -> usize {
        1
    }
    fn node_constraints<S: Scalar>(&self, _: &CompassGait, x: &SVector<S, 4>, out: &mut [S]) {
        out[0] = x[0] - x[1];
    }
    /// At the impact the foot is ahead and moving down.
    fn num_impact_constraints(&self) -> usize {
        2
    }
    fn impact_constraints<S: Scalar>(&self, walker: &CompassGait, x: &SVector<S, 4>, out: &mut [S]) {
        out[0] = -(x[0].sin() + x[1].sin());
        out[1] = (x[1].sin() * x[3] - x[0].sin() * x[2]) * walker.l();
    }
}

impl SimulationModel<4, 2> for CompassGait {
    /// A force on the hip \[N\], horizontal and vertical.
    type Force = Vector2<f64>;
    /// The stance foot's world position \[m\].
    type Frame = [f64; 2];

    /// A force on the hip enters as `J_hip^T F`.
    fn forced_flow(&self, x: &SVector<f64, 4>, u: &SVector<f64, 2>, force: &Vector2<f64>) -> SVector<f64, 4> {
        // the generalised force on q1 acts like an ankle torque of the opposite sign
        let q1 = self.l() * (x[0].cos() * force[0] - x[0].sin() * force[1]);
        self.flow(x, &vector![u[0] - q1, u[1]])
    }
    /// The step frame moves to the new stance foot.
    fn next_frame(&self, frame: &[f64; 2], x: &SVector<f64, 4>) -> [f64; 2] {
        let foot = self.points([x[0], x[1]], [0.0, 0.0])[3].0;
        [frame[0] + foot[0], frame[1] + foot[1]]
    }
    fn failure(&self, x: &SVector<f64, 4>) -> Option<&'static str> {
        (x[0].cos() < 0.7).then_some("the hip fell below 70% of the leg length")
    }
}

fn main() {
    let robot = Problem::new(CompassGait { hip_mass: 10.0, leg_mass: 5.0, a: 0.5, b: 0.5 }, Walk { speed: 0.6 });
    // the exact derivatives (num-dual, from the model above) against finite differences
    let at = CheckPoint {
        x: vector![0.2, -0.1, 0.7, 1.3],
        u: vector![3.0, -2.0],
        dt: 0.01,
        flow_weights: vector![0.3, -0.7, 1.1, 0.4],
        cost_weight: 0.8,
        path_weights: vec![],
    };
    check_system(&robot, &Rk4::new(4), &at).assert_ok(1e-6);
    let (n, alpha, period) = (20, 0.25, 0.8);
    // stage 1: the periodic gait, from a guess whose swing leg passes the stance leg
    let mut settings = TranscriptionSettings::<4, 2>::single_phase(n, 4, (0.3, 1.5));
    settings.state_lower = vector![-1.0, -1.0, -10.0, -10.0];
    settings.state_upper = vector![1.0, 1.0, 10.0, 10.0];
    settings.control_lower = vector![-50.0, -50.0];
    settings.control_upper = vector![50.0, 50.0];
    let mut tr = Transcription::new(&robot, settings).expect("valid settings");
    let node = |k: usize| {
        let s = k as f64 / n as f64;
        let pi = std::f64::consts::PI;
        vector![
            alpha * (2.0 * s - 1.0),
            -alpha * (pi * s).cos(),
            2.0 * alpha / period,
            alpha * pi * (pi * s).sin() / period
        ]
    };
    let phase = Phase { states: (0..=n).map(node).collect(), controls: vec![vector![0.0, 0.0]; n], duration: period };
    let guess = PeriodicTrajectory { phases: vec![phase] };
    let w0 = tr.pack(&guess).expect("the guess has the transcription's shape");
    let sqp = collocation::solve(&mut tr, &w0, &SqpSettings::default(), &mut |_| true).expect("valid settings");
    let gait = tr.unpack(&sqp.w);
    let ph = &gait.phases[0];
    println!(
        "stage 1: {} after {} iterations: T = {:.3} s, step {:.3} m, J = {:.4}",
        sqp.status,
        sqp.iterations,
        ph.duration,
        2.0 * robot.system.l() * ph.states[n][0].sin(),
        sqp.objective
    );
    assert!(matches!(sqp.status, SqpStatus::Converged | SqpStatus::Acceptable), "{}", sqp.status.describe());

    // stage 2: discounted DDP on 100 grid points from the gait
    let (states, controls, dt) = gait.resample(&robot, 100, 4).expect("100 is a multiple of 20");
    let problem = PeriodicProblem {
        dt,
        states,
        controls,
        state_lower: vector![-1.0, -1.0, -10.0, -10.0],
        state_upper: vector![1.0, 1.0, 10.0, 10.0],
        control_lower: vector![-50.0, -50.0],
        control_upper: vector![50.0, 50.0],
    };
    let refined = solve_periodic(&robot, &problem, &DdpSettings::default(), &mut |_| true).expect("valid problem");
    let value = refined.final_record.map_or(f64::NAN, |r| r.value);
    println!("stage 2: DDP {} after {} iterations, V(x0) = {value:.4}", refined.status, refined.iterations);
    assert_eq!(refined.status, DdpStatus::Converged);

    // stage 3: the state-only controller, its phase the hip's position ahead of the stance foot
    let l = robot.system.l();
    let phase = std::sync::Arc::new(move |x: &SVector<f64, 4>| l * x[0].sin());
    let x_end = *refined.states.last().expect("N + 1 states");
    let mut policy =
        PhaseInterpolated::new(refined.models.clone(), phase).and_then(|c| c.ending_at(x_end)).expect("valid models");
    let sim = Simulator::new(&robot.system, SimSettings::default()).expect("valid settings");
    for impulse in [0.0, 10.0, -10.0, 20.0, -20.0, 40.0, -40.0] {
        let run =
            sim.run(&mut policy, &refined.states[0], 8.0, &[Push::impulse(3.0, 0.01, Vector2::new(impulse, 0.0))]);
        let walked = run.events.last().map_or(0.0, |e| e.frame[0]);
        println!(
            "push {impulse:+.1} N s at 3 s: {} after {:.2} s, {} steps, {walked:.2} m",
            if run.outcome.survived() { "walking" } else { "fell" },
            run.final_time,
            run.events.len()
        );
        assert!(impulse.abs() > 10.0 || run.outcome.survived(), "it takes 10 N s either way: {:?}", run.outcome);
    }
}
