use biped5::{Biped, GaitBounds};
use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{SqpSettings, solve};
use ddp::{DdpSettings, PeriodicProblem, solve_periodic};
use hybrid_core::Rk4;
use nalgebra::SVector;

fn main() {
    let speed: f64 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(0.5);
    let robot = Biped::default().with_speed(speed).unwrap();
    let b = GaitBounds::default();
    let (xl, xu) = b.state_bounds();
    let n = 20;
    let mut set = TranscriptionSettings::<10, 5>::single_phase(n, 4, (b.period_min, b.period_max));
    set.state_lower = xl;
    set.state_upper = xu;
    set.control_lower = SVector::repeat(-b.torque_limit);
    set.control_upper = SVector::repeat(b.torque_limit);
    set.state_scale = SVector::from_fn(|i, _| if i < 5 { 0.5 } else { 2.0 });
    set.control_scale = SVector::repeat(30.0);
    let mut tr = Transcription::new(&robot, set).unwrap();
    let g = robot.gait_guess(speed, n);
    let guess = PeriodicTrajectory {
        phases: vec![Phase { states: g.states.clone(), controls: g.controls.clone(), duration: g.period }],
    };
    let w0 = tr.pack(&guess).unwrap();
    let sol = solve(&mut tr, &w0, &SqpSettings::default(), &mut |_| true).unwrap();
    println!("collocation {:?} {} its J {}", sol.status, sol.iterations, sol.objective);
    let t = tr.unpack(&sol.w);
    let ph = &t.phases[0];
    let m = 100;
    let dt = ph.duration / m as f64;
    // interpolate: from node k integrate with u_k held, 5 DDP steps per interval (4 substeps each)
    let fine = Rk4::new(4);
    let mut xs = Vec::new();
    let mut us = Vec::new();
    for k in 0..n {
        let mut x = ph.states[k];
        for _ in 0..(m / n) {
            xs.push(x);
            us.push(ph.controls[k]);
            x = fine.step_state(&robot, &x, &ph.controls[k], dt);
        }
    }
    xs.push(ph.states[n]);
    let prob = PeriodicProblem {
        dt,
        states: xs,
        controls: us,
        state_lower: xl,
        state_upper: xu,
        control_lower: SVector::repeat(-b.torque_limit),
        control_upper: SVector::repeat(b.torque_limit),
    };
    let mut ds = DdpSettings::default();
    if std::env::var("GN").is_ok() {
        ds.second_order = false;
    }
    if std::env::var("NOX0").is_ok() {
        ds.initial_state = ddp::InitialState::Fixed;
    }
    if std::env::var("NEWTON").is_ok() {
        ds.initial_state = ddp::InitialState::Newton;
    }
    if let Ok(v) = std::env::var("WP") {
        ds.penalties.periodicity = v.parse().unwrap();
    }
    let mut obs = |r: &ddp::DdpIteration| {
        println!(
            "{:4} cost {:.9e} V {:.9e} M {:.6e}->{:.6e} exp {:9.2e} eps {:.4} mu {:8.1e} sweeps {:3} per {:8.1e} viol {:8.1e} t {:.3}",
            r.iteration,
            r.cost,
            r.value,
            r.merit,
            r.merit_after,
            r.expected,
            r.epsilon,
            r.regularization,
            r.sweeps,
            r.periodicity,
            r.violation,
            r.seconds
        );
        true
    };
    let d = solve_periodic(&robot, &prob, &ds, &mut obs).unwrap();
    println!("{:?} {} iterations {:.3}s profile {:?}", d.status, d.iterations, d.seconds, d.profile);
    let fm = ddp::floquet_multipliers(&robot, &d.models, &d.states[m], dt);
    println!("floquet {:?}", fm.iter().map(|c| c.norm()).collect::<Vec<_>>());
}
