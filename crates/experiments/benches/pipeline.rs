//! The biped's pipeline, stage by stage, the speed targets of BENCHMARKS.md:
//! the N = 20 gait solve, one DDP iteration (Gauss-Newton and full second
//! order) and the whole refinement at N = 100, a 10 s closed-loop simulation
//! with the local-model controller, one decision of the lookahead library
//! controller and a 10 s run with it (whether each closed-loop run walks
//! the 10 s or falls, and when, is printed on stderr). Run:
//! `cargo bench -p experiments --bench pipeline`; with
//! `PIPELINE_BENCH_CONFIG=FILE` (what `--config` takes: a TOML file or an artifact)
//! every row runs at that configuration instead of the default, e.g.
//! `configs/l1-merit-proximal.toml` to compare with code whose defaults
//! were those.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ddp::DdpSettings;
use experiments::artifact::LibraryFile;
use experiments::closed_loop::{Controller, lookahead_controller, policy};
use experiments::pipeline;
use nalgebra::SVector;
use sim::{Policy, PolicyContext, SimSettings, Simulator};

fn bench(c: &mut Criterion) {
    let path = std::env::var_os("PIPELINE_BENCH_CONFIG").map(std::path::PathBuf::from);
    let cfg = experiments::load_config(path.as_deref()).unwrap_or_else(|e| {
        eprintln!("error: PIPELINE_BENCH_CONFIG: {e}");
        std::process::exit(2);
    });
    let robot = pipeline::robot(&cfg, cfg.cost.desired_speed, 0.0).expect("a valid configuration");
    let guess = pipeline::initial_guess(&robot, &cfg);

    let mut g = c.benchmark_group("biped");
    g.sample_size(10);
    g.bench_function("gait solve N=20 (SQP from the default guess)", |b| {
        b.iter(|| black_box(pipeline::run_collocation(&robot, &cfg, &guess, &mut |_| true).expect("valid").1.objective))
    });
    g.bench_function("stage 1: the multi-start, four starts in parallel, the best kept", |b| {
        b.iter(|| black_box(pipeline::multi_start_collocation(&robot, &cfg).expect("valid").sqp.objective))
    });
    let (traj, sqp, _) = pipeline::run_collocation(&robot, &cfg, &guess, &mut |_| true).expect("valid");
    let (xs, us, dt) =
        pipeline::interpolate(&robot, &traj, cfg.ddp.grid).expect("the grid is a multiple of the intervals");
    let problem = pipeline::ddp_problem(&cfg, xs, us, dt);
    let d = pipeline::run_ddp(&robot, &cfg, &problem, &mut |_| true).expect("valid");
    // one iteration from the converged trajectory: a solve with one iteration
    // minus a solve with none (both: the start's derivatives, its sweeps to the
    // wrap's fixed point and the final local models) is one forward pass, one
    // derivative pass and one backward sweep (BENCHMARKS.md takes the difference)
    let at = ddp::PeriodicProblem { states: d.states.clone(), controls: d.controls.clone(), ..problem.clone() };
    for (name, second_order) in [("Gauss-Newton", false), ("full second-order", true)] {
        for k in [0, 1] {
            let s = DdpSettings {
                second_order,
                gauss_newton_warmup: false,
                max_iterations: k,
                feedback_penalties: None,
                ..cfg.ddp.solver.clone()
            };
            g.bench_function(format!("DDP N=100: {name} solve with {k} iterations from the converged gait"), |b| {
                b.iter(|| black_box(ddp::solve_periodic(&robot, &at, &s, &mut |_| true).expect("valid").states[1]))
            });
        }
    }
    // per iteration in a real run: a whole solve in one mode from the
    // interpolated collocation gait, divided (in BENCHMARKS.md) by its
    // iteration count, which the name states (the solve is deterministic)
    for (name, second_order) in [("Gauss-Newton", false), ("full second-order", true)] {
        let s = DdpSettings { second_order, gauss_newton_warmup: false, ..cfg.ddp.solver.clone() };
        let k = ddp::solve_periodic(&robot, &problem, &s, &mut |_| true).expect("valid").iterations;
        g.bench_function(format!("DDP N=100: {name} solve from the collocation gait ({k} iterations)"), |b| {
            b.iter(|| black_box(ddp::solve_periodic(&robot, &problem, &s, &mut |_| true).expect("valid").iterations))
        });
    }
    g.bench_function("DDP N=100: whole refinement from the collocation gait (default settings)", |b| {
        b.iter(|| black_box(pipeline::run_ddp(&robot, &cfg, &problem, &mut |_| true).expect("valid").iterations))
    });
    // the same refinement with proximal terms in the iterations
    // (configs/ddp-proximal.toml): each phase stops nearer its start
    let mut proximal = cfg.ddp.solver.clone();
    proximal.penalties.deviation_state = 1e-3;
    proximal.penalties.deviation_control = 1e-6;
    let k = ddp::solve_periodic(&robot, &problem, &proximal, &mut |_| true).expect("valid").iterations;
    g.bench_function(
        format!("DDP N=100: whole refinement with proximal terms in the iterations ({k} iterations)"),
        |b| {
            b.iter(|| {
                black_box(ddp::solve_periodic(&robot, &problem, &proximal, &mut |_| true).expect("valid").iterations)
            })
        },
    );
    let floquet = ddp::floquet_multipliers(&robot, &d.models, &d.states[d.states.len() - 1], dt);
    let file = pipeline::gait_file(&robot, &cfg, &traj, &sqp, &d, &floquet);
    g.finish();

    let sim = Simulator::new(&robot, SimSettings { record: false, ..SimSettings::default() }).expect("valid");
    let x0 = SVector::from(file.ddp.states[0]);
    let mut g = c.benchmark_group("closed loop");
    g.sample_size(30);
    for ctl in [Controller::Proposed, Controller::ProposedScaled, Controller::Pd] {
        let run = sim.run(&mut *policy(&file, &cfg, ctl).expect("valid models"), &x0, 10.0, &[]);
        report_outcome(ctl.name(), &run.outcome, run.final_time);
        g.bench_function(format!("10 s at 1 ms, {} controller, no recording", ctl.name()), |b| {
            b.iter(|| {
                let mut p = policy(&file, &cfg, ctl).expect("valid models");
                black_box(sim.run(&mut *p, &x0, 10.0, &[]).torque_cost)
            })
        });
    }
    // the lookahead library controller over 7 gaits (copies of this gait: a
    // decision costs one predicted step per gait whatever the gaits are)
    let lib = LibraryFile::repeated(&file, 7);
    let mut la = lookahead_controller(&lib, &file, &cfg, 0.0).expect("valid library");
    let mut events = 0;
    g.bench_function("one lookahead decision over 7 gaits (7 predicted steps, contact check)", |b| {
        b.iter(|| {
            events += 1;
            black_box(la.control(0.0, &x0, &PolicyContext { time_since_event: 0.0, events }))
        })
    });
    let run = sim.run(&mut lookahead_controller(&lib, &file, &cfg, 0.0).expect("valid library"), &x0, 10.0, &[]);
    report_outcome("lookahead library", &run.outcome, run.final_time);
    g.bench_function("10 s at 1 ms, lookahead library controller over 7 gaits, no recording", |b| {
        b.iter(|| {
            let mut p = lookahead_controller(&lib, &file, &cfg, 0.0).expect("valid library");
            black_box(sim.run(&mut p, &x0, 10.0, &[]).torque_cost)
        })
    });
    g.finish();
}

/// Whether a timed closed-loop run walks its 10 s (a run that falls is
/// timed to its fall), on stderr beside criterion's rows.
fn report_outcome(controller: &str, outcome: &sim::Outcome, end: f64) {
    match outcome.reason() {
        None => eprintln!("closed loop, {controller} controller: walks the 10 s"),
        Some(reason) => eprintln!("closed loop, {controller} controller: ends at {end:.3} s ({reason})"),
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
