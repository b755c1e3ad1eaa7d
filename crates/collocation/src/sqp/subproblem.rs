//! The QP subproblem of an iteration: its fixed pattern, the convexified
//! Hessian (step 2 of the module docs), the right-hand sides, and the
//! direction from the backend chain (step 3).

use std::time::Instant;

use clarabel::solver::{SolverStatus as QpStatus, SupportedConeT};

use super::settings::{Convexification, SqpSettings};
use super::state::{HessianModel, Iterate, Layout, Memory, Sqp};
use crate::Error;
use crate::nlp::{Evaluation, NlpProblem};
use crate::qp::{BackendChain, QpData, QpSolution};
use crate::sparse::{PatternMatrix, PermutedSymmetric};

/// The QP in clarabel form with a fixed pattern.
pub(super) struct Qp {
    /// Element entry -> slot of P: `(local a, local b, entry)` per element.
    pub(super) emap: Vec<Vec<(usize, usize, usize)>>,
    /// `J^T J` products: `(row, A entry 1, A entry 2, P entry)` for each pair in a constraint row.
    pub(super) jtj: Vec<(usize, usize, usize, usize)>,
    /// The Cholesky factorisation of P's pattern (made on first use; `None`
    /// inside if faer cannot analyse it).
    pub(super) llt: Option<Option<PermutedSymmetric>>,
    pub(super) p: PatternMatrix,
    pub(super) a: PatternMatrix,
    pub(super) q: Vec<f64>,
    pub(super) b: Vec<f64>,
    pub(super) cones: Vec<SupportedConeT<f64>>,
    pub(super) backends: BackendChain,
}

impl Qp {
    /// Solves the QP with its current data by the backend chain.
    pub(super) fn solve(&mut self, settings: &SqpSettings) -> Result<QpSolution, Error> {
        let data = QpData { p: &self.p, a: &self.a, q: &self.q, b: &self.b, cones: &self.cones };
        self.backends.solve(data, &settings.qp())
    }
}

/// Builds the (standard or elastic) QP pattern. The standard QP's P also
/// holds the pattern of `J_E^T J_E` (for the augmented convexification).
pub(super) fn build_qp(
    lay: &Layout,
    jac: &[(usize, usize)],
    elements: &[Vec<usize>],
    elastic: bool,
    shortcut: bool,
) -> Qp {
    let n = lay.n;
    let m = lay.m_e + lay.m_i;
    let nx = if elastic { n + 2 * lay.m_e + lay.m_i } else { n };
    // A rows: equalities, inequalities, upper bounds, lower bounds, elastic slacks
    let mut aent: Vec<(usize, usize)> = jac.to_vec();
    let mut row = m;
    for &i in &lay.upper {
        aent.push((row, i));
        row += 1;
    }
    for &i in &lay.lower {
        aent.push((row, i));
        row += 1;
    }
    if elastic {
        for r in 0..lay.m_e {
            aent.push((r, n + r));
            aent.push((r, n + lay.m_e + r));
        }
        for r in 0..lay.m_i {
            aent.push((lay.m_e + r, n + 2 * lay.m_e + r));
        }
        for k in 0..(2 * lay.m_e + lay.m_i) {
            aent.push((row, n + k));
            row += 1;
        }
    }
    let mut a = PatternMatrix::new(row, nx, &aent);
    let nj = jac.len();
    for k in 0..lay.upper.len() {
        a.add(nj + k, 1.0);
    }
    for k in 0..lay.lower.len() {
        a.add(nj + lay.upper.len() + k, -1.0);
    }
    if elastic {
        let base = nj + lay.upper.len() + lay.lower.len();
        for r in 0..lay.m_e {
            a.add(base + 2 * r, -1.0);
            a.add(base + 2 * r + 1, 1.0);
        }
        let b2 = base + 2 * lay.m_e;
        for r in 0..lay.m_i {
            a.add(b2 + r, -1.0);
        }
        let b3 = b2 + lay.m_i;
        for k in 0..(2 * lay.m_e + lay.m_i) {
            a.add(b3 + k, -1.0);
        }
    }
    // P: the diagonal of d, the upper triangle of every element, and J_E^T J_E
    let mut pent: Vec<(usize, usize)> = (0..n).map(|i| (i, i)).collect();
    let mut emap = Vec::with_capacity(elements.len());
    for vars in elements {
        let mut e = Vec::new();
        for (ia, &va) in vars.iter().enumerate() {
            for (ib, &vb) in vars.iter().enumerate() {
                if va <= vb {
                    e.push((ia, ib, pent.len()));
                    pent.push((va, vb));
                }
            }
        }
        emap.push(e);
    }
    let mut jtj_pairs = Vec::new();
    let mut jtj_rows = Vec::new();
    if !elastic {
        // unique A slots of each constraint row (duplicates of the structure share a slot)
        let mut rows: Vec<Vec<(usize, usize)>> = vec![Vec::new(); m];
        for (k, &(r, c)) in jac.iter().enumerate() {
            let slot = a.slots[k];
            if !rows[r].iter().any(|&(_, s)| s == slot) {
                rows[r].push((c, slot));
            }
        }
        for (r, row) in rows.iter().enumerate() {
            for &(c1, s1) in row {
                for &(c2, s2) in row {
                    if c1 <= c2 {
                        jtj_pairs.push((s1, s2, pent.len()));
                        jtj_rows.push(r);
                        pent.push((c1, c2));
                    }
                }
            }
        }
    }
    let p = PatternMatrix::new(nx, nx, &pent);
    let jtj = jtj_pairs.into_iter().zip(jtj_rows).map(|((s1, s2, e), r)| (r, s1, s2, p.slots[e])).collect();
    let emap = emap.into_iter().map(|e| e.into_iter().map(|(ia, ib, k)| (ia, ib, p.slots[k])).collect()).collect();
    let mut cones = Vec::new();
    if lay.m_e > 0 {
        cones.push(SupportedConeT::ZeroConeT(lay.m_e));
    }
    let nn = row - lay.m_e;
    if nn > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(nn));
    }
    let backends = BackendChain::new(shortcut);
    Qp { emap, jtj, llt: None, q: vec![0.0; nx], b: vec![0.0; row], p, a, cones, backends }
}

impl Qp {
    /// Writes the scaled Jacobian into the first rows of `A` (the constant
    /// bound and slack entries live in other slots and are left alone).
    pub(super) fn fill_a<P: NlpProblem + ?Sized>(&mut self, sqp: &Sqp<'_, P>, ev: &Evaluation) {
        for k in 0..sqp.jac.len() {
            self.a.nzval[self.a.slots[k]] = 0.0;
        }
        for (k, &(r, c)) in sqp.jac.iter().enumerate() {
            self.a.nzval[self.a.slots[k]] += ev.jacobian[k] * sqp.sigma_c[r] * sqp.scale[c];
        }
    }

    /// Writes P: the given element values, `reg` on the diagonal of `d`, and
    /// `rho A_S^T A_S` over the augmented rows `S` (`aug_rows[r]`: constraint
    /// row r is augmented; `aug_diag[i]`: an active bound of variable i).
    pub(super) fn fill_p(
        &mut self,
        values: &[Vec<f64>],
        vars: &[Vec<usize>],
        n: usize,
        reg: f64,
        rho: f64,
        aug: Option<(&[bool], &[bool])>,
    ) {
        self.p.nzval.iter_mut().for_each(|v| *v = 0.0);
        for i in 0..n {
            let k = self.p.slots[i];
            self.p.nzval[k] += reg;
        }
        for (e, vals) in values.iter().enumerate() {
            let k = vars[e].len();
            for &(ia, ib, slot) in &self.emap[e] {
                // entries of one variable pair appearing twice in an element (ia != ib, same
                // variable) cannot happen: element variables are distinct
                self.p.nzval[slot] += vals[ia * k + ib];
            }
        }
        if let (true, Some((rows, diag))) = (rho != 0.0, aug) {
            for &(r, s1, s2, slot) in &self.jtj {
                if rows[r] {
                    self.p.nzval[slot] += rho * self.a.nzval[s1] * self.a.nzval[s2];
                }
            }
            for i in 0..n {
                if diag[i] {
                    let k = self.p.slots[i];
                    self.p.nzval[k] += rho;
                }
            }
        }
    }

    /// Whether P (its upper triangle) is positive definite: a sparse
    /// Cholesky factorisation by faer, the ordering and symbolic part made once.
    pub(super) fn p_is_positive_definite(&mut self) -> bool {
        let p = &self.p;
        match self.llt.get_or_insert_with(|| PermutedSymmetric::new(p)) {
            Some(f) => {
                f.set_values(&self.p.nzval);
                f.is_positive_definite()
            }
            None => false,
        }
    }
}

/// The two QPs of an iteration, each solved by its own backend chain
/// ([`crate::qp::BackendChain`]): the regular QP and its elastic (l1)
/// relaxation, always feasible, made on first use.
pub(super) struct Subproblems {
    pub(super) regular: Qp,
    pub(super) elastic: Option<Qp>,
}

impl Subproblems {
    pub(super) fn elastic<P: NlpProblem + ?Sized>(&mut self, sqp: &Sqp<'_, P>) -> &mut Qp {
        self.elastic
            .get_or_insert_with(|| build_qp(&sqp.lay, &sqp.jac, &sqp.element_vars, true, sqp.set.active_set_shortcut))
    }
}

/// The QP model of one iteration: the Hessian elements, the regularisation,
/// and the rows the augmentation acts on.
pub(super) struct Convexified {
    pub(super) exact: Vec<Vec<f64>>,
    pub(super) projected: Option<Vec<Vec<f64>>>,
    pub(super) reg: f64,
    /// Constraint rows augmented: the equalities and the inequalities active now.
    pub(super) aug_rows: Vec<bool>,
    /// Variables whose bound is active now.
    pub(super) aug_diag: Vec<bool>,
}

/// The step box grows by doubling after full steps that reach half of it,
/// up to this (scaled variables): a trust region that grows with success.
pub(super) const MAX_STEP_BOX: f64 = 1e8;

/// A multiplier counts as positive above this.
const ACTIVE_MULTIPLIER: f64 = 1e-9;
/// A constraint or bound within this of its limit counts as on it.
const ON_BOUND: f64 = 1e-6;

/// The search direction of one iteration and the QP's multipliers.
pub(super) struct Direction {
    pub(super) d: Vec<f64>,
    pub(super) y: Vec<f64>,
    pub(super) z_up: Vec<f64>,
    pub(super) z_lo: Vec<f64>,
    pub(super) qp_iterations: u32,
    pub(super) elastic: bool,
    /// The linearised l1 violation after the step (0 for the regular QP).
    pub(super) linear_violation: f64,
}

/// The QP's Hessian for this iteration, written into `qp.p`: the augmented
/// exact Hessian with the smallest `rho` of a factor-10 ladder that makes it
/// positive definite (and, where none does, the smallest shift `delta I` of
/// an IPOPT-like ladder), when `try_augmented`; else each element projected
/// onto the PSD cone. Also writes the Jacobian into `qp.a`.
pub(super) fn convexify<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    qp: &mut Qp,
    it: &Iterate,
    mem: &mut Memory,
) -> Convexified {
    let (set, n, m_e) = (sqp.set, sqp.lay.n, sqp.lay.m_e);
    let th = Instant::now();
    sqp.exact_hessian(&it.wh, &it.y);
    mem.profile.hessian += th.elapsed().as_secs_f64();
    let tc = Instant::now();
    let exact: Vec<Vec<f64>> = sqp.elements.iter().map(|e| e.values.clone()).collect();
    qp.fill_a(sqp, &it.ev);
    let aug_rows: Vec<bool> =
        (0..it.y.len()).map(|i| i < m_e || (it.y[i] > ACTIVE_MULTIPLIER && it.sc.c[i] > -ON_BOUND)).collect();
    let mut aug_diag = vec![false; n];
    for (k, &i) in sqp.lay.upper.iter().enumerate() {
        aug_diag[i] |= it.z_up[k] > ACTIVE_MULTIPLIER && sqp.hi[i] - it.wh[i] < ON_BOUND;
    }
    for (k, &i) in sqp.lay.lower.iter().enumerate() {
        aug_diag[i] |= it.z_lo[k] > ACTIVE_MULTIPLIER && it.wh[i] - sqp.lo[i] < ON_BOUND;
    }
    let mut cvx = Convexified { exact, projected: None, reg: set.regularization, aug_rows, aug_diag };
    mem.shift = 0.0;
    mem.model = match set.convexification {
        Convexification::Exact | Convexification::Augmented if mem.try_augmented => augmented_model(sqp, qp, &cvx, mem),
        _ => HessianModel::Projected,
    };
    if mem.model == HessianModel::Projected {
        let pe = cvx.projected.get_or_insert_with(|| sqp.projected_elements());
        qp.fill_p(pe, &sqp.element_vars, n, cvx.reg, 0.0, None);
    }
    mem.profile.convexification += tc.elapsed().as_secs_f64();
    cvx
}

/// The augmented exact Hessian of [`convexify`], or the projection where no
/// shift up to 1e12 makes it positive definite.
fn augmented_model<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    qp: &mut Qp,
    cvx: &Convexified,
    mem: &mut Memory,
) -> HessianModel {
    let (set, n) = (sqp.set, sqp.lay.n);
    let (vars, augs) = (&sqp.element_vars, Some((&cvx.aug_rows[..], &cvx.aug_diag[..])));
    let previous = mem.model.rho();
    let mut r = if previous > 0.0 { previous * 0.1 } else { 0.0 };
    loop {
        qp.fill_p(&cvx.exact, vars, n, cvx.reg, r, augs);
        if qp.p_is_positive_definite() {
            mem.last_shift = 0.0;
            return HessianModel::Augmented { rho: r };
        }
        if r >= set.max_augmentation {
            break;
        }
        r = if r == 0.0 { 1e-3 } else { (r * 10.0).min(set.max_augmentation) };
    }
    // the reduced Hessian is indefinite here: shift it by delta I, the
    // smallest of an IPOPT-like ladder (start at delta_last / 3, grow by 8)
    let mut d = if mem.last_shift > 0.0 { (mem.last_shift / 3.0).max(1e-12) } else { 1e-4 };
    loop {
        qp.fill_p(&cvx.exact, vars, n, cvx.reg + d, r, augs);
        if qp.p_is_positive_definite() {
            (mem.last_shift, mem.shift) = (d, d);
            return HessianModel::Augmented { rho: r };
        }
        d *= if mem.last_shift > 0.0 { 8.0 } else { 100.0 };
        if d > 1e12 {
            return HessianModel::Projected;
        }
    }
}

/// The QP's linear term: `q = g - rho A_S^T b_S` (b = -c on constraint
/// rows, the distance to the bound on bound rows) over the augmented rows.
pub(super) fn set_q<P: NlpProblem + ?Sized>(sqp: &Sqp<'_, P>, qp: &mut Qp, it: &Iterate, cvx: &Convexified, aug: f64) {
    let (n, m) = (sqp.lay.n, it.y.len());
    qp.q.iter_mut().for_each(|v| *v = 0.0);
    qp.q[..n].copy_from_slice(&it.sc.g);
    if aug > 0.0 {
        let mut bs = vec![0.0; qp.a.nrows];
        for i in 0..m {
            if cvx.aug_rows[i] {
                bs[i] = -aug * qp.b[i];
            }
        }
        for (k, &i) in sqp.lay.upper.iter().enumerate() {
            if cvx.aug_diag[i] && it.z_up[k] > ACTIVE_MULTIPLIER && qp.b[m + k] < ON_BOUND {
                bs[m + k] = -aug * qp.b[m + k];
            }
        }
        let nu_ = sqp.lay.upper.len();
        for (k, &i) in sqp.lay.lower.iter().enumerate() {
            if cvx.aug_diag[i] && it.z_lo[k] > ACTIVE_MULTIPLIER && qp.b[m + nu_ + k] < ON_BOUND {
                bs[m + nu_ + k] = -aug * qp.b[m + nu_ + k];
            }
        }
        qp.a.tr_mul_add(&bs, &mut qp.q);
    }
}

/// The direction from the QP chain: the regular QP (up to four attempts:
/// without the step box when that made it infeasible, with the projected
/// Hessian and more regularisation after a numerical failure), else the
/// elastic QP. `None`: even the elastic QP failed.
pub(super) fn compute_direction<P: NlpProblem + ?Sized>(
    sqp: &mut Sqp<'_, P>,
    qps: &mut Subproblems,
    it: &Iterate,
    mem: &mut Memory,
    cvx: &mut Convexified,
) -> Result<Option<Direction>, Error> {
    let (set, n, m) = (sqp.set, sqp.lay.n, it.y.len());
    let mut solved = None;
    let tq = Instant::now();
    let qp = &mut qps.regular;
    for _attempt in 0..4 {
        fill_b(sqp, &it.sc.c, &it.wh, &mut qp.b, None);
        set_q(sqp, qp, it, cvx, mem.model.rho());
        let QpSolution { status: st, x, z, iterations, backend, .. } = qp.solve(set)?;
        mem.profile.count_qp(backend);
        match st {
            QpStatus::Solved | QpStatus::AlmostSolved => {
                solved = Some((x, z, iterations, false));
                break;
            }
            QpStatus::PrimalInfeasible | QpStatus::AlmostPrimalInfeasible => {
                // the step box may be what makes the linearisation infeasible: drop it once
                if sqp.delta < set.step_box {
                    sqp.delta = set.step_box;
                    continue;
                }
                break;
            }
            _ => {
                // a numerical failure: the projected Hessian with more regularisation
                cvx.reg = (cvx.reg * 100.0).max(1e-8);
                let pe = cvx.projected.get_or_insert_with(|| sqp.projected_elements());
                qp.fill_p(pe, &sqp.element_vars, n, cvx.reg, 0.0, None);
                mem.model = HessianModel::Projected;
            }
        }
    }
    if solved.is_none() {
        // elastic (l1) QP: always feasible; the projected Hessian (no augmentation)
        let nu_el = mem.nu.max(1.0);
        let pe = cvx.projected.get_or_insert_with(|| sqp.projected_elements());
        let eqp = qps.elastic(sqp);
        eqp.fill_a(sqp, &it.ev);
        eqp.fill_p(pe, &sqp.element_vars, n, cvx.reg, 0.0, None);
        eqp.q.iter_mut().for_each(|v| *v = nu_el);
        eqp.q[..n].copy_from_slice(&it.sc.g);
        fill_b(sqp, &it.sc.c, &it.wh, &mut eqp.b, None);
        let nb = sqp.lay.upper.len() + sqp.lay.lower.len();
        for k in 0..(2 * sqp.lay.m_e + sqp.lay.m_i) {
            eqp.b[m + nb + k] = 0.0;
        }
        let QpSolution { status: st, x, z, iterations, backend, .. } = eqp.solve(set)?;
        mem.profile.count_qp(backend);
        if !matches!(st, QpStatus::Solved | QpStatus::AlmostSolved) {
            mem.profile.qp += tq.elapsed().as_secs_f64();
            return Ok(None);
        }
        solved = Some((x, z, iterations, true));
    }
    mem.profile.qp += tq.elapsed().as_secs_f64();
    let (x, z, qp_iterations, elastic) = solved.expect("set above");
    let nu_ = sqp.lay.upper.len();
    // multipliers of rows where the step box, not the bound, was the limit are not bound multipliers
    let z_up = (0..nu_).map(|i| if sqp.hi[i] - it.wh[i] <= sqp.delta { z[m + i] } else { 0.0 }).collect();
    let z_lo = (0..n).map(|i| if it.wh[i] - sqp.lo[i] <= sqp.delta { z[m + nu_ + i] } else { 0.0 }).collect();
    let linear_violation = if elastic { x[n..].iter().map(|v| v.max(0.0)).sum::<f64>() } else { 0.0 };
    Ok(Some(Direction { d: x[..n].to_vec(), y: z[..m].to_vec(), z_up, z_lo, qp_iterations, elastic, linear_violation }))
}

/// Right-hand sides: `-c` for the constraint rows (plus `J d` for a
/// second-order correction, whose constraints are `c(w + d) + J (d_soc - d)`),
/// distances to the bounds for the bound rows.
pub(super) fn fill_b<P: NlpProblem + ?Sized>(
    sqp: &Sqp<'_, P>,
    c: &[f64],
    wh: &[f64],
    b: &mut [f64],
    jd: Option<&[f64]>,
) {
    let m = c.len();
    for i in 0..m {
        b[i] = -c[i] + jd.map_or(0.0, |jd| jd[i]);
    }
    let delta = sqp.delta;
    let mut row = m;
    for &i in &sqp.lay.upper {
        b[row] = (sqp.hi[i] - wh[i]).min(delta);
        row += 1;
    }
    for &i in &sqp.lay.lower {
        b[row] = (wh[i] - sqp.lo[i]).min(delta);
        row += 1;
    }
}
