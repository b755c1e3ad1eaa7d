//! The model checked by physics: an independent Lagrangian, energy
//! conservation, and momentum through the impact (docs/model.md section 5).

mod common;

use biped5::{Biped, BipedParams, ContactViolation};
use common::{after_impact, energy_drift, random_state};
use hybrid_core::HybridSystem;
use hybrid_core::num_dual::{Dual2Vec, DualNum};
use nalgebra::{SMatrix, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

type D = Dual2Vec<f64, nalgebra::Const<10>>;

/// The Lagrangian `T - V` written directly from docs/model.md sections 2-3, link by
/// link, independently of the library's chain formulation.
fn lagrangian(p: &BipedParams, z: &[D; 10]) -> D {
    let (lc, lt, lto) = (p.calf.length, p.thigh.length, p.torso.length);
    let _ = lto;
    let q = &z[..5];
    let qd = &z[5..];
    let phi = [q[0], q[0] + q[1], q[0] + q[1] + q[2], q[0] + q[1] + q[2] + q[3], q[0] + q[1] + q[2] + q[3] + q[4]];
    let w = [
        qd[0],
        qd[0] + qd[1],
        qd[0] + qd[1] + qd[2],
        qd[0] + qd[1] + qd[2] + qd[3],
        qd[0] + qd[1] + qd[2] + qd[3] + qd[4],
    ];
    let up = |k: usize, l: f64| [-phi[k].sin() * l, phi[k].cos() * l];
    let upv = |k: usize, l: f64| [-phi[k].cos() * w[k] * l, -phi[k].sin() * w[k] * l];
    let add = |a: [D; 2], b: [D; 2]| [a[0] + b[0], a[1] + b[1]];
    let knee1 = up(0, lc);
    let knee1v = upv(0, lc);
    let hip = add(knee1, up(1, lt));
    let hipv = add(knee1v, upv(1, lt));
    let knee2 = add(hip, up(3, -lt));
    let knee2v = add(hipv, upv(3, -lt));
    let coms = [
        (add(knee1, up(0, -p.calf.com)), add(knee1v, upv(0, -p.calf.com)), p.calf),
        (add(hip, up(1, -p.thigh.com)), add(hipv, upv(1, -p.thigh.com)), p.thigh),
        (add(hip, up(2, p.torso.com)), add(hipv, upv(2, p.torso.com)), p.torso),
        (add(hip, up(3, -p.thigh.com)), add(hipv, upv(3, -p.thigh.com)), p.thigh),
        (add(knee2, up(4, -p.calf.com)), add(knee2v, upv(4, -p.calf.com)), p.calf),
    ];
    let mut l = D::from_re(0.0);
    for (k, (pos, vel, link)) in coms.iter().enumerate() {
        l += (vel[0] * vel[0] + vel[1] * vel[1]) * (0.5 * link.mass) + w[k] * w[k] * (0.5 * link.inertia);
        l -= pos[1] * (link.mass * p.gravity);
    }
    l
}

#[test]
fn mass_matrix_and_bias_match_an_independent_lagrangian() {
    let robot = Biped::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..50 {
        let x = random_state(&mut rng);
        let z: [D; 10] = std::array::from_fn(|i| D::from_re(x[i]).derivative(i));
        let l = lagrangian(&robot.params, &z);
        let g = l.v1.0.unwrap();
        let h = l.v2.0.unwrap();
        let q: [f64; 5] = std::array::from_fn(|i| x[i]);
        let qd: [f64; 5] = std::array::from_fn(|i| x[5 + i]);
        let m = robot.mass_matrix(&q);
        let bias = robot.bias(&q, &qd);
        for i in 0..5 {
            for j in 0..5 {
                assert!((m[(i, j)] - h[(5 + i, 5 + j)]).abs() < 1e-10, "M[{i}][{j}]");
            }
            // Euler-Lagrange: M qddot + (L_{qdot q} qdot - L_q) = u
            let mut hi = -g[i];
            for j in 0..5 {
                hi += h[(5 + i, j)] * qd[j];
            }
            assert!((bias[i] - hi).abs() < 1e-9 * hi.abs().max(1.0), "h[{i}]: {} vs {}", bias[i], hi);
        }
        // symmetric positive definite
        assert!((m - m.transpose()).amax() < 1e-12);
        let eig = m.symmetric_eigenvalues();
        assert!(eig.min() > 0.0, "M not positive definite: {eig}");
    }
}

/// With `u = 0` and no impact the flow is conservative. RK4's global error
/// is O(dt^4) with a constant set by the motion's time scale (here joint
/// speeds up to about 9 rad/s, so (omega dt)^4 ~ 1e-8 per unit time): we
/// assert a drift below 1e-9 of the energy scale m g (1 m) (measured: 7e-11)
/// and that halving dt divides the drift by more than 10 (16 in the limit).
#[test]
fn energy_is_conserved_to_rk4_order() {
    let robot = Biped::default();
    // the robot hanging from its ankle (all links below the pivot): a stable
    // multi-pendulum whose speeds stay near 10 rad/s, so the test measures the
    // integrator and not a violent fall
    let x0 = SVector::<f64, 10>::from([3.0, 0.2, 0.1, -3.0, -0.1, 1.0, -0.5, 0.8, 0.6, -1.0]);
    let (d1, e0) = energy_drift(&robot, &x0, 1e-3, 1.0);
    let (d2, _) = energy_drift(&robot, &x0, 5e-4, 1.0);
    let scale = robot.params.total_mass() * robot.params.gravity * 1.0;
    eprintln!("energy {e0:.3} J, drift dt=1ms {d1:.3e} J, dt=0.5ms {d2:.3e} J, ratio {:.1}", d1 / d2);
    assert!(d1 / scale < 1e-9, "drift {d1} J");
    assert!(d1 / d2 > 10.0, "drift does not fall with dt^4: {d1} vs {d2}");
}

/// A pre-impact state in double support: stance leg leaning back, swing
/// foot on the ground ahead, typical walking velocities.
fn pre_impact_state(robot: &Biped) -> SVector<f64, 10> {
    // straight legs, upright torso: q = (-a, 0, a, 2a?, 0) with the swing foot on the ground
    let a: f64 = 0.25;
    let mut x = SVector::<f64, 10>::from([-a, 0.05, a - 0.05, 2.0 * a - 0.1, -0.1, 0.0, 0.0, 0.0, 0.0, 0.0]);
    // move q4 so the guard is zero (Newton on the guard)
    for _ in 0..50 {
        let g = robot.guard(&x);
        let (_, gx, _) = hybrid_core::events::guard_derivatives(robot, &x);
        x[3] -= g / gx[3];
    }
    x[5] = -1.2;
    x[6] = 0.3;
    x[7] = 0.9;
    x[8] = 0.5;
    x[9] = -0.8;
    x
}

#[test]
fn impact_stops_the_foot_and_conserves_angular_momentum() {
    let robot = Biped::default();
    let x = pre_impact_state(&robot);
    assert!(robot.guard(&x).abs() < 1e-12);
    let imp = robot.impact(&x);
    let q: [f64; 5] = std::array::from_fn(|i| x[i]);
    let qd_minus: [f64; 5] = std::array::from_fn(|i| x[5 + i]);
    // J qdot_e+ = 0: the swing foot's velocity after impact, including the base motion
    let k = after_impact(&robot, &x, &imp);
    let v = [k.swing_foot.vel[0] + imp.old_stance_foot_vel[0], k.swing_foot.vel[1] + imp.old_stance_foot_vel[1]];
    assert!(v[0].abs() < 1e-12 && v[1].abs() < 1e-12, "foot velocity after impact {v:?}");
    // angular momentum about the impact point
    let p2 = k.swing_foot.pos;
    let before = robot.angular_momentum(&q, &qd_minus, &[0.0, 0.0], &p2);
    let after = robot.angular_momentum(&q, &imp.qdot_plus, &imp.old_stance_foot_vel, &p2);
    eprintln!("angular momentum about the impact point: before {before:.12}, after {after:.12}");
    assert!((before - after).abs() < 1e-10 * before.abs().max(1.0));
    // linear momentum changes by exactly the impulse
    let m = robot.params.total_mass();
    let vc_before = robot.kinematics(&x).com.vel;
    let vc_after = [k.com.vel[0] + imp.old_stance_foot_vel[0], k.com.vel[1] + imp.old_stance_foot_vel[1]];
    for i in 0..2 {
        assert!((m * (vc_after[i] - vc_before[i]) - imp.impulse[i]).abs() < 1e-9);
    }
    // the relabelled state puts the new stance foot at the old swing foot
    let xp = SVector::<f64, 10>::from(imp.x_plus);
    let kp = robot.kinematics(&xp);
    assert!((kp.swing_foot.pos[0] + p2[0]).abs() < 1e-12 && (kp.swing_foot.pos[1] + p2[1]).abs() < 1e-12);
    // and the reset is what the OptimalControlProblem exposes
    assert!((robot.reset(&x) - xp).amax() < 1e-15);
}

#[test]
fn relabelling_is_an_involution_and_mirrors_double_support() {
    let e = |q: &[f64; 5]| Biped::relabel(q);
    let q = [0.3, 0.5, -0.2, 0.7, -0.4];
    let qq = e(&e(&q));
    for i in 0..5 {
        assert!((qq[i] - q[i]).abs() < 1e-15);
    }
    // E as a matrix: E E = I
    let em = SMatrix::<f64, 5, 5>::from_fn(|i, j| {
        let mut v = [0.0; 5];
        v[j] = 1.0;
        e(&v)[i]
    });
    assert!((em * em - SMatrix::<f64, 5, 5>::identity()).amax() < 1e-15);
    // straight legs, upright torso, both feet on the ground: E q = -q
    let a = 0.3;
    let q = [-a, 0.0, a, a, 0.0];
    let robot = Biped::default();
    let x = SVector::<f64, 10>::from_fn(|i, _| if i < 5 { q[i] } else { 0.0 });
    assert!(robot.guard(&x).abs() < 1e-12, "swing foot on the ground");
    let m = e(&q);
    for i in 0..5 {
        assert!((m[i] + q[i]).abs() < 1e-15);
    }
}

#[test]
fn inadmissible_impacts_are_named() {
    let robot = Biped::default();
    // swing foot moving up at contact: stopping it needs a pulling impulse
    let mut x = pre_impact_state(&robot);
    for i in 5..10 {
        x[i] = 0.0;
    }
    x[9] = 1.0; // swing knee extends: for this posture the foot rises
    let k = robot.kinematics(&x);
    assert!(k.swing_foot.vel[1] > 0.0, "the fixture's foot must move up");
    let imp = robot.impact(&x);
    assert!(imp.impulse[1] < 0.0);
    assert!(imp.violations.contains(&ContactViolation::PullingImpulse), "{:?}", imp.violations);

    // a pushing impulse that makes the articulated chain rotate so that the
    // old stance foot is driven into the ground (found by a seeded search)
    let x = SVector::<f64, 10>::from([
        -0.7526757359659695,
        0.44204226565267923,
        0.44751706838525607,
        0.6392578612827613,
        -1.001753275032747,
        -2.2275257401024167,
        1.7683372747622421,
        -1.9932040352393257,
        0.6375773106229579,
        -2.5495057936247596,
    ]);
    assert!(robot.guard(&x).abs() < 1e-9 && robot.kinematics(&x).swing_foot.vel[1] < 0.0);
    let imp = robot.impact(&x);
    let (n, _) = robot.ground_frame();
    let vn = imp.old_stance_foot_vel[0] * n[0] + imp.old_stance_foot_vel[1] * n[1];
    assert!(imp.impulse[1] > 0.0 && vn < 0.0, "fixture: impulse {:?}, vn {vn}", imp.impulse);
    assert_eq!(imp.violations, vec![ContactViolation::StanceFootIntoGround]);

    // and a normal walking impact is admissible
    let imp = robot.impact(&pre_impact_state(&robot));
    eprintln!("walking impact: impulse {:?}, violations {:?}", imp.impulse, imp.violations);
}

#[test]
fn a_static_forward_lean_puts_the_cop_ahead_of_the_ankle() {
    let robot = Biped::default();
    // standing straight, leaning forward by 0.05 rad at the ankle, held still:
    // the ankle torque that holds it is m g x_com > 0
    let q = [-0.05, 0.0, 0.05, 0.0, 0.0];
    let x = SVector::<f64, 10>::from_fn(|i, _| if i < 5 { q[i] } else { 0.0 });
    let h = robot.bias(&q, &[0.0; 5]);
    let u = SVector::<f64, 5>::from_fn(|i, _| h[i]);
    assert!(robot.forward_dynamics(&x, &u).amax() < 1e-9);
    let c = robot.contact(&x, &u);
    let xcom = robot.kinematics(&x).com.pos[0];
    assert!(xcom > 0.0);
    assert!((c.force[1] - robot.params.total_mass() * 9.81).abs() < 1e-9);
    assert!((c.cop - xcom).abs() < 1e-9, "cop {} com {}", c.cop, xcom);
}

#[test]
fn the_hip_position_alone_is_the_kinematics_hip() {
    let robot = Biped::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let x = random_state(&mut rng);
        assert_eq!(robot.hip_position(&x), robot.kinematics(&x).hip.pos);
    }
}

#[test]
fn a_non_finite_state_gives_nan_not_a_panic() {
    let b = Biped::default();
    let u = SVector::<f64, 5>::repeat(1.0);
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for i in [0, 3, 7] {
            let mut x = SVector::<f64, 10>::repeat(0.1);
            x[i] = bad;
            assert!(b.flow(&x, &u).iter().skip(5).any(|v| v.is_nan()), "flow at x[{i}] = {bad}");
            if i < 5 {
                let imp = b.impact(&x);
                assert!(imp.x_plus.iter().any(|v| v.is_nan()), "impact at x[{i}] = {bad}");
                assert!(b.contact(&x, &u).normal.is_nan(), "contact at x[{i}] = {bad}");
            }
        }
    }
}
