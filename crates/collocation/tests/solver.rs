//! The SQP solver on problems with known optima.

use collocation::{Evaluation, HessianElement, NlpProblem, SqpSettings, SqpStatus, solve};
use nalgebra::{DMatrix, DVector};

/// A small dense problem given by closures for tests.
struct Dense {
    n: usize,
    m_e: usize,
    m_i: usize,
    lo: Vec<f64>,
    hi: Vec<f64>,
    f: fn(&[f64]) -> (f64, Vec<f64>, Vec<f64>),
    c: fn(&[f64]) -> (Vec<f64>, Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>),
}

impl NlpProblem for Dense {
    fn num_variables(&self) -> usize {
        self.n
    }
    fn num_equalities(&self) -> usize {
        self.m_e
    }
    fn num_inequalities(&self) -> usize {
        self.m_i
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lo.clone(), self.hi.clone())
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let m = self.m_e + self.m_i;
        (0..m).flat_map(|r| (0..self.n).map(move |c| (r, c))).collect()
    }
    fn hessian_structure(&self) -> Vec<Vec<usize>> {
        vec![(0..self.n).collect()]
    }
    fn evaluate(&mut self, w: &[f64], out: &mut Evaluation) {
        let (f, g, _) = (self.f)(w);
        let (c, j, _) = (self.c)(w);
        out.objective = f;
        out.gradient.copy_from_slice(&g);
        out.constraints.copy_from_slice(&c);
        for (r, row) in j.iter().enumerate() {
            for (k, v) in row.iter().enumerate() {
                out.jacobian[r * self.n + k] = *v;
            }
        }
    }
    fn hessian(&mut self, w: &[f64], sigma: f64, y: &[f64], el: &mut [HessianElement]) {
        let (_, _, hf) = (self.f)(w);
        let (_, _, hc) = (self.c)(w);
        let n = self.n;
        for a in 0..n {
            for b in 0..n {
                let mut v = sigma * hf[a * n + b];
                for (i, h) in hc.iter().enumerate() {
                    v += y[i] * h[a][b];
                }
                el[0].values[a * n + b] = v;
            }
        }
    }
}

fn quiet() -> impl FnMut(&collocation::IterationRecord) -> bool {
    |_| true
}

/// Hock-Schittkowski 71: optimum f* = 17.0140173 at (1, 4.7429994, 3.8211503, 1.3794082).
fn hs71() -> Dense {
    Dense {
        n: 4,
        m_e: 1,
        m_i: 1,
        lo: vec![1.0; 4],
        hi: vec![5.0; 4],
        f: |x| {
            let f = x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2];
            let g =
                vec![x[3] * (2.0 * x[0] + x[1] + x[2]), x[0] * x[3], x[0] * x[3] + 1.0, x[0] * (x[0] + x[1] + x[2])];
            let h = vec![
                2.0 * x[3],
                x[3],
                x[3],
                2.0 * x[0] + x[1] + x[2],
                x[3],
                0.0,
                0.0,
                x[0],
                x[3],
                0.0,
                0.0,
                x[0],
                2.0 * x[0] + x[1] + x[2],
                x[0],
                x[0],
                0.0,
            ];
            (f, g, h)
        },
        c: |x| {
            let ce = x.iter().map(|v| v * v).sum::<f64>() - 40.0;
            let ci = 25.0 - x[0] * x[1] * x[2] * x[3];
            let je: Vec<f64> = x.iter().map(|v| 2.0 * v).collect();
            let ji = vec![-x[1] * x[2] * x[3], -x[0] * x[2] * x[3], -x[0] * x[1] * x[3], -x[0] * x[1] * x[2]];
            let he: Vec<Vec<f64>> = (0..4).map(|a| (0..4).map(|b| if a == b { 2.0 } else { 0.0 }).collect()).collect();
            let hi: Vec<Vec<f64>> = (0..4)
                .map(|a| {
                    (0..4)
                        .map(|b| {
                            if a == b {
                                0.0
                            } else {
                                -(0..4).filter(|k| *k != a && *k != b).map(|k| x[k]).product::<f64>()
                            }
                        })
                        .collect()
                })
                .collect();
            (vec![ce, ci], vec![je, ji], vec![he, hi])
        },
    }
}

#[test]
fn hock_schittkowski_71() {
    let mut p = hs71();
    let sol = solve(&mut p, &[1.0, 5.0, 5.0, 1.0], &SqpSettings::default(), &mut quiet()).unwrap();
    assert_eq!(sol.status, SqpStatus::Converged, "{:?}", sol.history.last());
    let x = [1.0, 4.74299963, 3.82114998, 1.37940829];
    for i in 0..4 {
        assert!((sol.w[i] - x[i]).abs() < 1e-6, "x = {:?}", sol.w);
    }
    assert!((sol.objective - 17.0140173).abs() < 1e-6);
    assert!(sol.max_violation < 1e-8);
    eprintln!("HS71: {} iterations", sol.iterations);
}

#[test]
fn every_convexification_and_qp_solver_reaches_the_hs71_optimum() {
    use collocation::{Convexification, QpDirectSolver};
    let x = [1.0, 4.74299963, 3.82114998, 1.37940829];
    for convexification in [Convexification::Augmented, Convexification::Elementwise] {
        for qp_direct_solver in [QpDirectSolver::Faer, QpDirectSolver::Qdldl] {
            let s = SqpSettings { convexification, qp_direct_solver, active_set_shortcut: false, ..Default::default() };
            let sol = solve(&mut hs71(), &[1.0, 5.0, 5.0, 1.0], &s, &mut quiet()).unwrap();
            let what = format!("{convexification:?} with {qp_direct_solver:?}");
            assert_eq!(sol.status, SqpStatus::Converged, "{what}: {:?}", sol.history.last());
            // the element-wise model converges linearly: 1.3e-6 from the optimum at the KKT tolerance
            assert!(sol.w.iter().zip(x).all(|(w, x)| (w - x).abs() < 1e-5), "{what}: x = {:?}", sol.w);
            assert!((sol.objective - 17.0140173).abs() < 1e-6, "{what}");
        }
    }
}

#[test]
fn a_stop_near_the_optimum_is_acceptable_and_far_from_it_is_not() {
    let start = [1.0, 5.0, 5.0, 1.0];
    let run = |max_iterations, acceptable_factor| {
        let s = SqpSettings { max_iterations, acceptable_factor, ..Default::default() };
        solve(&mut hs71(), &start, &s, &mut quiet()).unwrap()
    };
    let full = run(200, 100.0);
    assert_eq!(full.status, SqpStatus::Converged);
    let k = full.iterations - 1;
    // one iteration short of convergence: not converged, but near
    let last = *run(k, 1.0).history.last().expect("records");
    let s = SqpSettings::default();
    assert!(
        last.violation > s.tol_primal
            || last.stationarity > s.tol_stationarity
            || last.complementarity > s.tol_complementarity,
        "iteration {k} is not yet converged: {last:?}"
    );
    assert_eq!(run(k, 1.0).status, SqpStatus::MaxIterations, "without a relaxed level it is the limit");
    let factor = [
        last.violation / s.tol_primal,
        last.stationarity / s.tol_stationarity,
        last.complementarity / s.tol_complementarity,
    ]
    .into_iter()
    .fold(1.0, f64::max);
    assert_eq!(run(k, 2.0 * factor).status, SqpStatus::Acceptable, "within twice its own residuals");
    assert_eq!(run(k, 0.5 * factor.max(2.0)).status, SqpStatus::MaxIterations, "a level it does not meet");
    assert_eq!(run(1, 100.0).status, SqpStatus::MaxIterations, "one step from the start is far from acceptable");
    assert!(SqpSettings { acceptable_factor: 0.5, ..Default::default() }.validate().is_err());
}

/// Hock-Schittkowski 21: optimum f* = -99.96 at (2, 0).
fn hs21() -> Dense {
    Dense {
        n: 2,
        m_e: 0,
        m_i: 1,
        lo: vec![2.0, -50.0],
        hi: vec![50.0, 50.0],
        f: |x| (0.01 * x[0] * x[0] + x[1] * x[1] - 100.0, vec![0.02 * x[0], 2.0 * x[1]], vec![0.02, 0.0, 0.0, 2.0]),
        c: |x| (vec![10.0 - 10.0 * x[0] + x[1]], vec![vec![-10.0, 1.0]], vec![vec![vec![0.0; 2]; 2]]),
    }
}

/// HS21 from an infeasible start.
#[test]
fn hock_schittkowski_21() {
    let mut p = hs21();
    let sol = solve(&mut p, &[-1.0, -1.0], &SqpSettings::default(), &mut quiet()).unwrap();
    assert_eq!(sol.status, SqpStatus::Converged);
    assert!((sol.w[0] - 2.0).abs() < 1e-7 && sol.w[1].abs() < 1e-7, "{:?}", sol.w);
    assert!((sol.objective + 99.96).abs() < 1e-8);
}

/// An equality-constrained convex QP against its KKT solution.
#[test]
fn equality_constrained_qp() {
    let mut p = Dense {
        n: 3,
        m_e: 2,
        m_i: 0,
        lo: vec![f64::NEG_INFINITY; 3],
        hi: vec![f64::INFINITY; 3],
        f: |x| {
            // 1/2 x' Q x + c' x with Q = [[4,1,0],[1,3,1],[0,1,2]], c = (1, -2, 3)
            let q = [[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]];
            let c = [1.0, -2.0, 3.0];
            let mut f = 0.0;
            let mut g = vec![0.0; 3];
            for i in 0..3 {
                f += c[i] * x[i];
                g[i] += c[i];
                for j in 0..3 {
                    f += 0.5 * x[i] * q[i][j] * x[j];
                    g[i] += q[i][j] * x[j];
                }
            }
            (f, g, q.iter().flatten().copied().collect())
        },
        c: |x| {
            (
                vec![x[0] + x[1] + x[2] - 1.0, x[0] - 2.0 * x[2] + 0.5],
                vec![vec![1.0, 1.0, 1.0], vec![1.0, 0.0, -2.0]],
                vec![vec![vec![0.0; 3]; 3], vec![vec![0.0; 3]; 3]],
            )
        },
    };
    let sol = solve(&mut p, &[0.0; 3], &SqpSettings::default(), &mut quiet()).unwrap();
    assert_eq!(sol.status, SqpStatus::Converged);
    let k = DMatrix::from_row_slice(
        5,
        5,
        &[
            4.0, 1.0, 0.0, 1.0, 1.0, 1.0, 3.0, 1.0, 1.0, 0.0, 0.0, 1.0, 2.0, 1.0, -2.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0,
            0.0, -2.0, 0.0, 0.0,
        ],
    );
    let rhs = DVector::from_row_slice(&[-1.0, 2.0, -3.0, 1.0, -0.5]);
    let xs = k.lu().solve(&rhs).unwrap();
    for i in 0..3 {
        assert!((sol.w[i] - xs[i]).abs() < 1e-8, "{:?} vs {}", sol.w, xs);
    }
    for i in 0..2 {
        assert!((sol.multipliers[i] - xs[3 + i]).abs() < 1e-6, "{:?} vs {}", sol.multipliers, xs);
    }
    assert!(sol.iterations <= 3, "a QP takes one SQP step, took {}", sol.iterations);
}

/// x1^2 + x2^2 <= 1 and x1 + x2 >= 3 have no common point. The l1
/// violation `max(0, |x|^2 - 1) + max(0, 3 - x1 - x2)` is least, by hand,
/// at `x1 = x2 = 1/sqrt 2` (the point of the disc nearest the half-plane),
/// where it is `3 - sqrt 2`: the certificate of infeasibility is that point.
#[test]
fn an_infeasible_problem_is_reported_infeasible() {
    let mut p = Dense {
        n: 2,
        m_e: 0,
        m_i: 2,
        lo: vec![-10.0; 2],
        hi: vec![10.0; 2],
        f: |x| (x[0] + 2.0 * x[1], vec![1.0, 2.0], vec![0.0; 4]),
        c: |x| {
            (
                vec![x[0] * x[0] + x[1] * x[1] - 1.0, 3.0 - x[0] - x[1]],
                vec![vec![2.0 * x[0], 2.0 * x[1]], vec![-1.0, -1.0]],
                vec![vec![vec![2.0, 0.0], vec![0.0, 2.0]], vec![vec![0.0; 2]; 2]],
            )
        },
    };
    let sol = solve(&mut p, &[0.3, -0.2], &SqpSettings::default(), &mut quiet()).unwrap();
    assert_eq!(sol.status, SqpStatus::Infeasible, "{:?}", sol.history.last());
    let h = std::f64::consts::FRAC_1_SQRT_2;
    assert!((sol.w[0] - h).abs() < 1e-3 && (sol.w[1] - h).abs() < 1e-3, "{:?}", sol.w);
    assert!((sol.max_violation - (3.0 - 2f64.sqrt())).abs() < 1e-3, "{}", sol.max_violation);
}

#[test]
fn misuse_is_an_error_not_a_panic() {
    let mut p = Dense {
        n: 2,
        m_e: 0,
        m_i: 0,
        lo: vec![1.0, 0.0],
        hi: vec![0.0, 1.0],
        f: |x| (x[0], vec![1.0, 0.0], vec![0.0; 4]),
        c: |_| (vec![], vec![], vec![]),
    };
    let e = solve(&mut p, &[0.0, 0.0], &SqpSettings::default(), &mut quiet()).unwrap_err();
    assert!(e.to_string().contains("inverted"), "{e}");
    let e = solve(&mut p, &[0.0], &SqpSettings::default(), &mut quiet()).unwrap_err();
    assert!(e.to_string().contains("starting point"), "{e}");
    let bad = SqpSettings { tol_primal: -1.0, ..Default::default() };
    assert!(solve(&mut p, &[0.0, 0.0], &bad, &mut quiet()).unwrap_err().to_string().contains("tol_primal"));
}

/// The active-set shortcut only makes QPs cheaper: with and without it the
/// SQP takes the same steps (to the QP tolerance) and ends at the same point,
/// and it does solve QPs here.
#[test]
fn the_active_set_shortcut_changes_the_cost_not_the_steps() {
    let off = SqpSettings { active_set_shortcut: false, ..SqpSettings::default() };
    let on = SqpSettings::default();
    let mut shortcuts = 0;
    for (name, make, w0) in
        [("HS71", hs71 as fn() -> Dense, vec![1.0, 5.0, 5.0, 1.0]), ("HS21", hs21, vec![-1.0, -1.0])]
    {
        let a = solve(&mut make(), &w0, &off, &mut quiet()).unwrap();
        let b = solve(&mut make(), &w0, &on, &mut quiet()).unwrap();
        assert_eq!(a.status, SqpStatus::Converged, "{name}");
        assert_eq!(b.status, a.status, "{name}");
        assert_eq!(b.iterations, a.iterations, "{name}");
        assert_eq!(a.profile.qp_shortcuts, 0, "{name}: the shortcut is off");
        for (x, y) in a.w.iter().zip(&b.w) {
            assert!((x - y).abs() < 1e-8, "{name}: {:?} vs {:?}", a.w, b.w);
        }
        for (ra, rb) in a.history.iter().zip(&b.history) {
            // clarabel's residual tolerance, amplified by the conditioning of the
            // augmented QP Hessian (rho = 100 on HS71): 1e-7 relative on the way
            assert!((ra.objective - rb.objective).abs() <= 1e-6 * (1.0 + ra.objective.abs()), "{name}: {ra:?} {rb:?}");
        }
        shortcuts += b.profile.qp_shortcuts;
    }
    assert!(shortcuts > 0, "the shortcut solved no QP");
}

/// `min (x - 2e5)^2` over `x >= 1e5` from `x = 0`: the start is moved to
/// the bound, so the variable's typical magnitude is taken there (1e5), not
/// at the start (which would give 1 and a step box of 10 against a distance
/// of 1e5).
#[test]
fn a_start_outside_the_bounds_is_scaled_where_the_bounds_put_it() {
    let mut p = Dense {
        n: 1,
        m_e: 0,
        m_i: 0,
        lo: vec![1e5],
        hi: vec![f64::INFINITY],
        f: |x| ((x[0] - 2e5).powi(2), vec![2.0 * (x[0] - 2e5)], vec![2.0]),
        c: |_| (vec![], vec![], vec![]),
    };
    let sol = solve(&mut p, &[0.0], &SqpSettings::default(), &mut quiet()).unwrap();
    assert_eq!(sol.status, SqpStatus::Converged, "{:?}", sol.history.last());
    assert!((sol.w[0] - 2e5).abs() < 1e-6 * 2e5, "x = {}", sol.w[0]);
    assert!(sol.iterations <= 3, "{} iterations", sol.iterations);
}

/// `min (x - 1e5)^2` from `x = 0` (scale 1): the step box starts at 10 and
/// doubles after every full step that reaches half of it, so the distance
/// 1e5 is covered after k steps with `10 (2^k - 1) >= 1e5`, k = 14; a box
/// capped at 10 would need 1e4 iterations.
#[test]
fn the_step_box_grows_with_success() {
    let mut p = Dense {
        n: 1,
        m_e: 0,
        m_i: 0,
        lo: vec![f64::NEG_INFINITY],
        hi: vec![f64::INFINITY],
        f: |x| ((x[0] - 1e5).powi(2), vec![2.0 * (x[0] - 1e5)], vec![2.0]),
        c: |_| (vec![], vec![], vec![]),
    };
    let sol = solve(&mut p, &[0.0], &SqpSettings::default(), &mut quiet()).unwrap();
    assert_eq!(sol.status, SqpStatus::Converged, "{:?}", sol.history.last());
    assert!((sol.w[0] - 1e5).abs() < 1e-6 * 1e5, "x = {}", sol.w[0]);
    assert!((14..=16).contains(&sol.iterations), "{} iterations", sol.iterations);
}
