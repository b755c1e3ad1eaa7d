//! The SQP as a general NLP solver on a collection of standard small
//! nonlinear programs with known optima: 66 problems of Hock and
//! Schittkowski ("Test Examples for Nonlinear Programming Codes", 1981;
//! `hs/mod.rs`), each from its standard start, with exact derivatives
//! (num-dual over the generic objective and constraints), and three copies
//! of 7 of them (variables x1e3, objective x1e8 and x1e-6). Every status is checked against an
//! independent KKT evaluation at the returned point (the AD derivatives and
//! the returned multipliers, not the solver's residuals), and every solve
//! that claims success against the known optimum.
//!
//! `cargo test --release -p collocation --test hock_schittkowski -- --nocapture`
//! prints the table of statuses, iterations and objective errors.

mod hs;

use collocation::{Convexification, LineSearch, NlpProblem, SqpSettings, SqpStatus, solve};
use hs::{Copy, Hs, LOCAL, Nlp, PUBLISHED, SCALED};

/// The first-order conditions at a returned point, evaluated independently
/// of the solver: the largest violation of each, relative to the size of the
/// objective's gradient and of the bounds.
#[derive(Debug, Clone, Copy)]
struct Kkt {
    /// Largest constraint or bound violation, relative to max(1, |w|).
    primal: f64,
    /// Largest component of `grad f + J^T y` not balanced by an active
    /// bound with the right sign, relative to max(1, |grad f|, |J^T y|).
    stationarity: f64,
    /// Largest `|y_i c_i|` of an inequality, and of a wrong-signed inequality multiplier.
    complementarity: f64,
}

fn kkt<P: Hs<N>, const N: usize>(p: &Nlp<P, N>, w: &[f64], y: &[f64]) -> Kkt {
    let (_, g, c, j) = p.derivatives(w);
    let (lo, hi) = p.bounds();
    let m = p.m();
    let size = w.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    let mut primal: f64 = 0.0;
    for (r, ci) in c.iter().enumerate() {
        primal = primal.max(if r < P::M_E { ci.abs() } else { ci.max(0.0) });
    }
    for i in 0..N {
        primal = primal.max((lo[i] - w[i]).max(w[i] - hi[i]).max(0.0));
    }
    let mut r = g.clone();
    let mut jty: f64 = 0.0;
    for i in 0..N {
        let s: f64 = (0..m).map(|row| j[row * N + i] * y[row]).sum();
        r[i] += s;
        jty = jty.max(s.abs());
    }
    let on = |b: f64, v: f64| b.is_finite() && (v - b).abs() <= 1e-6 * b.abs().max(1.0);
    let mut stat: f64 = 0.0;
    for i in 0..N {
        // at a lower bound the gradient may push down (r > 0), at an upper bound up
        let unbalanced = if on(lo[i], w[i]) {
            (-r[i]).max(0.0)
        } else if on(hi[i], w[i]) {
            r[i].max(0.0)
        } else {
            r[i].abs()
        };
        stat = stat.max(unbalanced);
    }
    let gsize = g.iter().fold(1.0f64, |a, v| a.max(v.abs())).max(jty);
    let mut comp: f64 = 0.0;
    for row in P::M_E..m {
        comp = comp.max((y[row] * c[row]).abs()).max((-y[row]).max(0.0));
    }
    Kkt { primal: primal / size, stationarity: stat / gsize, complementarity: comp / gsize }
}

/// One solve of the collection.
#[derive(Debug, Clone, Copy)]
struct Outcome {
    status: SqpStatus,
    iterations: usize,
    objective: f64,
    f_star: f64,
    /// The objective's weight (1 as published).
    weight: f64,
    kkt: Kkt,
    finite: bool,
}

impl Outcome {
    /// The objective within 1e-5 of the optimum, relative to
    /// max(1, |f*|) in the published objective's units.
    fn at_optimum(&self) -> bool {
        (self.objective - self.f_star).abs() <= 1e-5 * self.f_star.abs().max(self.weight)
    }
    /// The independent KKT test at `level` (1e-4 for `converged`, 100 times
    /// that for `acceptable`: the solver's own tests are in its scaled
    /// variables and objective, these in the problem's).
    fn kkt_holds(&self, level: f64) -> bool {
        self.kkt.primal <= level && self.kkt.stationarity <= level && self.kkt.complementarity <= level
    }
    fn solved(&self) -> bool {
        matches!(self.status, SqpStatus::Converged | SqpStatus::Acceptable) && self.at_optimum()
    }
}

fn run<P: Hs<N>, const N: usize>(copy: Copy, settings: &SqpSettings) -> Outcome {
    let mut p = Nlp::<P, N>::new(copy);
    let x0: Vec<f64> = P::x0().iter().map(|v| v * copy.scale).collect();
    // one solver for all 66 problems (through the trait object), not one compiled per problem
    let problem: &mut dyn NlpProblem = &mut p;
    let sol = solve(problem, &x0, settings, &mut |_| true).expect("valid settings");
    let finite = sol.w.iter().chain(&sol.multipliers).all(|v| v.is_finite()) && sol.objective.is_finite();
    let kkt = kkt(&p, &sol.w, &sol.multipliers);
    Outcome {
        status: sol.status,
        iterations: sol.iterations,
        objective: sol.objective,
        f_star: P::f_star() * copy.weight,
        weight: copy.weight,
        kkt,
        finite,
    }
}

const COLLECTION: &[(&str, fn(Copy, &SqpSettings) -> Outcome)] = collection!(run);

/// Problems whose optimum is not a KKT point, with the reason: no status
/// may claim convergence there, and the returned point must be feasible
/// and near the optimum.
const NOT_KKT: &[(&str, &str)] = &[(
    "hs013",
    "at the optimum (1, 0) the gradients of (1 - x1)^3 - x2 >= 0 and x2 >= 0 are (0, -1) and (0, 1), which cannot balance grad f = (-2, 0)",
)];

fn table() -> Vec<(String, Outcome)> {
    table_with(&SqpSettings::default())
}

fn table_with(settings: &SqpSettings) -> Vec<(String, Outcome)> {
    let mut rows = Vec::new();
    for (name, run) in COLLECTION {
        rows.push((name.to_string(), run(PUBLISHED, settings)));
        if SCALED.contains(name) {
            rows.push((format!("{name} x1e3"), run(Copy { scale: 1e3, weight: 1.0 }, settings)));
            rows.push((format!("{name} f1e8"), run(Copy { scale: 1.0, weight: 1e8 }, settings)));
            rows.push((format!("{name} f1e-6"), run(Copy { scale: 1.0, weight: 1e-6 }, settings)));
        }
    }
    for (name, o) in &rows {
        eprintln!(
            "{name:<12} {:<20} {:>4} its  f = {:<14.8e} f* = {:<14.8e} kkt ({:.1e}, {:.1e}, {:.1e})",
            o.status.to_string(),
            o.iterations,
            o.objective,
            o.f_star,
            o.kkt.primal,
            o.kkt.stationarity,
            o.kkt.complementarity
        );
    }
    rows
}

#[test]
fn every_status_agrees_with_an_independent_kkt_evaluation_and_every_optimum_is_found() {
    let rows = table();
    let mut solved = 0;
    for (name, o) in &rows {
        assert!(o.finite, "{name}: a non-finite iterate or multiplier");
        match o.status {
            SqpStatus::Converged => assert!(o.kkt_holds(1e-4), "{name}: converged, but {:?}", o.kkt),
            SqpStatus::Acceptable => assert!(o.kkt_holds(1e-2), "{name}: acceptable, but {:?}", o.kkt),
            // every problem of the collection is feasible
            SqpStatus::Infeasible => panic!("{name}: infeasible on a feasible problem"),
            _ => {}
        }
        let base = name.split(' ').next().expect("a name");
        if let Some((_, why)) = NOT_KKT.iter().find(|(n, _)| *n == base) {
            // no multipliers exist at the optimum: converged would be false
            assert_ne!(o.status, SqpStatus::Converged, "{name}: {why}");
            // at the cusp a violation v of (1 - x1)^3 - x2 >= 0 lets x1 reach
            // 1 + v^(1/3), so f as low as about f* - 2 v^(1/3), but no lower
            let floor = o.f_star - (2.0 * o.kkt.primal.cbrt() + 1e-6) * o.weight;
            let near = o.objective >= floor && o.objective <= o.f_star + 1e-3 * o.f_star.abs().max(o.weight);
            assert!(near && o.kkt.primal <= 1e-6, "{name}: {} at f = {} ({:?})", o.status, o.objective, o.kkt);
            continue;
        }
        let o = match LOCAL.iter().find(|(n, _)| *n == base) {
            Some((_, local)) => Outcome { f_star: *local, ..*o },
            None => *o,
        };
        assert!(o.solved(), "{name}: {} at f = {} (f* = {})", o.status, o.objective, o.f_star);
        solved += 1;
    }
    eprintln!("solved {solved} of {}", rows.len());
}

/// A problem and its copy in variables multiplied by 1e3 take the same
/// steps: the same status in the same number of iterations.
#[test]
fn the_scaled_copies_take_the_same_iterations() {
    let rows = table();
    for name in SCALED {
        let find = |n: &str| rows.iter().find(|(r, _)| r == n).map(|(_, o)| *o).expect("in the table");
        let (a, b) = (find(name), find(&format!("{name} x1e3")));
        assert_eq!((a.status, a.iterations), (b.status, b.iterations), "{name}");
    }
}

/// One problem under other settings, by name.
fn one(name: &str, copy: Copy, settings: &SqpSettings) -> Outcome {
    let (_, run) = COLLECTION.iter().find(|(n, _)| *n == name).expect("in the collection");
    run(copy, settings)
}

/// The Maratos effect: near a solution on a curved constraint the full SQP
/// step raises the l1 merit function, so without the second-order
/// correction the line search cuts every step short and the fast local
/// convergence is lost (HS6: `x2 = 10 (1 - x1^2)`; HS27: `x1 + x3^2 = -1`).
/// The filter does not weigh the second-order rise of the violation against
/// the objective's fall, so with it the full steps are taken either way.
#[test]
fn the_second_order_correction_overcomes_the_maratos_effect_of_the_merit_function() {
    let merit = SqpSettings {
        line_search: LineSearch::L1Merit,
        convexification: Convexification::Augmented,
        ..Default::default()
    };
    let without = SqpSettings { second_order_correction: false, ..merit.clone() };
    for name in ["hs006", "hs027"] {
        let with = one(name, PUBLISHED, &merit);
        let plain = one(name, PUBLISHED, &without);
        assert_eq!(with.status, SqpStatus::Converged, "{name}");
        assert!(with.iterations <= 20, "{name}: {} iterations", with.iterations);
        // measured: 2 against 40 (HS6), 18 against 200 ending acceptable (HS27)
        assert!(plain.iterations >= 2 * with.iterations, "{name}: {} against {}", plain.iterations, with.iterations);
        let filter = SqpSettings::default();
        let (a, b) = (
            one(name, PUBLISHED, &filter),
            one(name, PUBLISHED, &SqpSettings { second_order_correction: false, ..filter.clone() }),
        );
        // measured: 2 and 2 (HS6), 26 and 26 (HS27)
        assert_eq!((a.status, b.status), (SqpStatus::Converged, SqpStatus::Converged), "{name}");
        assert!(2 * b.iterations <= 3 * a.iterations, "{name}: the filter {} against {}", b.iterations, a.iterations);
    }
    assert_ne!(one("hs027", PUBLISHED, &without).status, SqpStatus::Converged);
}

/// The objective multiplied by 1e8: its gradient (about 1e9) would make
/// every QP's linear term dwarf its curvature and the stationarity test
/// absolute in units 1e8 times smaller; gradient scaling brings it back to
/// `gradient_scaling` (IPOPT's rule), and the floor of the stationarity
/// reference keeps the test in the user's units.
#[test]
fn gradient_scaling_makes_an_objective_weighted_by_1e8_converge() {
    let heavy = Copy { scale: 1.0, weight: 1e8 };
    let scaled = one("hs035", heavy, &SqpSettings::default());
    assert_eq!(scaled.status, SqpStatus::Converged);
    assert!(scaled.at_optimum(), "f = {} against {}", scaled.objective, scaled.f_star);
    // measured without: acceptable after the 200-iteration limit
    let unscaled = one("hs035", heavy, &SqpSettings { gradient_scaling: 0.0, ..Default::default() });
    assert_ne!(unscaled.status, SqpStatus::Converged, "in {} iterations", unscaled.iterations);
}
