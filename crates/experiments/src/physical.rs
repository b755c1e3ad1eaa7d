//! The physical survival test read from a run's record (docs/model.md
//! section 10): the rules written out again from the recorded states,
//! controls, ground force and stance-ankle positions, apart from the
//! model's own check that ends a run while it is simulated
//! (`SimulationModel::limit_violation`). The experiments' tests hold every
//! run that survived against it; the lookahead library judges its predicted
//! steps of the pinned-foot model by it.

use biped5::{Biped, Ground, MechanicalLimits};
use serde::Serialize;

use crate::pipeline::BipedRun;

/// A physical limit broken in a recorded run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Broken {
    /// What was broken, in the words of docs/model.md section 10.
    pub limit: &'static str,
    /// The sample at which it counted \[s\].
    pub time: f64,
    /// The first sample of the uninterrupted violation \[s\] (`time` for a joint past its stop).
    pub since: f64,
}

/// What one recorded sample breaks: a joint past its stop (it counts at
/// once), and the limit of each graced group (the joints' speeds, the
/// stance contact), which counts once it lasts longer than the grace.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Sample {
    stop: Option<&'static str>,
    graced: [Option<&'static str>; 2],
}
/// The test of runs of one plant: its limits, its contact and its ground.
#[derive(Debug, Clone, Copy)]
pub struct PhysicalTest {
    columns: [usize; 2],
    limits: MechanicalLimits,
    friction: f64,
    half_foot: f64,
    ground: Ground,
}

impl PhysicalTest {
    /// The test of recorded runs of `plant` whose outputs are `names`;
    /// `None` without the ground-force outputs.
    pub fn new(plant: &Biped, names: &[&str]) -> Option<Self> {
        let col = |name: &str| names.iter().position(|n| *n == name);
        Some(Self {
            columns: [col("f_normal")?, col("f_tangential")?],
            limits: plant.limits,
            friction: plant.contact.friction,
            half_foot: plant.contact.cop_limit,
            ground: *plant.ground(),
        })
    }

    fn sample(&self, run: &BipedRun, k: usize) -> Sample {
        let (x, u, l) = (&run.states[k], &run.controls[k], &self.limits);
        let row = &run.outputs[k * run.output_names.len()..];
        let [f_n, f_t] = self.columns.map(|c| row[c]);
        // the calf's angle from the normal of the ground under the stance ankle
        let ankle = x[0] - self.ground.slope_at(run.frames[k][0]);
        let (knee, swing_knee, hip, swing_hip) = (x[1], -x[4], -x[2], x[3]);
        let stop = if knee < -l.knee_hyperextension {
            Some("stance knee bent backwards")
        } else if swing_knee < -l.knee_hyperextension {
            Some("swing knee bent backwards")
        } else if knee > l.knee_flexion || swing_knee > l.knee_flexion {
            Some("knee beyond its flexion")
        } else if hip > l.hip_flexion || swing_hip > l.hip_flexion {
            Some("hip beyond its flexion")
        } else if -hip > l.hip_extension || -swing_hip > l.hip_extension {
            Some("hip beyond its extension")
        } else if -ankle > l.ankle_dorsiflexion || ankle > l.ankle_plantarflexion {
            Some("stance ankle beyond its range")
        } else {
            None
        };
        let speed = (5..10).any(|i| !(x[i].abs() <= l.joint_speed)).then_some("joint faster than its actuator");
        let contact = if !(f_n > 0.0) {
            Some("stance foot pulling on the ground")
        } else if u[0].abs() > self.half_foot * f_n {
            Some("centre of pressure off the foot")
        } else if f_t.abs() > self.friction * f_n {
            Some("stance foot slipping")
        } else {
            None
        };
        Sample { stop, graced: [speed, contact] }
    }

    /// Whether a graced stretch from `t0` to `t` has lasted longer than the
    /// grace (on the clock's resolution, as the simulator counts it).
    fn too_long(&self, t0: f64, t: f64) -> bool {
        self.limits.grace <= 0.0 || t - t0 > self.limits.grace + 1e-12
    }

    /// The first limit the recorded run breaks: a joint past its stop at
    /// its first sample, or a speed or contact violation at the first
    /// sample more than the grace after the start of its group's
    /// uninterrupted stretch. `None`: the run kept the robot's limits for as
    /// long as it was recorded.
    pub fn first_violation(&self, run: &BipedRun) -> Option<Broken> {
        let mut since: [Option<f64>; 2] = [None; 2];
        for k in 0..run.times.len() {
            let t = run.times[k];
            let sample = self.sample(run, k);
            if let Some(limit) = sample.stop {
                return Some(Broken { limit, time: t, since: t });
            }
            for (group, broken) in sample.graced.iter().enumerate() {
                match broken {
                    None => since[group] = None,
                    Some(limit) => {
                        let t0 = *since[group].get_or_insert(t);
                        if self.too_long(t0, t) {
                            return Some(Broken { limit, time: t, since: t0 });
                        }
                    }
                }
            }
        }
        None
    }

    /// Whether the last recorded sample of `run` is where
    /// [`Self::first_violation`] counts a violation: seen as the run is
    /// recorded, after which it fails the test whatever follows.
    pub fn failing_now(&self, run: &BipedRun) -> bool {
        let Some(k) = run.times.len().checked_sub(1) else { return false };
        let last = self.sample(run, k);
        if last.stop.is_some() {
            return true;
        }
        (0..2).any(|group| {
            if last.graced[group].is_none() {
                return false;
            }
            let mut j = k;
            while j > 0 && self.sample(run, j - 1).graced[group].is_some() {
                j -= 1;
            }
            self.too_long(run.times[j], run.times[k])
        })
    }
}

/// [`PhysicalTest::first_violation`] of a recorded run of `plant` (`None`
/// also for a run recorded without the ground-force outputs).
pub fn recheck(run: &BipedRun, plant: &Biped) -> Option<Broken> {
    PhysicalTest::new(plant, run.output_names)?.first_violation(run)
}

#[cfg(test)]
mod tests {
    use super::*;
    use hybrid_core::SimulationModel;
    use nalgebra::SVector;
    use proptest::prelude::*;

    /// A recorded run, one sample per ms: each sample's foot pulling
    /// (`f_n = -1 N`, else 500 N) and its swing knee too fast (`contact`,
    /// `fast`), standing straight.
    fn run_of(samples: &[(bool, bool)], robot: &Biped) -> BipedRun {
        let names = robot.output_names();
        let fnorm = names.iter().position(|n| *n == "f_normal").expect("the biped's outputs");
        let outputs = samples
            .iter()
            .flat_map(|(pull, _)| {
                (0..names.len()).map(move |i| match (i == fnorm, *pull) {
                    (true, true) => -1.0,
                    (true, false) => 500.0,
                    _ => 0.0,
                })
            })
            .collect();
        let speed = robot.limits.joint_speed;
        let states = samples
            .iter()
            .map(|(_, fast)| SVector::from_fn(|i, _| if i == 9 && *fast { 1.5 * speed } else { 0.0 }))
            .collect();
        sim::Run {
            times: (0..samples.len()).map(|k| k as f64 * 1e-3).collect(),
            states,
            controls: vec![SVector::zeros(); samples.len()],
            outputs,
            output_names: names,
            frames: vec![[0.0; 2]; samples.len()],
            events: Vec::new(),
            outcome: sim::Outcome::Completed,
            final_time: 0.0,
            final_state: SVector::zeros(),
            torque_cost: 0.0,
            peak_control: 0.0,
            peak_commanded_control: 0.0,
            saturated_time: 0.0,
        }
    }

    #[test]
    fn a_stretch_longer_than_the_grace_counts_and_two_groups_do_not_add_up() {
        let robot = Biped::default();
        let test = PhysicalTest::new(&robot, robot.output_names()).unwrap();
        let n = (robot.limits.grace / 1e-3).round() as usize;
        // pulling for the grace exactly: no; one sample more: at that sample
        let pull = |k: usize| (0..k + 5).map(|i| (i >= 2 && i < 2 + k, false)).collect::<Vec<_>>();
        assert_eq!(test.first_violation(&run_of(&pull(n + 1), &robot)), None);
        let v = test.first_violation(&run_of(&pull(n + 2), &robot)).unwrap();
        assert_eq!((v.limit, v.since), ("stance foot pulling on the ground", 2e-3));
        assert!((v.time - (n as f64 + 3.0) * 1e-3).abs() < 1e-12);
        // pulling, then a fast knee, each within the grace: two groups, no violation
        let both: Vec<_> = (0..2 * n).map(|i| (i < n, i >= n)).collect();
        assert_eq!(test.first_violation(&run_of(&both, &robot)), None);
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 300,
            failure_persistence: None,
            rng_seed: proptest::test_runner::RngSeed::Fixed(5),
            ..ProptestConfig::default()
        })]
        /// The watch fires first at the sample whose time the whole-run test
        /// reports, and never for a run that passes it.
        #[test]
        fn the_watch_fires_where_the_test_fails(samples in proptest::collection::vec(any::<(bool, bool)>(), 0..80), grace_ms in 0usize..6) {
            let limits = biped5::MechanicalLimits { grace: grace_ms as f64 * 1e-3, ..Default::default() };
            let robot = Biped::default().with_limits(limits).unwrap();
            let test = PhysicalTest::new(&robot, robot.output_names()).unwrap();
            let full = run_of(&samples, &robot);
            let first = (1..=samples.len()).find(|k| test.failing_now(&run_of(&samples[..*k], &robot))).map(|k| full.times[k - 1]);
            prop_assert_eq!(first, test.first_violation(&full).map(|b| b.time));
        }
    }
}
