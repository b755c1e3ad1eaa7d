//! The ground that bends into a slope and the robot's mechanical limits
//! (docs/model.md sections 5 and 10), checked against the geometry written
//! out from the skeleton.

use biped5::{Biped, Ground, HipForce, MechanicalLimits};
use hybrid_core::{HybridSystem, SimulationModel};
use nalgebra::SVector;

/// The first limit broken, over the model's groups in order.
fn violation(
    robot: &Biped,
    x: &SVector<f64, 10>,
    u: &SVector<f64, 5>,
    force: &HipForce,
) -> Option<hybrid_core::LimitViolation> {
    (0..robot.limit_groups().len()).find_map(|g| robot.limit_violation(g, x, u, force))
}

fn state(q: [f64; 5], qdot: [f64; 5]) -> SVector<f64, 10> {
    SVector::from_fn(|i, _| if i < 5 { q[i] } else { qdot[i - 5] })
}

/// A mid-step posture: the stance knee flexed, the swing foot ahead and up.
const MID_STEP: [f64; 5] = [0.05, 0.2, -0.2, 0.5, -0.9];

#[test]
fn on_a_ground_that_bends_the_guard_and_the_heights_are_those_of_the_world_geometry() {
    let slope = 10f64.to_radians();
    let onto = Ground::OntoSlope { onset: 0.5, slope };
    let robot = Biped::default().with_ground(onto).unwrap();
    let x = state(MID_STEP, [0.0; 5]);
    // stance ankles before the bend, at it and beyond it, each on the ground
    for ankle_x in [-0.3, 0.2, 0.45, 0.5, 0.7, 1.3] {
        let origin = [ankle_x, onto.height(ankle_x)];
        let at = robot.at(origin);
        assert_eq!(at.in_frame(&origin).as_ref(), Some(&at));
        assert_eq!(at.slope(), if ankle_x >= 0.5 { slope } else { 0.0 });
        let skeleton = at.skeleton(&MID_STEP);
        let world = |p: [f64; 2]| [origin[0] + p[0], origin[1] + p[1]];
        let foot = world(skeleton[5]);
        let expected = foot[1] - onto.height(foot[0]);
        assert!((at.guard(&x) - expected).abs() < 1e-12, "ankle at {ankle_x}: {} against {expected}", at.guard(&x));
        for p in &skeleton[1..] {
            let w = world(*p);
            assert!((at.height_above_ground(p) - (w[1] - onto.height(w[0]))).abs() < 1e-12);
        }
    }
    // before the bend it is flat ground; a plain slope is the same under every step
    let flat = Biped::default();
    assert!((robot.guard(&x) - flat.guard(&x)).abs() < 1e-15);
    let plain = Biped::default().with_slope(slope).unwrap();
    assert!(plain.in_frame(&[2.0, 0.3]).is_none());
}

#[test]
fn a_posture_within_the_limits_breaks_none_and_each_stop_is_named() {
    let robot = Biped::default();
    let l = MechanicalLimits::default();
    let none = HipForce::zeros();
    // standing straight at rest with gravity's ankle torque zero: inside every limit
    let rest = state([0.0; 5], [0.0; 5]);
    assert_eq!(violation(&robot, &rest, &SVector::zeros(), &none), None);
    let cases: [([f64; 5], &str, f64); 10] = [
        ([0.0, -0.1, 0.0, 0.0, 0.0], "stance knee bent backwards", 0.1),
        ([0.0, 0.0, 0.0, 0.0, 0.1], "swing knee bent backwards", 0.1),
        ([0.0, 2.4, 0.0, 0.0, 0.0], "stance knee beyond its flexion", 2.4),
        ([0.0, 0.0, 0.0, 0.0, -2.4], "swing knee beyond its flexion", 2.4),
        ([0.0, 0.0, -1.7, 0.0, 0.0], "stance hip beyond its flexion", 1.7),
        ([0.0, 0.0, 0.7, 0.0, 0.0], "stance hip beyond its extension", 0.7),
        ([0.0, 0.0, 0.0, 1.7, 0.0], "swing hip beyond its flexion", 1.7),
        ([0.0, 0.0, 0.0, -0.7, 0.0], "swing hip beyond its extension", 0.7),
        ([-1.1, 0.0, 0.0, 0.0, 0.0], "stance ankle beyond its dorsiflexion", 1.1),
        ([0.8, 0.0, 0.0, 0.0, 0.0], "stance ankle beyond its plantarflexion", 0.8),
    ];
    for (q, name, value) in cases {
        let v = violation(&robot, &state(q, [0.0; 5]), &SVector::zeros(), &none).expect(name);
        assert_eq!(v.limit, name);
        assert!((v.value - value).abs() < 1e-12, "{name}: {}", v.value);
        assert_eq!(v.grace, 0.0, "{name}: a stop counts at once");
    }
    // the ankle's range is measured from the ground's normal under the foot (leaning so, the
    // robot falls and its foot slips: a contact limit, not a stop)
    let uphill = robot.with_slope(0.3).unwrap();
    let leaning = state([-0.8, 0.0, 0.0, 0.0, 0.0], [0.0; 5]);
    assert!(violation(&robot, &leaning, &SVector::zeros(), &none).is_none_or(|v| v.grace > 0.0));
    let v = violation(&uphill, &leaning, &SVector::zeros(), &none).unwrap();
    assert_eq!(v.limit, "stance ankle beyond its dorsiflexion");
    assert!((v.value - 1.1).abs() < 1e-12);
    // a joint too fast: a limit with the grace
    let fast = state([0.0; 5], [0.0, 0.0, 0.0, -(l.joint_speed + 1.0), 0.0]);
    let v = violation(&robot, &fast, &SVector::zeros(), &none).unwrap();
    assert_eq!((v.limit, v.grace), ("swing hip faster than its actuator", l.grace));
}

#[test]
fn the_stance_contact_limits_follow_the_ground_force_the_model_reports() {
    let robot = Biped::default();
    let none = HipForce::zeros();
    let rest = state([0.0; 5], [0.0; 5]);
    let weight = robot.params.total_mass() * robot.params.gravity;
    // pulled up by twice its weight: the pinned foot pulls on the ground
    let up = HipForce::new(0.0, 2.0 * weight);
    let v = violation(&robot, &rest, &SVector::zeros(), &up).unwrap();
    assert_eq!(v.limit, "stance foot pulling on the ground");
    // an ankle torque whose centre of pressure is off the 0.1 m foot: u1 / f_n > 0.1
    let contact = robot.contact(&rest, &SVector::zeros());
    assert!((contact.normal - weight).abs() < 1e-6 * weight);
    let u = SVector::from([0.5 * weight, 0.0, 0.0, 0.0, 0.0]);
    let c = robot.contact(&rest, &u);
    assert!(c.normal > 0.0 && c.cop > robot.contact.cop_limit, "{c:?}");
    let v = violation(&robot, &rest, &u, &none).unwrap();
    assert_eq!(v.limit, "centre of pressure off the foot");
    assert!((v.value - (u[0] / c.normal).abs()).abs() < 1e-12);
    // leaning far forward without torques, the robot falls faster than friction lets the foot hold
    let leaning = state([-0.8, 0.0, 0.0, 0.0, 0.0], [0.0; 5]);
    let mut out = vec![0.0; robot.output_names().len()];
    robot.outputs(&leaning, &SVector::zeros(), &none, &mut out);
    let col = |name: &str| out[robot.output_names().iter().position(|n| *n == name).unwrap()];
    let ratio = (col("f_tangential") / col("f_normal")).abs();
    assert!(col("f_normal") > 0.0 && ratio > robot.contact.friction, "{out:?}");
    let v = violation(&robot, &leaning, &SVector::zeros(), &none).unwrap();
    assert_eq!(v.limit, "stance foot slipping");
    assert!((v.value - ratio).abs() < 1e-12);
}
