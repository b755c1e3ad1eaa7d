//! Speed of closed-loop simulation (a 6 s run at dt = 1 ms with a
//! linear feedback policy), with the physical limits checked at every
//! sample (the default) and without. Run: `cargo bench -p sim --bench sim`.

use std::hint::black_box;

use biped5::Biped;
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{SMatrix, SVector};
use sim::{LinearFeedback, SimSettings, Simulator};

fn bench(c: &mut Criterion) {
    let robot = Biped::default();
    // a stiff PD around a flexed standing posture with gravity compensation:
    // a linear feedback that keeps the robot up for the whole run
    let q_ref = [-0.05, 0.3, -0.25, 0.0, 0.0];
    let x_ref = SVector::<f64, 10>::from_fn(|i, _| if i < 5 { q_ref[i] } else { 0.0 });
    let u_ref = robot.bias(&q_ref, &[0.0; 5]);
    let mut gain = SMatrix::<f64, 5, 10>::zeros();
    for i in 0..5 {
        gain[(i, i)] = 1000.0;
        gain[(i, 5 + i)] = 50.0;
    }
    // perturbed at every joint but the ankle, whose torque then keeps the centre of pressure on the foot
    let x0 = x_ref + SVector::from_fn(|i, _| if (1..5).contains(&i) { 0.02 } else { 0.0 });
    for (record, physical_limits) in [(true, true), (false, true), (false, false)] {
        let settings =
            SimSettings { max_time_without_event: f64::INFINITY, record, physical_limits, ..Default::default() };
        let sim = Simulator::new(&robot, settings).unwrap();
        let mut policy = LinearFeedback { x_ref, u_ref, gain };
        let run = sim.run(&mut policy, &x0, 6.0, &[]);
        assert!(run.outcome.survived(), "the fixture must stand for 6 s: {:?}", run.outcome);
        let name = match (record, physical_limits) {
            (true, _) => "6 s closed loop, linear feedback, recording",
            (false, true) => "6 s closed loop, linear feedback, no recording",
            (false, false) => "6 s closed loop, linear feedback, no recording, no physical limits (pinned foot)",
        };
        c.bench_function(name, |b| b.iter(|| black_box(sim.run(&mut policy, black_box(&x0), 6.0, &[]).final_state[0])));
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
