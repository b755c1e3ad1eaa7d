//! A periodic orbit of a hybrid system by the sparse SQP: the minimum-effort
//! periodic bounce of a ball with restitution 0.8 and a 0.8 s period. The
//! thrust `u` must replace the energy every impact loses.
//!
//! Run: `cargo run --release -p collocation --example bouncing_ball_orbit`.

use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{SqpSettings, solve};
use hybrid_core::HybridSystem;
use hybrid_core::systems::Ball;
use hybrid_core::systems::BallTask;
use hybrid_core::systems::BouncingBall;
use nalgebra::vector;

fn main() {
    let ball = Ball::new(
        BouncingBall { restitution: 0.8, ..Default::default() },
        BallTask { discount: 0.0, ..Default::default() },
    );
    let (n, period) = (20, 0.8);
    // N intervals, 2 RK4 substeps each, the period fixed to 0.8 s
    let settings = TranscriptionSettings::<2, 1>::single_phase(n, 2, (period, period));
    let mut tr = Transcription::new(&ball, settings).expect("valid settings");

    // a guess: the uncontrolled parabola
    let v0 = 0.5 * ball.system.gravity * period;
    let guess = PeriodicTrajectory {
        phases: vec![Phase {
            states: (0..=n)
                .map(|k| {
                    let t = k as f64 * period / n as f64;
                    vector![(v0 * t - 0.5 * ball.system.gravity * t * t).max(0.0), v0 - ball.system.gravity * t]
                })
                .collect(),
            controls: vec![vector![0.0]; n],
            duration: period,
        }],
    };
    let w0 = tr.pack(&guess).expect("the guess has the transcription's shape");

    println!("{:>4} {:>12} {:>10} {:>10}", "iter", "cost", "violation", "stationar.");
    let sol = solve(&mut tr, &w0, &SqpSettings::default(), &mut |r| {
        println!("{:>4} {:>12.6} {:>10.1e} {:>10.1e}", r.iteration, r.objective, r.violation, r.stationarity);
        true // false would stop the solver
    })
    .expect("valid settings");
    println!("{} after {} iterations, J = {:.6}", sol.status.describe(), sol.iterations, sol.objective);

    let t = tr.unpack(&sol.w);
    let ph = &t.phases[0];
    let (x0, xn) = (ph.states[0], ph.states[n]);
    println!("lift-off velocity {:.4} m/s, touchdown velocity {:.4} m/s", x0[1], xn[1]);
    println!("|H(x_N) - x_0| = {:.1e} (periodic through the impact)", (ball.reset(&xn) - x0).amax());
    let thrust: Vec<String> = ph.controls.iter().map(|u| format!("{:.2}", u[0])).collect();
    println!("thrust profile [m/s^2]: {}", thrust.join(" "));
}
