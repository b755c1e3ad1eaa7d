//! The simulator's events against a 10x finer reference integration, over
//! generated pushes and slopes (proptest, fixed seed; 40 cases here, 1,000
//! with `--ignored`): the biped walks under a controller sampled on the DDP
//! grid from each impact (`proposed-phase`), so the control is the same
//! function of time in both runs and they differ only by the integration
//! step. Every impact of the reference is found, in the same order, in the
//! same simulator step, at the same time to 1e-7 s (measured: at most 1.3e-9 s over these 40 runs and
//! 1.5e-8 s over the 1,000 of the long mode, the difference of the two
//! integrations, not of the location), and each is located to 1e-9 s of
//! its own crossing (guard over guard rate at the located state).

use biped5::HipForce;
use std::sync::OnceLock;

use e2e_tests::{Refined, refined_gait};
use experiments::closed_loop::{Controller, simulate};
use hybrid_core::HybridSystem;
use nalgebra::SVector;
use proptest::prelude::*;
use proptest::test_runner::{Config as RunnerConfig, RngAlgorithm, TestRng, TestRunner};
use sim::Push;

fn nominal() -> &'static Refined {
    static G: OnceLock<Refined> = OnceLock::new();
    G.get_or_init(|| refined_gait(0.5))
}

fn check(cases: u32) {
    let r = nominal();
    // the events on a ground line of one slope (the guard checked below is that line's), of the
    // pinned-foot model (a broken physical limit would end a run at a sample, which the two clocks
    // do not share)
    let mut cfg = r.gait.cfg.clone();
    cfg.evaluation.incline_ground = experiments::config::InclineGround::Sloped;
    cfg.simulation.physical_limits = false;
    let mut fine = cfg.clone();
    fine.simulation.dt = cfg.simulation.dt / 10.0;
    let config = RunnerConfig { cases, failure_persistence: None, ..RunnerConfig::default() };
    let mut runner = TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[7; 32]));
    let events_checked = std::cell::Cell::new(0usize);
    let worst = std::cell::Cell::new(0.0f64);
    runner
        .run(&(-25.0..25.0f64, 0.3..1.5f64, -3.0..5.0f64), |(impulse, at, slope)| {
            let push = [Push::impulse(at, 0.01, HipForce::new(impulse, 0.0))];
            let horizon = 2.5;
            let run = simulate(&cfg, &r.file, Controller::ProposedPhase, slope, &push, horizon, false)
                .expect("valid settings");
            let reference = simulate(&fine, &r.file, Controller::ProposedPhase, slope, &push, horizon, false)
                .expect("valid settings");
            prop_assert_eq!(
                run.outcome.survived(),
                reference.outcome.survived(),
                "{:?} against the reference's {:?}",
                run.outcome,
                reference.outcome
            );
            prop_assert_eq!(run.events.len(), reference.events.len(), "impacts found against the reference's");
            let robot = experiments::pipeline::robot(&cfg, r.file.speed, slope).expect("robot");
            for (k, (e, f)) in run.events.iter().zip(&reference.events).enumerate() {
                prop_assert!((e.time - f.time).abs() < 1e-7, "impact {k} at {} s, reference {} s", e.time, f.time);
                worst.set(worst.get().max((e.time - f.time).abs()));
                // in the same 1 ms step of the simulator (unless the reference's
                // time lies within the comparison tolerance of a step boundary)
                let dt = cfg.simulation.dt;
                let near_boundary = ((f.time / dt).round() * dt - f.time).abs() < 1e-7;
                prop_assert!(
                    near_boundary || (e.time / dt).floor() == (f.time / dt).floor(),
                    "impact {k} in step {} against the reference's {}",
                    (e.time / dt).floor(),
                    (f.time / dt).floor()
                );
                // located on the surface to 1e-9 s: the guard's value over its
                // rate at the located state is the time to the crossing
                let xm = SVector::from(e.x_minus);
                let g = robot.guard(&xm);
                let v = robot.system.kinematics(&xm).swing_foot.vel;
                let rate = v[1] - robot.system.slope().tan() * v[0];
                prop_assert!(g <= 0.0 && rate < 0.0, "impact {k}: guard {g}, rate {rate}");
                prop_assert!(-g / -rate < 1e-9, "impact {k} located {} s past the crossing", g / rate);
            }
            events_checked.set(events_checked.get() + run.events.len());
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(events_checked.get() >= 3 * cases as usize, "{} impacts in {cases} runs", events_checked.get());
    eprintln!(
        "{} impacts in {cases} runs, largest timing difference to the reference {:.2e} s",
        events_checked.get(),
        worst.get()
    );
}

#[test]
fn every_impact_of_a_10x_finer_reference_is_found_and_located() {
    check(40);
}

#[test]
#[ignore = "long mode: 1,000 cases"]
fn every_impact_of_a_10x_finer_reference_is_found_and_located_long() {
    check(1_000);
}
