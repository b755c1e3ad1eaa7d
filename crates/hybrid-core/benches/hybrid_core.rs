//! Speed of the generic machinery on a toy system: the automatic-
//! differentiation defaults and the RK4 derivative sweeps.
//! Run: `cargo bench -p hybrid-core --bench hybrid_core`.

use hybrid_core::systems::Ball;
use hybrid_core::systems::BallTask;
use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hybrid_core::systems::BouncingBall;
use hybrid_core::{HessianBlocks, OptimalControlProblem, Rk4, StageFirstOrder, StageWeights, StepHessian};
use nalgebra::vector;

fn bench(c: &mut Criterion) {
    let ball = Ball::new(BouncingBall::default(), BallTask { discount: 0.5, ..Default::default() });
    let (x, u) = (vector![0.7, -1.0], vector![2.0]);
    let rk4 = Rk4::new(4);
    let mut data = rk4.create_data::<2, 1>();
    c.bench_function("ball: AD stage first order", |b| {
        let mut out = StageFirstOrder::default();
        b.iter(|| {
            ball.stage_first_order(black_box(&x), black_box(&u), &mut out);
            black_box(out.fx[(0, 1)])
        })
    });
    c.bench_function("ball: AD stage hessian", |b| {
        let mut out = HessianBlocks::zeros();
        let w = StageWeights { flow: vector![1.0, 0.5], cost: 1.0, path: &[] };
        b.iter(|| {
            ball.stage_hessian(black_box(&x), black_box(&u), &w, &mut out);
            black_box(out.uu[(0, 0)])
        })
    });
    c.bench_function("ball: rk4 (4 substeps) linearize", |b| {
        b.iter(|| {
            rk4.linearize(&ball, black_box(&x), black_box(&u), 0.1, &mut data);
            black_box(data.fx[(0, 1)])
        })
    });
    rk4.linearize(&ball, &x, &u, 0.1, &mut data);
    c.bench_function("ball: rk4 (4 substeps) contracted hessian", |b| {
        let mut h = StepHessian::default();
        b.iter(|| {
            rk4.hessian(&ball, &data, black_box(&vector![1.0, -0.5]), 1.0, &mut h);
            black_box(h.dtdt)
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
