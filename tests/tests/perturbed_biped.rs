//! The biped's own solvers from generated, perturbed starts (proptest, fixed
//! seed; 4 starts here, 100 with `--ignored`): the SQP from the
//! inverse-dynamics guess with its period, states and torques perturbed,
//! and the DDP from the collocation gait with its states and controls
//! perturbed. Each returns a status, never a panic; a converged SQP solution
//! passes the checks of an independent integration (every interval against
//! a 64-substep RK4, closed through the impact, on the guard, every bound of
//! the NLP), a converged DDP one is the RK4 discretisation of its controls.

use biped5::{NU, NX};
use collocation::SqpStatus;
use collocation::transcription::PeriodicTrajectory;
use ddp::DdpStatus;
use e2e_tests::collocation_gait;
use experiments::config::Config as XtaskConfig;
use experiments::pipeline;
use hybrid_core::{HybridSystem, Rk4};
use nalgebra::SVector;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

fn perturbed(guess: &PeriodicTrajectory<NX, NU>, scale: f64, dq: &[f64], du: &[f64]) -> PeriodicTrajectory<NX, NU> {
    let mut g = guess.clone();
    let ph = &mut g.phases[0];
    ph.duration *= scale;
    for (k, x) in ph.states.iter_mut().enumerate() {
        for i in 0..10 {
            x[i] += dq[(k * 10 + i) % dq.len()] * if i < 5 { 0.05 } else { 0.5 };
        }
    }
    for (k, u) in ph.controls.iter_mut().enumerate() {
        for i in 0..5 {
            u[i] += du[(k * 5 + i) % du.len()] * 10.0;
        }
    }
    g
}

fn check_sqp(cases: u32) {
    let cfg = XtaskConfig::default();
    let robot = pipeline::robot(&cfg, 0.5, 0.0).expect("robot");
    let guess = pipeline::initial_guess(&robot, &cfg);
    let fine = Rk4::new(64);
    let strategy =
        (0.85..1.15f64, proptest::collection::vec(-1.0..1.0f64, 210), proptest::collection::vec(-1.0..1.0f64, 100));
    let statuses = std::cell::RefCell::new(std::collections::BTreeMap::<String, u32>::new());
    runner(cases, 19)
        .run(&strategy, |(scale, dq, du)| {
            let start = perturbed(&guess, scale, &dq, &du);
            let (t, sol, _) = pipeline::run_collocation(&robot, &cfg, &start, &mut |_| true)
                .map_err(|e| TestCaseError::fail(format!("misuse error on a valid start: {e:#}")))?;
            *statuses.borrow_mut().entry(format!("{:?}", sol.status)).or_default() += 1;
            if sol.status != SqpStatus::Converged {
                return Ok(());
            }
            prop_assert!(sol.w.iter().all(|v| v.is_finite()) && sol.objective.is_finite());
            let ph = &t.phases[0];
            let n = ph.controls.len();
            let h = ph.duration / n as f64;
            for k in 0..n {
                let x = fine.step_state(&robot, &ph.states[k], &ph.controls[k], h);
                prop_assert!((x - ph.states[k + 1]).amax() < 5e-4, "interval {k} off the fine integration");
            }
            prop_assert!((robot.reset(&ph.states[n]) - ph.states[0]).amax() < 1e-7);
            prop_assert!(robot.guard(&ph.states[n]).abs() < 1e-7);
            let (lo, hi) = cfg.bounds.state_bounds();
            for x in &ph.states {
                prop_assert!((0..10).all(|i| x[i] >= lo[i] - 1e-7 && x[i] <= hi[i] + 1e-7), "a state bound: {x}");
            }
            let lim = cfg.bounds.torque_limit + 1e-7;
            prop_assert!(ph.controls.iter().all(|u| u.amax() <= lim));
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!("SQP statuses of {cases} perturbed starts: {:?}", statuses.borrow());
}

fn check_ddp(cases: u32) {
    let g = collocation_gait(0.5);
    let (xs, us, dt) = pipeline::interpolate(&g.robot, &g.trajectory, g.cfg.ddp.grid).expect("a valid grid");
    let rk4 = Rk4::new(1);
    let strategy = (proptest::collection::vec(-1.0..1.0f64, 1010), proptest::collection::vec(-1.0..1.0f64, 500));
    let statuses = std::cell::RefCell::new(std::collections::BTreeMap::<String, u32>::new());
    runner(cases, 23)
        .run(&strategy, |(dx, du)| {
            let states: Vec<SVector<f64, 10>> = xs
                .iter()
                .enumerate()
                .map(|(k, x)| x + SVector::from_fn(|i, _| dx[k * 10 + i] * if i < 5 { 0.01 } else { 0.1 }))
                .collect();
            let controls: Vec<SVector<f64, 5>> =
                us.iter().enumerate().map(|(k, u)| u + SVector::from_fn(|i, _| du[k * 5 + i] * 2.0)).collect();
            let problem = pipeline::ddp_problem(&g.cfg, states, controls, dt);
            let sol = pipeline::run_ddp(&g.robot, &g.cfg, &problem, &mut |_| true)
                .map_err(|e| TestCaseError::fail(format!("misuse error on a valid start: {e:#}")))?;
            *statuses.borrow_mut().entry(format!("{:?}", sol.status)).or_default() += 1;
            if sol.status != DdpStatus::Converged {
                return Ok(());
            }
            prop_assert!(sol.states.iter().all(|x| x.iter().all(|v| v.is_finite())));
            for k in 0..sol.controls.len() {
                let x1 = rk4.step_state(&g.robot, &sol.states[k], &sol.controls[k], dt);
                prop_assert!((x1 - sol.states[k + 1]).amax() < 1e-8, "step {k} is not the dynamics");
            }
            prop_assert!(sol.models.iter().all(|m| m.gain.iter().all(|v| v.is_finite())));
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!("DDP statuses of {cases} perturbed starts: {:?}", statuses.borrow());
}

#[test]
fn the_biped_sqp_from_perturbed_starts_returns_a_status_and_checks_out() {
    check_sqp(4);
}

#[test]
fn the_biped_ddp_from_perturbed_starts_returns_a_status_and_checks_out() {
    check_ddp(4);
}

#[test]
#[ignore = "long mode: 100 starts"]
fn the_biped_sqp_from_perturbed_starts_long() {
    check_sqp(100);
}

#[test]
#[ignore = "long mode: 100 starts"]
fn the_biped_ddp_from_perturbed_starts_long() {
    check_ddp(100);
}
