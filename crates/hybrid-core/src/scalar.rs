//! The scalar abstraction: `f64` and every dual number of `num-dual`.

use num_dual::DualNum;

/// A real scalar: `f64` or a (hyper-)dual number over `f64`.
///
/// Model code (flow, guard, reset, costs) is written once over `S: Scalar`;
/// `f64` runs simulations, dual numbers give exact derivatives. Constants made
/// with `S::from(c)` carry no derivative; write `s * 2.0`, not `2.0 * s`.
pub trait Scalar: DualNum<Primitive = f64> + Copy + Send + Sync {}

impl<T> Scalar for T where T: DualNum<Primitive = f64> + Copy + Send + Sync {}
