//! The five-link biped: coordinates, kinematics and single-support dynamics
//! (docs/model.md sections 1-4, paper eqs. 31-32), generic over the scalar.
//!
//! ## Formulation
//! With the absolute segment angles `theta = T q` (`T` lower-triangular ones,
//! docs/model.md section 3), every point of the robot is `p = sum_k L_k d(theta_k)`
//! with `d(theta) = (-sin theta, cos theta)` and constant signed lengths
//! `L_k` (negative for the downward-pointing swing leg). The kinetic energy is
//! then `1/2 omega^T (A o C(theta)) omega` with `A = L^T diag(m) L + diag(I)`
//! and `C_kl = cos(theta_k - theta_l)`, so Lagrange's equations in absolute
//! coordinates are
//!
//! ```text
//! M_theta(theta) alpha + h_theta = tau,  M_kl = A_kl cos(theta_k - theta_l),
//! h_k = sum_l A_kl sin(theta_k - theta_l) omega_l^2 - g b_k sin(theta_k),
//! ```
//!
//! `b_k = sum_i m_i L_ik`, and the joint torques enter as `tau = T^{-T} u`.
//! In the relative coordinates of docs/model.md section 3 this is eq. (31) with
//! `M(q) = T^T M_theta T`, `h = T^T h_theta` and `B = I`. The two hip joints
//! share one point, so the tree (stance leg, torso, swing leg) is a chain in
//! this formulation. The tests check `M` and `h` against an independent
//! Lagrangian computed by automatic differentiation of the kinetic and
//! potential energies.

use nalgebra::SVector;

use hybrid_core::Scalar;
use hybrid_core::linalg::spd_solve;

use crate::params::BipedParams;

/// Number of joints / generalised coordinates.
pub const NQ: usize = 5;

/// Constants of the chain derived once from [`BipedParams`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chain {
    /// `A_kl = sum_i m_i L_ik L_il + delta_kl I_k`.
    pub a: [[f64; NQ]; NQ],
    /// `b_k = sum_i m_i L_ik` (first moments).
    pub b: [f64; NQ],
    /// Link masses in segment order (stance calf, stance thigh, torso, swing thigh, swing calf).
    pub masses: [f64; NQ],
    /// Link inertias in segment order.
    pub inertias: [f64; NQ],
    /// `L` of each link's centre of mass, row per link.
    pub com_rows: [[f64; NQ]; NQ],
    /// Total mass \[kg\].
    pub total_mass: f64,
    /// Gravity [m/s^2].
    pub gravity: f64,
    /// Hip (p3).
    pub hip: [f64; NQ],
    /// Stance knee.
    pub stance_knee: [f64; NQ],
    /// Swing knee.
    pub swing_knee: [f64; NQ],
    /// Swing foot (p2).
    pub swing_foot: [f64; NQ],
    /// Top of the torso.
    pub torso_top: [f64; NQ],
}

impl Chain {
    /// Derives the chain constants.
    pub fn new(p: &BipedParams) -> Self {
        let (lc, lt) = (p.calf.length, p.thigh.length);
        let (dc, dt, dtor) = (p.calf.com, p.thigh.com, p.torso.com);
        let com_rows = [
            [lc - dc, 0.0, 0.0, 0.0, 0.0],
            [lc, lt - dt, 0.0, 0.0, 0.0],
            [lc, lt, dtor, 0.0, 0.0],
            [lc, lt, 0.0, -dt, 0.0],
            [lc, lt, 0.0, -lt, -dc],
        ];
        let masses = [p.calf.mass, p.thigh.mass, p.torso.mass, p.thigh.mass, p.calf.mass];
        let inertias = [p.calf.inertia, p.thigh.inertia, p.torso.inertia, p.thigh.inertia, p.calf.inertia];
        let mut a = [[0.0; NQ]; NQ];
        let mut b = [0.0; NQ];
        for i in 0..NQ {
            for k in 0..NQ {
                b[k] += masses[i] * com_rows[i][k];
                for l in 0..NQ {
                    a[k][l] += masses[i] * com_rows[i][k] * com_rows[i][l];
                }
            }
        }
        for k in 0..NQ {
            a[k][k] += inertias[k];
        }
        Self {
            a,
            b,
            masses,
            inertias,
            com_rows,
            total_mass: masses.iter().sum(),
            gravity: p.gravity,
            hip: [lc, lt, 0.0, 0.0, 0.0],
            stance_knee: [lc, 0.0, 0.0, 0.0, 0.0],
            swing_knee: [lc, lt, 0.0, -lt, 0.0],
            swing_foot: [lc, lt, 0.0, -lt, -lc],
            torso_top: [lc, lt, p.torso.length, 0.0, 0.0],
        }
    }

    /// Mass matrix in absolute coordinates, `M_kl = A_kl cos(theta_k - theta_l)`.
    pub fn mass_matrix_abs<S: Scalar>(&self, th: &[S; NQ]) -> [[S; NQ]; NQ] {
        self.mass_matrix_trig(&Trig::new(th))
    }

    fn mass_matrix_trig<S: Scalar>(&self, t: &Trig<S>) -> [[S; NQ]; NQ] {
        let mut m = [[S::zero(); NQ]; NQ];
        for k in 0..NQ {
            m[k][k] = S::from(self.a[k][k]);
            for l in 0..k {
                let v = t.cos_diff(k, l) * self.a[k][l];
                m[k][l] = v;
                m[l][k] = v;
            }
        }
        m
    }

    /// `h_theta`: Coriolis/centrifugal and gravity terms in absolute coordinates.
    pub fn bias_abs<S: Scalar>(&self, th: &[S; NQ], om: &[S; NQ]) -> [S; NQ] {
        self.bias_trig(&Trig::new(th), om)
    }

    fn bias_trig<S: Scalar>(&self, t: &Trig<S>, om: &[S; NQ]) -> [S; NQ] {
        let w2: [S; NQ] = std::array::from_fn(|l| om[l] * om[l]);
        let mut h = [S::zero(); NQ];
        for k in 0..NQ {
            h[k] = t.s[k] * (-self.gravity * self.b[k]);
        }
        for k in 0..NQ {
            for l in 0..k {
                // sin(theta_k - theta_l) = -sin(theta_l - theta_k)
                let skl = t.sin_diff(k, l) * self.a[k][l];
                h[k] += skl * w2[l];
                h[l] -= skl * w2[k];
            }
        }
        h
    }

    /// Absolute angular accelerations `alpha = M_theta^{-1} (tau - h_theta)`.
    pub fn accel_abs<S: Scalar>(&self, th: &[S; NQ], om: &[S; NQ], tau: &[S; NQ]) -> [S; NQ] {
        self.accel_trig(&Trig::new(th), om, tau)
    }

    /// [`Chain::accel_abs`] from the sines and cosines of the angles;
    /// non-finite ones (a state that overflowed) give NaN accelerations,
    /// which the integrators' callers test for.
    pub fn accel_trig<S: Scalar>(&self, t: &Trig<S>, om: &[S; NQ], tau: &[S; NQ]) -> [S; NQ] {
        let mut m = self.mass_matrix_trig(t);
        let h = self.bias_trig(t, om);
        let mut r = [S::zero(); NQ];
        for k in 0..NQ {
            r[k] = tau[k] - h[k];
        }
        // M_theta = A o C is symmetric positive definite for positive masses
        // and inertias (it is a Gram matrix plus a positive diagonal) and
        // finite angles, so the solve fails only on non-finite sines and cosines
        match spd_solve(&mut m, &mut r) {
            Ok(()) => r,
            Err(_) => [S::from(f64::NAN); NQ],
        }
    }

    /// Position of a point with coefficients `l` (step frame, stance ankle at the origin).
    pub fn point<S: Scalar>(&self, l: &[f64; NQ], th: &[S; NQ]) -> [S; 2] {
        point(l, &Trig::new(th))
    }

    /// Velocity of a point with coefficients `l`.
    pub fn point_velocity<S: Scalar>(&self, l: &[f64; NQ], th: &[S; NQ], om: &[S; NQ]) -> [S; 2] {
        point_velocity(l, &Trig::new(th), om)
    }

    /// Ground reaction force on the stance foot, `f1 = (sum m_i xddot_ci, sum m_i (yddot_ci + g))`.
    pub fn ground_force<S: Scalar>(&self, th: &[S; NQ], om: &[S; NQ], al: &[S; NQ]) -> [S; 2] {
        self.ground_force_trig(&Trig::new(th), om, al)
    }

    /// [`Chain::ground_force`] from the sines and cosines of the angles.
    pub fn ground_force_trig<S: Scalar>(&self, t: &Trig<S>, om: &[S; NQ], al: &[S; NQ]) -> [S; 2] {
        let mut f = [S::zero(), S::from(self.total_mass * self.gravity)];
        for k in 0..NQ {
            let (s, c) = (t.s[k], t.c[k]);
            let w2 = om[k] * om[k];
            f[0] += (s * w2 - c * al[k]) * self.b[k];
            f[1] -= (c * w2 + s * al[k]) * self.b[k];
        }
        f
    }
}

/// Position `sum_k l_k d(theta_k)` of a point with coefficients `l`.
pub fn point<S: Scalar>(l: &[f64; NQ], t: &Trig<S>) -> [S; 2] {
    let mut p = [S::zero(); 2];
    for k in 0..NQ {
        if l[k] != 0.0 {
            p[0] -= t.s[k] * l[k];
            p[1] += t.c[k] * l[k];
        }
    }
    p
}

/// Velocity of a point with coefficients `l`.
pub fn point_velocity<S: Scalar>(l: &[f64; NQ], t: &Trig<S>, om: &[S; NQ]) -> [S; 2] {
    let mut v = [S::zero(); 2];
    for k in 0..NQ {
        if l[k] != 0.0 {
            v[0] -= t.c[k] * om[k] * l[k];
            v[1] -= t.s[k] * om[k] * l[k];
        }
    }
    v
}

/// `theta = T q`: absolute segment angles from relative joint angles.
pub fn to_absolute<S: Scalar>(q: &[S]) -> [S; NQ] {
    let mut t = [S::zero(); NQ];
    let mut acc = S::zero();
    for k in 0..NQ {
        acc += q[k];
        t[k] = acc;
    }
    t
}

/// `q = T^{-1} theta`.
pub fn to_relative<S: Scalar>(th: &[S; NQ]) -> [S; NQ] {
    let mut q = *th;
    for k in (1..NQ).rev() {
        q[k] = th[k] - th[k - 1];
    }
    q
}

/// `tau = T^{-T} u`: generalised forces on the absolute angles from joint torques.
pub fn torques_to_absolute<S: Scalar>(u: &[S]) -> [S; NQ] {
    let mut t = [S::zero(); NQ];
    for k in 0..NQ {
        t[k] = if k + 1 < NQ { u[k] - u[k + 1] } else { u[k] };
    }
    t
}

/// `T^T v` (suffix sums): maps absolute-coordinate forces or gradients to relative ones.
pub fn transpose_to_relative<S: Scalar>(v: &[S; NQ]) -> [S; NQ] {
    let mut out = [S::zero(); NQ];
    let mut acc = S::zero();
    for k in (0..NQ).rev() {
        acc += v[k];
        out[k] = acc;
    }
    out
}

/// Splits a 10-state into absolute angles and angular velocities.
pub fn absolute_state<S: Scalar>(x: &SVector<S, 10>) -> ([S; NQ], [S; NQ]) {
    (to_absolute(&x.as_slice()[..5]), to_absolute(&x.as_slice()[5..]))
}

/// Sines and cosines of the absolute angles; those of their differences
/// follow by the addition theorems (5 `sin_cos` instead of 25 calls).
#[derive(Debug, Clone, Copy)]
pub struct Trig<S> {
    /// sin(theta_k)
    pub s: [S; NQ],
    /// cos(theta_k)
    pub c: [S; NQ],
}

impl<S: Scalar> Trig<S> {
    /// Evaluates the sines and cosines.
    pub fn new(th: &[S; NQ]) -> Self {
        let mut s = [S::zero(); NQ];
        let mut c = [S::zero(); NQ];
        for k in 0..NQ {
            (s[k], c[k]) = th[k].sin_cos();
        }
        Self { s, c }
    }
    fn sin_diff(&self, k: usize, l: usize) -> S {
        self.s[k] * self.c[l] - self.c[k] * self.s[l]
    }
    fn cos_diff(&self, k: usize, l: usize) -> S {
        self.c[k] * self.c[l] + self.s[k] * self.s[l]
    }
}
