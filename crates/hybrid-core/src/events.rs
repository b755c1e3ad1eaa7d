//! Exact derivatives of the functions that act at an event: the guard, the
//! reset map `H`, the impact cost `phi`, and the node and impact constraints.
//! They are evaluated once per trajectory, so they use automatic
//! differentiation of the generic model directly.

use nalgebra::{SMatrix, SVector};

use crate::Scalar;
use crate::ad::{self, MAX_OUTPUTS, ScalarFunction, VectorFunction};
use crate::system::{HybridSystem, OptimalControlProblem};

type Empty = SVector<f64, 0>;

fn none() -> Empty {
    SVector::zeros()
}

macro_rules! state_scalar_fn {
    ($name:ident, $method:ident, $bound:ident) => {
        struct $name<'a, Sys, const NU: usize>(&'a Sys);
        impl<Sys: $bound<NX, NU>, const NX: usize, const NU: usize> ScalarFunction<NX, 0> for $name<'_, Sys, NU> {
            fn eval<S: Scalar>(&self, x: &SVector<S, NX>, _u: &SVector<S, 0>) -> S {
                self.0.$method(x)
            }
        }
    };
}

state_scalar_fn!(GuardFn, guard, HybridSystem);
state_scalar_fn!(ImpactCostFn, impact_cost, OptimalControlProblem);

struct ResetFn<'a, Sys, const NU: usize>(&'a Sys);
impl<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, 0> for ResetFn<'_, Sys, NU> {
    fn len(&self) -> usize {
        NX
    }
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, _u: &SVector<S, 0>, out: &mut [S]) {
        out.copy_from_slice(self.0.reset(x).as_slice());
    }
}

struct NodeFn<'a, Sys, const NU: usize>(&'a Sys);
impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, 0>
    for NodeFn<'_, Sys, NU>
{
    fn len(&self) -> usize {
        self.0.num_node_constraints()
    }
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, _u: &SVector<S, 0>, out: &mut [S]) {
        self.0.node_constraints(x, out);
    }
}

struct ImpactFn<'a, Sys, const NU: usize>(&'a Sys);
impl<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize> VectorFunction<NX, 0>
    for ImpactFn<'_, Sys, NU>
{
    fn len(&self) -> usize {
        self.0.num_impact_constraints()
    }
    fn eval<S: Scalar>(&self, x: &SVector<S, NX>, _u: &SVector<S, 0>, out: &mut [S]) {
        self.0.impact_constraints(x, out);
    }
}

/// Guard value, gradient and Hessian.
pub fn guard_derivatives<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
) -> (f64, SVector<f64, NX>, SMatrix<f64, NX, NX>) {
    ad::hessian_x(&GuardFn::<Sys, NU>(sys), x, &none())
}

/// Impact cost value, gradient and Hessian.
pub fn impact_cost_derivatives<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
) -> (f64, SVector<f64, NX>, SMatrix<f64, NX, NX>) {
    ad::hessian_x(&ImpactCostFn::<Sys, NU>(sys), x, &none())
}

/// `H(x)` and its Jacobian `H_x` (used by eqs. 25-26).
pub fn reset_jacobian<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
) -> (SVector<f64, NX>, SMatrix<f64, NX, NX>) {
    let mut val = [0.0; MAX_OUTPUTS];
    let mut jx = [0.0; MAX_OUTPUTS * MAX_OUTPUTS];
    assert!(NX <= MAX_OUTPUTS);
    ad::jacobian_x(&ResetFn::<Sys, NU>(sys), x, &none(), &mut val, &mut jx);
    (SVector::from_fn(|i, _| val[i]), SMatrix::from_fn(|i, j| jx[i * NX + j]))
}

/// Contracted second derivative `sum_i mu_i d^2 H_i / dx^2` of the reset map.
pub fn reset_hessian<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
    mu: &SVector<f64, NX>,
) -> SMatrix<f64, NX, NX> {
    ad::weighted_hessian_x(&ResetFn::<Sys, NU>(sys), mu.as_slice(), x, &none())
}

/// Every second derivative `d^2 H_i / dx^2` of the reset map.
pub fn reset_second_derivatives<Sys: HybridSystem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
) -> [SMatrix<f64, NX, NX>; NX] {
    std::array::from_fn(|i| {
        let mut e = SVector::<f64, NX>::zeros();
        e[i] = 1.0;
        reset_hessian(sys, x, &e)
    })
}

/// Node constraints `s(x)` and their Jacobian (`jx[i * NX + j]`).
pub fn node_constraints_jacobian<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
    val: &mut [f64],
    jx: &mut [f64],
) {
    ad::jacobian_x(&NodeFn::<Sys, NU>(sys), x, &none(), val, jx);
}

/// Hessian of `w . s(x)` for the node constraints.
pub fn node_constraints_hessian<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
    w: &[f64],
) -> SMatrix<f64, NX, NX> {
    ad::weighted_hessian_x(&NodeFn::<Sys, NU>(sys), w, x, &none())
}

/// Impact constraints `e(x)` and their Jacobian (`jx[i * NX + j]`).
pub fn impact_constraints_jacobian<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
    val: &mut [f64],
    jx: &mut [f64],
) {
    ad::jacobian_x(&ImpactFn::<Sys, NU>(sys), x, &none(), val, jx);
}

/// Hessian of `w . e(x)` for the impact constraints.
pub fn impact_constraints_hessian<Sys: OptimalControlProblem<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
    w: &[f64],
) -> SMatrix<f64, NX, NX> {
    ad::weighted_hessian_x(&ImpactFn::<Sys, NU>(sys), w, x, &none())
}
