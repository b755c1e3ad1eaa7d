//! Nearest-model query speed: k-d tree against brute force, 100 to 10,000
//! models. Run: `cargo bench -p controller --bench controller`.

use std::hint::black_box;

use controller::{LocalModel, LocalModelController};
use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{SMatrix, SVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for n in [100usize, 1000, 10000] {
        // models on a noisy closed curve in 10-D, like the gaits of a library
        let models: Vec<LocalModel<10, 5>> = (0..n)
            .map(|k| {
                let s = k as f64 / n as f64 * std::f64::consts::TAU;
                LocalModel {
                    x: SVector::from_fn(|i, _| (s * (i + 1) as f64).sin() + rng.gen_range(-0.05..0.05)),
                    u: SVector::zeros(),
                    gain: SMatrix::zeros(),
                    phase: 0.0,
                    ..Default::default()
                }
            })
            .collect();
        let ctl = LocalModelController::new(models.clone()).unwrap();
        // queries as the controller sees them: states near the orbit (a model
        // state plus a perturbation of 0.05 per component), and uniform ones
        let near: Vec<SVector<f64, 10>> =
            (0..256).map(|k| models[(k * 7919) % n].x + SVector::from_fn(|_, _| rng.gen_range(-0.05..0.05))).collect();
        let uniform: Vec<SVector<f64, 10>> =
            (0..256).map(|_| SVector::from_fn(|_, _| rng.gen_range(-1.0..1.0))).collect();
        for (label, queries) in [("near the orbit", &near), ("uniform in the box", &uniform)] {
            let mut i = 0;
            c.bench_function(&format!("nearest model, k-d tree, {n} models, queries {label}"), |b| {
                b.iter(|| {
                    i = (i + 1) % queries.len();
                    black_box(ctl.nearest(&queries[i]))
                })
            });
            c.bench_function(&format!("nearest model, brute force, {n} models, queries {label}"), |b| {
                b.iter(|| {
                    i = (i + 1) % queries.len();
                    black_box(ctl.nearest_brute_force(&queries[i]))
                })
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
