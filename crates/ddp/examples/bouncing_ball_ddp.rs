//! Discounted periodic DDP through an impact, on a bouncing ball: start from
//! the uncontrolled bounce (not periodic: the impact loses energy), let DDP
//! find the discounted-optimal periodic thrust, and read off the local linear
//! models `u = u_bar - K (x - x_bar)` (eq. 29) and the closed-loop Floquet
//! multipliers of the Poincare map on the impact section.
//!
//! Run: `cargo run --release -p ddp --example bouncing_ball_ddp`.

use ddp::{DdpSettings, PeriodicProblem, floquet_multipliers, solve_periodic};
use hybrid_core::Rk4;
use hybrid_core::systems::Ball;
use hybrid_core::systems::BallTask;
use hybrid_core::systems::BouncingBall;
use nalgebra::{SVector, vector};

fn main() {
    let ball = Ball::new(
        BouncingBall { restitution: 0.8, ..Default::default() },
        BallTask { discount: 0.5, ..Default::default() },
    );
    let (n, period) = (80, 0.8);
    let dt = period / n as f64;
    // the start: thrust that makes the free flight last the period, which is
    // periodic only in the flight phase; DDP restores periodicity through the impact
    let v0 = 0.5 * ball.system.gravity * period;
    let rk4 = Rk4::new(1);
    let mut states = vec![vector![0.0, v0]];
    let controls = vec![vector![0.0]; n];
    for k in 0..n {
        let x = rk4.step_state(&ball, &states[k], &controls[k], dt);
        states.push(x);
    }
    let problem = PeriodicProblem {
        dt,
        states,
        controls,
        state_lower: SVector::repeat(f64::NEG_INFINITY),
        state_upper: SVector::repeat(f64::INFINITY),
        control_lower: vector![-20.0],
        control_upper: vector![20.0],
    };
    println!("{:>4} {:>12} {:>10} {:>10}", "iter", "V(x0)", "period.", "violation");
    let sol = solve_periodic(&ball, &problem, &DdpSettings::default(), &mut |it| {
        println!("{:>4} {:>12.6} {:>10.1e} {:>10.1e}", it.iteration, it.value, it.periodicity, it.violation);
        true
    })
    .expect("valid problem and settings");
    println!("{:?} after {} iterations in {:.3} s", sol.status, sol.iterations, sol.seconds);
    if let Some(note) = &sol.phase_note {
        println!("note: {note}");
    }
    for k in [0, n / 4, n / 2, 3 * n / 4, n - 1] {
        let m = &sol.models[k];
        println!(
            "model {k:>2}: x = ({:+.3}, {:+.3}), u = {:+.3}, K = ({:+.2}, {:+.2})",
            m.x[0],
            m.x[1],
            m.u[0],
            m.gain[(0, 0)],
            m.gain[(0, 1)]
        );
    }
    let f = floquet_multipliers(&ball, &sol.models, &sol.states[n], dt);
    let moduli: Vec<String> = f.iter().map(|c| format!("{:.4}", c.norm())).collect();
    println!("closed-loop Floquet multipliers |lambda|: {}", moduli.join(", "));
}
