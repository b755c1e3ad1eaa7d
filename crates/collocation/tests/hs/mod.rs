//! 66 problems of Hock and Schittkowski ("Test Examples for Nonlinear
//! Programming Codes", 1981), written once over a generic scalar so that
//! num-dual gives their exact derivatives, with their standard starts and
//! published optima; shared by the collection's test and the
//! `hs_server` example that serves them to other solvers.

use collocation::{Evaluation, HessianElement, NlpProblem};
use hybrid_core::Scalar;
use hybrid_core::num_dual;
use nalgebra::{DVector, SVector};

/// One problem of the collection: `min f(x)` subject to `c_E(x) = 0`,
/// `c_I(x) <= 0` and `lo <= x <= hi`, written once over the scalar.
pub trait Hs<const N: usize> {
    const M_E: usize;
    const M_I: usize;
    fn lo() -> [f64; N];
    fn hi() -> [f64; N];
    fn x0() -> [f64; N];
    fn f_star() -> f64;
    fn f<S: Scalar>(x: &[S; N]) -> S;
    /// The equalities, then the inequalities as `<= 0`.
    fn c<S: Scalar>(x: &[S; N]) -> Vec<S>;
}

/// Hock and Schittkowski's problem, their `g(x) >= 0` written as `-g(x) <= 0`.
macro_rules! hs {
    ($name:ident, $n:literal, $me:literal, $mi:literal, [$($lo:expr),*], [$($hi:expr),*], [$($x0:expr),*], $fs:expr,
     |$x:ident| $f:expr, |$xc:ident| $c:expr) => {
        pub struct $name;
        impl Hs<$n> for $name {
            const M_E: usize = $me;
            const M_I: usize = $mi;
            fn lo() -> [f64; $n] { [$($lo),*] }
            fn hi() -> [f64; $n] { [$($hi),*] }
            fn x0() -> [f64; $n] { [$($x0),*] }
            fn f_star() -> f64 { $fs }
            #[allow(unused_variables)]
            fn f<S: Scalar>($x: &[S; $n]) -> S { $f }
            #[allow(unused_variables)]
            fn c<S: Scalar>($xc: &[S; $n]) -> Vec<S> { $c }
        }
    };
}

/// A problem of the collection as the solver's [`NlpProblem`], in the
/// variables `w = scale x` with the objective `weight f` (both 1: the
/// problem as published).
pub struct Nlp<P, const N: usize> {
    scale: f64,
    weight: f64,
    problem: std::marker::PhantomData<P>,
}

impl<P: Hs<N>, const N: usize> Nlp<P, N> {
    pub fn new(Copy { scale, weight }: Copy) -> Self {
        Self { scale, weight, problem: std::marker::PhantomData }
    }
    fn f<S: Scalar>(&self, x: &[S; N]) -> S {
        P::f(x) * self.weight
    }
    fn unscaled<S: Scalar>(&self, w: &SVector<S, N>) -> [S; N] {
        std::array::from_fn(|i| w[i] / self.scale)
    }
    pub fn m(&self) -> usize {
        P::M_E + P::M_I
    }
    /// f, grad f, c and the dense Jacobian (row-major) at `w`.
    pub fn derivatives(&self, w: &[f64]) -> (f64, Vec<f64>, Vec<f64>, Vec<f64>) {
        let w = SVector::<f64, N>::from_column_slice(w);
        let (f, g) = num_dual::gradient(|v| self.f(&self.unscaled(&v)), &w);
        if self.m() == 0 {
            return (f, g.as_slice().to_vec(), Vec::new(), Vec::new());
        }
        let (c, j) = num_dual::jacobian(|v| DVector::from_vec(P::c(&self.unscaled(&v))), &w);
        let jac = (0..self.m()).flat_map(|r| (0..N).map(move |k| (r, k))).map(|(r, k)| j[(r, k)]).collect();
        (f, g.as_slice().to_vec(), c.as_slice().to_vec(), jac)
    }
}

impl<P: Hs<N>, const N: usize> NlpProblem for Nlp<P, N> {
    fn num_variables(&self) -> usize {
        N
    }
    fn num_equalities(&self) -> usize {
        P::M_E
    }
    fn num_inequalities(&self) -> usize {
        P::M_I
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (P::lo().iter().map(|v| v * self.scale).collect(), P::hi().iter().map(|v| v * self.scale).collect())
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        (0..self.m()).flat_map(|r| (0..N).map(move |k| (r, k))).collect()
    }
    fn hessian_structure(&self) -> Vec<Vec<usize>> {
        vec![(0..N).collect()]
    }
    fn evaluate(&mut self, w: &[f64], out: &mut Evaluation) {
        let (f, g, c, j) = self.derivatives(w);
        out.objective = f;
        out.gradient.copy_from_slice(&g);
        out.constraints.copy_from_slice(&c);
        out.jacobian.copy_from_slice(&j);
    }
    fn hessian(&mut self, w: &[f64], sigma: f64, y: &[f64], el: &mut [HessianElement]) {
        let w = SVector::<f64, N>::from_column_slice(w);
        let (_, _, h) = num_dual::hessian(
            |v| {
                let x = self.unscaled(&v);
                let mut l = self.f(&x) * sigma;
                for (ci, yi) in P::c(&x).into_iter().zip(y) {
                    l += ci * *yi;
                }
                l
            },
            &w,
        );
        el[0].values.copy_from_slice(h.transpose().as_slice());
    }
}

/// Rosenbrock's function, the objective of HS1, 2, 15-17 and 20.
pub fn rosenbrock<S: Scalar>(x1: S, x2: S) -> S {
    (x2 - x1 * x1).powi(2) * 100.0 + (-x1 + 1.0).powi(2)
}

/// A copy of a problem: variables multiplied by `scale`, objective by `weight`.
#[derive(Clone, Copy)]
pub struct Copy {
    pub scale: f64,
    pub weight: f64,
}

pub const PUBLISHED: Copy = Copy { scale: 1.0, weight: 1.0 };

hs!(
    Hs001,
    2,
    0,
    0,
    [f64::NEG_INFINITY, -1.5],
    [f64::INFINITY, f64::INFINITY],
    [-2.0, 1.0],
    0.0,
    |x| rosenbrock(x[0], x[1]),
    |x| vec![]
);
hs!(
    Hs002,
    2,
    0,
    0,
    [f64::NEG_INFINITY, 1.5],
    [f64::INFINITY, f64::INFINITY],
    [-2.0, 1.0],
    0.0504261879,
    |x| rosenbrock(x[0], x[1]),
    |x| vec![]
);
hs!(
    Hs003,
    2,
    0,
    0,
    [f64::NEG_INFINITY, 0.0],
    [f64::INFINITY, f64::INFINITY],
    [10.0, 1.0],
    0.0,
    |x| x[1] + (x[1] - x[0]).powi(2) * 1e-5,
    |x| vec![]
);
hs!(
    Hs004,
    2,
    0,
    0,
    [1.0, 0.0],
    [f64::INFINITY, f64::INFINITY],
    [1.125, 0.125],
    8.0 / 3.0,
    |x| (x[0] + 1.0).powi(3) / 3.0 + x[1],
    |x| vec![]
);
hs!(
    Hs005,
    2,
    0,
    0,
    [-1.5, -3.0],
    [4.0, 3.0],
    [0.0, 0.0],
    -0.5 * 3f64.sqrt() - std::f64::consts::PI / 3.0,
    |x| (x[0] + x[1]).sin() + (x[0] - x[1]).powi(2) - x[0] * 1.5 + x[1] * 2.5 + 1.0,
    |x| vec![]
);
hs!(
    Hs006,
    2,
    1,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [-1.2, 1.0],
    0.0,
    |x| (-x[0] + 1.0).powi(2),
    |x| vec![(x[1] - x[0] * x[0]) * 10.0]
);
hs!(
    Hs007,
    2,
    1,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [2.0, 2.0],
    -(3f64.sqrt()),
    |x| (x[0] * x[0] + 1.0).ln() - x[1],
    |x| vec![(x[0] * x[0] + 1.0).powi(2) + x[1] * x[1] - 4.0]
);
hs!(
    Hs008,
    2,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [2.0, 1.0],
    -1.0,
    |x| S::from(-1.0) + x[0] * 0.0,
    |x| vec![x[0] * x[0] + x[1] * x[1] - 25.0, x[0] * x[1] - 9.0]
);
hs!(
    Hs009,
    2,
    1,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [0.0, 0.0],
    -0.5,
    |x| (x[0] * (std::f64::consts::PI / 12.0)).sin() * (x[1] * (std::f64::consts::PI / 16.0)).cos(),
    |x| vec![x[0] * 4.0 - x[1] * 3.0]
);
hs!(
    Hs010,
    2,
    0,
    1,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [-10.0, 10.0],
    -1.0,
    |x| x[0] - x[1],
    |x| vec![-(x[0] * x[0] * (-3.0) + x[0] * x[1] * 2.0 - x[1] * x[1] + 1.0)]
);
hs!(
    Hs011,
    2,
    0,
    1,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [4.9, 0.1],
    -8.498464223,
    |x| (x[0] - 5.0).powi(2) + x[1] * x[1] - 25.0,
    |x| vec![-(-(x[0] * x[0]) + x[1])]
);
hs!(
    Hs012,
    2,
    0,
    1,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [0.0, 0.0],
    -30.0,
    |x| x[0] * x[0] * 0.5 + x[1] * x[1] - x[0] * x[1] - x[0] * 7.0 - x[1] * 7.0,
    |x| vec![-(-(x[0] * x[0] * 4.0) - x[1] * x[1] + 25.0)]
);
hs!(
    Hs014,
    2,
    1,
    1,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [2.0, 2.0],
    9.0 - 2.875 * 7f64.sqrt(),
    |x| (x[0] - 2.0).powi(2) + (x[1] - 1.0).powi(2),
    |x| vec![x[0] - x[1] * 2.0 + 1.0, -(-(x[0] * x[0]) / 4.0 - x[1] * x[1] + 1.0)]
);
hs!(
    Hs015,
    2,
    0,
    2,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [0.5, f64::INFINITY],
    [-2.0, 1.0],
    306.5,
    |x| rosenbrock(x[0], x[1]),
    |x| vec![-(x[0] * x[1] - 1.0), -(x[0] + x[1] * x[1])]
);
hs!(Hs016, 2, 0, 2, [-2.0, f64::NEG_INFINITY], [0.5, 1.0], [-2.0, 1.0], 0.25, |x| rosenbrock(x[0], x[1]), |x| vec![
    -(x[0] + x[1] * x[1]),
    -(x[0] * x[0] + x[1])
]);
hs!(Hs017, 2, 0, 2, [-2.0, f64::NEG_INFINITY], [0.5, 1.0], [-2.0, 1.0], 1.0, |x| rosenbrock(x[0], x[1]), |x| vec![
    -(x[1] * x[1] - x[0]),
    -(x[0] * x[0] - x[1])
]);
hs!(Hs018, 2, 0, 2, [2.0, 0.0], [50.0, 50.0], [2.0, 2.0], 5.0, |x| x[0] * x[0] * 0.01 + x[1] * x[1], |x| vec![
    -(x[0] * x[1] - 25.0),
    -(x[0] * x[0] + x[1] * x[1] - 25.0)
]);
hs!(
    Hs019,
    2,
    0,
    2,
    [13.0, 0.0],
    [100.0, 100.0],
    [20.1, 5.84],
    -6961.81381,
    |x| (x[0] - 10.0).powi(3) + (x[1] - 20.0).powi(3),
    |x| vec![
        -((x[0] - 5.0).powi(2) + (x[1] - 5.0).powi(2) - 100.0),
        -(-(x[1] - 5.0).powi(2) - (x[0] - 6.0).powi(2) + 82.81)
    ]
);
hs!(
    Hs020,
    2,
    0,
    3,
    [-0.5, f64::NEG_INFINITY],
    [0.5, f64::INFINITY],
    [-2.0, 1.0],
    81.5 - 25.0 * 3f64.sqrt(),
    |x| rosenbrock(x[0], x[1]),
    |x| vec![-(x[0] + x[1] * x[1]), -(x[0] * x[0] + x[1]), -(x[0] * x[0] + x[1] * x[1] - 1.0)]
);
hs!(
    Hs021,
    2,
    0,
    1,
    [2.0, -50.0],
    [50.0, 50.0],
    [-1.0, -1.0],
    -99.96,
    |x| x[0] * x[0] * 0.01 + x[1] * x[1] - 100.0,
    |x| vec![-(x[0] * 10.0 - x[1] - 10.0)]
);
hs!(
    Hs022,
    2,
    0,
    2,
    [f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY],
    [2.0, 2.0],
    1.0,
    |x| (x[0] - 2.0).powi(2) + (x[1] - 1.0).powi(2),
    |x| vec![-(-x[0] - x[1] + 2.0), -(-(x[0] * x[0]) + x[1])]
);
hs!(Hs023, 2, 0, 5, [-50.0, -50.0], [50.0, 50.0], [3.0, 1.0], 2.0, |x| x[0] * x[0] + x[1] * x[1], |x| vec![
    -(x[0] + x[1] - 1.0),
    -(x[0] * x[0] + x[1] * x[1] - 1.0),
    -(x[0] * x[0] * 9.0 + x[1] * x[1] - 9.0),
    -(x[0] * x[0] - x[1]),
    -(x[1] * x[1] - x[0])
]);
hs!(
    Hs024,
    2,
    0,
    3,
    [0.0, 0.0],
    [f64::INFINITY, f64::INFINITY],
    [1.0, 0.5],
    -1.0,
    |x| ((x[0] - 3.0).powi(2) - 9.0) * x[1].powi(3) / (27.0 * 3f64.sqrt()),
    |x| vec![-(x[0] / 3f64.sqrt() - x[1]), -(x[0] + x[1] * 3f64.sqrt()), -(-x[0] - x[1] * 3f64.sqrt() + 6.0)]
);
// the Gulf research and development problem: a plateau at the start, x1 on its upper bound
hs!(
    Hs025,
    3,
    0,
    0,
    [0.1, 0.0, 0.0],
    [100.0, 25.6, 5.0],
    [100.0, 12.5, 3.0],
    0.0,
    |x| {
        let mut f = x[0] * 0.0;
        for i in 1..=99 {
            let u = 25.0 + (-50.0 * (0.01 * i as f64).ln()).powf(2.0 / 3.0);
            let r = ((x[1] * -1.0 + u).powd(x[2]) / x[0] * -1.0).exp() - 0.01 * i as f64;
            f += r * r;
        }
        f
    },
    |x| vec![]
);
hs!(
    Hs026,
    3,
    1,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [-2.6, 2.0, 2.0],
    0.0,
    |x| (x[0] - x[1]).powi(2) + (x[1] - x[2]).powi(4),
    |x| vec![(x[1] * x[1] + 1.0) * x[0] + x[2].powi(4) - 3.0]
);
hs!(
    Hs027,
    3,
    1,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.0, 2.0, 2.0],
    0.04,
    |x| (x[0] - 1.0).powi(2) * 0.01 + (x[1] - x[0] * x[0]).powi(2),
    |x| vec![x[0] + x[2] * x[2] + 1.0]
);
hs!(
    Hs028,
    3,
    1,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [-4.0, 1.0, 1.0],
    0.0,
    |x| (x[0] + x[1]).powi(2) + (x[1] + x[2]).powi(2),
    |x| vec![x[0] + x[1] * 2.0 + x[2] * 3.0 - 1.0]
);
hs!(
    Hs029,
    3,
    0,
    1,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [1.0, 1.0, 1.0],
    -16.0 * 2f64.sqrt(),
    |x| -(x[0] * x[1] * x[2]),
    |x| vec![-(-(x[0] * x[0]) - x[1] * x[1] * 2.0 - x[2] * x[2] * 4.0 + 48.0)]
);
hs!(
    Hs030,
    3,
    0,
    1,
    [1.0, -10.0, -10.0],
    [10.0, 10.0, 10.0],
    [1.0, 1.0, 1.0],
    1.0,
    |x| x[0] * x[0] + x[1] * x[1] + x[2] * x[2],
    |x| vec![-(x[0] * x[0] + x[1] * x[1] - 1.0)]
);
hs!(
    Hs031,
    3,
    0,
    1,
    [-10.0, 1.0, -10.0],
    [10.0, 10.0, 1.0],
    [1.0, 1.0, 1.0],
    6.0,
    |x| x[0] * x[0] * 9.0 + x[1] * x[1] + x[2] * x[2] * 9.0,
    |x| vec![-(x[0] * x[1] - 1.0)]
);
hs!(
    Hs032,
    3,
    1,
    1,
    [0.0, 0.0, 0.0],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.1, 0.7, 0.2],
    1.0,
    |x| (x[0] + x[1] * 3.0 + x[2]).powi(2) + (x[0] - x[1]).powi(2) * 4.0,
    |x| vec![-x[0] - x[1] - x[2] + 1.0, -(x[1] * 6.0 + x[2] * 4.0 - x[0].powi(3) - 3.0)]
);
hs!(
    Hs035,
    3,
    0,
    1,
    [0.0, 0.0, 0.0],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.5, 0.5, 0.5],
    1.0 / 9.0,
    |x| x[0] * x[0] * 2.0 + x[1] * x[1] * 2.0 + x[2] * x[2] + x[0] * x[1] * 2.0 + x[0] * x[2] * 2.0
        - x[0] * 8.0
        - x[1] * 6.0
        - x[2] * 4.0
        + 9.0,
    |x| vec![-(-x[0] - x[1] - x[2] * 2.0 + 3.0)]
);
hs!(
    Hs036,
    3,
    0,
    1,
    [0.0, 0.0, 0.0],
    [20.0, 11.0, 42.0],
    [10.0, 10.0, 10.0],
    -3300.0,
    |x| -(x[0] * x[1] * x[2]),
    |x| vec![-(-x[0] - x[1] * 2.0 - x[2] * 2.0 + 72.0)]
);
hs!(
    Hs037,
    3,
    0,
    2,
    [0.0, 0.0, 0.0],
    [42.0, 42.0, 42.0],
    [10.0, 10.0, 10.0],
    -3456.0,
    |x| -(x[0] * x[1] * x[2]),
    |x| vec![-(-x[0] - x[1] * 2.0 - x[2] * 2.0 + 72.0), -(x[0] + x[1] * 2.0 + x[2] * 2.0)]
);
hs!(
    Hs038,
    4,
    0,
    0,
    [-10.0, -10.0, -10.0, -10.0],
    [10.0, 10.0, 10.0, 10.0],
    [-3.0, -1.0, -3.0, -1.0],
    0.0,
    |x| (x[1] - x[0] * x[0]).powi(2) * 100.0
        + (-x[0] + 1.0).powi(2)
        + (x[3] - x[2] * x[2]).powi(2) * 90.0
        + (-x[2] + 1.0).powi(2)
        + ((x[1] - 1.0).powi(2) + (x[3] - 1.0).powi(2)) * 10.1
        + (x[1] - 1.0) * (x[3] - 1.0) * 19.8,
    |x| vec![]
);
hs!(
    Hs039,
    4,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.0, 2.0, 2.0, 2.0],
    -1.0,
    |x| -x[0],
    |x| vec![x[1] - x[0].powi(3) - x[2] * x[2], x[0] * x[0] - x[1] - x[3] * x[3]]
);
hs!(
    Hs040,
    4,
    3,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.8, 0.8, 0.8, 0.8],
    -0.25,
    |x| -(x[0] * x[1] * x[2] * x[3]),
    |x| vec![x[0].powi(3) + x[1] * x[1] - 1.0, x[0] * x[0] * x[3] - x[2], x[3] * x[3] - x[1]]
);
hs!(
    Hs042,
    4,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [1.0, 1.0, 1.0, 1.0],
    28.0 - 10.0 * 2f64.sqrt(),
    |x| (x[0] - 1.0).powi(2) + (x[1] - 2.0).powi(2) + (x[2] - 3.0).powi(2) + (x[3] - 4.0).powi(2),
    |x| vec![x[0] - 2.0, x[2] * x[2] + x[3] * x[3] - 2.0]
);
hs!(
    Hs043,
    4,
    0,
    3,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.0, 0.0, 0.0, 0.0],
    -44.0,
    |x| x[0] * x[0] + x[1] * x[1] + x[2] * x[2] * 2.0 + x[3] * x[3] - x[0] * 5.0 - x[1] * 5.0 - x[2] * 21.0
        + x[3] * 7.0,
    |x| vec![
        -(-(x[0] * x[0]) - x[1] * x[1] - x[2] * x[2] - x[3] * x[3] - x[0] + x[1] - x[2] + x[3] + 8.0),
        -(-(x[0] * x[0]) - x[1] * x[1] * 2.0 - x[2] * x[2] - x[3] * x[3] * 2.0 + x[0] + x[3] + 10.0),
        -(-(x[0] * x[0] * 2.0) - x[1] * x[1] - x[2] * x[2] - x[0] * 2.0 + x[1] + x[3] + 5.0)
    ]
);
hs!(
    Hs046,
    5,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.5 * 2f64.sqrt(), 1.75, 0.5, 2.0, 2.0],
    0.0,
    |x| (x[0] - x[1]).powi(2) + (x[2] - 1.0).powi(2) + (x[3] - 1.0).powi(4) + (x[4] - 1.0).powi(6),
    |x| vec![x[0] * x[0] * x[3] + (x[3] - x[4]).sin() - 1.0, x[1] + x[2].powi(4) * x[3] * x[3] - 2.0]
);
hs!(
    Hs048,
    5,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [3.0, 5.0, -3.0, 2.0, -2.0],
    0.0,
    |x| (x[0] - 1.0).powi(2) + (x[1] - x[2]).powi(2) + (x[3] - x[4]).powi(2),
    |x| vec![x[0] + x[1] + x[2] + x[3] + x[4] - 5.0, x[2] - (x[3] + x[4]) * 2.0 + 3.0]
);
hs!(
    Hs049,
    5,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [10.0, 7.0, 2.0, -3.0, 0.8],
    0.0,
    |x| (x[0] - x[1]).powi(2) + (x[2] - 1.0).powi(2) + (x[3] - 1.0).powi(4) + (x[4] - 1.0).powi(6),
    |x| vec![x[0] + x[1] + x[2] + x[3] * 4.0 - 7.0, x[2] + x[4] * 5.0 - 6.0]
);
hs!(
    Hs050,
    5,
    3,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [35.0, -31.0, 11.0, 5.0, -5.0],
    0.0,
    |x| (x[0] - x[1]).powi(2) + (x[1] - x[2]).powi(2) + (x[2] - x[3]).powi(4) + (x[3] - x[4]).powi(2),
    |x| vec![
        x[0] + x[1] * 2.0 + x[2] * 3.0 - 6.0,
        x[1] + x[2] * 2.0 + x[3] * 3.0 - 6.0,
        x[2] + x[3] * 2.0 + x[4] * 3.0 - 6.0
    ]
);
hs!(
    Hs051,
    5,
    3,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.5, 0.5, 2.0, -1.0, 0.5],
    0.0,
    |x| (x[0] - x[1]).powi(2) + (x[1] + x[2] - 2.0).powi(2) + (x[3] - 1.0).powi(2) + (x[4] - 1.0).powi(2),
    |x| vec![x[0] + x[1] * 3.0 - 4.0, x[2] + x[3] - x[4] * 2.0, x[1] - x[4]]
);
hs!(
    Hs071,
    4,
    1,
    1,
    [1.0, 1.0, 1.0, 1.0],
    [5.0, 5.0, 5.0, 5.0],
    [1.0, 5.0, 5.0, 1.0],
    17.0140173,
    |x| x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2],
    |x| vec![x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3] - 40.0, -(x[0] * x[1] * x[2] * x[3]) + 25.0]
);

hs!(
    Hs013,
    2,
    0,
    1,
    [0.0, 0.0],
    [f64::INFINITY, f64::INFINITY],
    [-2.0, -2.0],
    1.0,
    |x| (x[0] - 2.0).powi(2) + x[1] * x[1],
    |x| vec![-((-x[0] + 1.0).powi(3) - x[1])]
);
hs!(
    Hs033,
    3,
    0,
    2,
    [0.0, 0.0, 0.0],
    [f64::INFINITY, f64::INFINITY, 5.0],
    [0.0, 0.0, 3.0],
    2f64.sqrt() - 6.0,
    |x| (x[0] - 1.0) * (x[0] - 2.0) * (x[0] - 3.0) + x[2],
    |x| vec![-(x[2] * x[2] - x[0] * x[0] - x[1] * x[1]), -(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] - 4.0)]
);
hs!(Hs034, 3, 0, 2, [0.0, 0.0, 0.0], [100.0, 100.0, 10.0], [0.0, 1.05, 2.9], -(10f64.ln().ln()), |x| -x[0], |x| vec![
    -(x[1] - x[0].exp()),
    -(x[2] - x[1].exp())
]);
hs!(
    Hs041,
    4,
    1,
    0,
    [0.0, 0.0, 0.0, 0.0],
    [1.0, 1.0, 1.0, 2.0],
    [2.0, 2.0, 2.0, 2.0],
    52.0 / 27.0,
    |x| -(x[0] * x[1] * x[2]) + 2.0,
    |x| vec![x[0] + x[1] * 2.0 + x[2] * 2.0 - x[3]]
);
hs!(
    Hs044,
    4,
    0,
    6,
    [0.0, 0.0, 0.0, 0.0],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.0, 0.0, 0.0, 0.0],
    -15.0,
    |x| x[0] - x[1] - x[2] - x[0] * x[2] + x[0] * x[3] + x[1] * x[2] - x[1] * x[3],
    |x| vec![
        -(-x[0] - x[1] * 2.0 + 8.0),
        -(-x[0] * 4.0 - x[1] + 12.0),
        -(-x[0] * 3.0 - x[1] * 4.0 + 12.0),
        -(-x[2] * 2.0 - x[3] + 8.0),
        -(-x[2] - x[3] * 2.0 + 8.0),
        -(-x[2] - x[3] + 5.0)
    ]
);
hs!(
    Hs045,
    5,
    0,
    0,
    [0.0, 0.0, 0.0, 0.0, 0.0],
    [1.0, 2.0, 3.0, 4.0, 5.0],
    [2.0, 2.0, 2.0, 2.0, 2.0],
    1.0,
    |x| -(x[0] * x[1] * x[2] * x[3] * x[4]) / 120.0 + 2.0,
    |x| vec![]
);
hs!(
    Hs047,
    5,
    3,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.0, 2f64.sqrt(), -1.0, 2.0 - 2f64.sqrt(), 0.5],
    0.0,
    |x| (x[0] - x[1]).powi(2) + (x[1] - x[2]).powi(3) + (x[2] - x[3]).powi(4) + (x[3] - x[4]).powi(4),
    |x| vec![x[0] + x[1] * x[1] + x[2].powi(3) - 3.0, x[1] - x[2] * x[2] + x[3] - 1.0, x[0] * x[4] - 1.0]
);
hs!(
    Hs052,
    5,
    3,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.0, 2.0, 2.0, 2.0, 2.0],
    1859.0 / 349.0,
    |x| (x[0] * 4.0 - x[1]).powi(2) + (x[1] + x[2] - 2.0).powi(2) + (x[3] - 1.0).powi(2) + (x[4] - 1.0).powi(2),
    |x| vec![x[0] + x[1] * 3.0, x[2] + x[3] - x[4] * 2.0, x[1] - x[4]]
);
hs!(
    Hs053,
    5,
    3,
    0,
    [-10.0, -10.0, -10.0, -10.0, -10.0],
    [10.0, 10.0, 10.0, 10.0, 10.0],
    [2.0, 2.0, 2.0, 2.0, 2.0],
    176.0 / 43.0,
    |x| (x[0] - x[1]).powi(2) + (x[1] + x[2] - 2.0).powi(2) + (x[3] - 1.0).powi(2) + (x[4] - 1.0).powi(2),
    |x| vec![x[0] + x[1] * 3.0, x[2] + x[3] - x[4] * 2.0, x[1] - x[4]]
);
hs!(
    Hs060,
    3,
    1,
    0,
    [-10.0, -10.0, -10.0],
    [10.0, 10.0, 10.0],
    [2.0, 2.0, 2.0],
    0.0325682002513,
    |x| (x[0] - 1.0).powi(2) + (x[0] - x[1]).powi(2) + (x[1] - x[2]).powi(4),
    |x| vec![x[0] * (x[1] * x[1] + 1.0) + x[2].powi(4) - 4.0 - 3.0 * 2f64.sqrt()]
);
hs!(
    Hs061,
    3,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.0, 0.0, 0.0],
    -143.646142201,
    |x| x[0] * x[0] * 4.0 + x[1] * x[1] * 2.0 + x[2] * x[2] * 2.0 - x[0] * 33.0 + x[1] * 16.0 - x[2] * 24.0,
    |x| vec![x[0] * 3.0 - x[1] * x[1] * 2.0 - 7.0, x[0] * 4.0 - x[2] * x[2] - 11.0]
);
hs!(
    Hs063,
    3,
    2,
    0,
    [0.0, 0.0, 0.0],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.0, 2.0, 2.0],
    961.715172127,
    |x| -(x[0] * x[0]) - x[1] * x[1] * 2.0 - x[2] * x[2] - x[0] * x[1] - x[0] * x[2] + 1000.0,
    |x| vec![x[0] * 8.0 + x[1] * 14.0 + x[2] * 7.0 - 56.0, x[0] * x[0] + x[1] * x[1] + x[2] * x[2] - 25.0]
);
hs!(
    Hs064,
    3,
    0,
    1,
    [1e-5, 1e-5, 1e-5],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [1.0, 1.0, 1.0],
    6299.84242821,
    |x| x[0] * 5.0
        + x[0].recip() * 50000.0
        + x[1] * 20.0
        + x[1].recip() * 72000.0
        + x[2] * 10.0
        + x[2].recip() * 144000.0,
    |x| vec![-(-x[0].recip() * 4.0 - x[1].recip() * 32.0 - x[2].recip() * 120.0 + 1.0)]
);
hs!(
    Hs065,
    3,
    0,
    1,
    [-4.5, -4.5, -5.0],
    [4.5, 4.5, 5.0],
    [-5.0, 5.0, 0.0],
    0.953528856757,
    |x| (x[0] - x[1]).powi(2) + (x[0] + x[1] - 10.0).powi(2) / 9.0 + (x[2] - 5.0).powi(2),
    |x| vec![-(-(x[0] * x[0]) - x[1] * x[1] - x[2] * x[2] + 48.0)]
);
hs!(
    Hs066,
    3,
    0,
    2,
    [0.0, 0.0, 0.0],
    [100.0, 100.0, 10.0],
    [0.0, 1.05, 2.9],
    0.518163274159,
    |x| x[2] * 0.2 - x[0] * 0.8,
    |x| vec![-(x[1] - x[0].exp()), -(x[2] - x[1].exp())]
);
hs!(
    Hs076,
    4,
    0,
    3,
    [0.0, 0.0, 0.0, 0.0],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [0.5, 0.5, 0.5, 0.5],
    -4.68181818182,
    |x| x[0] * x[0] + x[1] * x[1] * 0.5 + x[2] * x[2] + x[3] * x[3] * 0.5 - x[0] * x[2] + x[2] * x[3]
        - x[0]
        - x[1] * 3.0
        + x[2]
        - x[3],
    |x| vec![
        -(-x[0] - x[1] * 2.0 - x[2] - x[3] + 5.0),
        -(-x[0] * 3.0 - x[1] - x[2] * 2.0 + x[3] + 4.0),
        -(x[1] + x[2] * 4.0 - 1.5)
    ]
);
hs!(
    Hs077,
    5,
    2,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.0, 2.0, 2.0, 2.0, 2.0],
    0.24150513,
    |x| (x[0] - 1.0).powi(2)
        + (x[0] - x[1]).powi(2)
        + (x[2] - 1.0).powi(2)
        + (x[3] - 1.0).powi(4)
        + (x[4] - 1.0).powi(6),
    |x| vec![
        x[0] * x[0] * x[3] + (x[3] - x[4]).sin() - 2.0 * 2f64.sqrt(),
        x[1] + x[2].powi(4) * x[3] * x[3] - 8.0 - 2f64.sqrt()
    ]
);
hs!(
    Hs078,
    5,
    3,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [-2.0, 1.5, 2.0, -1.0, -1.0],
    -2.91970041,
    |x| x[0] * x[1] * x[2] * x[3] * x[4],
    |x| vec![
        x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3] + x[4] * x[4] - 10.0,
        x[1] * x[2] - x[3] * x[4] * 5.0,
        x[0].powi(3) + x[1].powi(3) + 1.0
    ]
);
hs!(
    Hs079,
    5,
    3,
    0,
    [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY],
    [f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY, f64::INFINITY],
    [2.0, 2.0, 2.0, 2.0, 2.0],
    0.0787768209,
    |x| (x[0] - 1.0).powi(2)
        + (x[0] - x[1]).powi(2)
        + (x[1] - x[2]).powi(2)
        + (x[2] - x[3]).powi(4)
        + (x[3] - x[4]).powi(4),
    |x| vec![
        x[0] + x[1] * x[1] + x[2].powi(3) - 2.0 - 3.0 * 2f64.sqrt(),
        x[1] - x[2] * x[2] + x[3] + 2.0 - 2.0 * 2f64.sqrt(),
        x[0] * x[4] - 2.0
    ]
);
hs!(
    Hs080,
    5,
    3,
    0,
    [-2.3, -2.3, -3.2, -3.2, -3.2],
    [2.3, 2.3, 3.2, 3.2, 3.2],
    [-2.0, 2.0, 2.0, -1.0, -1.0],
    0.0539498478,
    |x| (x[0] * x[1] * x[2] * x[3] * x[4]).exp(),
    |x| vec![
        x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3] + x[4] * x[4] - 10.0,
        x[1] * x[2] - x[3] * x[4] * 5.0,
        x[0].powi(3) + x[1].powi(3) + 1.0
    ]
);
hs!(
    Hs081,
    5,
    3,
    0,
    [-2.3, -2.3, -3.2, -3.2, -3.2],
    [2.3, 2.3, 3.2, 3.2, 3.2],
    [-2.0, 2.0, 2.0, -1.0, -1.0],
    0.0539498478,
    |x| (x[0] * x[1] * x[2] * x[3] * x[4]).exp() - (x[0].powi(3) + x[1].powi(3) + 1.0).powi(2) * 0.5,
    |x| vec![
        x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3] + x[4] * x[4] - 10.0,
        x[1] * x[2] - x[3] * x[4] * 5.0,
        x[0].powi(3) + x[1].powi(3) + 1.0
    ]
);

/// The collection as a list of `(name, $run::<Problem, N>)`, for any
/// function generic over the problem.
#[macro_export]
macro_rules! collection {
    ($run:ident) => {
        &[
            ("hs001", $run::<$crate::hs::Hs001, 2>),
            ("hs002", $run::<$crate::hs::Hs002, 2>),
            ("hs003", $run::<$crate::hs::Hs003, 2>),
            ("hs004", $run::<$crate::hs::Hs004, 2>),
            ("hs005", $run::<$crate::hs::Hs005, 2>),
            ("hs006", $run::<$crate::hs::Hs006, 2>),
            ("hs007", $run::<$crate::hs::Hs007, 2>),
            ("hs008", $run::<$crate::hs::Hs008, 2>),
            ("hs009", $run::<$crate::hs::Hs009, 2>),
            ("hs010", $run::<$crate::hs::Hs010, 2>),
            ("hs011", $run::<$crate::hs::Hs011, 2>),
            ("hs012", $run::<$crate::hs::Hs012, 2>),
            ("hs013", $run::<$crate::hs::Hs013, 2>),
            ("hs014", $run::<$crate::hs::Hs014, 2>),
            ("hs015", $run::<$crate::hs::Hs015, 2>),
            ("hs016", $run::<$crate::hs::Hs016, 2>),
            ("hs017", $run::<$crate::hs::Hs017, 2>),
            ("hs018", $run::<$crate::hs::Hs018, 2>),
            ("hs019", $run::<$crate::hs::Hs019, 2>),
            ("hs020", $run::<$crate::hs::Hs020, 2>),
            ("hs021", $run::<$crate::hs::Hs021, 2>),
            ("hs022", $run::<$crate::hs::Hs022, 2>),
            ("hs023", $run::<$crate::hs::Hs023, 2>),
            ("hs024", $run::<$crate::hs::Hs024, 2>),
            ("hs025", $run::<$crate::hs::Hs025, 3>),
            ("hs026", $run::<$crate::hs::Hs026, 3>),
            ("hs027", $run::<$crate::hs::Hs027, 3>),
            ("hs028", $run::<$crate::hs::Hs028, 3>),
            ("hs029", $run::<$crate::hs::Hs029, 3>),
            ("hs030", $run::<$crate::hs::Hs030, 3>),
            ("hs031", $run::<$crate::hs::Hs031, 3>),
            ("hs032", $run::<$crate::hs::Hs032, 3>),
            ("hs033", $run::<$crate::hs::Hs033, 3>),
            ("hs034", $run::<$crate::hs::Hs034, 3>),
            ("hs035", $run::<$crate::hs::Hs035, 3>),
            ("hs036", $run::<$crate::hs::Hs036, 3>),
            ("hs037", $run::<$crate::hs::Hs037, 3>),
            ("hs038", $run::<$crate::hs::Hs038, 4>),
            ("hs039", $run::<$crate::hs::Hs039, 4>),
            ("hs040", $run::<$crate::hs::Hs040, 4>),
            ("hs041", $run::<$crate::hs::Hs041, 4>),
            ("hs042", $run::<$crate::hs::Hs042, 4>),
            ("hs043", $run::<$crate::hs::Hs043, 4>),
            ("hs044", $run::<$crate::hs::Hs044, 4>),
            ("hs045", $run::<$crate::hs::Hs045, 5>),
            ("hs046", $run::<$crate::hs::Hs046, 5>),
            ("hs047", $run::<$crate::hs::Hs047, 5>),
            ("hs048", $run::<$crate::hs::Hs048, 5>),
            ("hs049", $run::<$crate::hs::Hs049, 5>),
            ("hs050", $run::<$crate::hs::Hs050, 5>),
            ("hs051", $run::<$crate::hs::Hs051, 5>),
            ("hs052", $run::<$crate::hs::Hs052, 5>),
            ("hs053", $run::<$crate::hs::Hs053, 5>),
            ("hs060", $run::<$crate::hs::Hs060, 3>),
            ("hs061", $run::<$crate::hs::Hs061, 3>),
            ("hs063", $run::<$crate::hs::Hs063, 3>),
            ("hs064", $run::<$crate::hs::Hs064, 3>),
            ("hs065", $run::<$crate::hs::Hs065, 3>),
            ("hs066", $run::<$crate::hs::Hs066, 3>),
            ("hs071", $run::<$crate::hs::Hs071, 4>),
            ("hs076", $run::<$crate::hs::Hs076, 4>),
            ("hs077", $run::<$crate::hs::Hs077, 5>),
            ("hs078", $run::<$crate::hs::Hs078, 5>),
            ("hs079", $run::<$crate::hs::Hs079, 5>),
            ("hs080", $run::<$crate::hs::Hs080, 5>),
            ("hs081", $run::<$crate::hs::Hs081, 5>),
        ]
    };
}

/// The problems where the SQP, from the standard start, converges to a
/// local minimum other than the published optimum, with that minimum's
/// objective (a KKT point by the independent test): HS2 at x1 = -1.2211 on
/// the bound x2 = 1.5, HS16 at x1 = -2 on its lower bound, HS20 at
/// x1 = -0.5 on its lower bound.
pub const LOCAL: &[(&str, f64)] = &[("hs002", 4.941229317), ("hs016", 3.982060449), ("hs020", 40.19873)];

/// Problems whose copies are solved too: every variable multiplied by 1e3
/// (`x1e3`), the objective multiplied by 1e8 (`f1e8`) and by 1e-6 (`f1e-6`).
pub const SCALED: &[&str] = &["hs006", "hs014", "hs028", "hs035", "hs042", "hs048", "hs071"];
