//! SQP and transcription speed on the toy systems (the biped's gait solve is
//! benchmarked in `crates/experiments/benches/pipeline.rs`). Run:
//! `cargo bench -p collocation --bench collocation`.

use hybrid_core::systems::Ball;
use hybrid_core::systems::BallTask;
use std::hint::black_box;

use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{Evaluation, HessianElement, NlpProblem, SqpSettings, solve};
use criterion::{Criterion, criterion_group, criterion_main};
use hybrid_core::systems::BouncingBall;
use nalgebra::vector;

fn ball_problem(n: usize) -> (Transcription<'static, Ball, 2, 1>, Vec<f64>) {
    let ball: &'static Ball = Box::leak(Box::new(Ball::new(
        BouncingBall { restitution: 0.8, ..Default::default() },
        BallTask { discount: 0.0, ..Default::default() },
    )));
    let big_t = 0.8;
    let g = ball.system.gravity;
    let set = TranscriptionSettings::<2, 1>::single_phase(n, 2, (big_t, big_t));
    let tr = Transcription::new(ball, set).expect("valid settings");
    let v0 = 0.5 * g * big_t;
    let guess = PeriodicTrajectory {
        phases: vec![Phase {
            states: (0..=n)
                .map(|k| {
                    let t = k as f64 * big_t / n as f64;
                    vector![(v0 * t - 0.5 * g * t * t).max(0.0), v0 - g * t]
                })
                .collect(),
            controls: vec![vector![0.0]; n],
            duration: big_t,
        }],
    };
    let w0 = tr.pack(&guess).expect("guess has the transcription's shape");
    (tr, w0)
}

fn bench(c: &mut Criterion) {
    for n in [20usize, 80] {
        let (mut tr, w0) = ball_problem(n);
        let m = tr.num_equalities() + tr.num_inequalities();
        let mut ev = Evaluation::new(tr.num_variables(), m, tr.jacobian_structure().len());
        c.bench_function(&format!("bouncing ball transcription N={n}: objective, constraints, Jacobian"), |b| {
            b.iter(|| {
                tr.evaluate(black_box(&w0), &mut ev);
                black_box(ev.objective)
            })
        });
        let y = vec![0.1; m];
        let mut h: Vec<HessianElement> = tr
            .hessian_structure()
            .into_iter()
            .map(|vars| HessianElement { values: vec![0.0; vars.len() * vars.len()], vars })
            .collect();
        c.bench_function(&format!("bouncing ball transcription N={n}: Lagrangian Hessian"), |b| {
            b.iter(|| {
                tr.hessian(black_box(&w0), 1.0, &y, &mut h);
                black_box(h[0].values[0])
            })
        });
        let mut group = c.benchmark_group("sqp");
        group.sample_size(20);
        group.bench_function(format!("bouncing ball periodic orbit N={n}: SQP solve"), |b| {
            b.iter(|| {
                let sol = solve(&mut tr, &w0, &SqpSettings::default(), &mut |_| true).expect("valid settings");
                black_box(sol.objective)
            })
        });
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
