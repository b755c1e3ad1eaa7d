//! Fixed-pattern sparse matrices: the pattern (CSC) is built once from the
//! problem's structure, with a map from every structural entry to its slot,
//! so each iteration only rewrites values (the symbolic work is done once).

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LdltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// A CSC matrix of fixed pattern with a slot map for its structural entries.
#[derive(Debug, Clone)]
pub struct PatternMatrix {
    /// Rows.
    pub nrows: usize,
    /// Columns.
    pub ncols: usize,
    /// Column pointers.
    pub colptr: Vec<usize>,
    /// Row indices (sorted within each column).
    pub rowval: Vec<usize>,
    /// Values.
    pub nzval: Vec<f64>,
    /// For each entry given to [`PatternMatrix::new`], its slot in `nzval`.
    pub slots: Vec<usize>,
}

impl PatternMatrix {
    /// Builds the pattern of the given `(row, col)` entries (duplicates share a slot).
    pub fn new(nrows: usize, ncols: usize, entries: &[(usize, usize)]) -> Self {
        // the entries by column (a counting sort), then by row within each column
        let mut start = vec![0usize; ncols + 1];
        for &(r, c) in entries {
            assert!(r < nrows && c < ncols, "entry ({r}, {c}) outside a {nrows}x{ncols} matrix");
            start[c + 1] += 1;
        }
        for c in 0..ncols {
            start[c + 1] += start[c];
        }
        let mut order = vec![0usize; entries.len()];
        let mut next = start.clone();
        for (k, &(_, c)) in entries.iter().enumerate() {
            order[next[c]] = k;
            next[c] += 1;
        }
        for c in 0..ncols {
            order[start[c]..start[c + 1]].sort_unstable_by_key(|&k| entries[k].0);
        }
        let mut colptr = vec![0usize; ncols + 1];
        let mut rowval = Vec::with_capacity(entries.len());
        let mut slots = vec![0usize; entries.len()];
        let mut last: Option<(usize, usize)> = None;
        for &k in &order {
            let (r, c) = entries[k];
            if last != Some((r, c)) {
                rowval.push(r);
                colptr[c + 1] += 1;
                last = Some((r, c));
            }
            slots[k] = rowval.len() - 1;
        }
        for c in 0..ncols {
            colptr[c + 1] += colptr[c];
        }
        let nnz = rowval.len();
        Self { nrows, ncols, colptr, rowval, nzval: vec![0.0; nnz], slots }
    }

    /// Sets all values to zero.
    pub fn clear(&mut self) {
        self.nzval.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Adds `v` to the value of structural entry `k`.
    pub fn add(&mut self, k: usize, v: f64) {
        self.nzval[self.slots[k]] += v;
    }

    /// `y += A x`
    pub fn mul_add(&self, x: &[f64], y: &mut [f64]) {
        for c in 0..self.ncols {
            let xc = x[c];
            if xc != 0.0 {
                for k in self.colptr[c]..self.colptr[c + 1] {
                    y[self.rowval[k]] += self.nzval[k] * xc;
                }
            }
        }
    }

    /// `y += A^T x`
    pub fn tr_mul_add(&self, x: &[f64], y: &mut [f64]) {
        for c in 0..self.ncols {
            let mut s = 0.0;
            for k in self.colptr[c]..self.colptr[c + 1] {
                s += self.nzval[k] * x[self.rowval[k]];
            }
            y[c] += s;
        }
    }

    /// A faer view of the matrix.
    pub fn as_faer(&self) -> SparseColMatRef<'_, usize, f64> {
        let sym = SymbolicSparseColMatRef::new_checked(self.nrows, self.ncols, &self.colptr, None, &self.rowval);
        SparseColMatRef::new(sym, &self.nzval)
    }

    /// The matrix as clarabel's CSC type (a copy).
    pub fn to_clarabel(&self) -> clarabel::algebra::CscMatrix<f64> {
        clarabel::algebra::CscMatrix::new(
            self.nrows,
            self.ncols,
            self.colptr.clone(),
            self.rowval.clone(),
            self.nzval.clone(),
        )
    }
}

/// A symmetric matrix of fixed pattern (its upper triangle), stored in the
/// order of its fill-reducing (AMD) permutation, and its sparse Cholesky
/// factorisations (`LL^T` or `LDL^T`). faer's factorisation of a matrix in
/// its own order permutes the matrix anew at every call; here the
/// permutation is applied to the pattern once and each factorisation only
/// scatters the values. The permuted matrix is laid out entry for entry as
/// faer lays it out (each column in the order its entries are met column
/// by column in the original, unsorted), so the factors and solutions are
/// bit for bit those of faer's factorisation of the unpermuted matrix.
pub(crate) struct PermutedSymmetric {
    /// New index -> index of the original matrix.
    fwd: Vec<usize>,
    /// The permuted upper triangle (CSC, rows unsorted within a column).
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    nzval: Vec<f64>,
    /// The slot in `nzval` of every entry of the original pattern.
    slot: Vec<usize>,
    /// Its symbolic factorisation (identity ordering).
    symbolic: SymbolicCholesky<usize>,
    l_values: Vec<f64>,
    work: MemBuffer,
    x: Vec<f64>,
}

impl PermutedSymmetric {
    /// The ordering and symbolic factorisation of the pattern of `upper`
    /// (its upper triangle); `None` if faer cannot analyse it.
    pub(crate) fn new(upper: &PatternMatrix) -> Option<Self> {
        let n = upper.ncols;
        let params = CholeskySymbolicParams::default();
        let amd = factorize_symbolic_cholesky(upper.as_faer().symbolic(), Side::Upper, SymmetricOrdering::Amd, params)
            .ok()?;
        let (fwd, inv): (Vec<usize>, Vec<usize>) = match amd.perm() {
            Some(p) => (p.arrays().0.to_vec(), p.arrays().1.to_vec()),
            None => ((0..n).collect(), (0..n).collect()),
        };
        let target = |k: usize, j: usize| {
            let (a, b) = (inv[upper.rowval[k]], inv[j]);
            (a.min(b), a.max(b))
        };
        let mut colptr = vec![0usize; n + 1];
        for j in 0..n {
            for k in upper.colptr[j]..upper.colptr[j + 1] {
                colptr[target(k, j).1 + 1] += 1;
            }
        }
        for c in 0..n {
            colptr[c + 1] += colptr[c];
        }
        let nnz = colptr[n];
        let (mut next, mut rowval, mut slot) = (colptr.clone(), vec![0usize; nnz], vec![0usize; nnz]);
        for j in 0..n {
            for k in upper.colptr[j]..upper.colptr[j + 1] {
                let (row, col) = target(k, j);
                rowval[next[col]] = row;
                slot[k] = next[col];
                next[col] += 1;
            }
        }
        let pattern = SymbolicSparseColMatRef::new_unsorted_checked(n, n, &colptr, None, &rowval);
        let symbolic = factorize_symbolic_cholesky(pattern, Side::Upper, SymmetricOrdering::Identity, params).ok()?;
        let req = StackReq::any_of(&[
            symbolic.factorize_numeric_ldlt_scratch::<f64>(Par::Seq, Default::default()),
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
        ]);
        Some(Self {
            fwd,
            colptr,
            rowval,
            nzval: vec![0.0; nnz],
            slot,
            l_values: vec![0.0; symbolic.len_val()],
            symbolic,
            work: MemBuffer::new(req),
            x: vec![0.0; n],
        })
    }

    /// Takes the values of the original matrix (`nzval` of its pattern).
    pub(crate) fn set_values(&mut self, values: &[f64]) {
        for (k, &v) in values.iter().enumerate() {
            self.nzval[self.slot[k]] = v;
        }
    }

    /// Whether the matrix is positive definite (its `LL^T` factorisation succeeds).
    pub(crate) fn is_positive_definite(&mut self) -> bool {
        let a = unsorted_csc(&self.colptr, &self.rowval, &self.nzval);
        self.symbolic
            .factorize_numeric_llt(
                &mut self.l_values,
                a,
                Side::Upper,
                LltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.work),
                Default::default(),
            )
            .is_ok()
    }

    /// Its `LDL^T` factorisation; false if faer reports a failure.
    pub(crate) fn factorize_ldlt(&mut self) -> bool {
        let a = unsorted_csc(&self.colptr, &self.rowval, &self.nzval);
        self.symbolic
            .factorize_numeric_ldlt(
                &mut self.l_values,
                a,
                Side::Upper,
                LdltRegularization::default(),
                Par::Seq,
                MemStack::new(&mut self.work),
                Default::default(),
            )
            .is_ok()
    }

    /// Solves with the last `LDL^T` factorisation, in place.
    pub(crate) fn solve_ldlt(&mut self, rhs: &mut [f64]) {
        for (x, &f) in self.x.iter_mut().zip(&self.fwd) {
            *x = rhs[f];
        }
        let n = self.x.len();
        LdltRef::new(&self.symbolic, &self.l_values).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut self.x, n, 1),
            Par::Seq,
            MemStack::new(&mut self.work),
        );
        for (x, &f) in self.x.iter().zip(&self.fwd) {
            rhs[f] = *x;
        }
    }
}

/// A faer view of a square CSC matrix whose rows may be unsorted within a column.
fn unsorted_csc<'a>(colptr: &'a [usize], rowval: &'a [usize], nzval: &'a [f64]) -> SparseColMatRef<'a, usize, f64> {
    let n = colptr.len() - 1;
    SparseColMatRef::new(SymbolicSparseColMatRef::new_unsorted_checked(n, n, colptr, None, rowval), nzval)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn duplicates_are_summed_and_products_agree() {
        let mut m = PatternMatrix::new(3, 2, &[(0, 0), (2, 1), (0, 0), (1, 0)]);
        assert_eq!(m.nzval.len(), 3);
        for (k, v) in [1.0, 2.0, 3.0, 4.0].iter().enumerate() {
            m.add(k, *v);
        }
        let mut y = vec![0.0; 3];
        m.mul_add(&[1.0, 10.0], &mut y);
        assert_eq!(y, vec![4.0, 4.0, 20.0]);
        let mut z = vec![0.0; 2];
        m.tr_mul_add(&[1.0, 1.0, 1.0], &mut z);
        assert_eq!(z, vec![8.0, 2.0]);
        let f = m.as_faer();
        assert_eq!(f.compute_nnz(), 3);
    }

    /// The 3x3 matrix [[4, 2, 0], [2, 5, 1], [0, 1, 3]] (det 46) and the
    /// indefinite [[1, 2], [2, 1]] by their upper triangles.
    #[test]
    fn the_permuted_factorisation_solves_and_tells_definite_from_indefinite() {
        let mut m = PatternMatrix::new(3, 3, &[(0, 0), (0, 1), (1, 1), (1, 2), (2, 2)]);
        for (k, v) in [4.0, 2.0, 5.0, 1.0, 3.0].iter().enumerate() {
            m.add(k, *v);
        }
        let mut f = PermutedSymmetric::new(&m).expect("analysable");
        f.set_values(&m.nzval);
        assert!(f.is_positive_definite());
        assert!(f.factorize_ldlt());
        // M (1, 1, 1) = (6, 8, 4)
        let mut x = vec![6.0, 8.0, 4.0];
        f.solve_ldlt(&mut x);
        for v in &x {
            assert!((v - 1.0).abs() < 1e-14, "x = {x:?}");
        }
        let mut s = PatternMatrix::new(2, 2, &[(0, 0), (0, 1), (1, 1)]);
        for (k, v) in [1.0, 2.0, 1.0].iter().enumerate() {
            s.add(k, *v);
        }
        let mut g = PermutedSymmetric::new(&s).expect("analysable");
        g.set_values(&s.nzval);
        assert!(!g.is_positive_definite(), "eigenvalues 3 and -1");
        // LDL^T of an indefinite matrix: (1, 2; 2, 1) x = (3, 3) has x = (1, 1)
        assert!(g.factorize_ldlt());
        let mut x = vec![3.0, 3.0];
        g.solve_ldlt(&mut x);
        assert!((x[0] - 1.0).abs() < 1e-14 && (x[1] - 1.0).abs() < 1e-14, "x = {x:?}");
    }
}
