//! The backward pass (eqs. 17-26) swept around the cycle to the fixed
//! point of the value model at the start of the period, and its
//! acceleration.

use std::time::Instant;

use hybrid_core::OptimalControlProblem;
use nalgebra::{SMatrix, SVector};

use super::context::{Ctx, Node, Terminal, Wrap};
use super::state::{Nominal, PhaseData, Regularization, update_regularization};

/// The backward pass (eqs. 17-26) swept around the cycle to the wrap's fixed
/// point (at most `sweeps_per_iteration` sweeps after the phase's first
/// iteration), raising the regularisation while `Q_uu` is not positive
/// definite. `false`: the regularisation exceeded its maximum.
pub(super) fn backward_sweep<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    data: &mut PhaseData<NX, NU>,
    nominal: &Nominal<NX, NU>,
) -> bool {
    let set = ctx.set;
    let tb = Instant::now();
    let mut sweeps = 0;
    let sweep_cap = if data.iteration == ctx.phase.first_iteration || set.sweeps_per_iteration == 0 || data.settle_wrap
    {
        set.max_sweeps
    } else {
        set.sweeps_per_iteration.min(set.max_sweeps)
    };
    data.settle_wrap = false;
    let ok = loop {
        let PhaseData { nodes, term, wrap, mu, .. } = data;
        match sweep_to_fixed_point(ctx, nodes, term, &nominal.xs, wrap, *mu, sweep_cap, &mut sweeps) {
            Ok(next) => {
                data.pending = next;
                break true;
            }
            Err(()) => {
                if !update_regularization(data, set, Regularization::Increase) {
                    break false;
                }
            }
        }
    };
    data.profile.backward += tb.elapsed().as_secs_f64();
    data.profile.sweeps += sweeps;
    data.last_sweeps = sweeps;
    ok
}

/// Sweeps the backward pass around the cycle until the value model at the
/// start of the period is a fixed point. `Err` when `Q_uu + mu I` is not
/// positive definite somewhere (the caller raises `mu`).
pub(super) fn sweep_to_fixed_point<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    nodes: &mut [Node<NX, NU>],
    term: &Terminal<NX>,
    xbar: &[SVector<f64, NX>],
    wrap: &mut Wrap<NX>,
    mu: f64,
    max_sweeps: usize,
    sweeps: &mut usize,
) -> Result<Option<Wrap<NX>>, ()> {
    let set = ctx.set;
    let lambda = ctx.lambda;
    let n = nodes.len();
    let mut reuse = false;
    // the acceleration stays on while the sweeps it starts contract (with a
    // large regularisation its linear model of the sweep is poor)
    let mut accelerate = set.periodic_wrap && set.wrap_acceleration;
    let mut last_change = f64::INFINITY;
    for sweep in 0..max_sweeps {
        *sweeps += 1;
        // terminal value through the impact map (eqs. 24-26)
        let tail = if set.periodic_wrap {
            *wrap
        } else {
            Wrap { v: 0.0, vx: SVector::zeros(), vxx: SMatrix::zeros(), dv1: 0.0, dv2: 0.0 }
        };
        let mut s = wrap_through_impact(term, &tail, &xbar[0]);
        // the closed-loop map over the period under this sweep's gains,
        // prod_k (F_x - F_u K)_k, for the wrap's acceleration
        let mut closed_loop = SMatrix::<f64, NX, NX>::identity();
        for node in nodes.iter_mut().rev() {
            backward_step(ctx, node, &mut s, mu, reuse, accelerate.then_some(&mut closed_loop))?;
        }
        let Wrap { v: vn, vx, vxx, dv1, dv2 } = s;
        if !(vx.iter().all(|v| v.is_finite()) && vxx.iter().all(|v| v.is_finite())) {
            return Err(());
        }
        let gchange = (vx - wrap.vx).amax() / (1.0 + vx.amax());
        let change = gchange + (vxx - wrap.vxx).amax() / (1.0 + vxx.amax());
        reuse = ctx.phase.second_order && gchange < set.reuse_hessian_below;
        let swept = Wrap { v: vn, vx, vxx, dv1, dv2 };
        if !set.periodic_wrap {
            // finite horizon: the tail is zero, one sweep is exact
            *wrap = swept;
            return Ok(None);
        }
        if change < set.sweep_tolerance {
            *wrap = swept;
            return Ok(None);
        }
        if change > 0.5 * last_change {
            accelerate = false;
        }
        last_change = change;
        let discount = lambda.powi(n as i32);
        let next = if accelerate {
            accelerated_wrap(&tail, &swept, &(term.jump * closed_loop), discount).unwrap_or(swept)
        } else {
            swept
        };
        if sweep + 1 == max_sweeps {
            // not converged: the gains are those of `tail`, so is the merit's
            // model of the next period; the next sweep starts from `next`
            *wrap = Wrap { dv1, dv2, ..tail };
            return Ok(Some(next));
        }
        *wrap = next;
    }
    Ok(Some(*wrap))
}

/// The value model at the pre-impact state `x_N` (eqs. 24-26): the
/// terminal data plus the model `tail` of the next period (centred at
/// `x0`), pulled back through the impact's Jacobian; the expected changes
/// zero (they are those of one period: the tail model is fixed in the
/// merit).
fn wrap_through_impact<const NX: usize>(term: &Terminal<NX>, tail: &Wrap<NX>, x0: &SVector<f64, NX>) -> Wrap<NX> {
    let dh = term.h - x0;
    let vx0 = tail.vx + tail.vxx * dh;
    let v = term.value + tail.v + tail.vx.dot(&dh) + 0.5 * dh.dot(&(tail.vxx * dh));
    let vx = term.gx + term.jump.tr_mul(&vx0);
    // eq. (26): the impact map enters linearly (no V_x H_xx term)
    let vxx = term.hxx + term.jump.tr_mul(&(tail.vxx * term.jump));
    Wrap { v, vx, vxx: (vxx + vxx.transpose()) * 0.5, dv1: 0.0, dv2: 0.0 }
}

/// One node of the backward pass (eqs. 17-23): the value model `s` after
/// the node becomes the one before it, and the node keeps its gains and
/// value derivatives; `Err` when `Q_uu + mu I` is not positive definite.
/// With `closed_loop`, the node's closed-loop map is multiplied into it.
fn backward_step<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    ctx: &Ctx<'_, Sys, NX, NU>,
    node: &mut Node<NX, NU>,
    s: &mut Wrap<NX>,
    mu: f64,
    reuse: bool,
    closed_loop: Option<&mut SMatrix<f64, NX, NX>>,
) -> Result<(), ()> {
    let lambda = ctx.lambda;
    let lvx = s.vx * lambda;
    let lvxx = s.vxx * lambda;
    if ctx.phase.second_order && !reuse {
        ctx.rk4.hessian(ctx.sys, &node.step, &lvx, 1.0, &mut node.lzz);
    }
    let d = &node.step;
    let hs = &node.lzz;
    let p = &node.pen;
    let qx = d.lx + p.gx + d.fx.tr_mul(&lvx);
    let qu = d.lu + p.gu + d.fu.tr_mul(&lvx);
    let vfx = lvxx * d.fx;
    let vfu = lvxx * d.fu;
    let qxx = hs.blocks.xx + p.h.xx + d.fx.tr_mul(&vfx);
    let qux = hs.blocks.xu.transpose() + p.h.xu.transpose() + d.fu.tr_mul(&vfx);
    let quu = hs.blocks.uu + p.h.uu + d.fu.tr_mul(&vfu);
    let quu = (quu + quu.transpose()) * 0.5;
    let qreg = quu + SMatrix::<f64, NU, NU>::identity() * mu;
    let ch = qreg.cholesky().ok_or(())?;
    let kk = ch.solve(&qux);
    let du = ch.solve(&qu);
    s.vx = qx - kk.tr_mul(&qu) - qux.tr_mul(&du) + kk.tr_mul(&(quu * du));
    let v2 = qxx - qux.tr_mul(&kk) - kk.tr_mul(&qux) + kk.tr_mul(&(quu * kk));
    s.vxx = (v2 + v2.transpose()) * 0.5;
    s.dv1 = -qu.dot(&du) + lambda * s.dv1;
    s.dv2 = 0.5 * du.dot(&(quu * du)) + lambda * s.dv2;
    s.v = lambda * s.v + d.cost + p.value;
    if let Some(closed_loop) = closed_loop {
        // with the regularisation the sweep's V_x responds to the
        // tail's through F_x - F_u (K + mu Q_reg^-1 K), not F_x - F_u K
        let k_eff = if mu > 0.0 { kk + ch.solve(&kk) * mu } else { kk };
        *closed_loop *= d.fx - d.fu * k_eff;
    }
    node.k = kk;
    node.du = du;
    node.vx = s.vx;
    node.vxx = s.vxx;
    Ok(())
}

/// The fixed point of the wrap for the gains of the last sweep (the
/// acceleration of [`DdpSettings::wrap_acceleration`]).
///
/// With the gains `K_k` fixed, a sweep maps the value model it starts from
/// (`tail`, at `x_0` after the impact) affinely to the one it ends with
/// (`swept`): `V_x <- c + a B^T V_x`, `V_xx <- W + a B^T V_xx B` with
/// `B = J prod_k (F_x - F_u K)_k` (the closed loop over one period and the
/// impact Jacobian `J`) and `a = lambda^N`. (In the Gauss-Newton mode
/// without regularisation this is the exact derivative of the Riccati sweep,
/// since `dK` does not change the value to first order; the second-order
/// terms make it approximate.) Its fixed point solves the linear equation
/// `(I - a B^T) V_x = V_x^swept - a B^T V_x^tail` and the discrete Lyapunov
/// (Stein) equation `E = D + a B^T E B` for `E = V_xx - V_xx^tail`, `D =
/// V_xx^swept - V_xx^tail`, solved by doubling (Smith's method); the value
/// itself by `v = (v^swept - a v^tail) / (1 - a)`. (The linear solve is the
/// product form of the Neumann series; it converges when `a rho(B) < 1`, the
/// Lyapunov series when `a rho(B)^2 < 1`.) The sweeps then continue
/// from this point until a sweep changes the model by less than
/// [`DdpSettings::sweep_tolerance`], so the accepted wrap is the same fixed
/// point as plain value iteration's; only fewer sweeps reach it. `None` when
/// the closed loop is not contractive enough for the series (the plain sweep
/// is used then).
fn accelerated_wrap<const NX: usize>(
    tail: &Wrap<NX>,
    swept: &Wrap<NX>,
    monodromy: &SMatrix<f64, NX, NX>,
    discount: f64,
) -> Option<Wrap<NX>> {
    // Smith's doubling, 2^i terms of both series after i steps:
    // V_x - V_x^tail = sum_j G^j r with G = a B^T, r = V_x^swept - V_x^tail
    // (the product form (I + G)(I + G^2)(I + G^4)...), and
    // E = sum_j C^T^j D C^j with C = sqrt(a) B; the powers share one matrix,
    // G^m = sqrt(a)^m (C^m)^T, so only C^(2^i) and the scalar sqrt(a)^(2^i) are kept
    let mut c = monodromy * discount.sqrt();
    let mut scale = discount.sqrt();
    let mut y = swept.vx - tail.vx;
    let mut e = swept.vxx - tail.vxx;
    let mut converged = false;
    for _ in 0..MAX_DOUBLINGS {
        let gy = c.tr_mul(&y) * scale;
        let term = c.transpose() * e * c;
        y += gy;
        e += term;
        c = c * c;
        scale *= scale;
        if gy.amax() <= 1e-15 * (1.0 + y.amax()) && term.amax() <= 1e-15 * (1.0 + e.amax()) {
            converged = true;
            break;
        }
    }
    let vx = tail.vx + y;
    let vxx = tail.vxx + (e + e.transpose()) * 0.5;
    let v = (swept.v - discount * tail.v) / (1.0 - discount);
    let finite = vx.iter().chain(vxx.iter()).all(|z| z.is_finite()) && v.is_finite();
    (converged && finite).then_some(Wrap { v, vx, vxx, dv1: swept.dv1, dv2: swept.dv2 })
}

/// Doubling steps of the Stein equation (2^20 terms of its series).
const MAX_DOUBLINGS: usize = 20;
