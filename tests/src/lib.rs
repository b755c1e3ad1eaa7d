//! Shared fixtures of the end-to-end tests (`tests/tests/*.rs`): the whole
//! pipeline of `cargo xtask optimize` run in-process with the default
//! configuration, without printing or writing files.

use biped5::WalkingProblem;
use biped5::{NU, NX};
use collocation::SqpSolution;
use collocation::transcription::PeriodicTrajectory;
use ddp::DdpSolution;
use experiments::artifact::GaitFile;
use experiments::config::Config;
use experiments::pipeline;

/// Stage one's result at one speed.
pub struct Gait {
    /// The configuration used (defaults with `cost.desired_speed` set).
    pub cfg: Config,
    /// The robot at that speed.
    pub robot: WalkingProblem,
    /// The optimal periodic trajectory.
    pub trajectory: PeriodicTrajectory<NX, NU>,
    /// The SQP's result.
    pub sqp: SqpSolution,
    /// The same trajectory's cost with four times finer quadrature.
    pub fine_cost: f64,
}

/// Runs stage one (collocation) with the default configuration at `speed`.
pub fn collocation_gait(speed: f64) -> Gait {
    collocation_gait_with(Config::default(), speed)
}

/// Runs stage one (collocation, the multi-start of `cargo xtask optimize`)
/// with the configuration `cfg` at `speed`.
pub fn collocation_gait_with(cfg: Config, speed: f64) -> Gait {
    let robot = pipeline::robot(&cfg, speed, 0.0).expect("default config is valid");
    let one = pipeline::multi_start_collocation(&robot, &cfg).expect("valid problem");
    Gait { cfg, robot, trajectory: one.traj, sqp: one.sqp, fine_cost: one.fine_cost }
}

/// Both stages.
pub struct Refined {
    /// Stage one.
    pub gait: Gait,
    /// Stage two.
    pub ddp: DdpSolution<NX, NU>,
    /// The gait file `cargo xtask optimize` would write.
    pub file: GaitFile,
}

/// Runs both stages at `speed` (what `cargo xtask optimize --speed` computes).
pub fn refined_gait(speed: f64) -> Refined {
    let gait = collocation_gait(speed);
    let (xs, us, dt) = pipeline::interpolate(&gait.robot, &gait.trajectory, gait.cfg.ddp.grid).expect("a valid grid");
    let problem = pipeline::ddp_problem(&gait.cfg, xs, us, dt);
    let ddp = pipeline::run_ddp(&gait.robot, &gait.cfg, &problem, &mut |_| true).expect("valid problem");
    let floquet = ddp::floquet_multipliers(&gait.robot, &ddp.models, &ddp.states[ddp.states.len() - 1], dt);
    let file = pipeline::gait_file(&gait.robot, &gait.cfg, &gait.trajectory, &gait.sqp, &ddp, &floquet);
    Refined { gait, ddp, file }
}
