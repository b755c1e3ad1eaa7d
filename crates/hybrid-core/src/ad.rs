//! Exact first and second derivatives of model functions by forward-mode
//! automatic differentiation (`num-dual`).
//!
//! A model function is written once, generic over [`Scalar`], as a
//! [`ScalarFunction`] or a [`VectorFunction`] of `(x, u)`. The helpers below
//! evaluate it on dual numbers: the gradient by two `DualVec` passes (over `x`,
//! then over `u`), the Hessian by three passes (`Dual2Vec` over `x`, `Dual2Vec`
//! over `u`, `HyperDualVec` for the mixed block), so no pass carries more
//! directions than it needs. None of them allocates.

use nalgebra::{Const, SMatrix, SVector};
use num_dual::{Derivative, Dual2Vec, DualVec, HyperDualVec};

use crate::Scalar;

/// Largest output length a [`VectorFunction`] may have (the work buffers are
/// fixed-size arrays on the stack).
pub const MAX_OUTPUTS: usize = 64;

/// A scalar function of state and control, generic over the scalar.
pub trait ScalarFunction<const NX: usize, const NU: usize> {
    /// Evaluates the function.
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S;
}

/// A vector function of state and control, generic over the scalar.
pub trait VectorFunction<const NX: usize, const NU: usize> {
    /// Number of outputs (at most [`MAX_OUTPUTS`]).
    fn len(&self) -> usize;
    /// Whether there are no outputs.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Evaluates the function into `out` (of length [`Self::len`]).
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>, out: &mut [S]);
}

/// Second derivatives of a scalar function of `(x, u)`, as its three blocks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HessianBlocks<const NX: usize, const NU: usize> {
    /// d^2/dx^2
    pub xx: SMatrix<f64, NX, NX>,
    /// d^2/dx du
    pub xu: SMatrix<f64, NX, NU>,
    /// d^2/du^2
    pub uu: SMatrix<f64, NU, NU>,
}

impl<const NX: usize, const NU: usize> Default for HessianBlocks<NX, NU> {
    fn default() -> Self {
        Self::zeros()
    }
}

impl<const NX: usize, const NU: usize> HessianBlocks<NX, NU> {
    /// All blocks zero.
    pub fn zeros() -> Self {
        Self { xx: SMatrix::zeros(), xu: SMatrix::zeros(), uu: SMatrix::zeros() }
    }

    /// `self += w * other`.
    pub fn add_scaled(&mut self, w: f64, other: &Self) {
        self.xx += other.xx * w;
        self.xu += other.xu * w;
        self.uu += other.uu * w;
    }
}

type D1<const N: usize> = DualVec<f64, Const<N>>;
type D2<const N: usize> = Dual2Vec<f64, Const<N>>;
type HD<const M: usize, const N: usize> = HyperDualVec<f64, Const<M>, Const<N>>;

fn seed1<const N: usize>(v: &SVector<f64, N>) -> SVector<D1<N>, N> {
    SVector::from_fn(|i, _| D1::<N>::from_re(v[i]).derivative(i))
}
fn seed2<const N: usize>(v: &SVector<f64, N>) -> SVector<D2<N>, N> {
    SVector::from_fn(|i, _| D2::<N>::from_re(v[i]).derivative(i))
}
fn lift<T: Scalar, const N: usize>(v: &SVector<f64, N>) -> SVector<T, N> {
    SVector::from_fn(|i, _| T::from(v[i]))
}

fn grad_of<const N: usize>(d: &D1<N>) -> SVector<f64, N> {
    d.eps.0.unwrap_or_else(SVector::zeros)
}

/// Value and gradient `(f, f_x, f_u)` of a scalar function.
pub fn gradient<F: ScalarFunction<NX, NU>, const NX: usize, const NU: usize>(
    f: &F,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (f64, SVector<f64, NX>, SVector<f64, NU>) {
    let vx = f.eval(&seed1(x), &lift::<D1<NX>, NU>(u));
    let vu = f.eval(&lift::<D1<NU>, NX>(x), &seed1(u));
    (vx.re, grad_of(&vx), grad_of(&vu))
}

/// Value, gradient and Hessian of a scalar function.
pub fn hessian<F: ScalarFunction<NX, NU>, const NX: usize, const NU: usize>(
    f: &F,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (f64, SVector<f64, NX>, SVector<f64, NU>, HessianBlocks<NX, NU>) {
    let vx = f.eval(&seed2(x), &lift::<D2<NX>, NU>(u));
    let vu = f.eval(&lift::<D2<NU>, NX>(x), &seed2(u));
    let xs: SVector<HD<NX, NU>, NX> = SVector::from_fn(|i, _| HD::<NX, NU>::from_re(x[i]).derivative1(i));
    let us: SVector<HD<NX, NU>, NU> = SVector::from_fn(|i, _| HD::<NX, NU>::from_re(u[i]).derivative2(i));
    let vxu = f.eval(&xs, &us);
    let gx = vx.v1.0.map(|r| r.transpose()).unwrap_or_else(SVector::zeros);
    let gu = vu.v1.0.map(|r| r.transpose()).unwrap_or_else(SVector::zeros);
    let h = HessianBlocks { xx: unwrap_or_zero(vx.v2), xu: unwrap_or_zero(vxu.eps1eps2), uu: unwrap_or_zero(vu.v2) };
    (vx.re, gx, gu, h)
}

fn unwrap_or_zero<const R: usize, const C: usize>(d: Derivative<f64, Const<R>, Const<C>>) -> SMatrix<f64, R, C> {
    d.0.unwrap_or_else(SMatrix::zeros)
}

/// Value and Jacobian of a vector function: `val[i]`, `jx[i * NX + j] = d val_i / d x_j`,
/// `ju[i * NU + j] = d val_i / d u_j`.
pub fn jacobian<F: VectorFunction<NX, NU>, const NX: usize, const NU: usize>(
    f: &F,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    val: &mut [f64],
    jx: &mut [f64],
    ju: &mut [f64],
) {
    let n = f.len();
    assert!(n <= MAX_OUTPUTS, "a VectorFunction has at most {MAX_OUTPUTS} outputs");
    assert!(val.len() >= n && jx.len() >= n * NX && ju.len() >= n * NU);
    let mut bx = [D1::<NX>::from_re(0.0); MAX_OUTPUTS];
    f.eval(&seed1(x), &lift::<D1<NX>, NU>(u), &mut bx[..n]);
    let mut bu = [D1::<NU>::from_re(0.0); MAX_OUTPUTS];
    f.eval(&lift::<D1<NU>, NX>(x), &seed1(u), &mut bu[..n]);
    for i in 0..n {
        val[i] = bx[i].re;
        let gx = grad_of(&bx[i]);
        let gu = grad_of(&bu[i]);
        jx[i * NX..(i + 1) * NX].copy_from_slice(gx.as_slice());
        ju[i * NU..(i + 1) * NU].copy_from_slice(gu.as_slice());
    }
}

/// Hessian of `sum_i w_i f_i(x, u)` for a vector function and weights `w`.
pub fn weighted_hessian<F: VectorFunction<NX, NU>, const NX: usize, const NU: usize>(
    f: &F,
    w: &[f64],
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> HessianBlocks<NX, NU> {
    struct Weighted<'a, F> {
        f: &'a F,
        w: &'a [f64],
    }
    impl<F: VectorFunction<NX, NU>, const NX: usize, const NU: usize> ScalarFunction<NX, NU> for Weighted<'_, F> {
        fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
            let n = self.f.len();
            let mut buf = [S::zero(); MAX_OUTPUTS];
            self.f.eval(x, u, &mut buf[..n]);
            let mut s = S::zero();
            for i in 0..n {
                s += buf[i] * self.w[i];
            }
            s
        }
    }
    assert!(w.len() >= f.len());
    hessian(&Weighted { f, w }, x, u).3
}

/// Gradient and Hessian with respect to `x` only (one `Dual2Vec` pass), for
/// functions of the state alone (write them with `NU = 0`).
pub fn hessian_x<F: ScalarFunction<NX, NU>, const NX: usize, const NU: usize>(
    f: &F,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> (f64, SVector<f64, NX>, SMatrix<f64, NX, NX>) {
    let v = f.eval(&seed2(x), &lift::<D2<NX>, NU>(u));
    let g = v.v1.0.map(|r| r.transpose()).unwrap_or_else(SVector::zeros);
    (v.re, g, unwrap_or_zero(v.v2))
}

/// Value and Jacobian with respect to `x` only (one `DualVec` pass):
/// `jx[i * NX + j] = d val_i / d x_j`.
pub fn jacobian_x<F: VectorFunction<NX, NU>, const NX: usize, const NU: usize>(
    f: &F,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    val: &mut [f64],
    jx: &mut [f64],
) {
    let n = f.len();
    assert!(n <= MAX_OUTPUTS, "a VectorFunction has at most {MAX_OUTPUTS} outputs");
    let mut bx = [D1::<NX>::from_re(0.0); MAX_OUTPUTS];
    f.eval(&seed1(x), &lift::<D1<NX>, NU>(u), &mut bx[..n]);
    for i in 0..n {
        val[i] = bx[i].re;
        jx[i * NX..(i + 1) * NX].copy_from_slice(grad_of(&bx[i]).as_slice());
    }
}

/// Hessian with respect to `x` of `sum_i w_i f_i`.
pub fn weighted_hessian_x<F: VectorFunction<NX, NU>, const NX: usize, const NU: usize>(
    f: &F,
    w: &[f64],
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
) -> SMatrix<f64, NX, NX> {
    struct Weighted<'a, F> {
        f: &'a F,
        w: &'a [f64],
    }
    impl<F: VectorFunction<NX, NU>, const NX: usize, const NU: usize> ScalarFunction<NX, NU> for Weighted<'_, F> {
        fn eval<S: Scalar>(&self, x: &SVector<S, NX>, u: &SVector<S, NU>) -> S {
            let n = self.f.len();
            let mut buf = [S::zero(); MAX_OUTPUTS];
            self.f.eval(x, u, &mut buf[..n]);
            let mut s = S::zero();
            for i in 0..n {
                s += buf[i] * self.w[i];
            }
            s
        }
    }
    hessian_x(&Weighted { f, w }, x, u).2
}
