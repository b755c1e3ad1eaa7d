//! Speed of the biped model and of its exact RK4 derivatives.
//! Run: `cargo bench -p biped5`. Fixtures are seeded.

use std::hint::black_box;

use biped5::WalkingProblem;
use criterion::{Criterion, criterion_group, criterion_main};
use hybrid_core::{HybridSystem, Rk4, StepHessian};
use nalgebra::SVector;

fn fixture() -> (SVector<f64, 10>, SVector<f64, 5>) {
    (
        SVector::from([-0.2, 0.5, -0.1, 0.4, -0.8, -0.9, 0.6, 0.3, 1.1, -1.4]),
        SVector::from([10.0, -20.0, 15.0, 5.0, -3.0]),
    )
}

fn bench(c: &mut Criterion) {
    let robot = WalkingProblem::default();
    let (x, u) = fixture();
    let rk4 = Rk4::new(1);
    let dt = 0.01;
    c.bench_function("flow f(x,u) f64", |b| b.iter(|| robot.flow(black_box(&x), black_box(&u))));
    c.bench_function("rk4 step f64 (state and cost)", |b| {
        b.iter(|| rk4.step_f64(&robot, black_box(&x), black_box(&u), dt))
    });
    c.bench_function("rk4 step f64 (state only)", |b| {
        b.iter(|| rk4.step_state(&robot, black_box(&x), black_box(&u), dt))
    });
    let mut data = rk4.create_data::<10, 5>();
    c.bench_function("rk4 step + F_x, F_u (exact)", |b| {
        b.iter(|| {
            rk4.linearize(&robot, black_box(&x), black_box(&u), dt, &mut data);
            black_box(data.fx[(3, 4)])
        })
    });
    let mut gn = hybrid_core::StepHessian::default();
    c.bench_function("rk4 step + F_x, F_u + Gauss-Newton cost Hessian", |b| {
        b.iter(|| {
            rk4.linearize_gauss_newton(&robot, black_box(&x), black_box(&u), dt, &mut data, &mut gn);
            black_box(gn.blocks.xx[(3, 4)])
        })
    });
    rk4.linearize(&robot, &x, &u, dt, &mut data);
    let w = SVector::<f64, 10>::from_fn(|i, _| 0.1 * i as f64 - 0.3);
    let mut h = StepHessian::default();
    c.bench_function("rk4 contracted second derivatives w.F_zz + l_zz", |b| {
        b.iter(|| {
            rk4.hessian(&robot, &data, black_box(&w), 1.0, &mut h);
            black_box(h.blocks.xx[(1, 2)])
        })
    });
    c.bench_function("rk4 step + first + all second derivatives (F_xx, F_xu, F_uu, l_zz)", |b| {
        b.iter(|| {
            rk4.linearize(&robot, black_box(&x), black_box(&u), dt, &mut data);
            black_box(rk4.second_derivatives(&robot, &data).fxx[3][(1, 2)])
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
