//! DDP against problems with known answers: the discounted LQR (Riccati),
//! a linear system with a linear reset (the periodic Riccati solution
//! through the reset, by an independent lifted computation), and the
//! second-order expansion of a nonlinear problem's cost-to-go.

use ddp::{DdpSettings, DdpStatus, InitialState, Penalties, PeriodicProblem, solve_periodic};
use hybrid_core::Problem;
use hybrid_core::systems::LinearQuadratic;
use hybrid_core::systems::LinearReset;
use hybrid_core::systems::QuadraticCost;
use hybrid_core::{HybridSystem, OptimalControlProblem, Rk4, Scalar, StepHessian};
use nalgebra::{DMatrix, SMatrix, SVector, vector};

fn lti(reset: SMatrix<f64, 2, 2>, p: SMatrix<f64, 2, 2>) -> LinearQuadratic<2, 1> {
    Problem::new(
        LinearReset {
            a: SMatrix::<f64, 2, 2>::new(0.0, 1.0, 2.0, -0.3), // unstable open loop
            b: SMatrix::<f64, 2, 1>::new(0.0, 1.0),
            reset,
            guard_normal: vector![1.0, 0.0],
            guard_offset: 0.0,
        },
        QuadraticCost {
            q: SMatrix::<f64, 2, 2>::new(1.0, 0.2, 0.2, 0.5),
            r: SMatrix::<f64, 1, 1>::new(0.1),
            p,
            discount: 0.5,
        },
    )
}

fn problem(n: usize, dt: f64) -> PeriodicProblem<2, 1> {
    PeriodicProblem {
        dt,
        states: vec![SVector::zeros(); n + 1],
        controls: vec![SVector::zeros(); n],
        state_lower: SVector::repeat(f64::NEG_INFINITY),
        state_upper: SVector::repeat(f64::INFINITY),
        control_lower: SVector::repeat(f64::NEG_INFINITY),
        control_upper: SVector::repeat(f64::INFINITY),
    }
}

fn exact_settings() -> DdpSettings {
    DdpSettings {
        penalties: Penalties::none(),
        max_sweeps: 20000,
        sweep_tolerance: 1e-15,
        reuse_hessian_below: 0.0,
        regularization_initial: 0.0,
        initial_state: InitialState::Fixed,
        feedback_penalties: None,
        ..Default::default()
    }
}

/// One-step matrices of the discretised system: A, B and the Hessian blocks of l.
fn step_matrices<Sys: OptimalControlProblem<2, 1>>(
    sys: &Sys,
    dt: f64,
) -> (SMatrix<f64, 2, 2>, SMatrix<f64, 2, 1>, StepHessian<2, 1>) {
    let rk4 = Rk4::new(1);
    let mut d = rk4.create_data::<2, 1>();
    rk4.linearize(sys, &SVector::zeros(), &SVector::zeros(), dt, &mut d);
    let mut h = StepHessian::default();
    rk4.hessian(sys, &d, &SVector::zeros(), 1.0, &mut h);
    (d.fx, d.fu, h)
}

#[test]
fn discounted_lqr_gains_equal_the_riccati_solution() {
    // the identity reset makes the periodic problem the time-invariant infinite-horizon LQR
    let sys = lti(SMatrix::identity(), SMatrix::zeros());
    let (n, dt) = (8, 0.05);
    let sol = solve_periodic(&sys, &problem(n, dt), &exact_settings(), &mut |_| true).unwrap();
    assert_eq!(sol.status, DdpStatus::Converged);
    // independent discounted DARE by value iteration
    let (a, b, h) = step_matrices(&sys, dt);
    let lambda = (-sys.task.discount * dt).exp();
    let (lxx, lxu, luu) = (h.blocks.xx, h.blocks.xu, h.blocks.uu);
    let mut p = SMatrix::<f64, 2, 2>::zeros();
    let mut k = SMatrix::<f64, 1, 2>::zeros();
    for _ in 0..100000 {
        let quu = luu + b.transpose() * p * b * lambda;
        let qux = lxu.transpose() + b.transpose() * p * a * lambda;
        k = quu.try_inverse().unwrap() * qux;
        let pn = lxx + a.transpose() * p * a * lambda - qux.transpose() * k;
        if (pn - p).amax() < 1e-15 {
            p = pn;
            break;
        }
        p = pn;
    }
    for m in &sol.models {
        assert!((m.gain - k).amax() < 1e-8 * k.amax(), "gain {} vs {}", m.gain, k);
        assert!((m.v_xx - p).amax() < 1e-8 * p.amax(), "V_xx {} vs {}", m.v_xx, p);
    }
}

/// The periodic Riccati solution of the linear system with the linear reset,
/// computed independently of DDP on the problem lifted over one period: the
/// value Hessian at the period's start and the lifted feedback `K_U` with
/// `U = -K_U x0` (its first row is the first step's gain).
fn periodic_riccati(
    sys: &LinearQuadratic<2, 1>,
    reset: &SMatrix<f64, 2, 2>,
    pimp: &SMatrix<f64, 2, 2>,
    n: usize,
    dt: f64,
) -> (DMatrix<f64>, DMatrix<f64>) {
    // lifted problem over one period: state x0 (2), input U (n), one-period cost
    // 1/2 [x0; U]' G [x0; U] and next start R (Phi x0 + Gamma U), discount lambda^n
    let (a, b, h) = step_matrices(sys, dt);
    let lambda: f64 = (-sys.task.discount * dt).exp();
    let dim = 2 + n;
    let mut sx = DMatrix::<f64>::zeros(2, dim); // x_k as a linear map of [x0; U]
    sx[(0, 0)] = 1.0;
    sx[(1, 1)] = 1.0;
    let mut g = DMatrix::<f64>::zeros(dim, dim);
    let ad = DMatrix::from_fn(2, 2, |i, j| a[(i, j)]);
    let bd = DMatrix::from_fn(2, 1, |i, j| b[(i, j)]);
    for k in 0..n {
        // z_k = [x_k; u_k] as a map of [x0; U]
        let mut z = DMatrix::<f64>::zeros(3, dim);
        z.view_mut((0, 0), (2, dim)).copy_from(&sx);
        z[(2, 2 + k)] = 1.0;
        let hk = DMatrix::from_fn(3, 3, |i, j| match (i < 2, j < 2) {
            (true, true) => h.blocks.xx[(i, j)],
            (true, false) => h.blocks.xu[(i, 0)],
            (false, true) => h.blocks.xu[(j, 0)],
            (false, false) => h.blocks.uu[(0, 0)],
        });
        g += z.transpose() * hk * z * lambda.powi(k as i32);
        let mut e = DMatrix::<f64>::zeros(1, dim);
        e[(0, 2 + k)] = 1.0;
        sx = &ad * sx + &bd * e;
    }
    let ln = lambda.powi(n as i32);
    let pimp_d = DMatrix::from_fn(2, 2, |i, j| 2.0 * pimp[(i, j)]);
    g += sx.transpose() * pimp_d * &sx * ln;
    let rd = DMatrix::from_fn(2, 2, |i, j| reset[(i, j)]);
    let next = &rd * &sx; // [M N]
    let mut p = DMatrix::<f64>::zeros(2, 2);
    for _ in 0..100000 {
        let full = &g + next.transpose() * &p * &next * ln;
        let gxx = full.view((0, 0), (2, 2)).clone_owned();
        let gxu = full.view((0, 2), (2, n)).clone_owned();
        let guu = full.view((2, 2), (n, n)).clone_owned();
        let pn = &gxx - &gxu * guu.try_inverse().unwrap() * gxu.transpose();
        if (&pn - &p).amax() < 1e-15 {
            p = pn;
            break;
        }
        p = pn;
    }
    let full = &g + next.transpose() * &p * &next * ln;
    let gxu = full.view((0, 2), (2, n)).clone_owned();
    let guu = full.view((2, 2), (n, n)).clone_owned();
    let k_u = guu.try_inverse().unwrap() * gxu.transpose();
    (p, k_u)
}

#[test]
fn linear_reset_value_hessian_equals_the_periodic_riccati_solution() {
    let reset = SMatrix::<f64, 2, 2>::new(0.6, 0.3, -0.2, -0.7);
    let pimp = SMatrix::<f64, 2, 2>::new(0.4, 0.1, 0.1, 0.2);
    let sys = lti(reset, pimp);
    let (n, dt) = (6, 0.08);
    let sol = solve_periodic(&sys, &problem(n, dt), &exact_settings(), &mut |_| true).unwrap();
    assert_eq!(sol.status, DdpStatus::Converged);
    let (p, _) = periodic_riccati(&sys, &reset, &pimp, n, dt);
    let v = sol.models[0].v_xx;
    for i in 0..2 {
        for j in 0..2 {
            assert!((v[(i, j)] - p[(i, j)]).abs() < 1e-8 * p.amax(), "V_xx(0) = {v}, periodic Riccati {p}");
        }
    }
}

/// A pendulum with a nonlinear "reset" (finite horizon, no wrap): at DDP's
/// optimum, V_x(0) and V_xx(0) of the full second-order backward pass equal
/// the gradient and the Schur complement `J_xx - J_xU J_UU^-1 J_Ux` of the
/// finite-difference Hessian of the total cost `J(x0, U)`. The Gauss-Newton
/// pass does not (it drops the tensor terms), which the test also checks.
struct Pendulum;

impl HybridSystem<2, 1> for Pendulum {
    fn flow<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> SVector<S, 2> {
        SVector::from([x[1], -x[0].sin() * 9.81 + u[0] - x[1] * 0.1])
    }
    fn guard<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        x[0]
    }
    fn reset<S: Scalar>(&self, x: &SVector<S, 2>) -> SVector<S, 2> {
        *x
    }
}

impl OptimalControlProblem<2, 1> for Pendulum {
    fn running_cost<S: Scalar>(&self, x: &SVector<S, 2>, u: &SVector<S, 1>) -> S {
        let c = (x[0] - 2.5).cos();
        -(c * 3.0) + x[1] * x[1] * 0.1 + u[0] * u[0] * 0.05
    }
    fn impact_cost<S: Scalar>(&self, x: &SVector<S, 2>) -> S {
        (x[0] - 2.8) * (x[0] - 2.8) * 5.0 + x[1] * x[1]
    }
    fn discount_rate(&self) -> f64 {
        0.5
    }
}

fn total_cost(x0: &SVector<f64, 2>, us: &[f64], dt: f64) -> f64 {
    let rk4 = Rk4::new(1);
    let lambda = (-0.5 * dt).exp();
    let mut x = *x0;
    let mut j = 0.0;
    let mut disc = 1.0;
    for u in us {
        let (xn, l) = rk4.step_f64(&Pendulum, &x, &vector![*u], dt);
        j += disc * l;
        disc *= lambda;
        x = xn;
    }
    j + disc * Pendulum.impact_cost(&x)
}

#[test]
fn second_order_backward_pass_matches_the_cost_to_go_expansion() {
    let (n, dt) = (10, 0.1);
    let mut prob = problem(n, dt);
    prob.states = vec![vector![0.3, 0.0]; n + 1];
    for second_order in [true, false] {
        let settings = DdpSettings {
            second_order,
            periodic_wrap: false,
            tolerance: 1e-13,
            max_iterations: 500,
            ..exact_settings()
        };
        let sol = solve_periodic(&Pendulum, &prob, &settings, &mut |_| true).unwrap();
        assert_eq!(sol.status, DdpStatus::Converged, "second_order = {second_order}");
        let x0 = sol.states[0];
        let us: Vec<f64> = sol.controls.iter().map(|u| u[0]).collect();
        // FD Hessian of J over z = (x0, U)
        let dim = 2 + n;
        let z0: Vec<f64> = x0.iter().copied().chain(us.iter().copied()).collect();
        let f = |z: &[f64]| total_cost(&vector![z[0], z[1]], &z[2..], dt);
        let hstep = 1e-4;
        let mut hess = DMatrix::<f64>::zeros(dim, dim);
        let mut grad = vec![0.0; dim];
        for i in 0..dim {
            let mut zp = z0.clone();
            zp[i] += hstep;
            let mut zm = z0.clone();
            zm[i] -= hstep;
            grad[i] = (f(&zp) - f(&zm)) / (2.0 * hstep);
            for j in 0..dim {
                let mut zpp = z0.clone();
                zpp[i] += hstep;
                zpp[j] += hstep;
                let mut zpm = z0.clone();
                zpm[i] += hstep;
                zpm[j] -= hstep;
                let mut zmp = z0.clone();
                zmp[i] -= hstep;
                zmp[j] += hstep;
                let mut zmm = z0.clone();
                zmm[i] -= hstep;
                zmm[j] -= hstep;
                hess[(i, j)] = (f(&zpp) - f(&zpm) - f(&zmp) + f(&zmm)) / (4.0 * hstep * hstep);
            }
        }
        // at the optimum the gradient over U vanishes
        assert!(grad[2..].iter().all(|g| g.abs() < 1e-6), "not optimal: {grad:?}");
        let hxx = hess.view((0, 0), (2, 2)).clone_owned();
        let hxu = hess.view((0, 2), (2, n)).clone_owned();
        let huu = hess.view((2, 2), (n, n)).clone_owned();
        let schur = &hxx - &hxu * huu.try_inverse().unwrap() * hxu.transpose();
        let v = sol.models[0].v_xx;
        let err = (0..2)
            .flat_map(|i| (0..2).map(move |j| (i, j)))
            .map(|(i, j)| (v[(i, j)] - schur[(i, j)]).abs())
            .fold(0.0, f64::max);
        let rel = err / schur.amax();
        eprintln!("second_order = {second_order}: |V_xx(0) - schur| / |schur| = {rel:.2e}");
        for i in 0..2 {
            assert!((sol.models[0].v_x[i] - grad[i]).abs() < 1e-6 * grad[i].abs().max(1.0), "V_x(0)");
        }
        if second_order {
            assert!(rel < 1e-5, "full second-order V_xx(0) must match: {rel}");
        } else {
            assert!(rel > 1e-3, "Gauss-Newton drops the tensor terms, so it must differ here: {rel}");
        }
    }
}

#[test]
fn wrap_acceleration_reaches_the_same_fixed_point_in_fewer_sweeps() {
    let reset = SMatrix::<f64, 2, 2>::new(0.6, 0.3, -0.2, -0.7);
    let pimp = SMatrix::<f64, 2, 2>::new(0.4, 0.1, 0.1, 0.2);
    let sys = lti(reset, pimp);
    let prob = problem(6, 0.08);
    let run = |wrap_acceleration: bool| {
        let s = DdpSettings { wrap_acceleration, sweep_tolerance: 1e-13, ..exact_settings() };
        let sol = solve_periodic(&sys, &prob, &s, &mut |_| true).unwrap();
        assert_eq!(sol.status, DdpStatus::Converged);
        let sweeps: usize = sol.history.iter().map(|h| h.sweeps).sum();
        (sol, sweeps)
    };
    let (plain, plain_sweeps) = run(false);
    let (fast, fast_sweeps) = run(true);
    for (a, b) in plain.models.iter().zip(&fast.models) {
        assert!((a.v_xx - b.v_xx).amax() < 1e-10 * a.v_xx.amax(), "V_xx {} vs {}", a.v_xx, b.v_xx);
        assert!((a.gain - b.gain).amax() < 1e-10 * a.gain.amax(), "K {} vs {}", a.gain, b.gain);
    }
    assert!(
        2 * fast_sweeps <= plain_sweeps,
        "accelerated {fast_sweeps} sweeps against plain value iteration's {plain_sweeps}"
    );
}

/// A start away from the optimum of the linear system with a linear reset
/// (the trajectory must move; the start of the period is fixed).
fn moving_problem() -> (LinearQuadratic<2, 1>, PeriodicProblem<2, 1>) {
    let sys = lti(SMatrix::<f64, 2, 2>::new(0.6, 0.3, -0.2, -0.7), SMatrix::<f64, 2, 2>::new(0.4, 0.1, 0.1, 0.2));
    let n = 30;
    let prob = PeriodicProblem {
        states: (0..=n).map(|k| vector![0.5 + 0.3 * (k as f64 * 0.2).sin(), -0.4]).collect(),
        controls: (0..n).map(|k| vector![0.2 * (k as f64 * 0.3).cos()]).collect(),
        ..problem(n, 0.03)
    };
    (sys, prob)
}

#[test]
fn one_sweep_per_iteration_converges_to_the_same_solution() {
    let (sys, prob) = moving_problem();
    let run = |sweeps_per_iteration: usize| {
        let s = DdpSettings {
            sweeps_per_iteration,
            sweep_tolerance: 1e-12,
            gauss_newton_warmup: false,
            ..exact_settings()
        };
        let sol = solve_periodic(&sys, &prob, &s, &mut |_| true).unwrap();
        assert_eq!(sol.status, DdpStatus::Converged, "sweeps_per_iteration = {sweeps_per_iteration}");
        assert!(sol.iterations >= 2, "the start must move");
        sol
    };
    let (one, full) = (run(1), run(0));
    let x_scale = full.states.iter().map(|x| x.amax()).fold(0.0, f64::max);
    for (a, b) in one.states.iter().zip(&full.states) {
        assert!((a - b).amax() < 1e-8 * x_scale, "state {a} vs {b}");
    }
    for (a, b) in one.models.iter().zip(&full.models) {
        assert!((a.gain - b.gain).amax() < 1e-8 * b.gain.amax(), "gain {} vs {}", a.gain, b.gain);
        assert!((a.v_xx - b.v_xx).amax() < 1e-8 * b.v_xx.amax());
    }
    // every iteration between the first and the final models takes one sweep
    let h = &one.history;
    assert!(h[1..h.len() - 1].iter().all(|r| r.sweeps == 1), "{h:#?}");
    assert!(one.profile.sweeps <= full.profile.sweeps, "{} vs {} sweeps", one.profile.sweeps, full.profile.sweeps);
}

#[test]
fn the_iterations_use_the_reset_jacobian_and_the_models_the_configured_one() {
    use ddp::ImpactJacobian;
    let (sys, prob) = moving_problem();
    let run = |impact_jacobian| {
        let s = DdpSettings { impact_jacobian, ..exact_settings() };
        solve_periodic(&sys, &prob, &s, &mut |_| true).unwrap()
    };
    let (reset, saltation) = (run(ImpactJacobian::Reset), run(ImpactJacobian::Saltation));
    assert_eq!(reset.status, DdpStatus::Converged);
    assert_eq!(reset.history.len(), saltation.history.len());
    for (a, b) in reset.states.iter().zip(&saltation.states) {
        assert_eq!(a, b, "the iterations do not depend on the models' impact Jacobian");
    }
    let diff = reset.models.iter().zip(&saltation.models).map(|(a, b)| (a.gain - b.gain).amax()).fold(0.0, f64::max);
    assert!(diff > 1e-6, "the saltation matrix changes the feedback law (gain difference {diff:e})");
}

#[test]
fn zero_iterations_give_the_local_models_of_the_start() {
    let (sys, prob) = moving_problem();
    // the reset's own Jacobian: the saltation matrix would add the flow at
    // the start's (off-guard) end, which the lifted solution has not
    let s = DdpSettings { max_iterations: 0, impact_jacobian: ddp::ImpactJacobian::Reset, ..exact_settings() };
    let sol = solve_periodic(&sys, &prob, &s, &mut |_| true).unwrap();
    assert_eq!(sol.states, prob.states);
    assert_eq!(sol.controls, prob.controls);
    assert_eq!(sol.models.len(), prob.controls.len());
    for (k, m) in sol.models.iter().enumerate() {
        assert_eq!((m.x, m.u), (prob.states[k], prob.controls[k]), "model {k} sits on the start");
    }
    // the system is linear with a linear reset and the cost quadratic, so the
    // backward pass along any start gives the periodic Riccati solution
    let (reset, pimp) = (sys.system.reset, sys.task.p);
    let (p, k_u) = periodic_riccati(&sys, &reset, &pimp, prob.controls.len(), prob.dt);
    let (v, k) = (sol.models[0].v_xx, sol.models[0].gain);
    for i in 0..2 {
        for j in 0..2 {
            assert!((v[(i, j)] - p[(i, j)]).abs() < 1e-8 * p.amax(), "V_xx(0) = {v}, periodic Riccati {p}");
        }
        assert!((k[(0, i)] - k_u[(0, i)]).abs() < 1e-8 * k_u.amax(), "K_0 = {k}, lifted {k_u}");
    }
}

#[test]
fn moving_the_start_lowers_the_periodic_cost_that_a_fixed_start_keeps() {
    // the start (0.5, -0.4) is off the guard x1 = 0: with it fixed, the
    // periodicity and guard penalties cannot both be met; eq. (27) (`Newton`)
    // and closing the orbit (`Close`) move the start and lower the cost
    let (sys, prob) = moving_problem();
    let run = |initial_state| {
        let s = DdpSettings { initial_state, max_iterations: 400, penalties: Penalties::default(), ..exact_settings() };
        solve_periodic(&sys, &prob, &s, &mut |_| true).unwrap()
    };
    let fixed = run(InitialState::Fixed);
    assert_eq!(fixed.states[0], prob.states[0], "a fixed start stays where it is");
    let fixed_cost = fixed.final_record.expect("a record").cost;
    for rule in [InitialState::Newton, InitialState::Close] {
        let sol = run(rule);
        let cost = sol.final_record.expect("a record").cost;
        assert!((sol.states[0] - prob.states[0]).amax() > 0.1, "{rule:?}: the start moved to {}", sol.states[0]);
        // measured: 36.9 with the start fixed, 6.5 for either rule (neither converges in 400 iterations)
        assert!(cost < 0.25 * fixed_cost, "{rule:?}: cost {cost} against {fixed_cost} with the start fixed");
    }
}

#[test]
fn warm_started_phases_end_at_the_wrap_of_a_cold_pass() {
    // the full phase starts from the Gauss-Newton phase's wrap and the
    // feedback-model pass from the full phase's; the models must be those
    // of a cold pass (zero wrap) at the solution with the feedback weights
    let (sys, prob) = moving_problem();
    let feedback = Penalties { periodicity: 3.0, deviation_state: 0.5, deviation_control: 0.2, ..Penalties::none() };
    let s = DdpSettings {
        feedback_penalties: Some(feedback),
        sweep_tolerance: 1e-13,
        initial_state: InitialState::Fixed,
        ..exact_settings()
    };
    let sol = solve_periodic(&sys, &prob, &s, &mut |_| true).unwrap();
    assert_eq!(sol.status, DdpStatus::Converged);
    let at = PeriodicProblem { states: sol.states.clone(), controls: sol.controls.clone(), ..prob.clone() };
    let cold = DdpSettings { max_iterations: 0, gauss_newton_warmup: false, penalties: feedback, ..s.clone() };
    let cold = solve_periodic(&sys, &at, &DdpSettings { feedback_penalties: None, ..cold }, &mut |_| true).unwrap();
    for (a, b) in sol.models.iter().zip(&cold.models) {
        assert!((a.gain - b.gain).amax() < 1e-9 * b.gain.amax(), "gain {} vs {}", a.gain, b.gain);
        assert!((a.v_xx - b.v_xx).amax() < 1e-9 * b.v_xx.amax(), "V_xx {} vs {}", a.v_xx, b.v_xx);
        assert!((a.v_x - b.v_x).amax() < 1e-9 * (1.0 + b.v_x.amax()), "V_x {} vs {}", a.v_x, b.v_x);
    }
    // the same weights in the iterations give other models: the test sees the pass
    let iter_models =
        solve_periodic(&sys, &at, &DdpSettings { feedback_penalties: None, max_iterations: 0, ..s }, &mut |_| true)
            .unwrap()
            .models;
    let diff = iter_models.iter().zip(&cold.models).map(|(a, b)| (a.v_xx - b.v_xx).amax()).fold(0.0, f64::max);
    assert!(diff > 1e-6, "the feedback weights change V_xx (difference {diff:e})");
}
