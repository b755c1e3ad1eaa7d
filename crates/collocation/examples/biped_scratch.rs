use biped5::{Biped, GaitBounds};
use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{SqpSettings, solve};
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
    println!("guess: T = {:.3}, L = {:.3}", g.period, g.step_length);
    let guess = PeriodicTrajectory {
        phases: vec![Phase { states: g.states.clone(), controls: g.controls.clone(), duration: g.period }],
    };
    let w0 = tr.pack(&guess).unwrap();
    let mut obs = |r: &collocation::IterationRecord| {
        println!(
            "{:4} J {:12.5e} viol {:9.2e} stat {:9.2e} comp {:9.2e} step {:9.2e} a {:6.3} nu {:8.1e} qp {:3} {}{} t {:.3} rho {:.1e} d {:.1e}",
            r.iteration,
            r.objective,
            r.violation,
            r.stationarity,
            r.complementarity,
            r.step,
            r.alpha,
            r.penalty,
            r.qp_iterations,
            if r.elastic { "E" } else { " " },
            if r.second_order_correction { "S" } else { " " },
            r.seconds,
            r.augmentation,
            r.shift
        );
        true
    };
    let mut ss = SqpSettings::default();
    if std::env::var("ELEM").is_ok() {
        ss.convexification = collocation::sqp::Convexification::Elementwise;
    }
    if let Ok(v) = std::env::var("QPS") {
        ss.qp_direct_solver = v;
    }
    if let Ok(v) = std::env::var("QPT") {
        ss.qp_tolerance = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("HFLOOR") {
        ss.hessian_floor = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("BOX") {
        ss.step_box = v.parse().unwrap();
    }
    if let Ok(v) = std::env::var("MAXAUG") {
        ss.max_augmentation = v.parse().unwrap();
    }
    let sol = solve(&mut tr, &w0, &ss, &mut obs).unwrap();
    println!("{:?} in {} iterations, {:.3} s, J = {}", sol.status, sol.iterations, sol.seconds, sol.objective);
    let t = tr.unpack(&sol.w);
    println!("T = {} profile {:?}", t.phases[0].duration, sol.profile);
    let k = robot.kinematics(&t.phases[0].states[n]);
    println!("step length {}", k.swing_foot.pos[0]);
    println!("x0 {:.4?}", t.phases[0].states[0].as_slice());
    println!("xN {:.4?}", t.phases[0].states[n].as_slice());
}
