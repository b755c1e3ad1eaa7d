//! The transcription: exact derivatives against finite differences, and
//! optimal control problems with analytic optima.

use collocation::transcription::{PeriodicTrajectory, Phase, Transcription, TranscriptionSettings};
use collocation::{Evaluation, HessianElement, NlpProblem, SqpSettings, SqpStatus, solve};
use hybrid_core::systems::Ball;
use hybrid_core::systems::BallTask;
use hybrid_core::systems::BouncingBall;
use hybrid_core::{HybridSystem, OptimalControlProblem, Scalar};
use nalgebra::{DMatrix, DVector, SVector, vector};

fn fd_check<P: NlpProblem>(p: &mut P, w: &[f64], y: &[f64], sigma: f64) {
    let n = p.num_variables();
    let m = p.num_equalities() + p.num_inequalities();
    let js = p.jacobian_structure();
    let mut ev = Evaluation::new(n, m, js.len());
    p.evaluate(w, &mut ev);
    let mut jd = DMatrix::zeros(m, n);
    for (k, &(r, c)) in js.iter().enumerate() {
        jd[(r, c)] += ev.jacobian[k];
    }
    let grad_l = |p: &mut P, w: &[f64]| -> (Vec<f64>, Vec<f64>, f64) {
        let mut e = Evaluation::new(n, m, js.len());
        p.evaluate(w, &mut e);
        let mut g: Vec<f64> = e.gradient.iter().map(|v| v * sigma).collect();
        for (k, &(r, c)) in js.iter().enumerate() {
            g[c] += y[r] * e.jacobian[k];
        }
        (g, e.constraints.clone(), e.objective)
    };
    let mut hfd = DMatrix::zeros(n, n);
    let mut jfd = DMatrix::zeros(m, n);
    let mut gfd = vec![0.0; n];
    for j in 0..n {
        let h = 1e-6 * w[j].abs().max(1.0);
        let mut wp = w.to_vec();
        wp[j] += h;
        let (gp, cp, fp) = grad_l(p, &wp);
        wp[j] -= 2.0 * h;
        let (gm, cm, fm) = grad_l(p, &wp);
        for i in 0..n {
            hfd[(i, j)] = (gp[i] - gm[i]) / (2.0 * h);
        }
        for i in 0..m {
            jfd[(i, j)] = (cp[i] - cm[i]) / (2.0 * h);
        }
        gfd[j] = (fp - fm) / (2.0 * h);
    }
    let rel = |a: &DMatrix<f64>, b: &DMatrix<f64>| (a - b).amax() / b.amax().max(1e-8);
    let gd = DMatrix::from_column_slice(1, n, &ev.gradient);
    let gf = DMatrix::from_column_slice(1, n, &gfd);
    assert!(rel(&gd, &gf) < 1e-6, "objective gradient error {}", rel(&gd, &gf));
    assert!(rel(&jd, &jfd) < 1e-6, "jacobian error {}", rel(&jd, &jfd));
    let hs = p.hessian_structure();
    let mut els: Vec<HessianElement> =
        hs.iter().map(|v| HessianElement { vars: v.clone(), values: vec![0.0; v.len() * v.len()] }).collect();
    p.hessian(w, sigma, y, &mut els);
    let mut hex = DMatrix::zeros(n, n);
    for el in &els {
        let k = el.vars.len();
        for a in 0..k {
            for b in 0..k {
                hex[(el.vars[a], el.vars[b])] += el.values[a * k + b];
            }
        }
    }
    assert!(rel(&hex, &hfd) < 1e-5, "hessian error {}", rel(&hex, &hfd));
}

#[test]
fn two_phase_ball_transcription_derivatives() {
    let ball = Ball::new(BouncingBall::default(), BallTask { discount: 0.5, impact_weight: 0.3, ..Default::default() });
    let mut set = TranscriptionSettings::<2, 1>::single_phase(4, 2, (0.2, 2.0));
    set.intervals = vec![4, 3];
    set.duration_bounds = vec![(0.2, 2.0), (0.2, 2.0)];
    let mut tr = Transcription::new(&ball, set).unwrap();
    let n = tr.num_variables();
    let m = tr.num_equalities() + tr.num_inequalities();
    let w: Vec<f64> = (0..n).map(|i| 0.3 + 0.17 * ((i * 7) % 5) as f64 - 0.1 * (i % 3) as f64).collect();
    let y: Vec<f64> = (0..m).map(|i| 0.5 - 0.13 * ((i * 3) % 7) as f64).collect();
    fd_check(&mut tr, &w, &y, 0.7);
}

#[test]
fn biped_transcription_derivatives() {
    let robot = biped5::WalkingProblem::default();
    let set = TranscriptionSettings::<10, 5>::single_phase(3, 2, (0.2, 1.5));
    let mut tr = Transcription::new(&robot, set).unwrap();
    let n = tr.num_variables();
    let m = tr.num_equalities() + tr.num_inequalities();
    let mut w = vec![0.0; n];
    for k in 0..4 {
        let q = [-0.2 + 0.1 * k as f64, 0.4, -0.15, 0.3 - 0.1 * k as f64, -0.6];
        for i in 0..5 {
            w[k * 10 + i] = q[i];
            w[k * 10 + 5 + i] = 0.3 * ((i + k) % 3) as f64 - 0.3;
        }
    }
    for k in 0..3 {
        for i in 0..5 {
            w[40 + k * 5 + i] = 10.0 * (i as f64 - 2.0) + k as f64;
        }
    }
    w[n - 1] = 0.6;
    let y: Vec<f64> = (0..m).map(|i| 0.5 - 0.13 * ((i * 3) % 7) as f64).collect();
    fd_check(&mut tr, &w, &y, 1.3);
}

/// A double integrator that must travel 1 m and stop: `g = 1 - p`, the reset
/// subtracts 1 m and stops it, the impact constraint `v <= 0` makes it arrive
/// at rest. With T = 1 s the minimum of the integral of u^2 is the rest-to-rest
/// transfer, u = 6 - 12 t, cost 12; with N piecewise-constant controls the
/// discrete optimum is a small equality-constrained least-squares problem.
struct Shuttle;

impl HybridSystem<2, 1> for Shuttle {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        SVector::from([x[1], u[0]])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        -x[0] + 1.0
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        SVector::from([x[0] - 1.0, x[1] * 0.0])
    }
}

impl OptimalControlProblem<2, 1> for Shuttle {
    fn running_cost<S: Scalar>(&self, _x: &SVector<S, 2>, u: &SVector<S, 1>) -> S {
        u[0] * u[0]
    }
    fn num_impact_constraints(&self) -> usize {
        1
    }
    fn impact_constraints<S: Scalar>(&self, x: &SVector<S, 2>, out: &mut [S]) {
        out[0] = x[1];
    }
}

#[test]
fn double_integrator_minimum_energy_transfer() {
    let n = 20;
    let set = TranscriptionSettings::<2, 1>::single_phase(n, 1, (1.0, 1.0));
    let mut tr = Transcription::new(&Shuttle, set).unwrap();
    let guess = PeriodicTrajectory {
        phases: vec![Phase {
            states: (0..=n).map(|k| vector![k as f64 / n as f64, 1.0]).collect(),
            controls: vec![vector![0.0]; n],
            duration: 1.0,
        }],
    };
    let w0 = tr.pack(&guess).unwrap();
    let sol = solve(&mut tr, &w0, &SqpSettings::default(), &mut |_| true).unwrap();
    assert_eq!(sol.status, SqpStatus::Converged, "{:?}", sol.history.last());
    // discrete optimum: p(1) = sum_k u_k h (h (N - k - 1) + h/2) = 1, v(1) = sum u_k h = 0
    let h = 1.0 / n as f64;
    let a = DMatrix::from_fn(2, n, |r, k| if r == 0 { h * (h * (n - k - 1) as f64 + h / 2.0) } else { h });
    let b = DVector::from_row_slice(&[1.0, 0.0]);
    let u = a.transpose() * (&a * a.transpose()).lu().solve(&b).unwrap();
    let t = tr.unpack(&sol.w);
    for k in 0..n {
        assert!(
            (t.phases[0].controls[k][0] - u[k]).abs() < 1e-6,
            "u[{k}] = {} vs {}",
            t.phases[0].controls[k][0],
            u[k]
        );
    }
    let cost = h * u.norm_squared();
    assert!((sol.objective - cost).abs() < 1e-8, "J = {} vs {}", sol.objective, cost);
    // and the discrete optimum tends to the continuous one, 12, as O(h^2)
    assert!((cost - 12.0).abs() < 12.0 * 2.0 * h * h, "{cost}");
}

/// A bouncing ball with restitution e and an actuated acceleration u, period
/// T fixed: the cheapest periodic bounce (cost integral of u^2, no discount).
/// By the maximum principle the optimal u is affine in time during the
/// flight, so the continuous optimum is the least-norm affine u(t) = a + b t
/// with `y(T) = 0` and `v(0) = -e v(T)`; the transcription's discrete optimum
/// must approach it as N grows.
#[test]
fn bouncing_ball_periodic_orbit() {
    let ball = Ball::new(
        BouncingBall { restitution: 0.8, ..Default::default() },
        BallTask { discount: 0.0, ..Default::default() },
    );
    let big_t: f64 = 0.8;
    let g = ball.system.gravity;
    let e = ball.system.restitution;
    // continuous optimum over (a, b, v0): minimise int (a + b t)^2 subject to
    // y(T) = v0 T + a T^2/2 + b T^3/6 - g T^2/2 = 0 and v0 + e (v0 + a T + b T^2/2 - g T) = 0
    let q = DMatrix::from_row_slice(
        3,
        3,
        &[2.0 * big_t, big_t * big_t, 0.0, big_t * big_t, 2.0 * big_t.powi(3) / 3.0, 0.0, 0.0, 0.0, 0.0],
    );
    let a = DMatrix::from_row_slice(
        2,
        3,
        &[big_t * big_t / 2.0, big_t.powi(3) / 6.0, big_t, e * big_t, e * big_t * big_t / 2.0, 1.0 + e],
    );
    let b = DVector::from_row_slice(&[g * big_t * big_t / 2.0, e * g * big_t]);
    let mut k = DMatrix::zeros(5, 5);
    k.view_mut((0, 0), (3, 3)).copy_from(&q);
    k.view_mut((3, 0), (2, 3)).copy_from(&a);
    k.view_mut((0, 3), (3, 2)).copy_from(&a.transpose());
    let mut rhs = DVector::zeros(5);
    rhs[3] = b[0];
    rhs[4] = b[1];
    let s = k.lu().solve(&rhs).unwrap();
    let j_cont = {
        let (aa, bb) = (s[0], s[1]);
        aa * aa * big_t + aa * bb * big_t * big_t + bb * bb * big_t.powi(3) / 3.0
    };
    let mut last = f64::INFINITY;
    for n in [10, 20, 40] {
        let set = TranscriptionSettings::<2, 1>::single_phase(n, 2, (big_t, big_t));
        let mut tr = Transcription::new(&ball, set).unwrap();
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
        let w0 = tr.pack(&guess).unwrap();
        let sol = solve(&mut tr, &w0, &SqpSettings::default(), &mut |_| true).unwrap();
        assert_eq!(sol.status, SqpStatus::Converged, "N = {n}: {:?}", sol.history.last());
        let t = tr.unpack(&sol.w);
        // periodic through the reset
        let xn = t.phases[0].states[n];
        let x0 = t.phases[0].states[0];
        assert!((ball.reset(&xn) - x0).amax() < 1e-8);
        assert!(xn[0].abs() < 1e-8 && xn[1] < 0.0);
        let err = (sol.objective - j_cont).abs();
        eprintln!(
            "N = {n}: J = {:.6}, continuous optimum {j_cont:.6}, error {err:.2e}, {} iterations",
            sol.objective, sol.iterations
        );
        assert!(err < last, "the discrete optimum must approach the continuous one");
        last = err;
    }
    assert!(last < 1e-3 * j_cont);
}

#[test]
fn resampling_holds_each_control_and_integrates_from_each_node() {
    use collocation::transcription::{PeriodicTrajectory, Phase};
    use hybrid_core::systems::LinearReset;
    use nalgebra::{SMatrix, SVector, vector};
    let a = SMatrix::<f64, 2, 2>::new(0.0, 1.0, -4.0, -0.3);
    let b = SMatrix::<f64, 2, 1>::new(0.0, 1.0);
    let sys = LinearReset { a, b, reset: SMatrix::identity(), guard_normal: vector![1.0, 0.0], guard_offset: 0.0 };
    let states = vec![vector![0.3, -0.1], vector![0.1, 0.4], vector![-0.2, 0.2]];
    let controls = vec![vector![1.5], vector![-0.7]];
    let traj = PeriodicTrajectory {
        phases: vec![Phase { states: states.clone(), controls: controls.clone(), duration: 0.4 }],
    };
    let (xs, us, dt) = traj.resample(&sys, 4, 1).expect("4 is a multiple of 2");
    assert_eq!((xs.len(), us.len(), dt), (5, 4, 0.1));
    assert_eq!((xs[0], xs[2], xs[4]), (states[0], states[1], states[2]), "the nodes are kept");
    assert_eq!((us[0], us[1], us[2], us[3]), (controls[0], controls[0], controls[1], controls[1]));
    // one RK4 step of a linear system is its Taylor series to h^4
    let h = dt;
    let i = SMatrix::<f64, 2, 2>::identity();
    let a2 = a * a;
    let phi = i + a * h + a2 * (h * h / 2.0) + a2 * a * (h.powi(3) / 6.0) + a2 * a2 * (h.powi(4) / 24.0);
    let gam = (i * h + a * (h * h / 2.0) + a2 * (h.powi(3) / 6.0) + a2 * a * (h.powi(4) / 24.0)) * b;
    let expected: SVector<f64, 2> = phi * states[0] + gam * controls[0];
    assert!((xs[1] - expected).amax() < 1e-14, "{} against {expected}", xs[1]);
    assert!(traj.resample(&sys, 5, 1).is_err(), "5 grid steps do not split 2 intervals");
    let two = PeriodicTrajectory { phases: vec![traj.phases[0].clone(), traj.phases[0].clone()] };
    assert!(two.resample(&sys, 4, 1).is_err(), "one phase only");
}
