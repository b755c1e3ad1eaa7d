//! Small dense symmetric solvers (LDL^T) that work for every [`Scalar`],
//! including nested duals that do not implement nalgebra's `RealField`: the
//! models' mass matrices and impact systems are solved with them once, for
//! values and exact derivatives alike.

use crate::Scalar;

/// A small symmetric matrix was not positive definite (a pivot of its
/// LDL^T factorisation was not positive).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NotPositiveDefinite {
    /// Index of the first non-positive pivot.
    pub pivot: usize,
}

/// Solves `A x = b` in place for a small symmetric positive definite `A`
/// (only the lower triangle is read; `A` is overwritten by its LDL^T factors
/// and `b` by the solution). Works for every [`Scalar`], including nested
/// duals that do not implement nalgebra's `RealField`.
pub fn spd_solve<S: Scalar, const N: usize>(a: &mut [[S; N]; N], b: &mut [S; N]) -> Result<(), NotPositiveDefinite> {
    let inv = factor(a)?;
    forward_substitution(a, b);
    for i in 0..N {
        b[i] *= inv[i];
    }
    back_substitution(a, b);
    Ok(())
}

/// In-place LDL^T factorisation of the lower triangle of `a`: afterwards
/// `a[i][i]` holds `D_i` and `a[i][j]` (`j < i`) holds `L_ij`.
pub fn ldl_factor<S: Scalar, const N: usize>(a: &mut [[S; N]; N]) -> Result<(), NotPositiveDefinite> {
    factor(a).map(|_| ())
}

/// [`ldl_factor`], returning the pivots' reciprocals `1 / D_i` as well.
fn factor<S: Scalar, const N: usize>(a: &mut [[S; N]; N]) -> Result<[S; N], NotPositiveDefinite> {
    let mut inverses = [S::zero(); N];
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            d -= a[j][k] * a[j][k] * a[k][k];
        }
        if !(d.re() > 0.0) {
            return Err(NotPositiveDefinite { pivot: j });
        }
        a[j][j] = d;
        let inv = d.recip();
        inverses[j] = inv;
        for i in (j + 1)..N {
            let mut s = a[i][j];
            for k in 0..j {
                s -= a[i][k] * a[j][k] * a[k][k];
            }
            a[i][j] = s * inv;
        }
    }
    Ok(inverses)
}

fn forward_substitution<S: Scalar, const N: usize>(f: &[[S; N]; N], b: &mut [S; N]) {
    for i in 0..N {
        let mut s = b[i];
        for k in 0..i {
            s -= f[i][k] * b[k];
        }
        b[i] = s;
    }
}

fn back_substitution<S: Scalar, const N: usize>(f: &[[S; N]; N], b: &mut [S; N]) {
    for i in (0..N).rev() {
        let mut s = b[i];
        for k in (i + 1)..N {
            s -= f[k][i] * b[k];
        }
        b[i] = s;
    }
}

/// Solves with factors produced by [`ldl_factor`].
pub fn ldl_solve<S: Scalar, const N: usize>(f: &[[S; N]; N], b: &mut [S; N]) {
    forward_substitution(f, b);
    for i in 0..N {
        b[i] /= f[i][i];
    }
    back_substitution(f, b);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spd_solve_matches_known_solution() {
        let mut a: [[f64; 3]; 3] = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let x = [1.0, -2.0, 0.5];
        let mut b = [0.0; 3];
        for i in 0..3 {
            for j in 0..3 {
                b[i] += a[i][j] * x[j];
            }
        }
        spd_solve(&mut a, &mut b).unwrap();
        for i in 0..3 {
            assert!((b[i] - x[i]).abs() < 1e-14);
        }
    }

    #[test]
    fn indefinite_matrix_is_refused() {
        let mut a = [[1.0, 2.0], [2.0, 1.0]];
        let mut b = [1.0, 1.0];
        assert_eq!(spd_solve(&mut a, &mut b), Err(NotPositiveDefinite { pivot: 1 }));
    }
}
