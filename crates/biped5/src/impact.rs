//! The impact map of Appendix A (eqs. 34-39).
//!
//! The stance foot is freed (extended coordinates `q_e = (q, p1h, p1v)`),
//! the swing foot is stopped by an impulse `F` (no rebound, no slip), and
//! eq. (38) is solved by its Schur complement:
//! `F = -(J M_e^{-1} J^T)^{-1} J qdot_e-`, `qdot_e+ = qdot_e- + M_e^{-1} J^T F`.
//! Then `x+ = (E q-, E qdot+)` (eq. 39).

use nalgebra::SVector;
use serde::Serialize;

use hybrid_core::Scalar;
use hybrid_core::linalg::{ldl_factor, ldl_solve};

use crate::Biped;
use crate::model::{self, NQ};

/// The generic result of the impact map.
#[derive(Debug, Clone, Copy)]
pub(crate) struct ImpactMap<S> {
    pub x_plus: SVector<S, 10>,
    pub impulse: [S; 2],
    pub foot_velocity: [S; 2],
    pub qdot_plus: [S; 5],
}

/// A named violation of the impact's admissibility (docs/model.md section 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ContactViolation {
    /// The impulse pulls the foot toward the ground (`F . n <= 0`).
    PullingImpulse,
    /// The impulse leaves the friction cone (`|F . t| > mu F . n`).
    ImpulseOutsideFrictionCone,
    /// The old stance foot is driven into the ground (normal velocity < 0 after impact).
    StanceFootIntoGround,
}

impl ContactViolation {
    /// A short stable name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::PullingImpulse => "pulling impulse",
            Self::ImpulseOutsideFrictionCone => "impulse outside friction cone",
            Self::StanceFootIntoGround => "old stance foot driven into the ground",
        }
    }
}

/// The impact at a pre-impact state, with its impulse and admissibility.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Impact {
    /// Post-impact state in the new (relabelled) coordinates.
    pub x_plus: [f64; 10],
    /// Impulse of the ground on the swing foot [N s].
    pub impulse: [f64; 2],
    /// Velocity of the old stance foot right after impact [m/s].
    pub old_stance_foot_vel: [f64; 2],
    /// Joint velocities right after impact, before relabelling.
    pub qdot_plus: [f64; 5],
    /// Violations of the admissibility conditions (empty: admissible).
    pub violations: Vec<ContactViolation>,
}

impl Biped {
    pub(crate) fn impact_map<S: Scalar>(&self, x: &SVector<S, 10>) -> ImpactMap<S> {
        let ch = self.chain();
        let q = &x.as_slice()[..5];
        let v = &x.as_slice()[5..];
        let th = model::to_absolute(q);
        let mth = ch.mass_matrix_abs(&th);
        // M_e (7x7) in the relative coordinates
        let mut me = [[S::zero(); 7]; 7];
        for i in 0..NQ {
            for j in 0..NQ {
                let mut s = S::zero();
                for k in i..NQ {
                    for l in j..NQ {
                        s += mth[k][l];
                    }
                }
                me[i][j] = s;
            }
        }
        // G = sum_i m_i J_ci (2x5) and J_p2 (2x5), both T-transformed (suffix sums)
        let mut gq = [[S::zero(); NQ]; 2];
        let mut jq = [[S::zero(); NQ]; 2];
        let mut acc_g = [S::zero(); 2];
        let mut acc_j = [S::zero(); 2];
        for k in (0..NQ).rev() {
            let (s, c) = th[k].sin_cos();
            acc_g[0] -= c * ch.b[k];
            acc_g[1] -= s * ch.b[k];
            let l = ch.swing_foot[k];
            acc_j[0] -= c * l;
            acc_j[1] -= s * l;
            for r in 0..2 {
                gq[r][k] = acc_g[r];
                jq[r][k] = acc_j[r];
            }
        }
        for r in 0..2 {
            for j in 0..NQ {
                me[5 + r][j] = gq[r][j];
                me[j][5 + r] = gq[r][j];
            }
            me[5 + r][5 + r] = S::from(ch.total_mass);
        }
        // the floating chain's mass matrix is positive definite (positive
        // masses and inertias) for finite angles; non-finite ones give NaN
        if ldl_factor(&mut me).is_err() {
            me = [[S::from(f64::NAN); 7]; 7];
        }
        // Y = M_e^{-1} J^T, J = [J_q, I]
        let mut y = [[S::zero(); 7]; 2];
        for r in 0..2 {
            let mut col = [S::zero(); 7];
            col[..NQ].copy_from_slice(&jq[r]);
            col[5 + r] = S::one();
            ldl_solve(&me, &mut col);
            y[r] = col;
        }
        // S = J Y (2x2), rhs = -J qdot_e- = -J_q v
        let mut s2 = [[S::zero(); 2]; 2];
        let mut rhs = [S::zero(); 2];
        for a in 0..2 {
            for b in 0..2 {
                let mut sum = y[b][5 + a];
                for j in 0..NQ {
                    sum += jq[a][j] * y[b][j];
                }
                s2[a][b] = sum;
            }
            let mut jv = S::zero();
            for j in 0..NQ {
                jv += jq[a][j] * v[j];
            }
            rhs[a] = -jv;
        }
        let det = s2[0][0] * s2[1][1] - s2[0][1] * s2[1][0];
        let f = [(s2[1][1] * rhs[0] - s2[0][1] * rhs[1]) / det, (s2[0][0] * rhs[1] - s2[1][0] * rhs[0]) / det];
        let mut qd = [S::zero(); 7];
        for j in 0..7 {
            let base = if j < NQ { v[j] } else { S::zero() };
            qd[j] = base + y[0][j] * f[0] + y[1][j] * f[1];
        }
        let qn = Biped::relabel(q);
        let vn = Biped::relabel(&qd[..5]);
        let mut xp = SVector::<S, 10>::zeros();
        for i in 0..5 {
            xp[i] = qn[i];
            xp[5 + i] = vn[i];
        }
        ImpactMap {
            x_plus: xp,
            impulse: f,
            foot_velocity: [qd[5], qd[6]],
            qdot_plus: [qd[0], qd[1], qd[2], qd[3], qd[4]],
        }
    }

    /// The impact at `x_minus` (applied regardless of the guard), its
    /// impulse, the old stance foot's velocity and any admissibility violations.
    pub fn impact(&self, x_minus: &SVector<f64, 10>) -> Impact {
        let m = self.impact_map(x_minus);
        // the impulse acts on the landing foot, along the ground where it lands
        let th = model::to_absolute(&x_minus.as_slice()[..5]);
        let landing = self.chain().point(&self.chain().swing_foot, &th);
        let (n, t) = self.ground_frame_at(landing[0]);
        let fnorm = m.impulse[0] * n[0] + m.impulse[1] * n[1];
        let ftan = m.impulse[0] * t[0] + m.impulse[1] * t[1];
        // the old stance foot leaves the ground under it
        let (n0, _) = self.ground_frame();
        let vn = m.foot_velocity[0] * n0[0] + m.foot_velocity[1] * n0[1];
        let mut violations = Vec::new();
        if !(fnorm > 0.0) {
            violations.push(ContactViolation::PullingImpulse);
        }
        if ftan.abs() > self.contact.friction * fnorm.max(0.0) {
            violations.push(ContactViolation::ImpulseOutsideFrictionCone);
        }
        if vn < -1e-9 {
            violations.push(ContactViolation::StanceFootIntoGround);
        }
        Impact {
            x_plus: std::array::from_fn(|i| m.x_plus[i]),
            impulse: m.impulse,
            old_stance_foot_vel: m.foot_velocity,
            qdot_plus: m.qdot_plus,
            violations,
        }
    }
}
