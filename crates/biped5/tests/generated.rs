//! Generated physics checks of the model (proptest, fixed seeds): over
//! random states, the unactuated flow conserves energy to RK4 order; through
//! the impact the angular momentum about the impact point is conserved and
//! the foot stops; the relabelling is an involution; and the impact's
//! admissibility report agrees with an independent check from the momentum
//! balance; the recorded outputs computed with the flow are the separate
//! calls' (and the model's kinematics and contact force). 200-300 cases each
//! here, 5,000 with `--ignored`.

mod common;

use biped5::{Biped, ContactViolation};
use common::{after_impact, energy_drift};
use hybrid_core::HybridSystem;
use nalgebra::SVector;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config { cases, failure_persistence: None, ..Config::default() };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &[seed; 32]))
}

/// Joint angles near walking postures and joint velocities.
fn state() -> impl Strategy<Value = SVector<f64, 10>> {
    ((-0.5..0.5f64, 0.05..1.2f64, -0.6..0.6f64, -0.8..0.8f64, -1.2..-0.05f64), proptest::array::uniform5(-2.0..2.0f64))
        .prop_map(|((a, b, c, d, e), v)| SVector::from([a, b, c, d, e, v[0], v[1], v[2], v[3], v[4]]))
}

fn check_energy(cases: u32) {
    let robot = Biped::default();
    let scale = robot.params.total_mass() * robot.params.gravity;
    runner(cases, 3)
        .run(&state(), |x0| {
            // 0.1 s of the unactuated fall from the state
            let (d1, _) = energy_drift(&robot, &x0, 1e-3, 0.1);
            let (d2, _) = energy_drift(&robot, &x0, 5e-4, 0.1);
            prop_assert!(d1 / scale < 1e-5, "drift {d1} J from {x0:?}");
            // fourth order: halving dt divides the drift by 16 in the limit
            // (above the round-off level, where the ratio means nothing)
            if d1 > 1e-9 * scale {
                prop_assert!(d1 / d2 > 8.0, "drift {d1} -> {d2} J when halving dt, from {x0:?}");
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn the_unactuated_flow_conserves_energy_to_rk4_order() {
    check_energy(200);
}

#[test]
#[ignore = "long mode"]
fn the_unactuated_flow_conserves_energy_to_rk4_order_long() {
    check_energy(5_000);
}

/// The state with its swing foot put on the ground by Newton on `q4`, or
/// `None` when it does not converge there with the foot ahead of the stance
/// foot.
fn on_the_ground(robot: &Biped, mut x: SVector<f64, 10>) -> Option<SVector<f64, 10>> {
    for _ in 0..50 {
        let g = robot.guard(&x);
        let (_, gx, _) = hybrid_core::events::guard_derivatives(robot, &x);
        if gx[3].abs() < 1e-6 {
            return None;
        }
        x[3] -= g / gx[3];
    }
    (robot.guard(&x).abs() < 1e-12 && robot.guard_enabled(&x) && x[3].abs() < 3.0).then_some(x)
}

fn check_impacts(cases: u32) {
    let robot = Biped::default();
    let m = robot.params.total_mass();
    let (n, t) = robot.ground_frame();
    let mu = robot.contact.friction;
    let (checked, admissible) = (std::cell::Cell::new(0u32), std::cell::Cell::new(0u32));
    runner(cases, 5)
        .run(&state(), |x| {
            let Some(x) = on_the_ground(&robot, x) else { return Ok(()) };
            let imp = robot.impact(&x);
            checked.set(checked.get() + 1);
            admissible.set(admissible.get() + u32::from(imp.violations.is_empty()));
            let q: [f64; 5] = std::array::from_fn(|i| x[i]);
            let qd_minus: [f64; 5] = std::array::from_fn(|i| x[5 + i]);
            let k = after_impact(&robot, &x, &imp);
            let base = imp.old_stance_foot_vel;
            // the foot that lands stops
            let v = [k.swing_foot.vel[0] + base[0], k.swing_foot.vel[1] + base[1]];
            prop_assert!(v[0].abs() < 1e-9 && v[1].abs() < 1e-9, "foot velocity after impact {v:?}");
            // angular momentum about the impact point is conserved
            let p2 = k.swing_foot.pos;
            let before = robot.angular_momentum(&q, &qd_minus, &[0.0, 0.0], &p2);
            let after = robot.angular_momentum(&q, &imp.qdot_plus, &base, &p2);
            prop_assert!((before - after).abs() < 1e-9 * before.abs().max(1.0), "{before} -> {after}");
            // the impulse from the momentum balance, independently of the solve
            let vc0 = robot.kinematics(&x).com.vel;
            let vc1 = [k.com.vel[0] + base[0], k.com.vel[1] + base[1]];
            let f = [m * (vc1[0] - vc0[0]), m * (vc1[1] - vc0[1])];
            prop_assert!((f[0] - imp.impulse[0]).abs() < 1e-8 && (f[1] - imp.impulse[1]).abs() < 1e-8);
            // the admissibility report against the conditions written out
            let fnorm = f[0] * n[0] + f[1] * n[1];
            let ftan = f[0] * t[0] + f[1] * t[1];
            let vn = base[0] * n[0] + base[1] * n[1];
            let margin = 1e-9;
            let mut expected = Vec::new();
            if fnorm <= 0.0 {
                expected.push(ContactViolation::PullingImpulse);
            }
            if ftan.abs() > mu * fnorm.max(0.0) {
                expected.push(ContactViolation::ImpulseOutsideFrictionCone);
            }
            if vn < 0.0 {
                expected.push(ContactViolation::StanceFootIntoGround);
            }
            // the borderline cases within round-off either way
            let borderline = fnorm.abs() < margin || (ftan.abs() - mu * fnorm).abs() < margin || vn.abs() < margin;
            if !borderline {
                let mut got = imp.violations.clone();
                got.sort_by_key(|v| v.name());
                expected.sort_by_key(|v| v.name());
                prop_assert_eq!(got, expected, "impulse {:?}, old stance foot velocity {:?}", f, base);
            }
            // E E = I on the post-impact angles
            let xp = imp.x_plus;
            let back = Biped::relabel(&Biped::relabel(&xp[..5]));
            for i in 0..5 {
                prop_assert!((back[i] - xp[i]).abs() < 1e-15);
            }
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
    // many random postures have a landing foot (85 of 200 with this seed), and both verdicts occur
    let (checked, admissible) = (checked.get(), admissible.get());
    assert!(checked >= cases / 4, "only {checked} of {cases} states had the swing foot on the ground ahead");
    assert!(admissible > 0 && admissible < checked, "{admissible} of {checked} impacts admissible");
}

#[test]
fn impacts_conserve_angular_momentum_and_report_admissibility_as_checked_independently() {
    check_impacts(200);
}

#[test]
#[ignore = "long mode"]
fn impacts_long() {
    check_impacts(5_000);
}

/// Joint torques, and a hip force that is zero in a third of the cases.
fn torques_and_force() -> impl Strategy<Value = (SVector<f64, 5>, biped5::HipForce)> {
    (proptest::array::uniform5(-150.0..150.0f64), 0..3u8, -300.0..300.0f64, -300.0..300.0f64).prop_map(
        |(u, k, fx, fy)| {
            let f = if k == 0 { biped5::HipForce::zeros() } else { biped5::HipForce::new(fx, fy) };
            (SVector::from(u), f)
        },
    )
}

fn check_outputs_and_flow(cases: u32) {
    use hybrid_core::SimulationModel;
    let robot = Biped::default().with_slope(0.05).expect("a valid slope");
    let names = robot.output_names();
    let at = |n: &str| names.iter().position(|m| *m == n).expect("an output");
    runner(cases, 9)
        .run(&(state(), torques_and_force()), |(x, (u, f))| {
            let (mut fused, mut plain) = (vec![0.0; names.len()], vec![0.0; names.len()]);
            let flow = robot.outputs_and_flow(&x, &u, &f, &mut fused);
            robot.outputs(&x, &u, &f, &mut plain);
            let want = if f == biped5::HipForce::zeros() { robot.flow(&x, &u) } else { robot.forced_flow(&x, &u, &f) };
            prop_assert_eq!(flow, want);
            prop_assert_eq!(&fused, &plain);
            // and with the guard and the failure, with and without the outputs
            let (guard, failure) = robot.guard_and_failure(&x);
            prop_assert_eq!(guard, robot.guard(&x));
            let mut with_guard = vec![0.0; names.len()];
            prop_assert_eq!(robot.guard_failure_and_flow(&x, &u, &f, Some(&mut with_guard)), (guard, failure, want));
            prop_assert_eq!(&with_guard, &plain);
            prop_assert_eq!(robot.guard_failure_and_flow(&x, &u, &f, None), (guard, failure, want));
            // the outputs are the model's kinematics and contact (with the hip force's joint torques)
            let k = robot.kinematics(&x);
            prop_assert_eq!(
                [plain[at("com_x")], plain[at("com_y")], plain[at("com_vx")], plain[at("hip_x")], plain[at("hip_vx")]],
                [k.com.pos[0], k.com.pos[1], k.com.vel[0], k.hip.pos[0], k.hip.vel[0]]
            );
            let q: [f64; 5] = std::array::from_fn(|i| x[i]);
            let c = robot.contact(&x, &(u + robot.hip_force_to_joints(&q, &[f[0], f[1]])));
            let tol = 1e-9 * (1.0 + c.force[0].abs() + c.force[1].abs());
            prop_assert!((plain[at("f1h")] - (c.force[0] - f[0])).abs() <= tol, "{} {}", plain[at("f1h")], c.force[0]);
            prop_assert!((plain[at("f1v")] - (c.force[1] - f[1])).abs() <= tol, "{} {}", plain[at("f1v")], c.force[1]);
            Ok(())
        })
        .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn the_outputs_the_guard_and_the_flow_computed_together_are_the_separate_calls_bit_for_bit() {
    check_outputs_and_flow(300);
}

#[test]
#[ignore = "long mode"]
fn the_outputs_the_guard_and_the_flow_computed_together_are_the_separate_calls_bit_for_bit_long() {
    check_outputs_and_flow(5_000);
}
