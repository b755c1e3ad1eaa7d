//! Where the events of a substep are: the crossing of the guard (located
//! by Illinois regula falsi), a dip below the surface and back (golden
//! section), the moment a penetrating state's guard became enabled; and the
//! RK4 substep they search along.

use hybrid_core::num_dual::Dual64;
use hybrid_core::{Rk4, SimulationModel};
use nalgebra::SVector;

use crate::records::Push;
use crate::simulator::Simulator;

/// `d g(x(t)) / dt` along the flow `xdot` at `x`: the guard's directional
/// derivative, exact by a dual number.
pub(crate) fn guard_rate<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize>(
    sys: &Sys,
    x: &SVector<f64, NX>,
    xdot: &SVector<f64, NX>,
) -> f64 {
    sys.guard(&SVector::<Dual64, NX>::from_fn(|i, _| Dual64::new(x[i], xdot[i]))).eps
}

impl<Sys> Simulator<'_, Sys> {
    /// The crossing time of `s -> g(RK4(x, u, s))` in `(0, h]`, given the
    /// guard at both ends (`g_start > 0 >= g_end`): a bracket
    /// `g(a) > 0 >= g(b)` shrunk by the Illinois variant of regula falsi
    /// (superlinear on the smooth guard, about 4 guard evaluations instead of
    /// bisection's 24 for a 1 ms step), each trial point kept at least half
    /// the tolerance inside the bracket so that it closes to the tolerance;
    /// a bisection step when the secant point is not finite (a non-finite
    /// guard), and an end when no trial point lies strictly inside the
    /// bracket (a tolerance below the clock's resolution). Returns `b`.
    pub(crate) fn locate<const NX: usize, const NU: usize>(
        &self,
        start: &SubstepStart<'_, Sys, NX, NU>,
        h: f64,
        (g_start, g_end): (f64, f64),
    ) -> f64
    where
        Sys: SimulationModel<NX, NU>,
    {
        let tol = self.settings.event_tolerance;
        let g = |s: f64| start.sys.guard(&rk4_step(start, s));
        let (mut a, mut b) = (0.0, h);
        let (mut ga, mut gb) = (g_start, g_end);
        // which end the previous trial point replaced (Illinois halves the other's value)
        let mut last_side = 0i8;
        while b - a > tol {
            let secant = b - gb * (b - a) / (gb - ga);
            let m = if secant.is_finite() { secant.clamp(a + 0.5 * tol, b - 0.5 * tol) } else { 0.5 * (a + b) };
            if !(a < m && m < b) {
                // the bracket is as narrow as the clock resolves (a tolerance below it)
                break;
            }
            let gm = g(m);
            if gm > 0.0 {
                (a, ga) = (m, gm);
                if last_side == 1 {
                    gb *= 0.5;
                }
                last_side = 1;
            } else {
                (b, gb) = (m, gm);
                if last_side == -1 {
                    ga *= 0.5;
                }
                last_side = -1;
            }
        }
        b
    }
}

impl<Sys> Simulator<'_, Sys> {
    /// A dip of the guard below the surface and back inside a substep of
    /// length `h` from `x` to `x_end` (the guard positive at both ends; the
    /// flows at the ends `k1` and `f_end`, computed when not given): when
    /// the guard's rates along the flow say it has a minimum inside (falling
    /// at the start, rising at the end) and the guard is enabled at an end,
    /// that minimum of `s -> g(RK4(x, u, s))` is searched by golden section
    /// to the event tolerance, stopping at the first `s` where the guard is
    /// at or below zero. Returns that `s` and the guard there: a bracket
    /// for [`Self::locate`].
    pub(crate) fn dip<const NX: usize, const NU: usize>(
        &self,
        start: &SubstepStart<'_, Sys, NX, NU>,
        h: f64,
        (x_end, f_end): (&SVector<f64, NX>, Option<&SVector<f64, NX>>),
    ) -> Option<(f64, f64)>
    where
        Sys: SimulationModel<NX, NU>,
    {
        let SubstepStart { sys, x, u, force, k1 } = *start;
        let f0 = k1.copied().unwrap_or_else(|| sys.forced_flow(x, u, force));
        if !(guard_rate(sys, x, &f0) < 0.0) {
            return None;
        }
        let f1 = f_end.copied().unwrap_or_else(|| sys.forced_flow(x_end, u, force));
        if !(guard_rate(sys, x_end, &f1) > 0.0) || !(sys.guard_enabled(x) || sys.guard_enabled(x_end)) {
            return None;
        }
        let g = |s: f64| start.sys.guard(&rk4_step(start, s));
        let r = 0.5 * (5f64.sqrt() - 1.0);
        let (mut a, mut b) = (0.0, h);
        let (mut c, mut d) = (b - r * h, a + r * h);
        let (mut gc, mut gd) = (g(c), g(d));
        // each iteration shrinks the bracket by r; the cap ends a search whose
        // tolerance is below the step's floating-point resolution
        for _ in 0..200 {
            if gc <= 0.0 {
                return Some((c, gc));
            }
            if gd <= 0.0 {
                return Some((d, gd));
            }
            if !(b - a > self.settings.event_tolerance) {
                break;
            }
            if gc < gd {
                (b, d, gd) = (d, c, gc);
                c = b - r * (b - a);
                gc = g(c);
            } else {
                (a, c, gc) = (c, d, gd);
                d = a + r * (b - a);
                gd = g(d);
            }
        }
        None
    }

    /// The first `s` in `[0, h]` at which the state `RK4(x, u, s)` is past
    /// the surface with its guard enabled (bisection to the event
    /// tolerance; 0 if it already is at `s = 0`), for a penetration taken
    /// as the event.
    pub(crate) fn locate_enabling<const NX: usize, const NU: usize>(
        &self,
        start: &SubstepStart<'_, Sys, NX, NU>,
        h: f64,
    ) -> f64
    where
        Sys: SimulationModel<NX, NU>,
    {
        let past = |s: f64| {
            let y = rk4_step(start, s);
            start.sys.guard(&y) <= 0.0 && start.sys.guard_enabled(&y)
        };
        if past(0.0) {
            return 0.0;
        }
        let (mut a, mut b) = (0.0, h);
        while b - a > self.settings.event_tolerance {
            let m = 0.5 * (a + b);
            if !(a < m && m < b) {
                break;
            }
            if past(m) {
                b = m;
            } else {
                a = m;
            }
        }
        b
    }
}

/// Where a substep starts: the model (in the current frame), the state,
/// the held control, the push force and, when known, the flow there (the
/// first RK4 slope). Steps of any length from it are [`rk4_step`]'s, the event
/// searches' trial points among them.
pub(crate) struct SubstepStart<'a, Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize> {
    pub(crate) sys: &'a Sys,
    pub(crate) x: &'a SVector<f64, NX>,
    pub(crate) u: &'a SVector<f64, NU>,
    pub(crate) force: &'a Sys::Force,
    pub(crate) k1: Option<&'a SVector<f64, NX>>,
}

impl<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize> Clone for SubstepStart<'_, Sys, NX, NU> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize> Copy for SubstepStart<'_, Sys, NX, NU> {}

/// The RK4 step of length `h` from `start`.
pub(crate) fn rk4_step<Sys: SimulationModel<NX, NU>, const NX: usize, const NU: usize>(
    start: &SubstepStart<'_, Sys, NX, NU>,
    h: f64,
) -> SVector<f64, NX> {
    let SubstepStart { sys, x, u, force, k1 } = *start;
    if *force == Sys::Force::default() {
        return match k1 {
            Some(k1) => Rk4::new(1).step_state_from(sys, x, u, h, k1),
            None => Rk4::new(1).step_state(sys, x, u, h),
        };
    }
    let f = |y: &SVector<f64, NX>| sys.forced_flow(y, u, force);
    let k1 = k1.copied().unwrap_or_else(|| f(x));
    let k2 = f(&(x + k1 * (0.5 * h)));
    let k3 = f(&(x + k2 * (0.5 * h)));
    let k4 = f(&(x + k3 * h));
    x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0)
}

/// A state, the control and force there, and the flow: a step's first slope.
pub(crate) type Slope<const NX: usize, const NU: usize, F> = (SVector<f64, NX>, SVector<f64, NU>, F, SVector<f64, NX>);

pub(crate) fn push_force<F: Copy + Default + std::ops::Add<Output = F>>(pushes: &[Push<F>], t: f64) -> F {
    let mut f = F::default();
    for p in pushes {
        if t >= p.start - 1e-12 && t < p.start + p.duration - 1e-12 {
            f = f + p.force;
        }
    }
    f
}

pub(crate) fn next_boundary<F>(pushes: &[Push<F>], t: f64, t1: f64) -> f64 {
    let mut tb = t1;
    for p in pushes {
        for b in [p.start, p.start + p.duration] {
            if b > t + 1e-12 && b < tb {
                tb = b;
            }
        }
    }
    tb
}
