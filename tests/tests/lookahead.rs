//! The lookahead library controller's predictions at one simulator step per
//! sample of the gait's grid (`library.lookahead_steps_per_sample = 1`): from
//! the orbit start and from pushed states, such a prediction ends where the one
//! at the plant's 1 ms step does, to well below the distance between
//! neighbouring gaits' orbit starts, which the choice between gaits compares,
//! and to a thousandth of its score.

use e2e_tests::refined_gait;
use experiments::artifact::LibraryFile;
use experiments::closed_loop::lookahead_controller;
use nalgebra::SVector;

#[test]
fn a_prediction_on_the_sample_grid_scores_as_the_one_at_the_plant_step() {
    let r = refined_gait(0.5);
    let cfg = &r.gait.cfg;
    let lib = LibraryFile::repeated(&r.file, 1);
    let grid = r.file.period / cfg.ddp.grid as f64;
    let mut coarse_cfg = cfg.clone();
    coarse_cfg.library.lookahead_steps_per_sample = 1;
    let mut too_fine = cfg.clone();
    too_fine.library.lookahead_steps_per_sample = 1_000_000_000_000;
    let refused = lookahead_controller(&lib, &r.file, &too_fine, 0.0).map(|_| ()).unwrap_err().to_string();
    assert!(refused.contains("`library.lookahead_steps_per_sample` = 1000000000000"), "{refused}");
    let fine = lookahead_controller(&lib, &r.file, cfg, 0.0).expect("a valid library");
    let coarse = lookahead_controller(&lib, &r.file, &coarse_cfg, 0.0).expect("a valid library");
    // 0.065: the scaled distance between neighbouring flat gaits' orbit starts
    let spacing2 = 0.065f64 * 0.065;
    let x0 = SVector::<f64, 10>::from(r.file.ddp.states[0]);
    // the orbit start, and pushes as joint-velocity changes [rad/s] that the step survives
    for (joint, dv) in [
        (0, 0.0),
        (5, 0.1),
        (5, -0.1),
        (6, 0.3),
        (6, -0.3),
        (7, 0.3),
        (7, -0.3),
        (8, 0.3),
        (8, -0.3),
        (9, 0.3),
        (9, -0.3),
    ] {
        let mut x = x0;
        x[joint] += dv;
        let (s_fine, pass_fine, states_fine) = fine.predict(0, &x, 0.0);
        let (s_coarse, pass_coarse, states_coarse) = coarse.predict(0, &x, 0.0);
        // one recorded sample per simulator step up to the impact (634 and 100 from the orbit start)
        assert!(
            states_fine.len() > 5 * states_coarse.len() && !states_coarse.is_empty(),
            "joint {joint} {dv:+}: {} and {} samples",
            states_fine.len(),
            states_coarse.len()
        );
        assert!(s_fine.is_finite() && s_coarse.is_finite(), "joint {joint} {dv:+}: {s_fine} and {s_coarse}");
        assert_eq!(pass_fine, pass_coarse, "joint {joint} {dv:+}: the contact check");
        assert!(
            (s_coarse - s_fine).abs() < (1e-3 * s_fine).min(0.01 * spacing2),
            "joint {joint} {dv:+}: scores {s_fine:.3e} at {} s and {s_coarse:.3e} at {grid:.4} s",
            cfg.simulation.dt
        );
    }
}
