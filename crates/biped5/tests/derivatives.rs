//! The biped's analytic derivative hooks against num-dual (exact) and
//! against central finite differences, at many random states.

mod common;

use biped5::{Biped, CopAndFriction, WalkingProblem, WalkingTask};
use common::{ad_twin, random_control, random_state};
use hybrid_core::numdiff::{CheckPoint, check_system};
use hybrid_core::{CostResidualRows, HessianBlocks, OptimalControlProblem, Rk4, StageFirstOrder, StageWeights};
use nalgebra::SVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The walking task on three slopes, and with the centre of pressure and
/// friction penalised instead of constrained (one path constraint).
fn robots() -> Vec<WalkingProblem> {
    let flat = Biped::default();
    let mut v: Vec<WalkingProblem> = [flat.clone(), flat.with_slope(0.17).unwrap(), flat.with_slope(-0.1).unwrap()]
        .into_iter()
        .map(|robot| WalkingProblem::new(robot, Default::default()))
        .collect();
    let penalised = WalkingTask::default().with_cop_and_friction(CopAndFriction::Penalised);
    v.push(WalkingProblem::new(flat.with_slope(0.1).unwrap(), penalised));
    v
}

#[test]
fn analytic_hooks_equal_automatic_differentiation() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for robot in robots() {
        let ad = ad_twin(&robot);
        for _ in 0..40 {
            let x = random_state(&mut rng);
            let u = random_control(&mut rng);
            let mut a = StageFirstOrder::default();
            let mut b = StageFirstOrder::default();
            robot.stage_first_order(&x, &u, &mut a);
            ad.stage_first_order(&x, &u, &mut b);
            let scale = b.fx.amax().max(b.fu.amax());
            assert!((a.f - b.f).amax() < 1e-10 * b.f.amax().max(1.0));
            assert!((a.fx - b.fx).amax() < 1e-10 * scale, "fx {}", (a.fx - b.fx).amax());
            assert!((a.fu - b.fu).amax() < 1e-10 * scale);
            assert!((a.c - b.c).abs() < 1e-10 * b.c.abs().max(1.0));
            assert!((a.cx - b.cx).amax() < 1e-9 * b.cx.amax().max(1.0), "cx {} vs {}", a.cx, b.cx);
            assert!((a.cu - b.cu).amax() < 1e-9 * b.cu.amax().max(1.0));

            // the residual hook against the default's num-dual residual Jacobian
            let (mut ga, mut gb) = (StageFirstOrder::default(), StageFirstOrder::default());
            let (mut ra, mut rb) = (CostResidualRows::default(), CostResidualRows::default());
            robot.stage_first_order_residuals(&x, &u, &mut ga, &mut ra);
            ad.stage_first_order_residuals(&x, &u, &mut gb, &mut rb);
            assert_eq!(ga, a);
            assert_eq!(ra.len, rb.len);
            let scale = rb.rx.iter().map(|r| r.amax()).chain(rb.ru.iter().map(|r| r.amax())).fold(0.0, f64::max);
            for i in 0..rb.len {
                assert!((ra.r[i] - rb.r[i]).abs() < 1e-10 * rb.r[i].abs().max(1.0), "residual {i}");
                assert!((ra.rx[i] - rb.rx[i]).amax() < 1e-10 * scale, "residual {i} x-row");
                assert!((ra.ru[i] - rb.ru[i]).amax() < 1e-10 * scale, "residual {i} u-row");
            }

            let mu = SVector::<f64, 10>::from_fn(|_, _| rng.gen_range(-1.0..1.0));
            let path: Vec<f64> = (0..robot.num_path_constraints()).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let w = StageWeights { flow: mu, cost: rng.gen_range(0.1..2.0), path: &path };
            let mut ha = HessianBlocks::zeros();
            let mut hb = HessianBlocks::zeros();
            robot.stage_hessian(&x, &u, &w, &mut ha);
            ad.stage_hessian(&x, &u, &w, &mut hb);
            let scale = hb.xx.amax().max(hb.xu.amax()).max(hb.uu.amax());
            assert!((ha.xx - hb.xx).amax() < 1e-9 * scale, "xx diff {} scale {}", (ha.xx - hb.xx).amax(), scale);
            assert!((ha.xu - hb.xu).amax() < 1e-9 * scale, "xu diff {}", (ha.xu - hb.xu).amax());
            assert!((ha.uu - hb.uu).amax() < 1e-9 * scale, "uu diff {}", (ha.uu - hb.uu).amax());

            let mut ba = [0.0; 5];
            let mut jxa = [0.0; 50];
            let mut jua = [0.0; 25];
            let mut bb = [0.0; 5];
            let mut jxb = [0.0; 50];
            let mut jub = [0.0; 25];
            robot.path_jacobian(&x, &u, &mut ba, &mut jxa, &mut jua);
            ad.path_jacobian(&x, &u, &mut bb, &mut jxb, &mut jub);
            for i in 0..robot.num_path_constraints() {
                assert!((ba[i] - bb[i]).abs() < 1e-9 * bb[i].abs().max(1.0));
            }
            let sc = jxb.iter().chain(jub.iter()).fold(0.0f64, |m, v| m.max(v.abs()));
            for (p, q) in jxa.iter().zip(jxb.iter()).chain(jua.iter().zip(jub.iter())) {
                assert!((p - q).abs() < 1e-9 * sc);
            }
        }
    }
}

#[test]
fn every_derivative_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for robot in robots() {
        for substeps in [1, 4] {
            let rk4 = Rk4::new(substeps);
            for _ in 0..12 {
                let x = random_state(&mut rng);
                let u = random_control(&mut rng);
                let mu = SVector::<f64, 10>::from_fn(|_, _| rng.gen_range(-1.0..1.0));
                let path: Vec<f64> = (0..robot.num_path_constraints()).map(|_| rng.gen_range(-1.0..1.0)).collect();
                let dt = rng.gen_range(0.005..0.03);
                let rep = check_system(
                    &robot,
                    &rk4,
                    &CheckPoint { x, u, dt, flow_weights: mu, cost_weight: 0.7, path_weights: path.to_vec() },
                );
                rep.assert_ok(1e-6);
            }
        }
    }
}
