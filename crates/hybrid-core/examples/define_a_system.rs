//! Five minutes with hybrid-core: define your own hybrid system once, generic
//! over the scalar, and get exact derivatives of its RK4 discretisation,
//! checked against finite differences.
//!
//! The system is a "rimless wheel"-like pendulum: it swings about its pivot
//! under a torque until its angle reaches `alpha`, where the next spoke hits
//! the ground: the angle jumps to `-alpha` and the angular velocity loses a
//! factor `cos(2 alpha)` (conservation of angular momentum about the new
//! contact).
//!
//! Run: `cargo run --release -p hybrid-core --example define_a_system`.

use hybrid_core::numdiff::{CheckPoint, check_system};
use hybrid_core::{HybridSystem, OptimalControlProblem, Rk4, Scalar};
use nalgebra::{SVector, vector};

struct RimlessWheel {
    /// Half the angle between spokes \[rad\].
    alpha: f64,
    /// g / l [1/s^2].
    g_over_l: f64,
}

impl HybridSystem<2, 1> for RimlessWheel {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        vector![x[1], x[0].sin() * self.g_over_l + u[0]]
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        -x[0] + self.alpha
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        vector![x[0] - 2.0 * self.alpha, x[1] * (2.0 * self.alpha).cos()]
    }
}

impl OptimalControlProblem<2, 1> for RimlessWheel {
    // theta measured from the vertical; gravity tips it forward

    // positive until the angle reaches alpha

    fn running_cost<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> S {
        u[0] * u[0] + (x[1] - 1.0).powi(2) * 0.1
    }
    fn discount_rate(&self) -> f64 {
        0.5
    }
}

fn main() {
    let wheel = RimlessWheel { alpha: 0.3, g_over_l: 9.81 };
    let rk4 = Rk4::new(2);
    let (x, u, dt) = (vector![0.1, 0.8], vector![0.2], 0.01);

    // one step and its exact first derivatives (num-dual behind the defaults)
    let mut d = rk4.create_data::<2, 1>();
    rk4.linearize(&wheel, &x, &u, dt, &mut d);
    println!("x_next = {:.6?}", d.x_next.as_slice());
    println!("F_x = {:.6}", d.fx);
    println!("F_u = {:.6?}, one-step cost l = {:.6e}", d.fu.as_slice(), d.cost);

    // every derivative hook against central finite differences
    let at = CheckPoint { x, u, dt, flow_weights: vector![0.7, -0.4], cost_weight: 1.0, path_weights: vec![] };
    let report = check_system(&wheel, &rk4, &at);
    for c in &report.checks {
        println!("  {:<40} relative error {:.1e}", c.name, c.error);
    }
    report.assert_ok(1e-5);
    println!("all {} derivative checks agree with finite differences", report.checks.len());
}
