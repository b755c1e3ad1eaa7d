//! DDP speed on a linear system with a linear reset (the biped's DDP is
//! benchmarked in `crates/experiments/benches/pipeline.rs`). Run:
//! `cargo bench -p ddp --bench ddp`.

use hybrid_core::Problem;
use hybrid_core::systems::LinearQuadratic;
use hybrid_core::systems::QuadraticCost;
use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ddp::{DdpSettings, PeriodicProblem, solve_periodic};
use hybrid_core::systems::LinearReset;
use nalgebra::{SMatrix, SVector, vector};

fn system() -> LinearQuadratic<2, 1> {
    Problem::new(
        LinearReset {
            a: SMatrix::<f64, 2, 2>::new(0.0, 1.0, 2.0, -0.3),
            b: SMatrix::<f64, 2, 1>::new(0.0, 1.0),
            reset: SMatrix::<f64, 2, 2>::new(0.8, 0.1, 0.0, -0.6),
            guard_normal: vector![1.0, 0.0],
            guard_offset: 0.0,
        },
        QuadraticCost {
            q: SMatrix::<f64, 2, 2>::new(1.0, 0.2, 0.2, 0.5),
            r: SMatrix::<f64, 1, 1>::new(0.1),
            p: SMatrix::<f64, 2, 2>::new(0.5, 0.0, 0.0, 0.5),
            discount: 0.5,
        },
    )
}

fn problem(n: usize, dt: f64) -> PeriodicProblem<2, 1> {
    PeriodicProblem {
        dt,
        states: (0..=n).map(|k| vector![0.3 * (k as f64 * 0.1).sin(), 0.1]).collect(),
        controls: vec![SVector::zeros(); n],
        state_lower: SVector::repeat(f64::NEG_INFINITY),
        state_upper: SVector::repeat(f64::INFINITY),
        control_lower: SVector::repeat(-5.0),
        control_upper: SVector::repeat(5.0),
    }
}

fn bench(c: &mut Criterion) {
    let sys = system();
    let n = 100;
    let prob = problem(n, 0.01);
    let mut group = c.benchmark_group("ddp");
    group.sample_size(30);
    for (name, second_order) in [("Gauss-Newton", false), ("full second-order", true)] {
        let one = DdpSettings {
            second_order,
            gauss_newton_warmup: false,
            max_iterations: 1,
            feedback_penalties: None,
            ..Default::default()
        };
        group.bench_function(format!("linear reset N={n}: one {name} iteration"), |b| {
            b.iter(|| black_box(solve_periodic(&sys, &prob, &one, &mut |_| true).expect("valid settings").states[0]))
        });
    }
    let full = DdpSettings::default();
    group.bench_function(format!("linear reset N={n}: solve to convergence (default settings)"), |b| {
        b.iter(|| black_box(solve_periodic(&sys, &prob, &full, &mut |_| true).expect("valid settings").iterations))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
