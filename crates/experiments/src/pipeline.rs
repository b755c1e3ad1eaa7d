//! The pipeline of the paper: the periodic gait by collocation (stage one),
//! its DDP refinement on the fine grid (stage two), and the local models.

use biped5::{Biped, ContactParams, HipForce, WalkingProblem, WalkingTask};
use biped5::{NU, NX};
use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{IterationRecord, NlpProblem, SqpSolution, SqpStatus};
use ddp::{DdpIteration, DdpSolution, PeriodicProblem};
use hybrid_core::{HybridSystem, OptimalControlProblem};
use nalgebra::{SMatrix, SVector};

use crate::artifact::{self, CollocationPart, DdpPart, GaitFile, LocalOptimum};
use crate::bad_input;
use crate::config::Config;

/// State and control vectors of the biped.
pub type X = SVector<f64, 10>;
/// Controls of the biped.
pub type U = SVector<f64, 5>;
/// A run of the biped (its frame: the stance ankle's world position).
pub type BipedRun = sim::Run<NX, NU, [f64; 2]>;
/// A push on the biped's hip.
pub type BipedPush = sim::Push<HipForce>;

/// The robot of a configuration on `slope_deg` \[degrees\] with the
/// walking task at `speed` [m/s].
pub fn robot(cfg: &Config, speed: f64, slope_deg: f64) -> crate::Result<WalkingProblem> {
    let contact = ContactParams { friction: cfg.bounds.friction, cop_limit: cfg.bounds.cop_limit };
    let biped = Biped::new(cfg.robot, contact, slope_deg.to_radians())
        .and_then(|b| b.with_torque_limit(cfg.bounds.torque_limit))
        .and_then(|b| b.with_limits(cfg.limits))
        .map_err(|e| bad_input(e.to_string()))?;
    let task = WalkingTask::new(cfg.cost)
        .and_then(|t| t.with_speed(speed))
        .map(|t| t.with_cop_and_friction(cfg.bounds.cop_and_friction))
        .map_err(|e| bad_input(e.to_string()))?;
    Ok(WalkingProblem::new(biped, task))
}

/// The same robot with the walking task at another speed [m/s].
pub fn at_speed(robot: &WalkingProblem, speed: f64) -> Result<WalkingProblem, biped5::Error> {
    Ok(WalkingProblem::new(robot.system.clone(), robot.task.with_speed(speed)?))
}

/// The transcription settings of docs/model.md section 7 from the configuration.
pub fn transcription_settings(cfg: &Config) -> TranscriptionSettings<NX, NU> {
    let b = &cfg.bounds;
    let (xl, xu) = b.state_bounds();
    let c = &cfg.collocation;
    let mut set = TranscriptionSettings::<NX, NU>::single_phase(c.intervals, c.substeps, (b.period_min, b.period_max));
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
pub fn initial_guess(robot: &WalkingProblem, cfg: &Config) -> PeriodicTrajectory<NX, NU> {
    let g = robot.system.gait_guess(robot.task.cost().desired_speed, cfg.collocation.intervals);
    PeriodicTrajectory { phases: vec![Phase { states: g.states, controls: g.controls, duration: g.period }] }
}

/// Stage one: the periodic gait by the SQP. Returns the trajectory and the solver's result.
pub fn run_collocation(
    robot: &WalkingProblem,
    cfg: &Config,
    guess: &PeriodicTrajectory<NX, NU>,
    observer: &mut dyn FnMut(&IterationRecord) -> bool,
) -> crate::Result<(PeriodicTrajectory<NX, NU>, SqpSolution, f64)> {
    let mut tr = Transcription::new(robot, transcription_settings(cfg)).map_err(|e| bad_input(e.to_string()))?;
    let w0 = tr.pack(guess).map_err(|e| bad_input(e.to_string()))?;
    let sol = collocation::solve(&mut tr, &w0, &cfg.collocation.solver, observer)?;
    let t = tr.unpack(&sol.w);
    let _ = tr.num_variables();
    let fine_cost = tr.cost_with_substeps(&t, 4 * cfg.collocation.substeps).unwrap_or(f64::NAN);
    Ok((t, sol, fine_cost))
}

/// The gait on the DDP grid ([`PeriodicTrajectory::resample`] with the
/// fine integration of 4 substeps per grid step).
pub fn interpolate(
    robot: &WalkingProblem,
    t: &PeriodicTrajectory<NX, NU>,
    grid: usize,
) -> crate::Result<(Vec<X>, Vec<U>, f64)> {
    Ok(t.resample(robot, grid, 4)?)
}

/// The DDP problem on the grid.
pub fn ddp_problem(cfg: &Config, states: Vec<X>, controls: Vec<U>, dt: f64) -> PeriodicProblem<NX, NU> {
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
    robot: &WalkingProblem,
    cfg: &Config,
    problem: &PeriodicProblem<NX, NU>,
    observer: &mut dyn FnMut(&DdpIteration) -> bool,
) -> crate::Result<DdpSolution<NX, NU>> {
    Ok(ddp::solve_periodic(robot, problem, &cfg.ddp.solver, observer)?)
}

/// Names of the constraints active (within 1e-6) at the collocation solution.
pub fn active_constraints(robot: &WalkingProblem, cfg: &Config, t: &PeriodicTrajectory<NX, NU>) -> Vec<String> {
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
pub fn gait_measures(robot: &WalkingProblem, t: &PeriodicTrajectory<NX, NU>) -> (f64, f64) {
    let ph = &t.phases[0];
    let n = ph.controls.len();
    let k0 = robot.system.kinematics(&ph.states[0]);
    let kn = robot.system.kinematics(&ph.states[n]);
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
    robot: &WalkingProblem,
    cfg: &Config,
    traj: &PeriodicTrajectory<NX, NU>,
    sqp: &SqpSolution,
    ddp_sol: &DdpSolution<NX, NU>,
    floquet: &[nalgebra::Complex<f64>],
) -> GaitFile {
    let dt = ddp_sol.dt;
    let (mean_speed, step_length) = gait_measures(robot, traj);
    let ph = &traj.phases[0];
    let max_torque = ddp_sol.controls.iter().fold(0.0f64, |m, u| m.max(u.amax()));
    GaitFile {
        schema: artifact::GAIT_SCHEMA.into(),
        robot: artifact::ROBOT_ID.into(),
        slope_degrees: robot.system.slope().to_degrees(),
        speed: robot.task.cost().desired_speed,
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
            status: sqp.status,
            stationarity: sqp.stationarity,
            history: sqp.history.clone(),
            profile: sqp.profile,
            start: "given guess".into(),
            local_optima: Vec::new(),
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
            status: Some(ddp_sol.status),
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
    robot: &WalkingProblem,
    cfg: &Config,
    traj: &PeriodicTrajectory<NX, NU>,
    sqp: &SqpSolution,
) -> GaitFile {
    let empty = DdpSolution::<NX, NU> {
        status: ddp::DdpStatus::NonFinite,
        states: Vec::new(),
        controls: Vec::new(),
        models: Vec::new(),
        dt: 0.0,
        terminal: (SVector::zeros(), SMatrix::zeros()),
        history: Vec::new(),
        iterations: 0,
        seconds: 0.0,
        profile: ddp::DdpProfile::default(),
        phase_note: None,
        final_record: None,
    };
    gait_file(robot, cfg, traj, sqp, &empty, &[])
}

/// The local models of a gait file (phase = time in the step).
pub fn controller_models(g: &GaitFile) -> Vec<controller::LocalModel<NX, NU>> {
    g.ddp
        .controls
        .iter()
        .enumerate()
        .map(|(k, u)| controller::LocalModel {
            x: SVector::from(g.ddp.states[k]),
            u: SVector::from(*u),
            gain: SMatrix::from_fn(|i, j| g.ddp.gains[k][i][j]),
            v_x: g.ddp.value_gradients.get(k).map_or(SVector::zeros(), |v| SVector::from(*v)),
            v_xx: g.ddp.value_hessians.get(k).map_or(SMatrix::zeros(), |h| SMatrix::from_fn(|i, j| h[i][j])),
            phase: k as f64 * g.ddp.dt,
        })
        .collect()
}

/// Whether a collocation status counts as success.
pub fn collocation_ok(s: SqpStatus) -> bool {
    s == SqpStatus::Converged
}

/// How often the swing knee flexes over a step: the local minima of `q5`
/// (flexion is negative) deeper than 0.05 rad below the maxima on both sides.
pub fn swing_flexions(states: &[X]) -> usize {
    const H: f64 = 0.05;
    let mut count = 0;
    let mut descending = false;
    let mut extreme = states.first().map_or(0.0, |x| x[4]);
    for x in states {
        let v = x[4];
        if descending {
            if v < extreme {
                extreme = v;
            } else if v > extreme + H {
                count += 1;
                descending = false;
                extreme = v;
            }
        } else if v > extreme {
            extreme = v;
        } else if v < extreme - H {
            descending = true;
            extreme = v;
        }
    }
    count + usize::from(descending)
}

/// A short label of the swing pattern of a gait's states.
pub fn swing_pattern(states: &[X]) -> String {
    match swing_flexions(states) {
        0 => "swing knee does not flex".into(),
        1 => "swing knee flexes once".into(),
        2 => "swing knee flexes twice".into(),
        n => format!("swing knee flexes {n} times"),
    }
}

/// Stage one's result: the best solution over every start.
pub struct StageOne {
    /// The chosen trajectory.
    pub traj: PeriodicTrajectory<NX, NU>,
    /// Its solver result.
    pub sqp: SqpSolution,
    /// Its cost with 4x finer quadrature.
    pub fine_cost: f64,
    /// What the gait file records of the multi-start.
    pub record: MultiStartRecord,
}

/// The multi-start as the gait file records it.
#[derive(Debug, Clone, PartialEq)]
pub struct MultiStartRecord {
    /// The start that reached the kept solution.
    pub start: String,
    /// Every distinct local optimum found, best first.
    pub optima: Vec<LocalOptimum>,
    /// Wall time of the whole stage, every start included \[s\].
    pub seconds: f64,
}

/// The structured starts of the multi-start at `speed`: `(label, guess,
/// continuation speed)`; a start with a continuation speed is first solved
/// at that speed from its guess, and its solution is the guess at `speed`.
fn starts(
    robot: &WalkingProblem,
    cfg: &Config,
    speed: f64,
) -> crate::Result<Vec<(String, PeriodicTrajectory<NX, NU>, Option<f64>)>> {
    let n = cfg.collocation.intervals;
    let l = biped5::gait::guess_step_length(speed);
    let traj = |g: biped5::GaitGuess| PeriodicTrajectory {
        phases: vec![Phase { states: g.states, controls: g.controls, duration: g.period }],
    };
    let mut v = vec![("inverse-dynamics guess".to_string(), initial_guess(robot, cfg), None)];
    for (label, scale, clearance) in
        [("steps 15% longer", 1.15, 0.08), ("steps 15% shorter", 0.85, 0.08), ("swing foot raised 0.30 m", 1.0, 0.3)]
    {
        v.push((label.to_string(), traj(robot.system.gait_guess_shaped(speed, n, l * scale, clearance)), None));
    }
    for dv in cfg.collocation.continuation_starts.iter().copied() {
        let s = speed + dv;
        if s > 0.05 {
            let r = at_speed(robot, s).map_err(|e| {
                bad_input(format!("config key `collocation.continuation_starts`: {dv} gives {s} m/s: {e}"))
            })?;
            v.push((format!("continued from {s:.2} m/s"), initial_guess(&r, cfg), Some(s)));
        }
    }
    Ok(v)
}

/// The structured starts of stage one at the task's speed, labelled as in
/// `gait.json`'s `local_optima` (those without a speed continuation).
pub fn stage_one_starts(
    robot: &WalkingProblem,
    cfg: &Config,
) -> crate::Result<Vec<(String, PeriodicTrajectory<NX, NU>)>> {
    let speed = robot.task.cost().desired_speed;
    Ok(starts(robot, cfg, speed)?.into_iter().filter(|s| s.2.is_none()).map(|(l, g, _)| (l, g)).collect())
}

fn rank(s: &SqpSolution) -> (u8, f64) {
    if s.status == SqpStatus::Converged {
        (0, s.objective)
    } else if s.max_violation <= 1e-8 && s.objective.is_finite() {
        (1, s.objective)
    } else {
        (2, if s.max_violation.is_finite() { s.max_violation } else { f64::INFINITY })
    }
}

/// Stage one by multi-start: the SQP from every structured start (the
/// inverse-dynamics guess, steps 15% longer and shorter, the swing foot
/// raised to 0.30 m, and `collocation.continuation_starts`) in parallel
/// (rayon), the best kept: converged before merely
/// feasible, then the lowest J. With `collocation.multi_start = false`,
/// the inverse-dynamics guess alone.
pub fn multi_start_collocation(robot: &WalkingProblem, cfg: &Config) -> crate::Result<StageOne> {
    multi_start_collocation_with(robot, cfg, None)
}

/// [`multi_start_collocation`] with one more start, `given` (its label and
/// guess, e.g. a neighbouring gait of a library), first in the list: the
/// best of it and the structured starts is kept (a tie goes to `given`).
/// With `collocation.multi_start = false`, `given` alone.
pub fn multi_start_collocation_with(
    robot: &WalkingProblem,
    cfg: &Config,
    given: Option<(String, PeriodicTrajectory<NX, NU>)>,
) -> crate::Result<StageOne> {
    use rayon::prelude::*;
    let t0 = std::time::Instant::now();
    let speed = robot.task.cost().desired_speed;
    let mut list = starts(robot, cfg, speed)?;
    if let Some((label, guess)) = given {
        list.insert(0, (label, guess, None));
    }
    if !cfg.collocation.multi_start {
        list.truncate(1);
    }
    let results: Vec<(String, PeriodicTrajectory<NX, NU>, SqpSolution, f64)> = list
        .into_par_iter()
        .map(|(label, guess, via)| {
            let guess = match via {
                Some(s) => {
                    let r = at_speed(robot, s).map_err(|e| bad_input(e.to_string()))?;
                    run_collocation(&r, cfg, &guess, &mut |_| true)?.0
                }
                None => guess,
            };
            let (t, sol, fine) = run_collocation(robot, cfg, &guess, &mut |_| true)?;
            Ok((label, t, sol, fine))
        })
        .collect::<crate::Result<_>>()?;
    let mut optima: Vec<LocalOptimum> = Vec::new();
    let mut order: Vec<usize> = (0..results.len()).collect();
    order.sort_by(|a, b| {
        let (ra, rb) = (rank(&results[*a].2), rank(&results[*b].2));
        ra.0.cmp(&rb.0).then(ra.1.total_cmp(&rb.1))
    });
    for &i in &order {
        let (label, t, sol, _) = &results[i];
        let (_, step_length) = gait_measures(robot, t);
        let status = sol.status;
        let same = optima.iter_mut().find(|o| {
            o.status == status
                && (o.cost - sol.objective).abs() <= 1e-6 * sol.objective.abs().max(1.0)
                && (o.period - t.period()).abs() <= 1e-4
        });
        match same {
            Some(o) => o.starts.push(label.clone()),
            None => optima.push(LocalOptimum {
                starts: vec![label.clone()],
                status,
                cost: sol.objective,
                period: t.period(),
                step_length,
                max_violation: sol.max_violation,
                iterations: sol.iterations,
                swing_pattern: swing_pattern(&t.phases[0].states),
            }),
        }
    }
    let best = order[0];
    let mut results = results;
    let (start, traj, sqp, fine_cost) = results.swap_remove(best);
    let record = MultiStartRecord { start, optima, seconds: t0.elapsed().as_secs_f64() };
    Ok(StageOne { traj, sqp, fine_cost, record })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn knee(q5: &[f64]) -> Vec<X> {
        q5.iter().map(|v| X::from_fn(|i, _| if i == 4 { *v } else { 0.0 })).collect()
    }

    #[test]
    fn swing_flexions_count_the_deep_minima_of_the_swing_knee() {
        // the two optima at 0.5 m/s, q5 every tenth DDP grid point (RESULTS.md)
        let twice = knee(&[-0.10, -0.69, -0.96, -0.98, -0.86, -0.73, -0.75, -0.88, -0.97, -0.82, -0.1]);
        let once = knee(&[-0.08, -0.63, -1.03, -1.28, -1.43, -1.50, -1.50, -1.41, -1.20, -0.81, -0.1]);
        assert_eq!(swing_flexions(&twice), 2);
        assert_eq!(swing_flexions(&once), 1);
        assert_eq!(swing_pattern(&once), "swing knee flexes once");
        // a wiggle shallower than 0.05 rad is no flexion
        assert_eq!(swing_flexions(&knee(&[-0.1, -0.8, -0.78, -0.8, -0.1])), 1);
        // a flexion still under way at the end of the step counts
        assert_eq!(swing_flexions(&knee(&[-0.1, -0.5, -0.9])), 1);
        assert_eq!(swing_flexions(&knee(&[-0.1, -0.1])), 0);
    }
}
