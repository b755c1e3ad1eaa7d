//! The active-set shortcut of the SQP's QP subproblem.
//!
//! From one SQP iteration to the next the QPs mostly keep their active set.
//! With the working set `W` of the last QP solved on the same pattern (its
//! equalities and the inequality rows whose multiplier exceeded their slack),
//! or, for the first QP of a pattern, the rows active or violated at the
//! current iterate (`b_r <= 0`: the step `d = 0` meets them with equality or
//! not at all), the candidate step solves the equality-constrained QP
//!
//! ```text
//! [ P    A_W^T ] [d]   [ -q  ]
//! [ A_W  0     ] [z] = [ b_W ]
//! ```
//!
//! (clarabel's sign convention: `A d + s = b`, `s` in the cone, `P d + q +
//! A^T z = 0`). If `d` is feasible on the inequality rows outside `W` and the
//! multipliers of the inequality rows in `W` are non-negative, `(d, z)`
//! satisfies the KKT conditions of the convex QP, which are sufficient: it
//! *is* the QP's solution, found with one sparse LDL^T factorisation instead
//! of an interior-point solve. If not, `W` is corrected as in a primal-dual
//! active-set method (rows with a negative multiplier leave; of the violated
//! rows, those violated by at least half the worst violation enter, so that
//! a far step does not pull in every row it crosses, which for parallel
//! bounds makes `W` inconsistent) up to `MAX_ROUNDS` times; if that does not
//! end at the solution either, the caller solves the QP with clarabel. So
//! the shortcut never changes which step the SQP takes (up to the QP
//! tolerance), only what it costs.
//!
//! The KKT matrix holds every row of the QP so that its pattern is fixed: a
//! row outside `W` has its `A` entries set to zero and `-1` on the diagonal
//! (so its multiplier is zero). faer's sparse LDL^T with an AMD ordering is
//! analysed once per pattern and refactorised numerically per solve. The
//! matrix is made quasi-definite (so that any pivot order is stable) by a
//! static regularisation `+-eps` on the diagonal, which iterative refinement
//! against the exact system removes; a system the refinement cannot solve to
//! the tolerance (an inconsistent working set) is handed to clarabel too.

use crate::sparse::{PatternMatrix, PermutedSymmetric};

/// Static regularisation of the KKT diagonal (removed by refinement).
const STATIC_REGULARIZATION: f64 = 1e-9;
/// Iterative refinement steps at most.
const MAX_REFINEMENT: usize = 10;
/// Equality-constrained solves per QP at most (working-set corrections).
/// On the biped's gait at 0.5 m/s the 62 QPs of the four starts of stage 1
/// take 1 to 7, the first QPs of the starts the most.
const MAX_ROUNDS: usize = 12;
/// The share of the worst violation a violated row needs to enter `W`.
const ENTERING_SHARE: f64 = 0.5;

/// The working-set KKT system of one QP pattern.
pub(crate) struct ActiveSet {
    nx: usize,
    rows: usize,
    /// Equality rows (the first rows of the QP).
    m_eq: usize,
    /// The KKT matrix (upper triangle) and its factorisation (`None` if
    /// faer could not analyse the pattern: the shortcut is off).
    kkt: PatternMatrix,
    factor: Option<PermutedSymmetric>,
    /// KKT slot of every entry of P, of A (as `A^T` above the diagonal), of
    /// the primal diagonal and of the constraint diagonal.
    p_slot: Vec<usize>,
    a_slot: Vec<usize>,
    primal_diag: Vec<usize>,
    dual_diag: Vec<usize>,
    /// The working set: `Some` once a QP on this pattern was solved.
    working: Option<Vec<bool>>,
    sol: Vec<f64>,
    rhs: Vec<f64>,
    res: Vec<f64>,
    step: Vec<f64>,
    ad: Vec<f64>,
}

impl ActiveSet {
    /// The KKT pattern of the QP with Hessian pattern `p` (upper triangle)
    /// and constraint pattern `a` (`m_eq` equality rows first).
    pub(crate) fn new(p: &PatternMatrix, a: &PatternMatrix, m_eq: usize) -> Self {
        let nx = p.ncols;
        let rows = a.nrows;
        let dim = nx + rows;
        let mut entries = Vec::with_capacity(p.nzval.len() + a.nzval.len() + dim);
        for j in 0..nx {
            for k in p.colptr[j]..p.colptr[j + 1] {
                entries.push((p.rowval[k], j));
            }
        }
        for j in 0..a.ncols {
            for k in a.colptr[j]..a.colptr[j + 1] {
                entries.push((j, nx + a.rowval[k]));
            }
        }
        entries.extend((0..dim).map(|i| (i, i)));
        let pat = PatternMatrix::new(dim, dim, &entries);
        let (np, na) = (p.nzval.len(), a.nzval.len());
        let p_slot = pat.slots[..np].to_vec();
        let a_slot = pat.slots[np..np + na].to_vec();
        let primal_diag = pat.slots[np + na..np + na + nx].to_vec();
        let dual_diag = pat.slots[np + na + nx..].to_vec();
        let factor = PermutedSymmetric::new(&pat);
        Self {
            nx,
            rows,
            m_eq,
            kkt: pat,
            factor,
            p_slot,
            a_slot,
            primal_diag,
            dual_diag,
            working: None,
            sol: vec![0.0; dim],
            rhs: vec![0.0; dim],
            res: vec![0.0; dim],
            step: vec![0.0; dim],
            ad: vec![0.0; rows],
        }
    }

    /// The working set of a QP solution `(z, s)` from clarabel.
    pub(crate) fn set_working(&mut self, z: &[f64], s: &[f64]) {
        let w = (0..self.rows).map(|r| r < self.m_eq || z[r] > s[r]).collect();
        self.working = Some(w);
    }

    /// Solves the QP `min 1/2 d'Pd + q'd  s.t.  A d (=, <=) b` on the working
    /// set; `Some((d, z))` only if that is the QP's solution to `tol`
    /// (relative to `max(1, |q|_inf)` in the stationarity rows and the
    /// multipliers, to `max(1, |b_r|)` in row `r`). A working set that
    /// gives no solution is corrected as in a primal-dual active-set method
    /// (rows of `W` with a negative multiplier leave, the most violated rows
    /// outside enter) for at most `MAX_ROUNDS` equality-constrained solves.
    /// Without a working set from an earlier QP, `W` starts as the rows with
    /// `b_r <= 0`. The solution comes as `(d, z, s)` with the slacks
    /// `s = b - A d`.
    pub(crate) fn solve(
        &mut self,
        p: &PatternMatrix,
        a: &PatternMatrix,
        q: &[f64],
        b: &[f64],
        tol: f64,
    ) -> Option<(Vec<f64>, Vec<f64>, Vec<f64>)> {
        let mut w = self.working.take().unwrap_or_else(|| self.at_the_iterate(b));
        let mut result = None;
        for _ in 0..MAX_ROUNDS {
            match self.solve_on(&mut w, p, a, q, b, tol) {
                Some(true) => {
                    let (d, z) = self.sol.split_at(self.nx);
                    let mut z = z.to_vec();
                    z[self.m_eq..].iter_mut().for_each(|v| *v = v.max(0.0));
                    let s = b.iter().zip(&self.ad).map(|(b, ad)| b - ad).collect();
                    result = Some((d.to_vec(), z, s));
                    break;
                }
                Some(false) => {}
                None => break,
            }
        }
        self.working = Some(w);
        result
    }

    /// The rows active or violated at `d = 0`, and the equalities.
    fn at_the_iterate(&self, b: &[f64]) -> Vec<bool> {
        (0..self.rows).map(|r| r < self.m_eq || b[r] <= 0.0).collect()
    }

    /// One equality-constrained solve on `w`: `None` if it cannot be solved
    /// to the tolerance, `Some(true)` if the result is the QP's solution,
    /// `Some(false)` with `w` corrected otherwise.
    fn solve_on(
        &mut self,
        w: &mut [bool],
        p: &PatternMatrix,
        a: &PatternMatrix,
        q: &[f64],
        b: &[f64],
        tol: f64,
    ) -> Option<bool> {
        let nx = self.nx;
        let values = &mut self.kkt.nzval;
        values.iter_mut().for_each(|v| *v = 0.0);
        for (k, &s) in self.p_slot.iter().enumerate() {
            values[s] += p.nzval[k];
        }
        for &s in &self.primal_diag {
            values[s] += STATIC_REGULARIZATION;
        }
        for j in 0..a.ncols {
            for k in a.colptr[j]..a.colptr[j + 1] {
                if w[a.rowval[k]] {
                    values[self.a_slot[k]] = a.nzval[k];
                }
            }
        }
        for (r, &s) in self.dual_diag.iter().enumerate() {
            values[s] = if w[r] { -STATIC_REGULARIZATION } else { -1.0 };
        }
        let factor = self.factor.as_mut()?;
        factor.set_values(&self.kkt.nzval);
        if !factor.factorize_ldlt() {
            return None;
        }
        self.rhs[..nx].iter_mut().zip(q).for_each(|(r, q)| *r = -q);
        for r in 0..self.rows {
            self.rhs[nx + r] = if w[r] { b[r] } else { 0.0 };
        }
        // residuals relative to |q| (dual rows) and to each row's |b_r| (primal rows)
        let qscale = q.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        self.sol.iter_mut().for_each(|v| *v = 0.0);
        self.res.copy_from_slice(&self.rhs);
        // refine to rounding (the SQP's tail needs the linearised constraints
        // met to the last digits, not to the QP tolerance), accept within tol
        let mut norm = f64::INFINITY;
        for _ in 0..MAX_REFINEMENT {
            self.step.copy_from_slice(&self.res);
            factor.solve_ldlt(&mut self.step);
            self.sol.iter_mut().zip(&self.step).for_each(|(x, d)| *x += d);
            if self.sol.iter().any(|v| !v.is_finite()) {
                return None;
            }
            exact_residual(p, a, w, &self.rhs, &self.sol, &mut self.res, &mut self.ad);
            let (r1, r2) = self.res.split_at(nx);
            let dual = r1.iter().fold(0.0f64, |m, v| m.max(v.abs())) / qscale;
            let next = r2.iter().zip(b).fold(dual, |m, (v, b)| m.max(v.abs() / b.abs().max(1.0)));
            let stalled = next > 0.5 * norm;
            norm = next;
            if stalled || norm <= 1e3 * f64::EPSILON {
                break;
            }
        }
        let converged = norm <= tol;
        if !converged {
            return None;
        }
        let z = &self.sol[nx..];
        // slacks s = b - A d on the rows outside W (A d is the last residual's),
        // multipliers on the rows inside
        let violation = |r: usize| (self.ad[r] - b[r]) / b[r].abs().max(1.0);
        let worst = (self.m_eq..self.rows).filter(|&r| !w[r]).map(violation).fold(0.0, f64::max);
        let mut optimal = true;
        for r in self.m_eq..self.rows {
            if w[r] && z[r] < -tol * qscale {
                w[r] = false;
                optimal = false;
            } else if !w[r] && violation(r) > tol {
                optimal = false;
                w[r] = violation(r) >= ENTERING_SHARE * worst;
            }
        }
        Some(optimal)
    }
}

/// `res = rhs - K x` for the exact (unregularised) working-set KKT matrix,
/// and `ad = A d` over all rows.
fn exact_residual(
    p: &PatternMatrix,
    a: &PatternMatrix,
    w: &[bool],
    rhs: &[f64],
    x: &[f64],
    res: &mut [f64],
    ad: &mut [f64],
) {
    let nx = p.ncols;
    let (d, z) = x.split_at(nx);
    res.copy_from_slice(rhs);
    let (r1, r2) = res.split_at_mut(nx);
    // P is stored as its upper triangle
    for j in 0..nx {
        for k in p.colptr[j]..p.colptr[j + 1] {
            let i = p.rowval[k];
            let v = p.nzval[k];
            r1[i] -= v * d[j];
            if i != j {
                r1[j] -= v * d[i];
            }
        }
    }
    ad.iter_mut().for_each(|v| *v = 0.0);
    for j in 0..a.ncols {
        for k in a.colptr[j]..a.colptr[j + 1] {
            let r = a.rowval[k];
            ad[r] += a.nzval[k] * d[j];
            if w[r] {
                r1[j] -= a.nzval[k] * z[r];
            }
        }
    }
    for (r, (res, &in_w)) in r2.iter_mut().zip(w).enumerate() {
        *res = if in_w { *res - ad[r] } else { z[r] };
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// `min 1/2 |d|^2 - d0 - d1` under `d0 <= 0.5`, `d1 <= 2`, `d0 + d1 <= 1.2`:
    /// the optimum is `d = (0.5, 0.7)` with multipliers `z = (0.2, 0, 0.3)`.
    pub(crate) fn small_qp() -> (PatternMatrix, PatternMatrix, Vec<f64>, Vec<f64>) {
        let mut p = PatternMatrix::new(2, 2, &[(0, 0), (1, 1)]);
        p.add(0, 1.0);
        p.add(1, 1.0);
        let mut a = PatternMatrix::new(3, 2, &[(0, 0), (1, 1), (2, 0), (2, 1)]);
        for k in 0..4 {
            a.add(k, 1.0);
        }
        (p, a, vec![-1.0, -1.0], vec![0.5, 2.0, 1.2])
    }

    /// `P = [1]` and the constraint column `A = rows` of a QP in one variable.
    pub(crate) fn one_variable(rows: &[f64]) -> (PatternMatrix, PatternMatrix) {
        let mut p = PatternMatrix::new(1, 1, &[(0, 0)]);
        p.add(0, 1.0);
        let entries: Vec<(usize, usize)> = (0..rows.len()).map(|r| (r, 0)).collect();
        let mut a = PatternMatrix::new(rows.len(), 1, &entries);
        for (k, v) in rows.iter().enumerate() {
            a.add(k, *v);
        }
        (p, a)
    }

    #[test]
    fn a_wrong_working_set_is_corrected_to_the_known_optimum() {
        let (p, a, q, b) = small_qp();
        let mut act = ActiveSet::new(&p, &a, 0);
        // clarabel's view of "nothing active": multipliers below the slacks
        act.set_working(&[0.0; 3], &[1.0; 3]);
        let (d, z, s) = act.solve(&p, &a, &q, &b, 1e-9).expect("two corrections reach the optimum");
        for (x, e) in d.iter().zip([0.5, 0.7]) {
            assert!((x - e).abs() < 1e-12, "d = {d:?}");
        }
        for (x, e) in z.iter().zip([0.2, 0.0, 0.3]) {
            assert!((x - e).abs() < 1e-12, "z = {z:?}");
        }
        // slacks b - A d at d = (0.5, 0.7): 0, 2 - 0.7, 0
        for (x, e) in s.iter().zip([0.0, 1.3, 0.0]) {
            assert!((x - e).abs() < 1e-12, "s = {s:?}");
        }
        assert_eq!(act.working.as_deref(), Some(&[true, false, true][..]));
        // the right working set solves a changed right-hand side at once: d0 <= 0.4 moves the optimum to (0.4, 0.8)
        let b2 = [0.4, 2.0, 1.2];
        let (d, _, _) = act.solve(&p, &a, &q, &b2, 1e-9).expect("same working set");
        assert!((d[0] - 0.4).abs() < 1e-12 && (d[1] - 0.8).abs() < 1e-12, "d = {d:?}");
    }

    #[test]
    fn the_first_qp_starts_from_the_rows_active_at_the_iterate() {
        // b = (0.5, 2, 1.2) > 0: nothing active at d = 0, so W starts empty,
        // the unconstrained step (1, 1) violates rows 0 and 2 by 0.5 and 0.8,
        // both enter, and the second solve is the optimum (0.5, 0.7)
        let (p, a, q, b) = small_qp();
        let mut act = ActiveSet::new(&p, &a, 0);
        let (d, z, _) = act.solve(&p, &a, &q, &b, 1e-9).expect("two rounds reach the optimum");
        assert!((d[0] - 0.5).abs() < 1e-12 && (d[1] - 0.7).abs() < 1e-12, "d = {d:?}");
        assert!((z[0] - 0.2).abs() < 1e-12 && z[1] == 0.0 && (z[2] - 0.3).abs() < 1e-12, "z = {z:?}");
        assert_eq!(act.working.as_deref(), Some(&[true, false, true][..]));
        // a row with b_r < 0 (violated at the iterate) is in the first W:
        // d0 <= -0.1 alone, min 1/2 d0^2 - d0 -> d0 = -0.1 with z = 1.1
        let (p1, a1) = one_variable(&[1.0]);
        let mut act = ActiveSet::new(&p1, &a1, 0);
        assert_eq!(act.at_the_iterate(&[-0.1]), vec![true]);
        let (d, z, _) = act.solve(&p1, &a1, &[-1.0], &[-0.1], 1e-9).expect("one round");
        assert!((d[0] + 0.1).abs() < 1e-12 && (z[0] - 1.1).abs() < 1e-12, "d = {d:?}, z = {z:?}");
    }

    #[test]
    fn only_the_most_violated_rows_enter() {
        // min 1/2 d^2 - 10 d under d <= 1 and d <= 8: the unconstrained d = 10
        // violates both (by 9 and 2); both in W would ask d = 1 and d = 8 at
        // once (inconsistent), so only the worst enters, and d = 1 with
        // z = (9, 0) is the optimum at the second solve
        let (p, a) = one_variable(&[1.0, 1.0]);
        let mut act = ActiveSet::new(&p, &a, 0);
        let (d, z, s) = act.solve(&p, &a, &[-10.0], &[1.0, 8.0], 1e-9).expect("the worst row first");
        assert!((d[0] - 1.0).abs() < 1e-12, "d = {d:?}");
        assert!((z[0] - 9.0).abs() < 1e-9 && z[1] == 0.0, "z = {z:?}");
        assert!(s[0].abs() < 1e-12 && (s[1] - 7.0).abs() < 1e-12, "s = {s:?}");
        assert_eq!(act.working.as_deref(), Some(&[true, false][..]));
    }

    #[test]
    fn an_inconsistent_working_set_is_handed_back() {
        // d0 <= 0.5 and -d0 <= -0.6 both active: no solution, so no answer
        let (p, a) = one_variable(&[1.0, -1.0]);
        let mut act = ActiveSet::new(&p, &a, 0);
        act.set_working(&[1.0, 1.0], &[0.0, 0.0]);
        assert!(act.solve(&p, &a, &[0.0], &[0.5, -0.6], 1e-9).is_none());
    }
}
