//! The SQP from generated, perturbed starts of the bouncing ball's periodic
//! orbit (proptest, fixed seed; 100 starts here, 2,000 with `--ignored`):
//! every solve returns a status, never a panic, and never a non-finite
//! number in a converged solution; every converged solution passes an
//! independent check (each interval re-integrated by RK4 outside the
//! transcription, periodic through the reset, the impact on the ground
//! moving down) and is the optimum the unperturbed start reaches.

use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{SqpSettings, SqpStatus, solve};
use hybrid_core::systems::Ball;
use hybrid_core::systems::BallTask;
use hybrid_core::systems::BouncingBall;
use hybrid_core::{HybridSystem, Rk4};
use nalgebra::vector;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

const N: usize = 20;
const SUBSTEPS: usize = 2;
const PERIOD: f64 = 0.8;

fn guess(ball: &BouncingBall, v_scale: f64, noise: &[f64], controls: &[f64]) -> PeriodicTrajectory<2, 1> {
    let g = ball.gravity;
    let v0 = 0.5 * g * PERIOD * v_scale;
    PeriodicTrajectory {
        phases: vec![Phase {
            states: (0..=N)
                .map(|k| {
                    let t = k as f64 * PERIOD / N as f64;
                    vector![(v0 * t - 0.5 * g * t * t).max(0.0) + noise[k], v0 - g * t + 3.0 * noise[N + 1 + k]]
                })
                .collect(),
            controls: controls.iter().map(|u| vector![*u]).collect(),
            duration: PERIOD,
        }],
    }
}

fn run(cases: u32) {
    let ball = Ball::new(
        BouncingBall { restitution: 0.8, ..Default::default() },
        BallTask { discount: 0.0, ..Default::default() },
    );
    let settings = TranscriptionSettings::<2, 1>::single_phase(N, SUBSTEPS, (PERIOD, PERIOD));
    let mut tr = Transcription::new(&ball, settings.clone()).unwrap();
    let w0 = tr.pack(&guess(&ball.system, 1.0, &[0.0; 2 * (N + 1)], &[0.0; N])).unwrap();
    let reference = solve(&mut tr, &w0, &SqpSettings::default(), &mut |_| true).unwrap();
    assert_eq!(reference.status, SqpStatus::Converged);
    let rk4 = Rk4::new(SUBSTEPS);
    let dt = PERIOD / N as f64;
    let converged = std::cell::Cell::new(0u32);
    let statuses = std::cell::RefCell::new(std::collections::BTreeMap::<String, u32>::new());
    let strategy = (
        0.3..2.0f64,
        proptest::collection::vec(-0.1..0.1f64, 2 * (N + 1)),
        proptest::collection::vec(-20.0..20.0f64, N),
    );
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[11; 32]))
        .run(&strategy, |(v_scale, noise, controls)| {
            let mut tr = Transcription::new(&ball, settings.clone()).unwrap();
            let start = guess(&ball.system, v_scale, &noise, &controls);
            let w0 = tr.pack(&start).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let sol = solve(&mut tr, &w0, &SqpSettings::default(), &mut |_| true)
                .map_err(|e| TestCaseError::fail(format!("misuse error on a valid start: {e}")))?;
            *statuses.borrow_mut().entry(format!("{:?}", sol.status)).or_default() += 1;
            if sol.status != SqpStatus::Converged {
                return Ok(());
            }
            converged.set(converged.get() + 1);
            prop_assert!(sol.w.iter().all(|v| v.is_finite()) && sol.objective.is_finite());
            let t = tr.unpack(&sol.w);
            let ph = &t.phases[0];
            for k in 0..N {
                let x1 = rk4.step_state(&ball, &ph.states[k], &ph.controls[k], dt);
                prop_assert!(
                    (x1 - ph.states[k + 1]).amax() < 1e-7,
                    "interval {k}: defect {}",
                    (x1 - ph.states[k + 1]).amax()
                );
            }
            let (x0, xn) = (ph.states[0], ph.states[N]);
            prop_assert!((ball.reset(&xn) - x0).amax() < 1e-7, "not periodic through the reset");
            prop_assert!(xn[0].abs() < 1e-7 && xn[1] < 0.0, "the impact is not on the ground moving down: {xn}");
            prop_assert!(
                (sol.objective - reference.objective).abs() < 1e-6 * reference.objective.abs().max(1.0),
                "J = {} against the optimum {}",
                sol.objective,
                reference.objective
            );
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    eprintln!("statuses of {cases} perturbed starts: {:?}", statuses.borrow());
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
