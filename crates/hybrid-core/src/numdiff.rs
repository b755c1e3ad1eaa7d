//! Finite-difference checks of exact derivatives (the counterpart of
//! Crocoddyl's NumDiff). Finite differences are used only here, to check the
//! exact derivatives every model and solver relies on.
//!
//! Errors are normwise relative: `max_ij |A_ij - B_ij| / max(max_ij |B_ij|, floor)`
//! where `B` is the finite-difference estimate and `floor` (default 1e-8)
//! keeps an all-zero derivative from dividing by zero. First derivatives are
//! compared with central differences of values, second derivatives with
//! central differences of the exact first derivatives (which are checked
//! first), so a tolerance of 1e-6 is meaningful.

use nalgebra::{DMatrix, SMatrix, SVector};

use crate::ad::HessianBlocks;
use crate::events;
use crate::rk4::{Rk4, StepData, StepHessian};
use crate::system::{CostResidualRows, OptimalControlProblem, StageFirstOrder, StageWeights};

/// Central-difference Jacobian of `f: R^n -> R^m` at `x` with step `h`.
pub fn jacobian(f: impl Fn(&[f64]) -> Vec<f64>, x: &[f64], h: f64) -> DMatrix<f64> {
    let n = x.len();
    let m = f(x).len();
    let mut jac = DMatrix::zeros(m, n);
    let mut xp = x.to_vec();
    for j in 0..n {
        let hj = h * x[j].abs().max(1.0);
        xp[j] = x[j] + hj;
        let fp = f(&xp);
        xp[j] = x[j] - hj;
        let fm = f(&xp);
        xp[j] = x[j];
        for i in 0..m {
            jac[(i, j)] = (fp[i] - fm[i]) / (2.0 * hj);
        }
    }
    jac
}

/// Normwise relative error of `exact` against the estimate `fd`.
pub fn relative_error(exact: &DMatrix<f64>, fd: &DMatrix<f64>, floor: f64) -> f64 {
    assert_eq!(exact.shape(), fd.shape());
    let scale = fd.amax().max(exact.amax()).max(floor);
    (exact - fd).amax() / scale
}

/// One compared derivative.
#[derive(Debug, Clone)]
pub struct Check {
    /// What was compared, e.g. `"rk4 F_x"`.
    pub name: String,
    /// Normwise relative error.
    pub error: f64,
    /// The entry `(row, column)` with the largest difference.
    pub worst_entry: (usize, usize),
    /// The exact derivative at that entry.
    pub exact: f64,
    /// The finite-difference estimate at that entry.
    pub finite_difference: f64,
}

impl std::fmt::Display for Check {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (i, j) = self.worst_entry;
        write!(
            f,
            "{}: relative error {:.2e}, worst at entry ({i}, {j}): exact {:e}, finite difference {:e}",
            self.name, self.error, self.exact, self.finite_difference
        )
    }
}

/// Where and how [`check_system`] compares: the point, the step, and the
/// weights of the contracted second derivatives (pick them non-zero and
/// generic, so that no term cancels by accident).
#[derive(Debug, Clone)]
pub struct CheckPoint<const NX: usize, const NU: usize> {
    /// The state.
    pub x: SVector<f64, NX>,
    /// The control.
    pub u: SVector<f64, NU>,
    /// The RK4 step \[s\].
    pub dt: f64,
    /// The weights of the flow in the contracted Hessians (an adjoint).
    pub flow_weights: SVector<f64, NX>,
    /// The weight of the running cost.
    pub cost_weight: f64,
    /// The weights of the path constraints (one per constraint; ignored for
    /// a system without any).
    pub path_weights: Vec<f64>,
}

/// The result of [`check_system`]: every compared derivative and its error.
#[derive(Debug, Clone, Default)]
pub struct Report {
    /// The individual checks.
    pub checks: Vec<Check>,
}

impl Report {
    fn push(&mut self, name: impl Into<String>, exact: &DMatrix<f64>, fd: &DMatrix<f64>) {
        let diff = exact - fd;
        let worst_entry = diff.iamax_full();
        self.checks.push(Check {
            name: name.into(),
            error: relative_error(exact, fd, 1e-8),
            worst_entry,
            exact: exact[worst_entry],
            finite_difference: fd[worst_entry],
        });
    }

    /// The largest error.
    pub fn max_error(&self) -> f64 {
        self.checks.iter().map(|c| c.error).fold(0.0, f64::max)
    }

    /// The checks whose error exceeds `tol`.
    pub fn failures(&self, tol: f64) -> Vec<&Check> {
        self.checks.iter().filter(|c| !(c.error <= tol)).collect()
    }

    /// Panics with the list of failed checks, each naming its worst entry,
    /// if any error exceeds `tol`.
    pub fn assert_ok(&self, tol: f64) {
        let bad: Vec<String> = self.failures(tol).iter().map(|c| c.to_string()).collect();
        assert!(bad.is_empty(), "derivative checks above {tol:e}:\n  {}", bad.join("\n  "));
    }
}

fn mat<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> DMatrix<f64> {
    DMatrix::from_fn(R, C, |i, j| m[(i, j)])
}

fn row<const N: usize>(v: &SVector<f64, N>) -> DMatrix<f64> {
    DMatrix::from_fn(1, N, |_, j| v[j])
}

fn split<const NX: usize, const NU: usize>(z: &[f64]) -> (SVector<f64, NX>, SVector<f64, NU>) {
    (SVector::from_fn(|i, _| z[i]), SVector::from_fn(|i, _| z[NX + i]))
}

fn blocks_full<const NX: usize, const NU: usize>(b: &HessianBlocks<NX, NU>) -> DMatrix<f64> {
    let n = NX + NU;
    let mut m = DMatrix::zeros(n, n);
    for i in 0..NX {
        for j in 0..NX {
            m[(i, j)] = b.xx[(i, j)];
        }
        for j in 0..NU {
            m[(i, NX + j)] = b.xu[(i, j)];
            m[(NX + j, i)] = b.xu[(i, j)];
        }
    }
    for i in 0..NU {
        for j in 0..NU {
            m[(NX + i, NX + j)] = b.uu[(i, j)];
        }
    }
    m
}

fn step_hessian_full<const NX: usize, const NU: usize>(h: &StepHessian<NX, NU>) -> DMatrix<f64> {
    let n = NX + NU + 1;
    let mut m = DMatrix::zeros(n, n);
    m.view_mut((0, 0), (NX + NU, NX + NU)).copy_from(&blocks_full(&h.blocks));
    for i in 0..NX {
        m[(i, n - 1)] = h.xdt[i];
        m[(n - 1, i)] = h.xdt[i];
    }
    for i in 0..NU {
        m[(NX + i, n - 1)] = h.udt[i];
        m[(n - 1, NX + i)] = h.udt[i];
    }
    m[(n - 1, n - 1)] = h.dtdt;
    m
}

/// Checks every derivative hook of `sys` and the RK4 step derivatives at
/// the point `at` against central finite differences. Returns the report;
/// call [`Report::assert_ok`] on it.
pub fn check_system<Sys, const NX: usize, const NU: usize>(sys: &Sys, rk4: &Rk4, at: &CheckPoint<NX, NU>) -> Report
where
    Sys: OptimalControlProblem<NX, NU>,
{
    let CheckPoint { x, u, dt, flow_weights, cost_weight, path_weights } = at;
    let (dt, cost_weight, path_weights) = (*dt, *cost_weight, &path_weights[..]);
    let h1 = 1e-6;
    let h2 = 1e-5;
    let mut rep = Report::default();
    let z0: Vec<f64> = x.iter().chain(u.iter()).copied().collect();

    // stage first order
    let mut st = StageFirstOrder::<NX, NU>::default();
    sys.stage_first_order(x, u, &mut st);
    let fd = jacobian(
        |z| {
            let (x, u) = split::<NX, NU>(z);
            let mut v: Vec<f64> = sys.flow(&x, &u).iter().copied().collect();
            v.push(sys.running_cost(&x, &u));
            v
        },
        &z0,
        h1,
    );
    let f_exact = sys.flow(x, u);
    rep.push(
        "flow value",
        &DMatrix::from_column_slice(NX, 1, st.f.as_slice()),
        &DMatrix::from_column_slice(NX, 1, f_exact.as_slice()),
    );
    rep.push("flow f_x", &mat(&st.fx), &fd.view((0, 0), (NX, NX)).into());
    rep.push("flow f_u", &mat(&st.fu), &fd.view((0, NX), (NX, NU)).into());
    rep.push("cost c_x", &row(&st.cx), &fd.view((NX, 0), (1, NX)).into());
    rep.push("cost c_u", &row(&st.cu), &fd.view((NX, NX), (1, NU)).into());

    // stage Hessian: FD of the exact gradient of psi = mu.f + w c + lambda.b
    let npc = sys.num_path_constraints();
    let mut hs = HessianBlocks::<NX, NU>::zeros();
    let pw: Vec<f64> = if npc == 0 { Vec::new() } else { path_weights.to_vec() };
    let sw = StageWeights { flow: *flow_weights, cost: cost_weight, path: &pw };
    sys.stage_hessian(x, u, &sw, &mut hs);
    let grad_psi = |z: &[f64]| -> Vec<f64> {
        let (x, u) = split::<NX, NU>(z);
        let mut s = StageFirstOrder::<NX, NU>::default();
        sys.stage_first_order(&x, &u, &mut s);
        let mut gx = s.fx.tr_mul(flow_weights) + s.cx * cost_weight;
        let mut gu = s.fu.tr_mul(flow_weights) + s.cu * cost_weight;
        if npc > 0 {
            let mut b = vec![0.0; npc];
            let mut jx = vec![0.0; npc * NX];
            let mut ju = vec![0.0; npc * NU];
            sys.path_jacobian(&x, &u, &mut b, &mut jx, &mut ju);
            for i in 0..npc {
                for j in 0..NX {
                    gx[j] += pw[i] * jx[i * NX + j];
                }
                for j in 0..NU {
                    gu[j] += pw[i] * ju[i * NU + j];
                }
            }
        }
        gx.iter().chain(gu.iter()).copied().collect()
    };
    let fdh = jacobian(grad_psi, &z0, h2);
    rep.push("stage hessian", &blocks_full(&hs), &fdh);

    // cost residuals: |r|^2 = c, and the residual hook's values, rows and first order
    let nr = sys.num_cost_residuals();
    if nr > 0 {
        let residuals = |z: &[f64]| -> Vec<f64> {
            let (x, u) = split::<NX, NU>(z);
            let mut r = vec![0.0; nr];
            sys.cost_residuals(&x, &u, &mut r);
            r
        };
        let r = residuals(&z0);
        let c_of_r: f64 = r.iter().map(|v| v * v).sum();
        rep.push(
            "cost residuals |r|^2 = c",
            &DMatrix::from_element(1, 1, c_of_r),
            &DMatrix::from_element(1, 1, sys.running_cost(x, u)),
        );
        let mut first = StageFirstOrder::<NX, NU>::default();
        let mut rows = CostResidualRows::<NX, NU>::default();
        sys.stage_first_order_residuals(x, u, &mut first, &mut rows);
        let first_row = |s: &StageFirstOrder<NX, NU>| {
            let v: Vec<f64> = s.f.iter().chain(s.fx.iter()).chain(s.fu.iter()).copied().chain([s.c]).collect();
            DMatrix::from_row_slice(1, v.len(), &v)
        };
        rep.push("residual hook: first order", &first_row(&first), &first_row(&st));
        let n_rows = DMatrix::from_element(1, 1, rows.len as f64);
        rep.push("residual hook: number of rows", &n_rows, &DMatrix::from_element(1, 1, nr as f64));
        rep.push(
            "residual hook: values",
            &DMatrix::from_row_slice(1, nr, &rows.r[..nr]),
            &DMatrix::from_row_slice(1, nr, &r),
        );
        let exact = DMatrix::from_fn(nr, NX + NU, |i, j| if j < NX { rows.rx[i][j] } else { rows.ru[i][j - NX] });
        rep.push("residual hook: jacobian rows", &exact, &jacobian(residuals, &z0, h1));
    }

    // path constraints
    if npc > 0 {
        let mut b = vec![0.0; npc];
        let mut jx = vec![0.0; npc * NX];
        let mut ju = vec![0.0; npc * NU];
        sys.path_jacobian(x, u, &mut b, &mut jx, &mut ju);
        let fd = jacobian(
            |z| {
                let (x, u) = split::<NX, NU>(z);
                let mut out = vec![0.0; npc];
                sys.path_constraints(&x, &u, &mut out);
                out
            },
            &z0,
            h1,
        );
        let mut exact = DMatrix::zeros(npc, NX + NU);
        for i in 0..npc {
            for j in 0..NX {
                exact[(i, j)] = jx[i * NX + j];
            }
            for j in 0..NU {
                exact[(i, NX + j)] = ju[i * NU + j];
            }
        }
        rep.push("path jacobian", &exact, &fd);
    }

    // RK4 step, first order over (x, u, dt)
    let mut data = rk4.create_data::<NX, NU>();
    rk4.linearize(sys, x, u, dt, &mut data);
    let zt: Vec<f64> = z0.iter().copied().chain(std::iter::once(dt)).collect();
    let step_vals = |z: &[f64]| -> Vec<f64> {
        let (x, u) = split::<NX, NU>(z);
        let (xn, l) = rk4.step_f64(sys, &x, &u, z[NX + NU]);
        xn.iter().copied().chain(std::iter::once(l)).collect()
    };
    let fd = jacobian(step_vals, &zt, h1);
    let mut exact = DMatrix::zeros(NX + 1, NX + NU + 1);
    exact.view_mut((0, 0), (NX, NX)).copy_from(&mat(&data.fx));
    exact.view_mut((0, NX), (NX, NU)).copy_from(&mat(&data.fu));
    exact.view_mut((0, NX + NU), (NX, 1)).copy_from(&mat(&data.fdt));
    exact.view_mut((NX, 0), (1, NX)).copy_from(&row(&data.lx));
    exact.view_mut((NX, NX), (1, NU)).copy_from(&row(&data.lu));
    exact[(NX, NX + NU)] = data.ldt;
    rep.push("rk4 first derivatives (F, l over x, u, dt)", &exact, &fd);
    let (xn, l) = rk4.step_f64(sys, x, u, dt);
    rep.push("rk4 value", &DMatrix::from_column_slice(1, 1, &[l]), &DMatrix::from_column_slice(1, 1, &[data.cost]));
    rep.push("rk4 next state", &mat(&data.x_next), &mat(&xn));

    // the Gauss-Newton step: the same first derivatives as linearize
    let mut gn_data = rk4.create_data::<NX, NU>();
    rk4.linearize_gauss_newton(sys, x, u, dt, &mut gn_data, &mut StepHessian::default());
    let step_row = |d: &StepData<NX, NU>| {
        let v: Vec<f64> = d
            .x_next
            .iter()
            .chain(d.fx.iter())
            .chain(d.fu.iter())
            .chain(d.fdt.iter())
            .chain(d.lx.iter())
            .chain(d.lu.iter())
            .copied()
            .chain([d.cost, d.ldt])
            .collect();
        DMatrix::from_row_slice(1, v.len(), &v)
    };
    rep.push("rk4 gauss-newton: first derivatives", &step_row(&gn_data), &step_row(&data));

    // RK4 contracted Hessian: FD of the exact gradient of w_x.F + w_l l
    let mut sh = StepHessian::<NX, NU>::default();
    rk4.hessian(sys, &data, flow_weights, cost_weight, &mut sh);
    let grad_step = |z: &[f64]| -> Vec<f64> {
        let (x, u) = split::<NX, NU>(z);
        let mut d = rk4.create_data::<NX, NU>();
        rk4.linearize(sys, &x, &u, z[NX + NU], &mut d);
        let gx = d.fx.tr_mul(flow_weights) + d.lx * cost_weight;
        let gu = d.fu.tr_mul(flow_weights) + d.lu * cost_weight;
        let gd = d.fdt.dot(flow_weights) + d.ldt * cost_weight;
        gx.iter().chain(gu.iter()).copied().chain(std::iter::once(gd)).collect()
    };
    let fdh = jacobian(grad_step, &zt, h2);
    rep.push("rk4 contracted hessian (over x, u, dt)", &step_hessian_full(&sh), &fdh);

    // reset map
    let (hv, hx) = events::reset_jacobian(sys, x);
    let fd = jacobian(
        |z| {
            let x: SVector<f64, NX> = SVector::from_fn(|i, _| z[i]);
            sys.reset(&x).iter().copied().collect()
        },
        x.as_slice(),
        h1,
    );
    rep.push("reset H_x", &mat(&hx), &fd);
    rep.push("reset value", &mat(&hv), &mat(&sys.reset(x)));
    let hh = events::reset_hessian(sys, x, flow_weights);
    let fd = jacobian(
        |z| {
            let x: SVector<f64, NX> = SVector::from_fn(|i, _| z[i]);
            let (_, j) = events::reset_jacobian(sys, &x);
            j.tr_mul(flow_weights).iter().copied().collect()
        },
        x.as_slice(),
        h2,
    );
    rep.push("reset contracted H_xx", &mat(&hh), &fd);

    // guard and impact cost
    let (_, gg, ggg) = events::guard_derivatives(sys, x);
    let fd = jacobian(|z| vec![sys.guard(&SVector::<f64, NX>::from_fn(|i, _| z[i]))], x.as_slice(), h1);
    rep.push("guard g_x", &row(&gg), &fd);
    let fd = jacobian(
        |z| events::guard_derivatives(sys, &SVector::<f64, NX>::from_fn(|i, _| z[i])).1.iter().copied().collect(),
        x.as_slice(),
        h2,
    );
    rep.push("guard g_xx", &mat(&ggg), &fd);
    let (_, pg, pgg) = events::impact_cost_derivatives(sys, x);
    let fd = jacobian(|z| vec![sys.impact_cost(&SVector::<f64, NX>::from_fn(|i, _| z[i]))], x.as_slice(), h1);
    rep.push("impact cost phi_x", &row(&pg), &fd);
    let fd = jacobian(
        |z| events::impact_cost_derivatives(sys, &SVector::<f64, NX>::from_fn(|i, _| z[i])).1.iter().copied().collect(),
        x.as_slice(),
        h2,
    );
    rep.push("impact cost phi_xx", &mat(&pgg), &fd);
    rep
}
