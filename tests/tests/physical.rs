//! The physical survival test (docs/model.md section 10) on the biped's
//! experiments: every run that survives it keeps the robot's limits by the
//! independent re-check of its record (`experiments::physical`), every run
//! it ends is ended where the re-check says; the ground that bends into a
//! slope starts every foot above the ground; the paper-literal
//! configuration differs from the default only where it says.

use std::sync::OnceLock;

use biped5::HipForce;
use e2e_tests::{Refined, refined_gait};
use experiments::closed_loop::{Controller, Criterion, Setup};
use experiments::config::{Config, InclineGround};
use experiments::physical::recheck;
use rayon::prelude::*;
use sim::{Outcome, Push, Until};

fn nominal() -> &'static Refined {
    static G: OnceLock<Refined> = OnceLock::new();
    G.get_or_init(|| refined_gait(0.5))
}

#[test]
fn every_run_the_physical_test_passes_keeps_the_limits_by_its_record_and_every_run_it_ends_breaks_them_there() {
    let r = nominal();
    let s = Setup::new(&r.gait.cfg, &r.file);
    // the paper's cases, Fig. 3's push and Fig. 4's incline, and pushes and slopes around the limits
    let mut cases: Vec<(f64, f64)> = vec![(0.0, 0.0), (5.0, 0.0), (0.0, 3.0), (30.0, 0.0), (0.0, 10.0)];
    cases.extend([-80.0, -45.0, 20.0, 40.0, 45.0, 60.0].map(|j| (j, 0.0)));
    cases.extend([-6.0, -3.0, 8.0, 12.0, 20.0].map(|d| (0.0, d)));
    let jobs: Vec<(Controller, (f64, f64))> =
        Controller::ALL.into_iter().flat_map(|c| cases.iter().map(move |k| (c, *k))).collect();
    let verdicts: Vec<(bool, bool)> = jobs
        .par_iter()
        .map(|(c, (impulse, slope))| {
            let pushes =
                if *impulse == 0.0 { vec![] } else { vec![Push::impulse(1.5, 0.01, HipForce::new(*impulse, 0.0))] };
            let run = s.run(*c, *slope, &pushes, Until::time(4.0), s.settings(true, Criterion::Physical)).expect("run");
            let plant = s.plant(*slope).expect("plant");
            let again = recheck(&run, &plant);
            let what = format!("{} with a {impulse} N s push on {slope} degrees", c.name());
            match &run.outcome {
                Outcome::Violated { time, since, violation } => {
                    let b =
                        again.unwrap_or_else(|| panic!("{what}: ended on {violation} but its record keeps the limits"));
                    assert_eq!((b.time, b.since), (*time, *since), "{what}: {violation} against the record's {b:?}");
                }
                // a run that survives, or falls, kept the limits for as long as it lasted
                outcome => assert_eq!(again, None, "{what}: {outcome:?}, but its record breaks a limit"),
            }
            (run.outcome.survived(), matches!(run.outcome, Outcome::Violated { .. }))
        })
        .collect();
    // both kinds were checked, for the default and for others
    assert!(verdicts.iter().filter(|v| v.0).count() >= 20, "{verdicts:?}");
    assert!(verdicts.iter().filter(|v| v.1).count() >= 20, "{verdicts:?}");
    let default: Vec<_> = verdicts[..cases.len()].to_vec();
    assert!(default[..5].iter().all(|v| v.0), "the default survives the paper's cases and figures: {default:?}");
    assert!(default.iter().any(|v| v.1), "some push or slope is beyond the default's limits: {default:?}");
}

#[test]
fn walking_onto_a_slope_every_part_of_the_robot_starts_above_the_ground() {
    let r = nominal();
    let x0 = nalgebra::SVector::from(r.file.ddp.states[0]);
    let q0: [f64; 5] = std::array::from_fn(|i| x0[i]);
    let onto = Setup::new(&r.gait.cfg, &r.file);
    for deg in (-15..=30).map(f64::from) {
        let plant = onto.plant(deg).expect("plant");
        for (i, p) in plant.skeleton(&q0).iter().enumerate().skip(1) {
            let h = plant.height_above_ground(p);
            // the trailing foot has just left the ground: on it to the gait's periodicity defect
            assert!(h >= -1e-4, "{deg} degrees: point {i} starts {h} m below the ground");
        }
    }
    // sloped from t = 0 instead, the trailing foot starts inside a downslope
    let sloped = Config {
        evaluation: experiments::config::EvaluationConfig {
            incline_ground: InclineGround::Sloped,
            ..r.gait.cfg.evaluation.clone()
        },
        ..r.gait.cfg.clone()
    };
    let plant = Setup::new(&sloped, &r.file).plant(-8.0).expect("plant");
    let foot = plant.skeleton(&q0)[5];
    let h = plant.height_above_ground(&foot);
    assert!((h - foot[0] * 8f64.to_radians().tan()).abs() < 1e-4 && h < -0.03, "{h}");
}

#[test]
fn the_literal_selection_alone_reproduces_the_paper_euclidean_row() {
    let r = nominal();
    let cfg = &r.gait.cfg;
    let euclid = Config {
        evaluation: experiments::config::EvaluationConfig {
            controller: Controller::Proposed,
            ..cfg.evaluation.clone()
        },
        ..cfg.clone()
    };
    let (default, selection) = (Setup::new(cfg, &r.file), Setup::new(&euclid, &r.file));
    assert_eq!(selection.default_controller(), Controller::Proposed);
    for (slope, pushes) in
        [(0.0, vec![]), (0.0, vec![Push::impulse(3.0, 0.01, HipForce::new(5.0, 0.0))]), (3.0, vec![])]
    {
        let a = default.simulate(Controller::Proposed, slope, &pushes, 6.0, false).expect("run");
        let b = selection.simulate(selection.default_controller(), slope, &pushes, 6.0, false).expect("run");
        assert_eq!((a.torque_cost, &a.outcome, a.final_time), (b.torque_cost, &b.outcome, b.final_time));
    }
}

#[test]
fn the_configurations_limits_and_contact_constraints_reach_the_plant_and_the_task() {
    use hybrid_core::OptimalControlProblem;
    let r = nominal();
    let mut cfg = r.gait.cfg.clone();
    cfg.limits.joint_speed = 7.5;
    cfg.limits.grace = 0.004;
    cfg.bounds.cop_and_friction = biped5::CopAndFriction::Penalised;
    let plant = Setup::new(&cfg, &r.file).plant(0.0).expect("plant");
    assert_eq!(plant.limits, cfg.limits);
    let robot = experiments::pipeline::robot(&cfg, 0.5, 0.0).expect("robot");
    assert_eq!(robot.system.limits, cfg.limits);
    assert_eq!(robot.num_path_constraints(), 1, "only f_n >= 0 with the CoP and friction penalised");
    assert_eq!(experiments::pipeline::robot(&r.gait.cfg, 0.5, 0.0).expect("robot").num_path_constraints(), 5);
    // and they decide: the nominal gait's swing knee at 10 rad/s breaks a 7.5 rad/s limit
    let run = Setup::new(&cfg, &r.file).simulate(Controller::PhaseInterpolated, 0.0, &[], 2.0, false).expect("run");
    let v = run.outcome.violation().expect("a broken limit");
    assert!(v.limit.contains("faster than its actuator") && v.bound == 7.5, "{v}");
}

#[test]
fn a_run_that_survives_the_physical_test_is_its_pinned_foot_run_bit_for_bit() {
    let r = nominal();
    let s = Setup::new(&r.gait.cfg, &r.file);
    for (impulse, slope) in [(0.0, 0.0), (30.0, 0.0), (-60.0, 0.0), (0.0, 10.0)] {
        let pushes = if impulse == 0.0 { vec![] } else { vec![Push::impulse(3.0, 0.01, HipForce::new(impulse, 0.0))] };
        let run = |criterion| {
            let settings = s.settings(true, criterion);
            s.run(Controller::PhaseInterpolated, slope, &pushes, Until::time(6.0), settings).expect("run")
        };
        let (physical, pinned) = (run(Criterion::Physical), run(Criterion::PinnedFoot));
        assert!(physical.outcome.survived(), "{impulse} N s on {slope} degrees: {:?}", physical.outcome);
        assert_eq!(
            (&physical.times, &physical.states, &physical.controls),
            (&pinned.times, &pinned.states, &pinned.controls)
        );
        assert_eq!(
            (&physical.outputs, &physical.events, &physical.outcome),
            (&pinned.outputs, &pinned.events, &pinned.outcome)
        );
        assert_eq!(physical.torque_cost, pinned.torque_cost);
    }
}
