//! Every derivative of the RK4 discretisation and of the event functions
//! against central finite differences, on systems with non-zero second
//! derivatives in every block.

use hybrid_core::Problem;
use hybrid_core::numdiff::{CheckPoint, check_system};
use hybrid_core::systems::Ball;
use hybrid_core::systems::BallTask;
use hybrid_core::systems::QuadraticCost;
use hybrid_core::systems::{BouncingBall, LinearReset};
use hybrid_core::{HybridSystem, OptimalControlProblem, Rk4, Scalar};
use nalgebra::{SMatrix, SVector, vector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A nonlinear system whose flow, cost, constraints, guard and reset all have
/// non-zero mixed second derivatives.
struct Twisty;

impl HybridSystem<3, 2> for Twisty {
    fn flow<S: Scalar>(&self, x: &SVector<S, 3>, u: &SVector<S, 2>) -> SVector<S, 3> {
        SVector::from([
            x[1] + u[1] * x[2],
            -x[0].sin() + u[0] * x[2].cos() + x[1] * u[1],
            u[0] * u[1] - x[2] * x[2] * 0.3 + x[0] * x[1],
        ])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 3>) -> S {
        x[0] * x[0] - x[1] * 0.5 + x[2].sin()
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 3>) -> SVector<S, 3> {
        SVector::from([x[1] * x[2], x[0].cos(), x[2] * 0.5 + x[0] * x[1]])
    }
}

impl OptimalControlProblem<3, 2> for Twisty {
    fn running_cost<S: Scalar>(&self, x: &SVector<S, 3>, u: &SVector<S, 2>) -> S {
        u[0] * u[0] + x[0] * x[0] * u[1] + x[1].sin() * x[2] + u[0] * u[1] * x[2]
    }
    fn impact_cost<S: Scalar>(&self, x: &SVector<S, 3>) -> S {
        x[0] * x[1] + x[2].exp()
    }
    fn discount_rate(&self) -> f64 {
        0.7
    }
    fn num_path_constraints(&self) -> usize {
        2
    }
    fn path_constraints<S: Scalar>(&self, x: &SVector<S, 3>, u: &SVector<S, 2>, out: &mut [S]) {
        out[0] = x[0] * u[0] - x[1].cos();
        out[1] = u[1] * u[1] * x[2] - 1.0;
    }
}

fn random_vec<const N: usize>(rng: &mut ChaCha8Rng, s: f64) -> SVector<f64, N> {
    SVector::from_fn(|_, _| rng.gen_range(-s..s))
}

#[test]
fn nonlinear_system_derivatives_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for substeps in [1, 3] {
        let rk4 = Rk4::new(substeps);
        for _ in 0..20 {
            let x = random_vec::<3>(&mut rng, 1.0);
            let u = random_vec::<2>(&mut rng, 1.0);
            let w = random_vec::<3>(&mut rng, 1.0);
            let dt = rng.gen_range(0.01..0.3);
            let rep = check_system(
                &Twisty,
                &rk4,
                &CheckPoint { x, u, dt, flow_weights: w, cost_weight: 0.8, path_weights: vec![0.3, -1.2] },
            );
            rep.assert_ok(1e-6);
        }
    }
}

#[test]
fn full_second_derivative_tensors_are_consistent_with_contractions() {
    let rk4 = Rk4::new(2);
    let x = vector![0.3, -0.2, 0.5];
    let u = vector![0.1, 0.7];
    let mut data = rk4.create_data::<3, 2>();
    rk4.linearize(&Twisty, &x, &u, 0.1, &mut data);
    let full = rk4.second_derivatives(&Twisty, &data);
    let w = vector![0.4, -1.1, 2.0];
    let mut h = hybrid_core::StepHessian::default();
    rk4.hessian(&Twisty, &data, &w, 0.5, &mut h);
    let mut xx = full.lxx * 0.5;
    let mut xu = full.lxu * 0.5;
    let mut uu = full.luu * 0.5;
    for i in 0..3 {
        xx += full.fxx[i] * w[i];
        xu += full.fxu[i] * w[i];
        uu += full.fuu[i] * w[i];
    }
    assert!((xx - h.blocks.xx).amax() < 1e-12);
    assert!((xu - h.blocks.xu).amax() < 1e-12);
    assert!((uu - h.blocks.uu).amax() < 1e-12);
    // and the full tensors themselves against finite differences of F_x
    let fd = hybrid_core::numdiff::jacobian(
        |z| {
            let mut d = rk4.create_data::<3, 2>();
            rk4.linearize(&Twisty, &SVector::from_fn(|i, _| z[i]), &u, 0.1, &mut d);
            d.fx.row(1).iter().copied().collect()
        },
        x.as_slice(),
        1e-5,
    );
    let exact = nalgebra::DMatrix::from_fn(3, 3, |i, j| full.fxx[1][(i, j)]);
    assert!(hybrid_core::numdiff::relative_error(&exact, &fd, 1e-8) < 1e-6);
}

/// A point of the bouncing ball's state space with generic weights.
fn ball_point() -> CheckPoint<2, 1> {
    CheckPoint {
        x: vector![0.7, -1.0],
        u: vector![2.0],
        dt: 0.05,
        flow_weights: vector![1.0, -0.5],
        cost_weight: 1.0,
        path_weights: vec![],
    }
}

#[test]
fn toy_systems_pass_the_checker() {
    let rk4 = Rk4::new(4);
    let ball = Ball::new(BouncingBall::default(), BallTask { discount: 0.5, impact_weight: 0.1, ..Default::default() });
    let at = ball_point();
    check_system(&ball, &rk4, &at).assert_ok(1e-6);

    let lin = Problem::new(
        LinearReset::<2, 1> {
            a: SMatrix::<f64, 2, 2>::new(0.0, 1.0, -2.0, -0.1),
            b: SMatrix::<f64, 2, 1>::new(0.0, 1.0),
            reset: SMatrix::<f64, 2, 2>::new(1.0, 0.0, 0.0, -0.5),
            guard_normal: vector![1.0, 0.0],
            guard_offset: 0.0,
        },
        QuadraticCost {
            q: SMatrix::<f64, 2, 2>::identity(),
            r: SMatrix::<f64, 1, 1>::new(0.1),
            p: SMatrix::<f64, 2, 2>::identity() * 0.3,
            discount: 0.5,
        },
    );
    let at = CheckPoint {
        x: vector![0.3, 0.2],
        u: vector![-0.4],
        dt: 0.1,
        flow_weights: vector![1.0, 2.0],
        cost_weight: 1.0,
        path_weights: vec![],
    };
    check_system(&lin, &rk4, &at).assert_ok(1e-6);
}

#[test]
fn rk4_is_fourth_order_and_cost_is_the_discounted_integral() {
    // xdot = -x, c = x^2: x(t) = x0 e^-t, l = x0^2 (1 - e^-(2+beta) dt) / (2 + beta)
    let lin = Problem::new(
        LinearReset::<1, 1> {
            a: SMatrix::<f64, 1, 1>::new(-1.0),
            b: SMatrix::<f64, 1, 1>::new(0.0),
            reset: SMatrix::<f64, 1, 1>::identity(),
            guard_normal: vector![1.0],
            guard_offset: 0.0,
        },
        QuadraticCost {
            q: SMatrix::<f64, 1, 1>::identity(),
            r: SMatrix::<f64, 1, 1>::new(0.0),
            p: SMatrix::<f64, 1, 1>::zeros(),
            discount: 0.5,
        },
    );
    let dt: f64 = 0.8;
    let exact_x = (-dt).exp();
    let exact_l = (1.0 - (-2.5 * dt).exp()) / 2.5;
    let mut errs = Vec::new();
    for n in [1, 2, 4, 8] {
        let (x, l) = Rk4::new(n).step_f64(&lin, &vector![1.0], &vector![0.0], dt);
        errs.push(((x[0] - exact_x).abs(), (l - exact_l).abs()));
    }
    for w in errs.windows(2) {
        // halving h divides the error by about 2^4 = 16
        assert!(w[0].0 / w[1].0 > 12.0, "state error ratio {:?}", errs);
        assert!(w[0].1 / w[1].1 > 12.0, "cost error ratio {:?}", errs);
    }
}

/// The Gauss-Newton Hessian of the RK4 one-step cost drops only the cost
/// gradient times the stage points' curvature, `c_y . y_zz`: with a linear
/// flow the stage points are linear in `(x, u)` and the `(x, u)` blocks equal
/// the exact ones; with a nonlinear flow `y - x = O(h)`, so the dropped term
/// is `O(dt^2)` against an `O(dt)` Hessian and halving `dt` divides the
/// difference by about 4.
#[test]
fn the_gauss_newton_step_hessian_drops_only_the_stage_curvature() {
    let lin = Problem::new(
        LinearReset::<2, 1> {
            a: SMatrix::<f64, 2, 2>::new(0.0, 1.0, -2.0, -0.1),
            b: SMatrix::<f64, 2, 1>::new(0.0, 1.0),
            reset: SMatrix::<f64, 2, 2>::identity(),
            guard_normal: vector![1.0, 0.0],
            guard_offset: 0.0,
        },
        QuadraticCost {
            q: SMatrix::<f64, 2, 2>::new(1.0, 0.3, 0.3, 2.0),
            r: SMatrix::<f64, 1, 1>::new(0.1),
            p: SMatrix::<f64, 2, 2>::identity(),
            discount: 0.5,
        },
    );
    let rk4 = Rk4::new(2);
    let (x, u) = (vector![0.4, -0.3], vector![0.8]);
    let mut d = rk4.create_data::<2, 1>();
    let mut gn = hybrid_core::StepHessian::default();
    rk4.linearize_gauss_newton(&lin, &x, &u, 0.1, &mut d, &mut gn);
    let mut exact = hybrid_core::StepHessian::default();
    rk4.hessian(&lin, &d, &SVector::zeros(), 1.0, &mut exact);
    assert!(exact.blocks.xx.amax() > 0.05);
    assert!((gn.blocks.xx - exact.blocks.xx).amax() < 1e-14);
    assert!((gn.blocks.xu - exact.blocks.xu).amax() < 1e-14);
    assert!((gn.blocks.uu - exact.blocks.uu).amax() < 1e-14);

    let (x, u) = (vector![0.3, -0.2, 0.5], vector![0.1, 0.7]);
    let diff = |dt: f64| {
        let mut d = rk4.create_data::<3, 2>();
        let mut gn = hybrid_core::StepHessian::default();
        rk4.linearize_gauss_newton(&Twisty, &x, &u, dt, &mut d, &mut gn);
        let mut exact = hybrid_core::StepHessian::default();
        rk4.hessian(&Twisty, &d, &SVector::zeros(), 1.0, &mut exact);
        let e = (gn.blocks.xx - exact.blocks.xx)
            .amax()
            .max((gn.blocks.xu - exact.blocks.xu).amax())
            .max((gn.blocks.uu - exact.blocks.uu).amax());
        (e, exact.blocks.xx.amax())
    };
    let (e1, h1) = diff(0.1);
    let (e2, _) = diff(0.05);
    assert!(e1 > 1e-6 * h1, "the nonlinear flow's curvature term is not negligible: {e1:e}");
    assert!(e1 < 0.2 * h1, "Gauss-Newton far from exact: {e1:e} of {h1:e}");
    let ratio = e1 / e2;
    assert!((3.0..5.0).contains(&ratio), "dropped term not O(dt^2): ratio {ratio}");
}

/// A running cost in residual form with nonlinear residuals, for the default
/// (num-dual) Gauss-Newton hook.
struct LeastSquares;

impl HybridSystem<2, 2> for LeastSquares {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 2>) -> SVector<S, 2> {
        SVector::from([x[1] + u[1] * x[0], -x[0].sin() + u[0]])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0]
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        SVector::from([x[0], -x[1]])
    }
}

impl OptimalControlProblem<2, 2> for LeastSquares {
    fn running_cost<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 2>) -> S {
        let mut r = [S::zero(); 3];
        self.cost_residuals(x, u, &mut r);
        r[0] * r[0] + r[1] * r[1] + r[2] * r[2]
    }
    fn discount_rate(&self) -> f64 {
        0.4
    }
    fn num_cost_residuals(&self) -> usize {
        3
    }
    fn cost_residuals<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 2>, out: &mut [S]) {
        out[0] = x[0] * u[0] - 0.3;
        out[1] = x[1].sin() + u[1] * 2.0;
        out[2] = x[0] * x[1];
    }
}

#[test]
fn residual_costs_pass_the_checker() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let rk4 = Rk4::new(2);
    for _ in 0..10 {
        let x = random_vec::<2>(&mut rng, 1.0);
        let u = random_vec::<2>(&mut rng, 1.0);
        let w = random_vec::<2>(&mut rng, 1.0);
        let rep = check_system(
            &LeastSquares,
            &rk4,
            &CheckPoint { x, u, dt: 0.05, flow_weights: w, cost_weight: 0.8, path_weights: vec![] },
        );
        assert!(rep.checks.iter().any(|c| c.name == "residual hook: jacobian rows"));
        rep.assert_ok(1e-6);
    }
}

/// The residual-form Gauss-Newton Hessian of one RK4 step against an
/// independent assembly: the stage points `y_i(x, u)` of one classical RK4
/// step written out here, the residual Jacobians `R_i = d r(y_i, u)/d(x, u)`
/// by finite differences, and `sum_i rho_i 2 R_i^T R_i` with the quadrature
/// weights `rho_i = (m_i dt / 6) exp(-beta c_i dt)`.
#[test]
fn the_residual_gauss_newton_step_hessian_matches_an_independent_assembly() {
    let sys = LeastSquares;
    let rk4 = Rk4::new(1);
    let (x, u, dt) = (vector![0.4, -0.7], vector![0.3, 0.9], 0.08);
    let mut d = rk4.create_data::<2, 2>();
    let mut gn = hybrid_core::StepHessian::default();
    rk4.linearize_gauss_newton(&sys, &x, &u, dt, &mut d, &mut gn);
    let stage_point = |i: usize, x: &SVector<f64, 2>, u: &SVector<f64, 2>| {
        let k1 = sys.flow(x, u);
        let k2 = sys.flow(&(x + k1 * (dt / 2.0)), u);
        let k3 = sys.flow(&(x + k2 * (dt / 2.0)), u);
        [*x, x + k1 * (dt / 2.0), x + k2 * (dt / 2.0), x + k3 * dt][i]
    };
    let (c, m) = ([0.0, 0.5, 0.5, 1.0], [1.0, 2.0, 2.0, 1.0]);
    let mut reference = nalgebra::DMatrix::<f64>::zeros(4, 4);
    for i in 0..4 {
        let r_of = |z: &[f64]| {
            let (x, u) = (vector![z[0], z[1]], vector![z[2], z[3]]);
            let mut r = vec![0.0; 3];
            sys.cost_residuals(&stage_point(i, &x, &u), &u, &mut r);
            r
        };
        let jr = hybrid_core::numdiff::jacobian(r_of, &[x[0], x[1], u[0], u[1]], 1e-6);
        let rho = m[i] * dt / 6.0 * (-sys.discount_rate() * c[i] * dt).exp();
        reference += jr.transpose() * &jr * (2.0 * rho);
    }
    let exact = nalgebra::DMatrix::from_fn(4, 4, |i, j| match (i < 2, j < 2) {
        (true, true) => gn.blocks.xx[(i, j)],
        (true, false) => gn.blocks.xu[(i, j - 2)],
        (false, true) => gn.blocks.xu[(j, i - 2)],
        (false, false) => gn.blocks.uu[(i - 2, j - 2)],
    });
    assert!(reference.amax() > 0.01);
    let err = hybrid_core::numdiff::relative_error(&exact, &reference, 1e-8);
    assert!(err < 1e-7, "Gauss-Newton step Hessian vs independent assembly: {err:e}");
}

/// The bouncing ball with one wrong entry in its analytic flow Jacobian.
struct WrongJacobian(Ball);

impl HybridSystem<2, 1> for WrongJacobian {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        self.0.flow(x, u)
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        self.0.guard(x)
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        self.0.reset(x)
    }
}

impl OptimalControlProblem<2, 1> for WrongJacobian {
    fn running_cost<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> S {
        self.0.running_cost(x, u)
    }
    fn stage_first_order(
        &self,
        x: &SVector<f64, 2>,
        u: &SVector<f64, 1>,
        out: &mut hybrid_core::StageFirstOrder<2, 1>,
    ) {
        self.0.stage_first_order(x, u, out);
        out.fx[(1, 0)] += 0.5;
    }
}

#[test]
fn a_wrong_derivative_is_reported_by_its_check_and_entry() {
    let rk4 = Rk4::new(2);
    let at = ball_point();
    let report = check_system(&WrongJacobian(Default::default()), &rk4, &at);
    let flow = report.failures(1e-6).into_iter().find(|c| c.name == "flow f_x").expect("flow f_x fails");
    assert_eq!(flow.worst_entry, (1, 0));
    assert!((flow.exact - 0.5).abs() < 1e-12 && flow.finite_difference.abs() < 1e-8, "{flow}");
    let message = std::panic::catch_unwind(|| report.assert_ok(1e-6)).expect_err("it fails");
    let text = message.downcast_ref::<String>().expect("a message");
    assert!(text.contains("flow f_x") && text.contains("entry (1, 0)"), "{text}");
    // the correct ball passes
    check_system(&Ball::default(), &rk4, &at).assert_ok(1e-6);
}

/// One system, two tasks: the bouncing ball with its own task and with a
/// quadratic one. The dynamics are the ball's in both, the costs each
/// task's, and both problems pass the derivative checker.
#[test]
fn one_system_serves_two_tasks() {
    let ball = BouncingBall { restitution: 0.7, ..Default::default() };
    let own = Problem::new(ball, BallTask { control_weight: 2.0, impact_weight: 0.4, discount: 0.3 });
    let q = SMatrix::<f64, 2, 2>::new(3.0, 0.5, 0.5, 1.0);
    let quadratic = Problem::new(
        ball,
        QuadraticCost { q, r: SMatrix::<f64, 1, 1>::new(0.2), p: SMatrix::<f64, 2, 2>::zeros(), discount: 0.9 },
    );
    let (x, u): (SVector<f64, 2>, SVector<f64, 1>) = (vector![0.4, -1.5], vector![0.8]);
    // the ball: ydot = v, vdot = u - g; the reset reverses v with restitution 0.7
    for f in [own.flow(&x, &u), quadratic.flow(&x, &u)] {
        assert_eq!(f, vector![-1.5, 0.8 - 9.81]);
    }
    assert!((quadratic.reset(&x) - vector![0.4, 1.05]).amax() < 1e-15);
    assert!((own.running_cost::<f64>(&x, &u) - 2.0 * 0.64).abs() < 1e-15);
    assert!((own.impact_cost::<f64>(&x) - 0.4 * 2.25).abs() < 1e-15);
    // x^T Q x + r u^2 = 3 (0.16) + 2 (0.5)(0.4)(-1.5) + 2.25 + 0.2 (0.64)
    assert!((quadratic.running_cost::<f64>(&x, &u) - (0.48 - 0.6 + 2.25 + 0.128)).abs() < 1e-14);
    assert_eq!((own.discount_rate(), quadratic.discount_rate()), (0.3, 0.9));
    assert_eq!((own.num_impact_constraints(), quadratic.num_impact_constraints()), (1, 0));
    let rk4 = Rk4::new(2);
    let at = CheckPoint { x, u, dt: 0.02, flow_weights: vector![0.3, -0.8], cost_weight: 1.0, path_weights: vec![] };
    check_system(&own, &rk4, &at).assert_ok(1e-6);
    check_system(&quadratic, &rk4, &at).assert_ok(1e-6);
}

#[test]
fn a_step_given_its_first_slope_is_the_step_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for substeps in [1, 3] {
        let rk4 = Rk4::new(substeps);
        for _ in 0..20 {
            let (x, u) = (random_vec::<3>(&mut rng, 1.0), random_vec::<2>(&mut rng, 1.0));
            let dt = rng.gen_range(1e-4..0.05);
            let plain = rk4.step_state(&Twisty, &x, &u, dt);
            assert_eq!(rk4.step_state_from(&Twisty, &x, &u, dt, &Twisty.flow(&x, &u)), plain);
            // the given slope is the one used: a wrong one changes the step
            let wrong = Twisty.flow(&x, &u) + SVector::<f64, 3>::repeat(1.0);
            assert_ne!(rk4.step_state_from(&Twisty, &x, &u, dt, &wrong), plain);
        }
    }
}
