//! Exact analytic first and second derivatives of the absolute-coordinate
//! accelerations `alpha(theta, omega, tau) = M_theta^{-1} (tau - h_theta)`.
//!
//! Variables `z = (theta, omega, tau)` (15). With `M alpha = r`,
//! `r = tau - h`, differentiating twice gives
//!
//! ```text
//! alpha_j  = M^{-1} (r_j - M_j alpha)
//! mu . alpha_ij = nu . (r_ij - M_ij alpha) - G_i . alpha_j - G_j . alpha_i,
//! nu = M^{-1} mu,  G_i = M_i nu,
//! ```
//!
//! and every derivative of `M_kl = A_kl cos(theta_k - theta_l)` and of `h`
//! has the "graph Laplacian" pattern of a function of angle differences, so a
//! contracted Hessian costs a few hundred flops instead of a 15-variable
//! second-order dual pass. [`crate::Biped`]'s derivative hooks are built on
//! this; the tests check them against num-dual and finite differences.

use hybrid_core::linalg::{ldl_factor, ldl_solve};

use crate::model::{Chain, NQ};

/// Number of expansion variables `(theta, omega, tau)`.
pub const NZ: usize = 3 * NQ;

/// The accelerations and their first derivatives at one point.
#[derive(Debug, Clone)]
pub struct Expansion {
    /// Absolute angular velocities.
    pub om: [f64; NQ],
    /// sin(theta_k), cos(theta_k)
    pub sth: [f64; NQ],
    /// cos(theta_k)
    pub cth: [f64; NQ],
    /// sin(theta_k - theta_l)
    pub s: [[f64; NQ]; NQ],
    /// cos(theta_k - theta_l)
    pub c: [[f64; NQ]; NQ],
    ldl: [[f64; NQ]; NQ],
    /// alpha
    pub alpha: [f64; NQ],
    /// d alpha_k / d z_j
    pub dalpha: [[f64; NZ]; NQ],
}

impl Expansion {
    /// Evaluates `alpha` and its Jacobian.
    pub fn new(ch: &Chain, th: &[f64; NQ], om: &[f64; NQ], tau: &[f64; NQ]) -> Self {
        let mut sth = [0.0; NQ];
        let mut cth = [0.0; NQ];
        for k in 0..NQ {
            (sth[k], cth[k]) = th[k].sin_cos();
        }
        let mut s = [[0.0; NQ]; NQ];
        let mut c = [[1.0; NQ]; NQ];
        let mut m = [[0.0; NQ]; NQ];
        for k in 0..NQ {
            s[k][k] = 0.0;
            m[k][k] = ch.a[k][k];
            for l in 0..k {
                // sin(a - b) = sa cb - ca sb, cos(a - b) = ca cb + sa sb
                let skl = sth[k] * cth[l] - cth[k] * sth[l];
                let ckl = cth[k] * cth[l] + sth[k] * sth[l];
                s[k][l] = skl;
                s[l][k] = -skl;
                c[k][l] = ckl;
                c[l][k] = ckl;
                m[k][l] = ch.a[k][l] * ckl;
                m[l][k] = m[k][l];
            }
        }
        let a = &ch.a;
        let g = ch.gravity;
        let mut r = [0.0; NQ];
        for k in 0..NQ {
            let mut h = -g * ch.b[k] * sth[k];
            for l in 0..NQ {
                h += a[k][l] * s[k][l] * om[l] * om[l];
            }
            r[k] = tau[k] - h;
        }
        let mut ldl = m;
        // A o C is a Gram matrix plus a positive diagonal: positive definite
        // for finite angles; non-finite ones give a NaN expansion
        if ldl_factor(&mut ldl).is_err() {
            ldl = [[f64::NAN; NQ]; NQ];
        }
        let mut alpha = r;
        ldl_solve(&ldl, &mut alpha);

        let mut dalpha = [[0.0; NZ]; NQ];
        for j in 0..NQ {
            // theta_j
            let mut rhs = [0.0; NQ];
            for k in 0..NQ {
                let (hj, mj) = if k == j {
                    let mut hs = -g * ch.b[j] * cth[j];
                    let mut ms = 0.0;
                    for l in 0..NQ {
                        if l != j {
                            hs += a[j][l] * c[j][l] * om[l] * om[l];
                            ms -= a[j][l] * s[j][l] * alpha[l];
                        }
                    }
                    (hs, ms)
                } else {
                    (-a[k][j] * c[k][j] * om[j] * om[j], a[k][j] * s[k][j] * alpha[j])
                };
                rhs[k] = -hj - mj;
            }
            ldl_solve(&ldl, &mut rhs);
            for k in 0..NQ {
                dalpha[k][j] = rhs[k];
            }
            // omega_j
            let mut rhs = [0.0; NQ];
            for k in 0..NQ {
                rhs[k] = -2.0 * a[k][j] * s[k][j] * om[j];
            }
            ldl_solve(&ldl, &mut rhs);
            for k in 0..NQ {
                dalpha[k][NQ + j] = rhs[k];
            }
            // tau_j
            let mut rhs = [0.0; NQ];
            rhs[j] = 1.0;
            ldl_solve(&ldl, &mut rhs);
            for k in 0..NQ {
                dalpha[k][2 * NQ + j] = rhs[k];
            }
        }
        Self { om: *om, sth, cth, s, c, ldl, alpha, dalpha }
    }

    /// Adds the contracted Hessian `mu . d^2 alpha / dz^2` to `out`.
    pub fn add_contracted_hessian(&self, ch: &Chain, mu: &[f64; NQ], out: &mut [[f64; NZ]; NZ]) {
        if mu.iter().all(|m| *m == 0.0) {
            return;
        }
        let a = &ch.a;
        let (s, c, om, al) = (&self.s, &self.c, &self.om, &self.alpha);
        let mut nu = *mu;
        ldl_solve(&self.ldl, &mut nu);
        // G_i = M_{theta_i} nu
        let mut gm = [[0.0; NQ]; NQ]; // gm[i][k] = (G_i)_k
        for i in 0..NQ {
            for k in 0..NQ {
                gm[i][k] = if k == i {
                    let mut v = 0.0;
                    for l in 0..NQ {
                        if l != i {
                            v -= a[i][l] * s[i][l] * nu[l];
                        }
                    }
                    v
                } else {
                    a[k][i] * s[k][i] * nu[i]
                };
            }
        }
        // Laplacian-pattern matrices: D (from nu . h_thth) and B (from nu . M_thth alpha)
        let mut dmat = [[0.0; NQ]; NQ];
        let mut bmat = [[0.0; NQ]; NQ];
        for k in 0..NQ {
            for l in 0..NQ {
                if k != l {
                    dmat[k][l] = -nu[k] * a[k][l] * s[k][l] * om[l] * om[l];
                    bmat[k][l] = a[k][l] * c[k][l] * nu[k] * al[l];
                }
            }
        }
        // theta-theta
        for i in 0..NQ {
            for j in 0..NQ {
                let lap = |m: &[[f64; NQ]; NQ]| -> f64 {
                    if i == j {
                        let mut v = 0.0;
                        for l in 0..NQ {
                            if l != i {
                                v += m[i][l] + m[l][i];
                            }
                        }
                        v
                    } else {
                        -(m[i][j] + m[j][i])
                    }
                };
                let mut nu_h = lap(&dmat);
                if i == j {
                    nu_h += nu[i] * ch.gravity * ch.b[i] * self.sth[i];
                }
                let nu_m_alpha = -lap(&bmat);
                let mut ga = 0.0;
                for k in 0..NQ {
                    ga += gm[i][k] * self.dalpha[k][j] + gm[j][k] * self.dalpha[k][i];
                }
                out[i][j] += -nu_h - nu_m_alpha - ga;
            }
        }
        // theta-omega and theta-tau
        for i in 0..NQ {
            for j in 0..NQ {
                let nu_h = if i != j {
                    2.0 * nu[i] * a[i][j] * c[i][j] * om[j]
                } else {
                    let mut v = 0.0;
                    for k in 0..NQ {
                        if k != j {
                            v -= 2.0 * nu[k] * a[k][j] * c[k][j] * om[j];
                        }
                    }
                    v
                };
                let mut gw = 0.0;
                let mut gt = 0.0;
                for k in 0..NQ {
                    gw += gm[i][k] * self.dalpha[k][NQ + j];
                    gt += gm[i][k] * self.dalpha[k][2 * NQ + j];
                }
                let vw = -nu_h - gw;
                out[i][NQ + j] += vw;
                out[NQ + j][i] += vw;
                out[i][2 * NQ + j] -= gt;
                out[2 * NQ + j][i] -= gt;
            }
        }
        // omega-omega (diagonal)
        for i in 0..NQ {
            let mut v = 0.0;
            for k in 0..NQ {
                v += nu[k] * a[k][i] * s[k][i];
            }
            out[NQ + i][NQ + i] -= 2.0 * v;
        }
    }
}

/// A linear functional of the ground reaction force `gamma . f1` (docs/model.md
/// section 4): `F = sum_k b_k (P_k omega_k^2 - Q_k alpha_k) + gamma_v m g`
/// with `P = gamma_h sin - gamma_v cos`, `Q = gamma_h cos + gamma_v sin` of `theta_k`.
#[derive(Debug, Clone, Copy)]
pub struct ForceFunctional {
    /// Horizontal component of the direction.
    pub gh: f64,
    /// Vertical component of the direction.
    pub gv: f64,
}

impl ForceFunctional {
    fn pq(&self, e: &Expansion, k: usize) -> (f64, f64) {
        (self.gh * e.sth[k] - self.gv * e.cth[k], self.gh * e.cth[k] + self.gv * e.sth[k])
    }

    /// Value.
    pub fn value(&self, ch: &Chain, e: &Expansion) -> f64 {
        let mut f = self.gv * ch.total_mass * ch.gravity;
        for k in 0..NQ {
            let (p, q) = self.pq(e, k);
            f += ch.b[k] * (p * e.om[k] * e.om[k] - q * e.alpha[k]);
        }
        f
    }

    /// dF/d alpha.
    pub fn alpha_coefficients(&self, ch: &Chain, e: &Expansion) -> [f64; NQ] {
        std::array::from_fn(|k| -ch.b[k] * self.pq(e, k).1)
    }

    /// Gradient over z, including the dependence through alpha.
    pub fn gradient(&self, ch: &Chain, e: &Expansion) -> [f64; NZ] {
        let mut g = [0.0; NZ];
        let fa = self.alpha_coefficients(ch, e);
        for k in 0..NQ {
            let (p, q) = self.pq(e, k);
            g[k] += ch.b[k] * (q * e.om[k] * e.om[k] + p * e.alpha[k]);
            g[NQ + k] += 2.0 * ch.b[k] * p * e.om[k];
            for j in 0..NZ {
                g[j] += fa[k] * e.dalpha[k][j];
            }
        }
        g
    }

    /// Adds `w (F_dd + F_da alpha_z + alpha_z^T F_ad)`, the Hessian without
    /// the `F_alpha . alpha_zz` term (which goes through
    /// [`Expansion::add_contracted_hessian`] with `mu = w F_alpha`).
    pub fn add_direct_hessian(&self, ch: &Chain, e: &Expansion, w: f64, out: &mut [[f64; NZ]; NZ]) {
        if w == 0.0 {
            return;
        }
        for k in 0..NQ {
            let (p, q) = self.pq(e, k);
            let b = ch.b[k] * w;
            out[k][k] += b * (-p * e.om[k] * e.om[k] + q * e.alpha[k]);
            let tw = 2.0 * b * q * e.om[k];
            out[k][NQ + k] += tw;
            out[NQ + k][k] += tw;
            out[NQ + k][NQ + k] += 2.0 * b * p;
            // d^2 F / d theta_k d alpha_k = b_k P_k, chained through alpha_z
            let ta = b * p;
            for j in 0..NZ {
                let v = ta * e.dalpha[k][j];
                out[k][j] += v;
                out[j][k] += v;
            }
        }
    }
}

/// `J^T g` for `J = blockdiag(T, T, T^{-T})`: maps a gradient over
/// `(theta, omega, tau)` to one over `(q, qdot, u)`.
pub fn to_joint_gradient(g: &[f64; NZ]) -> [f64; NZ] {
    let mut out = [0.0; NZ];
    for blk in 0..2 {
        let mut acc = 0.0;
        for k in (0..NQ).rev() {
            acc += g[blk * NQ + k];
            out[blk * NQ + k] = acc;
        }
    }
    out[2 * NQ] = g[2 * NQ];
    for k in 1..NQ {
        out[2 * NQ + k] = g[2 * NQ + k] - g[2 * NQ + k - 1];
    }
    out
}

/// `J^T H J`: maps a Hessian over `(theta, omega, tau)` to `(q, qdot, u)`.
pub fn to_joint_hessian(h: &[[f64; NZ]; NZ]) -> [[f64; NZ]; NZ] {
    let mut tmp = [[0.0; NZ]; NZ];
    for i in 0..NZ {
        tmp[i] = to_joint_gradient(&h[i]);
    }
    let mut out = [[0.0; NZ]; NZ];
    for j in 0..NZ {
        let col: [f64; NZ] = std::array::from_fn(|i| tmp[i][j]);
        let t = to_joint_gradient(&col);
        for i in 0..NZ {
            out[i][j] = t[i];
        }
    }
    out
}
