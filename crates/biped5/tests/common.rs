//! Shared fixtures: random states in the walking range and an AD-only twin.
#![allow(dead_code)]

use biped5::{Biped, WalkingProblem, WalkingTask};
use hybrid_core::{Problem, Rk4, Scalar, Task};
use nalgebra::SVector;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A random state near walking postures.
pub fn random_state(rng: &mut ChaCha8Rng) -> SVector<f64, 10> {
    let q = [
        rng.gen_range(-0.5..0.5),
        rng.gen_range(0.05..1.2),
        rng.gen_range(-0.6..0.6),
        rng.gen_range(-0.8..0.8),
        rng.gen_range(-1.2..-0.05),
    ];
    SVector::from_fn(|i, _| if i < 5 { q[i] } else { rng.gen_range(-2.0..2.0) })
}

/// A random torque.
pub fn random_control(rng: &mut ChaCha8Rng) -> SVector<f64, 5> {
    SVector::from_fn(|_, _| rng.gen_range(-80.0..80.0))
}

/// The walking task with only its generic methods: every derivative hook
/// takes the num-dual default, so it is an independent reference for the
/// analytic hooks.
pub struct AdWalking(pub WalkingTask);

impl Task<Biped, 10, 5> for AdWalking {
    fn running_cost<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, u: &SVector<S, 5>) -> S {
        self.0.running_cost(sys, x, u)
    }
    fn impact_cost<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>) -> S {
        self.0.impact_cost(sys, x)
    }
    fn discount_rate(&self) -> f64 {
        self.0.discount_rate()
    }
    fn num_cost_residuals(&self) -> usize {
        self.0.num_cost_residuals()
    }
    fn cost_residuals<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, u: &SVector<S, 5>, out: &mut [S]) {
        self.0.cost_residuals(sys, x, u, out)
    }
    fn num_path_constraints(&self) -> usize {
        self.0.num_path_constraints()
    }
    fn path_constraints<S: Scalar>(&self, sys: &Biped, x: &SVector<S, 10>, u: &SVector<S, 5>, out: &mut [S]) {
        self.0.path_constraints(sys, x, u, out)
    }
}

/// The problem `p` with its task's derivative hooks replaced by num-dual's.
pub fn ad_twin(p: &WalkingProblem) -> Problem<Biped, AdWalking> {
    Problem::new(p.system.clone(), AdWalking(p.task))
}

/// The largest deviation of the energy from its start along the unactuated
/// flow from `x0` by RK4 steps of `dt` over `duration`, and that energy.
pub fn energy_drift(robot: &Biped, x0: &SVector<f64, 10>, dt: f64, duration: f64) -> (f64, f64) {
    let rk4 = Rk4::new(1);
    let u = SVector::<f64, 5>::zeros();
    let e = |x: &SVector<f64, 10>| {
        let (k, p) = robot.energy(x);
        k + p
    };
    let e0 = e(x0);
    let mut x = *x0;
    let mut drift: f64 = 0.0;
    let steps = (duration / dt).round() as usize;
    for _ in 0..steps {
        x = rk4.step_state(robot, &x, &u, dt);
        drift = drift.max((e(&x) - e0).abs());
    }
    (drift, e0)
}

/// The kinematics right after the impact at `x`: the joint velocities
/// `qdot_plus` before relabelling, in the old step frame. World velocities
/// add the old stance foot's velocity `imp.old_stance_foot_vel`.
pub fn after_impact(robot: &Biped, x: &SVector<f64, 10>, imp: &biped5::Impact) -> biped5::Kinematics {
    let mut xe = *x;
    for i in 0..5 {
        xe[5 + i] = imp.qdot_plus[i];
    }
    robot.kinematics(&xe)
}
