//! The filter of the SQP's line search (Wächter and Biegler, "On the
//! implementation of an interior-point filter line-search algorithm for
//! large-scale nonlinear programming", Math. Program. 106, 2006, section
//! 2.3; the line search of IPOPT).
//!
//! A trial point is judged by two numbers instead of one merit function:
//! the violation `theta` (the l1 norm of the scaled constraint violation)
//! and the scaled objective `phi`. It is accepted when it is not dominated
//! by an entry of the filter (a pair `(theta_j, phi_j)` with `theta >=
//! theta_j` and `phi >= phi_j`) and
//!
//! - near feasibility (`theta <= theta_min`) where the step is a descent
//!   direction of `phi` large against the violation (the switching condition
//!   `alpha (-g'd)^s_phi > delta theta^s_theta`), when `phi` passes the
//!   Armijo test `phi_t <= phi + eta alpha g'd` (an objective step: the
//!   filter is left as it is);
//! - otherwise, when it lowers the violation or the objective by a margin
//!   proportional to the violation: `theta_t <= (1 - gamma_theta) theta` or
//!   `phi_t <= phi - gamma_phi theta` (a violation step: the current point's
//!   margin corner `((1 - gamma_theta) theta, phi - gamma_phi theta)` enters
//!   the filter unless the step also passed the objective test).
//!
//! Trial points with `theta > theta_max` are rejected. The constants are
//! IPOPT's defaults; `theta_min` and `theta_max` are `1e-4` and `1e4` times
//! `max(1, theta_0)` at the start.
//!
//! Unlike the l1 merit function, no penalty weighs the violation against the
//! objective: a step that lowers the objective while the violation rises by
//! a second-order amount far below `theta_min` is taken, which is what the
//! exact-Hessian steps along a curved constraint manifold need.

/// Margin on the violation.
const GAMMA_THETA: f64 = 1e-5;
/// Margin on the objective.
const GAMMA_PHI: f64 = 1e-5;
/// Switching condition: `delta`, `s_theta`, `s_phi`.
const DELTA: f64 = 1.0;
const S_THETA: f64 = 1.1;
const S_PHI: f64 = 2.3;

/// How a trial point was judged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Verdict {
    Rejected,
    /// Accepted by the Armijo test on the objective: the filter is unchanged.
    ObjectiveStep,
    /// Accepted by the margins: the current point's corner enters the filter.
    ViolationStep,
}

/// The filter: the corners of the points it excludes, and the violation
/// limits of the acceptance tests.
#[derive(Debug, Clone)]
pub(crate) struct Filter {
    entries: Vec<(f64, f64)>,
    theta_min: f64,
    theta_max: f64,
}

impl Filter {
    /// An empty filter for a solve whose start has violation `theta0`.
    pub(crate) fn new(theta0: f64) -> Self {
        let base = theta0.max(1.0);
        Self { entries: Vec::new(), theta_min: 1e-4 * base, theta_max: 1e4 * base }
    }

    /// Judges the trial `(theta_t, phi_t)` at step length `alpha` from the
    /// current `(theta, phi)` along a direction with objective slope `gd`
    /// (`g'd`), with Armijo constant `eta`.
    pub(crate) fn judge(&self, current: (f64, f64), trial: (f64, f64), gd: f64, alpha: f64, eta: f64) -> Verdict {
        let ((theta, phi), (theta_t, phi_t)) = (current, trial);
        if !(theta_t.is_finite() && phi_t.is_finite()) || theta_t > self.theta_max {
            return Verdict::Rejected;
        }
        if self.entries.iter().any(|&(a, b)| theta_t >= a && phi_t >= b) {
            return Verdict::Rejected;
        }
        let switching = gd < 0.0 && alpha * (-gd).powf(S_PHI) > DELTA * theta.powf(S_THETA);
        let armijo = phi_t <= phi + eta * alpha * gd;
        if theta <= self.theta_min && switching {
            return if armijo { Verdict::ObjectiveStep } else { Verdict::Rejected };
        }
        if theta_t <= (1.0 - GAMMA_THETA) * theta || phi_t <= phi - GAMMA_PHI * theta {
            return if switching && armijo { Verdict::ObjectiveStep } else { Verdict::ViolationStep };
        }
        Verdict::Rejected
    }

    /// Adds the margin corner of the point `(theta, phi)`, dropping the
    /// entries it dominates.
    pub(crate) fn augment(&mut self, theta: f64, phi: f64) {
        let corner = ((1.0 - GAMMA_THETA) * theta, phi - GAMMA_PHI * theta);
        self.entries.retain(|&(a, b)| !(a >= corner.0 && b >= corner.1));
        self.entries.push(corner);
    }

    /// Empties the filter (after a restoration phase, whose end point the
    /// old entries may exclude).
    pub(crate) fn clear(&mut self) {
        self.entries.clear();
    }

    #[cfg(test)]
    fn len(&self) -> usize {
        self.entries.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ETA: f64 = 1e-4;

    #[test]
    fn a_point_dominated_by_an_entry_is_rejected_and_one_beside_it_is_not() {
        let mut f = Filter::new(0.0);
        f.augment(1.0, 5.0);
        // the corner is (1 - 1e-5, 5 - 1e-5); from (2, 4) with an ascent direction
        let current = (2.0, 4.0);
        assert_eq!(f.judge(current, (1.5, 5.5), 1.0, 1.0, ETA), Verdict::Rejected);
        // lower violation than the corner: not dominated, and 1.5 <= (1 - 1e-5) 2
        assert_eq!(f.judge(current, (0.5, 5.5), 1.0, 1.0, ETA), Verdict::ViolationStep);
        // lower objective than the corner: not dominated, and again 1.5 <= (1 - 1e-5) 2
        assert_eq!(f.judge(current, (1.5, 3.0), 1.0, 1.0, ETA), Verdict::ViolationStep);
    }

    #[test]
    fn near_feasibility_a_descent_step_needs_the_armijo_decrease_of_the_objective() {
        let f = Filter::new(0.0);
        // theta = 1e-6 <= theta_min = 1e-4; gd = -1: 1 * 1^2.3 > 1e-6^1.1, switching holds
        let current = (1e-6, 2.0);
        // the objective falls by 0.5 >= 1e-4 * 1 * 1 while the violation doubles
        assert_eq!(f.judge(current, (2e-6, 1.5), -1.0, 1.0, ETA), Verdict::ObjectiveStep);
        // the objective falls by 5e-5 < 1e-4: rejected although the violation halves
        assert_eq!(f.judge(current, (5e-7, 2.0 - 5e-5), -1.0, 1.0, ETA), Verdict::Rejected);
    }

    #[test]
    fn far_from_feasibility_a_fall_of_the_violation_is_enough() {
        let f = Filter::new(10.0);
        // theta = 5 > theta_min = 1e-3: the margin test; the objective may rise
        let current = (5.0, 1.0);
        assert_eq!(f.judge(current, (4.0, 3.0), -1.0, 1.0, ETA), Verdict::ViolationStep);
        // neither margin: 5 (1 - 1e-5) < 4.99999999 and 1 - 5e-5 < 0.99999999
        assert_eq!(f.judge(current, (4.999_999_99, 0.999_999_99), -1.0, 1.0, ETA), Verdict::Rejected);
        // theta_max = 1e5
        assert_eq!(f.judge(current, (2e5, -10.0), -1.0, 1.0, ETA), Verdict::Rejected);
        assert_eq!(f.judge(current, (f64::NAN, 0.0), -1.0, 1.0, ETA), Verdict::Rejected);
    }

    #[test]
    fn a_new_corner_replaces_the_entries_it_dominates() {
        let mut f = Filter::new(0.0);
        f.augment(2.0, 2.0);
        f.augment(3.0, 1.0);
        assert_eq!(f.len(), 2);
        // (1, 0.5) lies below and left of both corners
        f.augment(1.0, 0.5);
        assert_eq!(f.len(), 1);
        f.clear();
        assert_eq!(f.len(), 0);
    }
}
