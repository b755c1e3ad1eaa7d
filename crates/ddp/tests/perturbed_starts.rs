//! Discounted periodic DDP from generated, perturbed starts (proptest,
//! fixed seed; 100 starts here, 2,000 with `--ignored`) on a linear system
//! with a linear reset whose start of the period is fixed: every solve
//! returns a status, never a panic, never a non-finite number in a converged
//! solution; every converged one passes an independent check (the
//! trajectory re-integrated by RK4 outside the solver, gains and value
//! Hessians finite) and is the solution the unperturbed start reaches.

use ddp::{DdpSettings, DdpStatus, InitialState, Penalties, PeriodicProblem, solve_periodic};
use hybrid_core::Problem;
use hybrid_core::Rk4;
use hybrid_core::systems::LinearQuadratic;
use hybrid_core::systems::LinearReset;
use hybrid_core::systems::QuadraticCost;
use nalgebra::{SMatrix, SVector, vector};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

const N: usize = 30;
const DT: f64 = 0.03;

fn system() -> LinearQuadratic<2, 1> {
    Problem::new(
        LinearReset {
            a: SMatrix::<f64, 2, 2>::new(0.0, 1.0, 2.0, -0.3),
            b: SMatrix::<f64, 2, 1>::new(0.0, 1.0),
            reset: SMatrix::<f64, 2, 2>::new(0.6, 0.3, -0.2, -0.7),
            guard_normal: vector![1.0, 0.0],
            guard_offset: 0.0,
        },
        QuadraticCost {
            q: SMatrix::<f64, 2, 2>::new(1.0, 0.2, 0.2, 0.5),
            r: SMatrix::<f64, 1, 1>::new(0.1),
            p: SMatrix::<f64, 2, 2>::new(0.4, 0.1, 0.1, 0.2),
            discount: 0.5,
        },
    )
}

fn settings() -> DdpSettings {
    DdpSettings {
        penalties: Penalties::none(),
        initial_state: InitialState::Fixed,
        feedback_penalties: None,
        sweep_tolerance: 1e-12,
        ..Default::default()
    }
}

fn problem(states: Vec<SVector<f64, 2>>, controls: Vec<SVector<f64, 1>>) -> PeriodicProblem<2, 1> {
    PeriodicProblem {
        dt: DT,
        states,
        controls,
        state_lower: SVector::repeat(f64::NEG_INFINITY),
        state_upper: SVector::repeat(f64::INFINITY),
        control_lower: SVector::repeat(f64::NEG_INFINITY),
        control_upper: SVector::repeat(f64::INFINITY),
    }
}

fn run(cases: u32) {
    let sys = system();
    let x0 = vector![0.5, -0.4];
    let nominal = problem(
        (0..=N).map(|k| vector![0.5 + 0.3 * (k as f64 * 0.2).sin(), -0.4]).collect(),
        (0..N).map(|k| vector![0.2 * (k as f64 * 0.3).cos()]).collect(),
    );
    let reference = solve_periodic(&sys, &nominal, &settings(), &mut |_| true).unwrap();
    assert_eq!(reference.status, DdpStatus::Converged);
    let scale = reference.states.iter().map(|x| x.amax()).fold(0.0, f64::max);
    let rk4 = Rk4::new(1);
    let converged = std::cell::Cell::new(0u32);
    let strategy = (proptest::collection::vec(-1.0..1.0f64, 2 * N), proptest::collection::vec(-5.0..5.0f64, N));
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[13; 32]))
        .run(&strategy, |(noise, controls)| {
            let mut states = nominal.states.clone();
            for k in 1..=N {
                states[k] += vector![noise[2 * (k - 1)], noise[2 * (k - 1) + 1]];
            }
            states[0] = x0;
            let prob = problem(states, controls.iter().map(|u| vector![*u]).collect());
            let sol = solve_periodic(&sys, &prob, &settings(), &mut |_| true)
                .map_err(|e| TestCaseError::fail(format!("misuse error on a valid start: {e}")))?;
            if sol.status != DdpStatus::Converged {
                return Ok(());
            }
            converged.set(converged.get() + 1);
            for k in 0..N {
                let x1 = rk4.step_state(&sys, &sol.states[k], &sol.controls[k], DT);
                prop_assert!((x1 - sol.states[k + 1]).amax() < 1e-10 * scale.max(1.0), "step {k} is not the dynamics");
            }
            prop_assert!(sol.models.iter().all(|m| m.gain.iter().chain(m.v_xx.iter()).all(|v| v.is_finite())));
            for (a, b) in sol.states.iter().zip(&reference.states) {
                prop_assert!((a - b).amax() < 1e-6 * scale, "state {a} against the reference's {b}");
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    assert!(converged.get() * 2 >= cases, "only {} of {cases} perturbed starts converged", converged.get());
}

#[test]
fn perturbed_starts_return_a_status_and_converged_ones_pass_an_independent_check() {
    run(100);
}

#[test]
#[ignore = "long mode: 2,000 starts"]
fn perturbed_starts_long() {
    run(2_000);
}
