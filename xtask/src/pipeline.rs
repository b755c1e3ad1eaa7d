//! The pipeline of the paper: the periodic gait by collocation (stage one),
//! its DDP refinement on the fine grid (stage two), and the local models.

use biped5::{Biped, ContactParams};
use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{IterationRecord, NlpProblem, SqpSolution, SqpStatus};
use ddp::{DdpIteration, DdpSolution, PeriodicProblem};
use hybrid_core::{HybridSystem, Rk4};
use nalgebra::{SMatrix, SVector};

use crate::artifact::{self, CollocationPart, DdpPart, GaitFile};
use crate::bad_input;
use crate::config::Config;

/// State and control vectors of the biped.
pub type X = SVector<f64, 10>;
/// Controls of the biped.
pub type U = SVector<f64, 5>;

/// The robot of a configuration at `speed` [m/s] on `slope_deg` \[degrees\].
pub fn robot(cfg: &Config, speed: f64, slope_deg: f64) -> anyhow::Result<Biped> {
    let mut cost = cfg.cost;
    cost.desired_speed = speed;
    let contact = ContactParams { friction: cfg.bounds.friction, cop_limit: cfg.bounds.cop_limit };
    Biped::new(cfg.robot, cost, contact, slope_deg.to_radians()).map_err(|e| bad_input(e.to_string()))
}

/// The transcription settings of SPEC section 7 from the configuration.
pub fn transcription_settings(cfg: &Config) -> TranscriptionSettings<10, 5> {
    let b = &cfg.bounds;
    let (xl, xu) = b.state_bounds();
    let c = &cfg.collocation;
    let mut set = TranscriptionSettings::<10, 5>::single_phase(c.intervals, c.substeps, (b.period_min, b.period_max));
    set.state_lower = xl;
    set.state_upper = xu;
    set.control_lower = SVector::repeat(-b.torque_limit);
    set.control_upper = SVector::repeat(b.torque_limit);
    set.state_scale = SVector::from_fn(|i, _| if i < 5 { c.angle_scale } else { c.velocity_scale });
    set.control_scale = SVector::repeat(c.torque_scale);
    set.parallel = c.parallel;
    set
}

/// The documented initial guess (biped5's `gait_guess`) as a trajectory.
pub fn initial_guess(robot: &Biped, cfg: &Config) -> PeriodicTrajectory<10, 5> {
    let g = robot.gait_guess(robot.cost.desired_speed, cfg.collocation.intervals);
    PeriodicTrajectory { phases: vec![Phase { states: g.states, controls: g.controls, duration: g.period }] }
}

/// Stage one: the periodic gait by the SQP. Returns the trajectory and the solver's result.
pub fn run_collocation(
    robot: &Biped,
    cfg: &Config,
    guess: &PeriodicTrajectory<10, 5>,
    observer: &mut dyn FnMut(&IterationRecord) -> bool,
) -> anyhow::Result<(PeriodicTrajectory<10, 5>, SqpSolution, f64)> {
    let mut tr = Transcription::new(robot, transcription_settings(cfg)).map_err(|e| bad_input(e.to_string()))?;
    let w0 = tr.pack(guess).map_err(|e| bad_input(e.to_string()))?;
    let sol = collocation::solve(&mut tr, &w0, &cfg.collocation.solver, observer)?;
    let t = tr.unpack(&sol.w);
    let _ = tr.num_variables();
    let fine_cost = tr.cost_with_substeps(&t, 4 * cfg.collocation.substeps).unwrap_or(f64::NAN);
    Ok((t, sol, fine_cost))
}

/// The collocation gait on the DDP grid: each collocation interval is split
/// into `grid / N` steps under its held control, the states integrated with
/// four RK4 substeps per step from the interval's node (SPEC section 8).
pub fn interpolate(robot: &Biped, t: &PeriodicTrajectory<10, 5>, grid: usize) -> (Vec<X>, Vec<U>, f64) {
    let ph = &t.phases[0];
    let n = ph.controls.len();
    let per = grid / n;
    let dt = ph.duration / grid as f64;
    let fine = Rk4::new(4);
    let mut xs = Vec::with_capacity(grid + 1);
    let mut us = Vec::with_capacity(grid);
    for k in 0..n {
        let mut x = ph.states[k];
        for _ in 0..per {
            xs.push(x);
            us.push(ph.controls[k]);
            x = fine.step_state(robot, &x, &ph.controls[k], dt);
        }
    }
    xs.push(ph.states[n]);
    (xs, us, dt)
}

/// The DDP problem on the grid.
pub fn ddp_problem(cfg: &Config, states: Vec<X>, controls: Vec<U>, dt: f64) -> PeriodicProblem<10, 5> {
    let (xl, xu) = cfg.bounds.state_bounds();
    PeriodicProblem {
        dt,
        states,
        controls,
        state_lower: xl,
        state_upper: xu,
        control_lower: SVector::repeat(-cfg.bounds.torque_limit),
        control_upper: SVector::repeat(cfg.bounds.torque_limit),
    }
}

/// Stage two: the DDP refinement.
pub fn run_ddp(
    robot: &Biped,
    cfg: &Config,
    problem: &PeriodicProblem<10, 5>,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
) -> anyhow::Result<DdpSolution<10, 5>> {
    Ok(ddp::solve_periodic(robot, problem, &cfg.ddp.solver, observer)?)
}

/// Names of the constraints active (within 1e-6) at the collocation solution.
pub fn active_constraints(robot: &Biped, cfg: &Config, t: &PeriodicTrajectory<10, 5>) -> Vec<String> {
    let ph = &t.phases[0];
    let b = &cfg.bounds;
    let mut out = Vec::new();
    let tol = 1e-6;
    let names = ["q1", "q2", "q3", "q4", "q5"];
    for (k, x) in ph.states.iter().enumerate() {
        for i in 0..5 {
            if (x[i] - b.joint_lower[i]).abs() < tol {
                out.push(format!("{} at its lower limit at node {k}", names[i]));
            }
            if (x[i] - b.joint_upper[i]).abs() < tol {
                out.push(format!("{} at its upper limit at node {k}", names[i]));
            }
            if (x[5 + i].abs() - b.velocity_limit).abs() < tol {
                out.push(format!("|qdot{}| = {} at node {k}", i + 1, b.velocity_limit));
            }
        }
    }
    let pnames = ["f_n >= 0", "friction (forward)", "friction (backward)", "CoP (front)", "CoP (back)"];
    for (k, (x, u)) in ph.states.iter().zip(&ph.controls).enumerate() {
        for i in 0..5 {
            if (u[i].abs() - b.torque_limit).abs() < tol {
                out.push(format!("|u{}| = {} on interval {k}", i + 1, b.torque_limit));
            }
        }
        let mut g = [0.0; 5];
        robot.path_constraints(x, u, &mut g);
        for (i, v) in g.iter().enumerate() {
            if v.abs() < tol {
                out.push(format!("{} on interval {k}", pnames[i]));
            }
        }
    }
    for (k, x) in ph.states.iter().enumerate().skip(1).take(ph.controls.len().saturating_sub(1)) {
        if robot.guard(x).abs() < tol {
            out.push(format!("swing foot on the ground at node {k}"));
        }
    }
    let _ = cfg;
    out
}

/// Mean hip speed [m/s] and step length \[m\] of a trajectory.
pub fn gait_measures(robot: &Biped, t: &PeriodicTrajectory<10, 5>) -> (f64, f64) {
    let ph = &t.phases[0];
    let n = ph.controls.len();
    let k0 = robot.kinematics(&ph.states[0]);
    let kn = robot.kinematics(&ph.states[n]);
    let step = kn.swing_foot.pos[0];
    // the hip moves from its post-impact position to its pre-impact one, and the
    // frame moves by the step length: hip displacement = hip_N - hip_0
    let mean = (kn.hip.pos[0] - k0.hip.pos[0]) / ph.duration;
    (mean, step)
}

fn arr10(x: &X) -> [f64; 10] {
    std::array::from_fn(|i| x[i])
}
fn arr5(u: &U) -> [f64; 5] {
    std::array::from_fn(|i| u[i])
}

/// Everything of one optimised gait, ready to be written.
#[allow(clippy::too_many_arguments)]
pub fn gait_file(
    robot: &Biped,
    cfg: &Config,
    traj: &PeriodicTrajectory<10, 5>,
    sqp: &SqpSolution,
    ddp_sol: &DdpSolution<10, 5>,
    dt: f64,
    floquet: &[nalgebra::Complex<f64>],
) -> GaitFile {
    let (mean_speed, step_length) = gait_measures(robot, traj);
    let ph = &traj.phases[0];
    let max_torque = ddp_sol.controls.iter().fold(0.0f64, |m, u| m.max(u.amax()));
    GaitFile {
        schema: artifact::GAIT_SCHEMA.into(),
        robot: artifact::ROBOT_ID.into(),
        slope_degrees: robot.slope().to_degrees(),
        speed: robot.cost.desired_speed,
        period: ph.duration,
        step_length,
        mean_speed,
        max_torque,
        active_constraints: active_constraints(robot, cfg, traj),
        collocation: CollocationPart {
            states: ph.states.iter().map(arr10).collect(),
            controls: ph.controls.iter().map(arr5).collect(),
            cost: sqp.objective,
            max_violation: sqp.max_violation,
            iterations: sqp.iterations,
            seconds: sqp.seconds,
            status: format!("{:?}", sqp.status).to_lowercase(),
            stationarity: sqp.stationarity,
            history: sqp.history.clone(),
            profile: sqp.profile,
        },
        ddp: DdpPart {
            dt,
            states: ddp_sol.states.iter().map(arr10).collect(),
            controls: ddp_sol.controls.iter().map(arr5).collect(),
            gains: ddp_sol
                .models
                .iter()
                .map(|m| std::array::from_fn(|i| std::array::from_fn(|j| m.gain[(i, j)])))
                .collect(),
            value_gradients: ddp_sol.models.iter().map(|m| arr10(&m.v_x)).collect(),
            value_hessians: ddp_sol
                .models
                .iter()
                .map(|m| std::array::from_fn(|i| std::array::from_fn(|j| m.v_xx[(i, j)])))
                .collect(),
            value_history: ddp_sol.history.iter().map(|h| h.value).collect(),
            value: ddp_sol.final_record.map(|h| h.value),
            note: ddp_sol.phase_note.clone(),
            iterations: ddp_sol.iterations,
            seconds: ddp_sol.seconds,
            status: format!("{:?}", ddp_sol.status).to_lowercase(),
            floquet_multipliers: floquet.iter().map(|c| [c.re, c.im]).collect(),
            history: ddp_sol.history.clone(),
            profile: ddp_sol.profile,
        },
        config: cfg.to_toml(),
        created_unix: artifact::now_unix(),
    }
}

/// A gait file with only the collocation part (stage two did not run).
pub fn gait_file_without_ddp(
    robot: &Biped,
    cfg: &Config,
    traj: &PeriodicTrajectory<10, 5>,
    sqp: &SqpSolution,
) -> GaitFile {
    let empty = DdpSolution::<10, 5> {
        status: ddp::DdpStatus::NonFinite,
        states: Vec::new(),
        controls: Vec::new(),
        models: Vec::new(),
        terminal: (SVector::zeros(), SMatrix::zeros()),
        history: Vec::new(),
        iterations: 0,
        seconds: 0.0,
        profile: ddp::DdpProfile::default(),
        phase_note: None,
        final_record: None,
    };
    gait_file(robot, cfg, traj, sqp, &empty, 0.0, &[])
}

/// The local models of a gait file for the controller (phase = time in the step).
pub fn controller_models(g: &GaitFile) -> Vec<controller::LocalModel<10, 5>> {
    g.ddp
        .controls
        .iter()
        .enumerate()
        .map(|(k, u)| controller::LocalModel {
            x: SVector::from(g.ddp.states[k]),
            u: SVector::from(*u),
            gain: SMatrix::from_fn(|i, j| g.ddp.gains[k][i][j]),
            phase: k as f64 * g.ddp.dt,
        })
        .collect()
}

/// Whether a collocation status counts as success.
pub fn collocation_ok(s: SqpStatus) -> bool {
    s == SqpStatus::Converged
}
