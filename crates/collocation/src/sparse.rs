//! Fixed-pattern sparse matrices: the pattern (CSC) is built once from the
//! problem's structure, with a map from every structural entry to its slot,
//! so each iteration only rewrites values (the symbolic work is done once).

use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};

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
        let mut order: Vec<usize> = (0..entries.len()).collect();
        order.sort_unstable_by_key(|&k| (entries[k].1, entries[k].0));
        let mut colptr = vec![0usize; ncols + 1];
        let mut rowval = Vec::with_capacity(entries.len());
        let mut slots = vec![0usize; entries.len()];
        let mut last: Option<(usize, usize)> = None;
        for &k in &order {
            let (r, c) = entries[k];
            assert!(r < nrows && c < ncols, "entry ({r}, {c}) outside a {nrows}x{ncols} matrix");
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
}
