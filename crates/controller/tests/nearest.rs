//! The k-d tree search equals brute force; the controller reproduces the
//! nominal torques on the nominal trajectory.

use controller::{LocalModel, LocalModelController, Metric, Selection};
use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_models(rng: &mut ChaCha8Rng, n: usize) -> Vec<LocalModel<10, 5>> {
    (0..n)
        .map(|k| LocalModel {
            x: SVector::from_fn(|_, _| rng.gen_range(-1.0..1.0)),
            u: SVector::from_fn(|_, _| rng.gen_range(-50.0..50.0)),
            gain: SMatrix::from_fn(|_, _| rng.gen_range(-100.0..100.0)),
            phase: k as f64 * 0.01,
        })
        .collect()
}

#[test]
fn kd_tree_nearest_equals_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for (n, metric) in [
        (1, Metric::Euclidean),
        (100, Metric::Euclidean),
        (5000, Metric::Weighted(vec![1.0, 2.0, 0.5, 1.0, 1.0, 0.1, 0.2, 0.3, 0.1, 0.1])),
    ] {
        let c =
            LocalModelController::with_options(random_models(&mut rng, n), metric, Selection::Nearest, None).unwrap();
        for _ in 0..2000 {
            let q: SVector<f64, 10> = SVector::from_fn(|_, _| rng.gen_range(-1.5..1.5));
            let (i, d) = c.nearest(&q);
            let (j, e) = c.nearest_brute_force(&q);
            assert!(i == j || (d - e).abs() <= 1e-12 * e.max(1.0), "n = {n}: tree {i} ({d}) vs brute {j} ({e})");
            assert!((d - e).abs() <= 1e-12 * e.max(1.0));
        }
    }
}

#[test]
fn on_the_nominal_states_the_nominal_torques_come_out() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let models = random_models(&mut rng, 300);
    let mut c = LocalModelController::new(models.clone()).unwrap();
    for m in &models {
        let u = c.control_at(&m.x, 0.0);
        assert!((u - m.u).amax() < 1e-12);
    }
    // and a blend of one model is the model
    let mut b =
        LocalModelController::with_options(models.clone(), Metric::Euclidean, Selection::Blend { k: 1 }, None).unwrap();
    let x = models[7].x + SVector::repeat(1e-3);
    let mut c2 = LocalModelController::new(models.clone()).unwrap();
    assert!((b.control_at(&x, 0.0) - c2.control_at(&x, 0.0)).amax() < 1e-12);
}

#[test]
fn bad_models_are_refused() {
    assert!(LocalModelController::<10, 5>::new(vec![]).is_err());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut m = random_models(&mut rng, 3);
    m[1].gain[(0, 0)] = f64::NAN;
    assert!(LocalModelController::new(m).unwrap_err().to_string().contains("non-finite"));
}
