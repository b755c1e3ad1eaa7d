//! The RK4 discretisation `F(x, u, dt)` with the control held (zero-order
//! hold), the discounted one-step cost integrated by the same stages, and
//! their exact first and second derivatives.
//!
//! One call integrates an interval of length `dt` with `substeps` classical
//! RK4 steps of length `h = dt / substeps`. The state is augmented with
//! `zdot = exp(-beta s) c(x, u)`, `z(0) = 0`, `s` measured from the start of
//! the interval, so the one-step cost is
//! `l(x, u, dt) = z(dt) ~ integral_0^dt exp(-beta s) c(x(s), u) ds`
//! (docs/model.md section 6; `L` of eq. 13 in DDP).
//!
//! Derivatives are taken with respect to `z = (x, u, dt)`:
//! * first order by a forward (tangent) sweep through the stages, from the
//!   stage Jacobians of [`OptimalControlProblem::stage_first_order`];
//! * second order as a contraction `w_x . F_zz + w_l l_zz` by a reverse
//!   (adjoint) sweep over the recorded stages: each stage contributes
//!   `W^T (kbar . f_ww + w_l rho c_ww) W` (from [`OptimalControlProblem::stage_hessian`]),
//!   and the products with `dt` add their mixed terms. This is exactly the
//!   `V_x F_xx`, `V_x F_xu`, `V_x F_uu` of the paper's eqs. (17)-(19) when
//!   `w_x = lambda V_x(k+1)`, at the cost of one scalar Hessian instead of `NX`.
//!
//! The work space ([`StepData`]) is made once by [`Rk4::create_data`]; the
//! derivative sweeps allocate nothing.

use nalgebra::{SMatrix, SVector};

use crate::Scalar;
use crate::ad::HessianBlocks;
use crate::system::{CostResidualRows, HybridSystem, OptimalControlProblem, StageFirstOrder, StageWeights};

const C: [f64; 4] = [0.0, 0.5, 0.5, 1.0];
const MW: [f64; 4] = [1.0, 2.0, 2.0, 1.0];

/// Classical fourth-order Runge-Kutta with `substeps` steps per interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Rk4 {
    /// RK4 steps per interval (>= 1).
    pub substeps: usize,
}

impl Default for Rk4 {
    fn default() -> Self {
        Self { substeps: 1 }
    }
}

/// One recorded RK4 stage.
#[derive(Debug, Clone)]
struct Stage<const NX: usize, const NU: usize> {
    y: SVector<f64, NX>,
    d: StageFirstOrder<NX, NU>,
    // tangents of the stage point y with respect to (x, u, dt)
    yx: SMatrix<f64, NX, NX>,
    yu: SMatrix<f64, NX, NU>,
    ydt: SVector<f64, NX>,
    // tangents of the stage slope k = f(y, u)
    kx: SMatrix<f64, NX, NX>,
    ku: SMatrix<f64, NX, NU>,
    kdt: SVector<f64, NX>,
    // cost quadrature weight rho(dt) and its first two dt-derivatives
    rho: [f64; 3],
}

impl<const NX: usize, const NU: usize> Default for Stage<NX, NU> {
    fn default() -> Self {
        Self {
            y: SVector::zeros(),
            d: StageFirstOrder::default(),
            yx: SMatrix::zeros(),
            yu: SMatrix::zeros(),
            ydt: SVector::zeros(),
            kx: SMatrix::zeros(),
            ku: SMatrix::zeros(),
            kdt: SVector::zeros(),
            rho: [0.0; 3],
        }
    }
}

/// Work space and results of [`Rk4::linearize`]: the next state, the
/// one-step cost and their exact first derivatives.
#[derive(Debug, Clone)]
pub struct StepData<const NX: usize, const NU: usize> {
    stages: Vec<Stage<NX, NU>>,
    u: SVector<f64, NU>,
    dt: f64,
    /// F(x, u, dt)
    pub x_next: SVector<f64, NX>,
    /// l(x, u, dt)
    pub cost: f64,
    /// F_x
    pub fx: SMatrix<f64, NX, NX>,
    /// F_u
    pub fu: SMatrix<f64, NX, NU>,
    /// dF/d dt
    pub fdt: SVector<f64, NX>,
    /// l_x
    pub lx: SVector<f64, NX>,
    /// l_u
    pub lu: SVector<f64, NU>,
    /// dl/d dt
    pub ldt: f64,
}

/// The contracted second derivative `w_x . F_zz + w_l l_zz` over `z = (x, u, dt)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepHessian<const NX: usize, const NU: usize> {
    /// (x, x), (x, u) and (u, u) blocks.
    pub blocks: HessianBlocks<NX, NU>,
    /// (x, dt) block.
    pub xdt: SVector<f64, NX>,
    /// (u, dt) block.
    pub udt: SVector<f64, NU>,
    /// (dt, dt) entry.
    pub dtdt: f64,
}

impl<const NX: usize, const NU: usize> Default for StepHessian<NX, NU> {
    fn default() -> Self {
        Self { blocks: HessianBlocks::zeros(), xdt: SVector::zeros(), udt: SVector::zeros(), dtdt: 0.0 }
    }
}

/// Every second derivative of the step, component by component
/// (`fxx[i] = d^2 F_i / dx^2`, and so on) and of the one-step cost.
#[derive(Debug, Clone)]
pub struct StepSecondDerivatives<const NX: usize, const NU: usize> {
    /// d^2 F_i / dx^2
    pub fxx: [SMatrix<f64, NX, NX>; NX],
    /// d^2 F_i / dx du
    pub fxu: [SMatrix<f64, NX, NU>; NX],
    /// d^2 F_i / du^2
    pub fuu: [SMatrix<f64, NU, NU>; NX],
    /// d^2 l / dx^2
    pub lxx: SMatrix<f64, NX, NX>,
    /// d^2 l / dx du
    pub lxu: SMatrix<f64, NX, NU>,
    /// d^2 l / du^2
    pub luu: SMatrix<f64, NU, NU>,
}

impl Rk4 {
    /// RK4 with `substeps` steps per interval.
    pub fn new(substeps: usize) -> Self {
        assert!(substeps >= 1, "Rk4 needs at least one substep");
        Self { substeps }
    }

    /// Makes the work space for [`Self::linearize`].
    pub fn create_data<const NX: usize, const NU: usize>(&self) -> StepData<NX, NU> {
        StepData {
            stages: vec![Stage::default(); 4 * self.substeps],
            u: SVector::zeros(),
            dt: 0.0,
            x_next: SVector::zeros(),
            cost: 0.0,
            fx: SMatrix::zeros(),
            fu: SMatrix::zeros(),
            fdt: SVector::zeros(),
            lx: SVector::zeros(),
            lu: SVector::zeros(),
            ldt: 0.0,
        }
    }

    /// `(F(x, u, dt), l(x, u, dt))` for any scalar type.
    pub fn step<Sys, S, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<S, NX>,
        u: &SVector<S, NU>,
        dt: S,
    ) -> (SVector<S, NX>, S)
    where
        Sys: OptimalControlProblem<NX, NU>,
        S: Scalar,
    {
        let beta = sys.discount_rate();
        let n = self.substeps as f64;
        let h = dt / n;
        let mut xs = *x;
        let mut cost = S::zero();
        for j in 0..self.substeps {
            let mut k = [SVector::<S, NX>::zeros(); 4];
            let mut acc = S::zero();
            for i in 0..4 {
                let y = if i == 0 { xs } else { xs + k[i - 1] * (h * C[i]) };
                let (ky, l) = sys.flow_and_running_cost(&y, u);
                k[i] = ky;
                let e = (h * (-beta * (j as f64 + C[i]))).exp();
                acc += e * l * MW[i];
            }
            let incr = (k[0] + k[1] * S::from(2.0) + k[2] * S::from(2.0) + k[3]) * (h / 6.0);
            xs += incr;
            cost += acc * (h / 6.0);
        }
        (xs, cost)
    }

    /// The state part of the step only, `F(x, u, dt)` (no cost quadrature):
    /// what a simulator needs.
    pub fn step_state<Sys, S, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<S, NX>,
        u: &SVector<S, NU>,
        dt: S,
    ) -> SVector<S, NX>
    where
        Sys: HybridSystem<NX, NU>,
        S: Scalar,
    {
        self.step_state_after(sys, x, u, dt, None)
    }

    /// [`Self::step_state`] given the flow at its start, `k1 = f(x, u)`,
    /// computed together with other work (a simulator's recorded outputs):
    /// the same step, one flow evaluation fewer.
    pub fn step_state_from<Sys, S, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<S, NX>,
        u: &SVector<S, NU>,
        dt: S,
        k1: &SVector<S, NX>,
    ) -> SVector<S, NX>
    where
        Sys: HybridSystem<NX, NU>,
        S: Scalar,
    {
        self.step_state_after(sys, x, u, dt, Some(*k1))
    }

    fn step_state_after<Sys, S, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<S, NX>,
        u: &SVector<S, NU>,
        dt: S,
        mut first: Option<SVector<S, NX>>,
    ) -> SVector<S, NX>
    where
        Sys: HybridSystem<NX, NU>,
        S: Scalar,
    {
        let h = dt / self.substeps as f64;
        let mut xs = *x;
        for _ in 0..self.substeps {
            let k1 = first.take().unwrap_or_else(|| sys.flow(&xs, u));
            let k2 = sys.flow(&(xs + k1 * (h * 0.5)), u);
            let k3 = sys.flow(&(xs + k2 * (h * 0.5)), u);
            let k4 = sys.flow(&(xs + k3 * h), u);
            xs += (k1 + (k2 + k3) * S::from(2.0) + k4) * (h / 6.0);
        }
        xs
    }

    /// The f64 step without derivatives.
    pub fn step_f64<Sys, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        dt: f64,
    ) -> (SVector<f64, NX>, f64)
    where
        Sys: OptimalControlProblem<NX, NU>,
    {
        self.step(sys, x, u, dt)
    }

    /// Evaluates the step and its exact first derivatives into `data`, and
    /// records the stages for [`Self::hessian`].
    pub fn linearize<Sys, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        dt: f64,
        data: &mut StepData<NX, NU>,
    ) where
        Sys: OptimalControlProblem<NX, NU>,
    {
        self.linearize_impl(sys, x, u, dt, data, None);
    }

    /// [`Self::linearize`] and the Gauss-Newton Hessian of the one-step cost
    /// over `(x, u, dt)`: the stage points are taken as linear in `(x, u, dt)`
    /// (their curvature `c_y . y_zz` dropped), `l_zz ~ sum_i rho_i W_i^T
    /// c_ww,i W_i` plus the exact derivatives of the quadrature weights
    /// `rho_i(dt)`, with `W_i = d(y_i, u)/d(x, u, dt)` and the stage cost
    /// Hessian `c_ww` that of the residual form, `2 sum_j r_j,w r_j,w^T`
    /// ([`OptimalControlProblem::stage_first_order_residuals`]: a few outer products
    /// per stage, no second derivatives), or, for a system that declares no
    /// residuals, the exact [`OptimalControlProblem::stage_hessian`] of the cost. What
    /// a Gauss-Newton DDP uses in place of [`Self::hessian`] with `w_x = 0`.
    pub fn linearize_gauss_newton<Sys, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        dt: f64,
        data: &mut StepData<NX, NU>,
        cost_hessian: &mut StepHessian<NX, NU>,
    ) where
        Sys: OptimalControlProblem<NX, NU>,
    {
        *cost_hessian = StepHessian::default();
        self.linearize_impl(sys, x, u, dt, data, Some(cost_hessian));
    }

    fn linearize_impl<Sys, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        dt: f64,
        data: &mut StepData<NX, NU>,
        mut gauss_newton: Option<&mut StepHessian<NX, NU>>,
    ) where
        Sys: OptimalControlProblem<NX, NU>,
    {
        assert_eq!(data.stages.len(), 4 * self.substeps, "StepData was made for another Rk4");
        let beta = sys.discount_rate();
        let n = self.substeps as f64;
        let h = dt / n;
        let dh = 1.0 / n;
        data.u = *u;
        data.dt = dt;

        let mut xs = *x;
        let mut xx = SMatrix::<f64, NX, NX>::identity();
        let mut xu = SMatrix::<f64, NX, NU>::zeros();
        let mut xdt = SVector::<f64, NX>::zeros();
        let mut cost = 0.0;
        let mut lx = SVector::<f64, NX>::zeros();
        let mut lu = SVector::<f64, NU>::zeros();
        let mut ldt = 0.0;
        // the residual rows only for a Gauss-Newton Hessian in residual form
        let mut rows =
            (gauss_newton.is_some() && sys.num_cost_residuals() > 0).then(CostResidualRows::<NX, NU>::default);

        for j in 0..self.substeps {
            for i in 0..4 {
                let idx = 4 * j + i;
                let (before, rest) = data.stages.split_at_mut(idx);
                let st = &mut rest[0];
                if i == 0 {
                    st.y = xs;
                    st.yx = xx;
                    st.yu = xu;
                    st.ydt = xdt;
                } else {
                    let p = &before[idx - 1];
                    let a = C[i] * h;
                    st.y = xs + p.d.f * a;
                    st.yx = xx + p.kx * a;
                    st.yu = xu + p.ku * a;
                    st.ydt = xdt + p.kdt * a + p.d.f * (C[i] * dh);
                }
                match rows.as_mut() {
                    Some(rows) => sys.stage_first_order_residuals(&st.y, u, &mut st.d, rows),
                    None => sys.stage_first_order(&st.y, u, &mut st.d),
                }
                st.kx = st.d.fx * st.yx;
                st.ku = st.d.fx * st.yu + st.d.fu;
                st.kdt = st.d.fx * st.ydt;

                // rho(dt) = (m h / 6) exp(-beta kappa dt), kappa = (j + c) / n
                let kappa = (j as f64 + C[i]) / n;
                let e = (-beta * kappa * dt).exp();
                let m6 = MW[i] / (6.0 * n);
                let bk = beta * kappa;
                st.rho = [m6 * dt * e, m6 * e * (1.0 - bk * dt), m6 * e * (-bk) * (2.0 - bk * dt)];

                cost += st.rho[0] * st.d.c;
                lx += st.yx.tr_mul(&st.d.cx) * st.rho[0];
                lu += (st.yu.tr_mul(&st.d.cx) + st.d.cu) * st.rho[0];
                ldt += st.rho[0] * st.d.cx.dot(&st.ydt) + st.rho[1] * st.d.c;
                if let Some(out) = gauss_newton.as_deref_mut() {
                    if let Some(rows) = rows.as_ref() {
                        add_residual_outer_products(out, st, rows);
                    } else {
                        // no residuals declared: the exact stage cost Hessian
                        let mut hc = HessianBlocks::<NX, NU>::zeros();
                        let weights = StageWeights { flow: SVector::zeros(), cost: st.rho[0], path: &[] };
                        sys.stage_hessian(&st.y, u, &weights, &mut hc);
                        sandwich(out, st, &hc);
                    }
                    cost_weight_dt_terms(out, st, 1.0);
                }
            }
            let base = 4 * j;
            let s = &data.stages[base..base + 4];
            let mut kf = SVector::<f64, NX>::zeros();
            let mut kx = SMatrix::<f64, NX, NX>::zeros();
            let mut ku = SMatrix::<f64, NX, NU>::zeros();
            let mut kdt = SVector::<f64, NX>::zeros();
            for i in 0..4 {
                kf += s[i].d.f * MW[i];
                kx += s[i].kx * MW[i];
                ku += s[i].ku * MW[i];
                kdt += s[i].kdt * MW[i];
            }
            xs += kf * (h / 6.0);
            xx += kx * (h / 6.0);
            xu += ku * (h / 6.0);
            xdt += kdt * (h / 6.0) + kf * (dh / 6.0);
        }
        data.x_next = xs;
        data.fx = xx;
        data.fu = xu;
        data.fdt = xdt;
        data.cost = cost;
        data.lx = lx;
        data.lu = lu;
        data.ldt = ldt;
    }

    /// The contracted second derivative `w_x . F_zz + w_l l_zz` at the point
    /// recorded by the last [`Self::linearize`] on `data`.
    pub fn hessian<Sys, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        data: &StepData<NX, NU>,
        w_x: &SVector<f64, NX>,
        w_l: f64,
        out: &mut StepHessian<NX, NU>,
    ) where
        Sys: OptimalControlProblem<NX, NU>,
    {
        let n = self.substeps as f64;
        let h = data.dt / n;
        let dh = 1.0 / n;
        let u = &data.u;
        *out = StepHessian::default();
        let mut xbar = *w_x;
        let mut hs = HessianBlocks::<NX, NU>::zeros();
        for j in (0..self.substeps).rev() {
            let s = &data.stages[4 * j..4 * j + 4];
            // mixed (dt, k) terms of the final combination x + (h/6) sum m k
            let mut kdt_row_x = SVector::<f64, NX>::zeros();
            let mut kdt_row_u = SVector::<f64, NU>::zeros();
            let mut kdt_row_dt = 0.0;
            for i in 0..4 {
                let w = MW[i] * dh / 6.0;
                kdt_row_x += s[i].kx.tr_mul(&xbar) * w;
                kdt_row_u += s[i].ku.tr_mul(&xbar) * w;
                kdt_row_dt += s[i].kdt.dot(&xbar) * w;
            }
            add_dt_row(out, &kdt_row_x, &kdt_row_u, kdt_row_dt);

            let mut ybar_sum = SVector::<f64, NX>::zeros();
            let mut ybar_next = SVector::<f64, NX>::zeros();
            for i in (0..4).rev() {
                let st = &s[i];
                let mut kbar = xbar * (MW[i] * h / 6.0);
                if i < 3 {
                    kbar += ybar_next * (C[i + 1] * h);
                    // mixed (dt, k_i) term of y_{i+1} = x + c h k_i
                    let w = C[i + 1] * dh;
                    let rx = st.kx.tr_mul(&ybar_next) * w;
                    let ru = st.ku.tr_mul(&ybar_next) * w;
                    let rd = st.kdt.dot(&ybar_next) * w;
                    add_dt_row(out, &rx, &ru, rd);
                }
                let wc = w_l * st.rho[0];
                let weights = StageWeights { flow: kbar, cost: wc, path: &[] };
                sys.stage_hessian(&st.y, u, &weights, &mut hs);
                sandwich(out, st, &hs);
                if w_l != 0.0 {
                    cost_weight_dt_terms(out, st, w_l);
                }
                let ybar = st.d.fx.tr_mul(&kbar) + st.d.cx * wc;
                ybar_sum += ybar;
                ybar_next = ybar;
            }
            xbar += ybar_sum;
        }
    }

    /// All second derivatives of the step, component by component, by
    /// `NX + 1` contractions (for checks and for users who want the tensors).
    pub fn second_derivatives<Sys, const NX: usize, const NU: usize>(
        &self,
        sys: &Sys,
        data: &StepData<NX, NU>,
    ) -> StepSecondDerivatives<NX, NU>
    where
        Sys: OptimalControlProblem<NX, NU>,
    {
        let mut hh = StepHessian::default();
        let mut fxx = [SMatrix::zeros(); NX];
        let mut fxu = [SMatrix::zeros(); NX];
        let mut fuu = [SMatrix::zeros(); NX];
        for i in 0..NX {
            let mut e = SVector::<f64, NX>::zeros();
            e[i] = 1.0;
            self.hessian(sys, data, &e, 0.0, &mut hh);
            fxx[i] = hh.blocks.xx;
            fxu[i] = hh.blocks.xu;
            fuu[i] = hh.blocks.uu;
        }
        self.hessian(sys, data, &SVector::zeros(), 1.0, &mut hh);
        StepSecondDerivatives { fxx, fxu, fuu, lxx: hh.blocks.xx, lxu: hh.blocks.xu, luu: hh.blocks.uu }
    }
}

/// Adds `2 rho_0 sum_i a_i a_i^T` with `a_i = W^T (dr_i/dx, dr_i/du)` over
/// `(x, u, dt)`, the Gauss-Newton Hessian of a stage's cost node in residual
/// form (`W = d(y, u)/d(x, u, dt)`).
fn add_residual_outer_products<const NX: usize, const NU: usize>(
    out: &mut StepHessian<NX, NU>,
    st: &Stage<NX, NU>,
    rows: &CostResidualRows<NX, NU>,
) {
    let w = 2.0 * st.rho[0];
    for i in 0..rows.len {
        let (rx, ru) = (&rows.rx[i], &rows.ru[i]);
        if rx.iter().all(|v| *v == 0.0) {
            // a residual of the control alone (e.g. a torque): only the (u, u) block
            out.blocks.uu += ru * ru.transpose() * w;
            continue;
        }
        let ax = st.yx.tr_mul(rx);
        let au = st.yu.tr_mul(rx) + ru;
        let ad = st.ydt.dot(rx);
        let wax = ax * w;
        out.blocks.xx += wax * ax.transpose();
        out.blocks.xu += wax * au.transpose();
        out.blocks.uu += au * au.transpose() * w;
        out.xdt += wax * ad;
        out.udt += au * (w * ad);
        out.dtdt += w * ad * ad;
    }
}

/// The (dt, w) and (dt, dt) terms of a stage's cost node `rho(dt) c(y, u)`
/// weighted by `w_l`.
#[inline]
fn cost_weight_dt_terms<const NX: usize, const NU: usize>(out: &mut StepHessian<NX, NU>, st: &Stage<NX, NU>, w_l: f64) {
    let gx = st.yx.tr_mul(&st.d.cx);
    let gu = st.yu.tr_mul(&st.d.cx) + st.d.cu;
    let gd = st.d.cx.dot(&st.ydt);
    add_dt_row(out, &(gx * (w_l * st.rho[1])), &(gu * (w_l * st.rho[1])), gd * w_l * st.rho[1]);
    out.dtdt += w_l * st.rho[2] * st.d.c;
}

/// Adds `r e_dt^T + e_dt r^T` for a row `r = (rx, ru, rd)` over `(x, u, dt)`.
fn add_dt_row<const NX: usize, const NU: usize>(
    out: &mut StepHessian<NX, NU>,
    rx: &SVector<f64, NX>,
    ru: &SVector<f64, NU>,
    rd: f64,
) {
    out.xdt += rx;
    out.udt += ru;
    out.dtdt += 2.0 * rd;
}

/// Adds `W^T Hs W` with `W = d(y, u)/d(x, u, dt)` of one stage.
fn sandwich<const NX: usize, const NU: usize>(
    out: &mut StepHessian<NX, NU>,
    st: &Stage<NX, NU>,
    hs: &HessianBlocks<NX, NU>,
) {
    let px = hs.xx * st.yx;
    let pu = hs.xx * st.yu;
    let pd = hs.xx * st.ydt;
    let q = &hs.xu;
    out.blocks.xx += st.yx.tr_mul(&px);
    out.blocks.xu += st.yx.tr_mul(&pu) + st.yx.tr_mul(q);
    let yuq = st.yu.tr_mul(q);
    out.blocks.uu += st.yu.tr_mul(&pu) + yuq + yuq.transpose() + hs.uu;
    out.xdt += st.yx.tr_mul(&pd);
    out.udt += st.yu.tr_mul(&pd) + q.tr_mul(&st.ydt);
    out.dtdt += st.ydt.dot(&pd);
}
