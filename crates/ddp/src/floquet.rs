//! Stability of the closed-loop orbit: the linearised Poincare return map.

use nalgebra::{Complex, SMatrix, SVector};

use hybrid_core::{OptimalControlProblem, Rk4, events};

use crate::LocalModel;

/// The monodromy of the closed loop over one period: the discrete steps
/// `A_k = F_x - F_u K_k` with the local models' gains, then the impact
/// through the saltation matrix
/// `Xi = H_x + (f+ - H_x f-) g_x / (g_x f-)`, which accounts for the impact
/// happening when the guard is reached rather than at a fixed time.
pub fn monodromy<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    models: &[LocalModel<NX, NU>],
    x_end: &SVector<f64, NX>,
    dt: f64,
) -> SMatrix<f64, NX, NX> {
    let rk4 = Rk4::new(1);
    let mut data = rk4.create_data::<NX, NU>();
    let mut m = SMatrix::<f64, NX, NX>::identity();
    for md in models {
        rk4.linearize(sys, &md.x, &md.u, dt, &mut data);
        m = (data.fx - data.fu * md.gain) * m;
    }
    let (_, hx) = events::reset_jacobian(sys, x_end);
    let (_, gx, _) = events::guard_derivatives(sys, x_end);
    let u_last = models.last().map_or(SVector::zeros(), |m| m.u);
    let f_minus = sys.flow(x_end, &u_last);
    let x_plus = sys.reset(x_end);
    let u_first = models.first().map_or(SVector::zeros(), |m| m.u + m.gain * (m.x - x_plus));
    let f_plus = sys.flow(&x_plus, &u_first);
    let gf = gx.dot(&f_minus);
    let xi = if gf.abs() > 1e-12 { hx + (f_plus - hx * f_minus) * gx.transpose() / gf } else { hx };
    xi * m
}

/// Floquet multipliers of the closed-loop orbit: the eigenvalues of the
/// linearised Poincare map on the hyperplane through the post-impact state
/// orthogonal to the flow, `P M` with `P = I - f+ f+^T / |f+|^2` and `M` the
/// [`monodromy`]. The flow direction (a multiplier 1 of `M` for an
/// autonomous loop) is projected to 0; the orbit is locally stable when
/// every multiplier is inside the unit circle. Sorted by decreasing modulus.
pub fn floquet_multipliers<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    models: &[LocalModel<NX, NU>],
    x_end: &SVector<f64, NX>,
    dt: f64,
) -> Vec<Complex<f64>> {
    let m = monodromy(sys, models, x_end, dt);
    let x_plus = sys.reset(x_end);
    let u0 = models.first().map_or(SVector::zeros(), |m| m.u);
    let f = sys.flow(&x_plus, &u0);
    let p = if f.norm_squared() > 0.0 {
        SMatrix::<f64, NX, NX>::identity() - f * f.transpose() / f.norm_squared()
    } else {
        SMatrix::identity()
    };
    let pm = p * m;
    let dm = nalgebra::DMatrix::from_fn(NX, NX, |i, j| pm[(i, j)]);
    let mut ev: Vec<Complex<f64>> = dm.complex_eigenvalues().iter().copied().collect();
    ev.sort_by(|a, b| b.norm().partial_cmp(&a.norm()).unwrap_or(std::cmp::Ordering::Equal));
    ev
}
