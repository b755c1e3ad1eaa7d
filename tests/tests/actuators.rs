//! Actuator limits belong to the robot: whatever a controller commands, the
//! simulated biped receives at most its torque limit on each joint.

use biped5::Biped;
use biped5::{NU, NX};
use nalgebra::SVector;
use sim::{OpenLoop, Policy, PolicyContext, SimSettings, Simulator};

/// Commands a constant torque on every joint.
struct Constant(SVector<f64, 5>);

impl Policy<NX, NU> for Constant {
    fn control(&mut self, _t: f64, _x: &SVector<f64, 10>, _ctx: &PolicyContext) -> SVector<f64, 5> {
        self.0
    }
}

#[test]
fn a_controller_commanding_1000_n_m_gets_300_n_m_at_the_plant() {
    let robot = Biped::default();
    assert_eq!(robot.torque_limit(), 300.0);
    // the pinned-foot model: 300 N m on every joint breaks the physical limits at once
    let settings = SimSettings { physical_limits: false, ..SimSettings::default() };
    let sim = Simulator::new(&robot, settings).unwrap();
    let x0 = SVector::<f64, 10>::from([0.1, 0.3, -0.2, 0.2, -0.4, 0.5, -0.5, 0.2, 0.0, 0.0]);
    let command = SVector::<f64, 5>::from([1000.0, -1000.0, 1000.0, 150.0, -1000.0]);
    let applied = SVector::<f64, 5>::from([300.0, -300.0, 300.0, 150.0, -300.0]);
    let horizon = 0.02;
    let run = sim.run(&mut Constant(command), &x0, horizon, &[]);
    for u in &run.controls {
        assert_eq!(*u, applied);
    }
    assert_eq!(run.peak_commanded_control, 1000.0);
    assert_eq!(run.peak_control, 300.0);
    assert!((run.saturated_time - horizon).abs() < 1e-12, "saturated {} s of {horizon}", run.saturated_time);
    // the motion is that of the saturated torque commanded directly
    let mut open = OpenLoop { controls: vec![applied], dt: horizon };
    let direct = sim.run(&mut open, &x0, horizon, &[]);
    assert_eq!(run.final_state, direct.final_state);
    assert!((run.torque_cost - direct.torque_cost).abs() < 1e-9 * direct.torque_cost);
    assert_eq!(direct.saturated_time, 0.0);
    // a higher limit lets more through
    let strong = Biped::default().with_torque_limit(2000.0).unwrap();
    let run = Simulator::new(&strong, settings).unwrap().run(&mut Constant(command), &x0, horizon, &[]);
    assert_eq!(run.controls[0], command);
    assert!(Biped::default().with_torque_limit(f64::NAN).is_err());
    assert!(Biped::default().with_torque_limit(0.0).is_err());
}
