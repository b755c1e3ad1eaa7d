//! # controller
//!
//! Feedback laws for periodic tasks, as [`sim::Policy`]s:
//!
//! * [`LocalModelController`]: the paper's controller, eq. (30): the local
//!   linear models `u = u_bar - K (x - x_bar)` of DDP (eq. 29), of which the
//!   one nearest to the current state (Euclidean distance in `x`, the paper's
//!   choice, by default) is applied. The nearest neighbour is found exactly by
//!   a k-d tree ([`kiddo`]), which stays fast for tens of thousands of
//!   models. Clearly named alternatives, never the default: a weighted
//!   metric ([`Metric::Weighted`]), a phase window that only admits models
//!   near the expected phase of the step ([`Selection::PhaseWindow`]), and an
//!   inverse-distance blend of the `k` nearest models ([`Selection::Blend`]).
//! * [`PdServo`]: the baseline of the paper's comparison, a stiff PD on every
//!   joint tracking the optimal trajectory indexed by the time since the last
//!   impact, with or without the optimal torque as feedforward (the paper does
//!   not say; `pd` and `pd+ff`).

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};
use sim::{Policy, PolicyContext};

/// Errors for misuse.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// The controller needs at least one model.
    #[error("a local-model controller needs at least one model")]
    NoModels,
    /// A model or a weight is not finite.
    #[error("{0}")]
    Invalid(String),
}

/// One local model of eq. (29).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalModel<const NX: usize, const NU: usize> {
    /// State on the optimal trajectory.
    pub x: SVector<f64, NX>,
    /// Control on the optimal trajectory.
    pub u: SVector<f64, NU>,
    /// Feedback gain.
    pub gain: SMatrix<f64, NU, NX>,
    /// Phase of the model in its step \[s\] (time since the impact), for [`Selection::PhaseWindow`].
    pub phase: f64,
}

impl<const NX: usize, const NU: usize> LocalModel<NX, NU> {
    /// The model's control at `x`: `u_bar - K (x - x_bar)`.
    pub fn control(&self, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        self.u - self.gain * (x - self.x)
    }
}

/// A gait between two gaits of a library: the models of `a` and `b` (each
/// `(grid step dt, models)` on grids of the same length) blended at equal
/// grid index, i.e. equal fraction of the period, with weight `w` in
/// `[0, 1]`: `x = (1 - w) x_a + w x_b`, likewise `u`, `K` and `dt`.
///
/// Not part of the paper. The blend is not an optimal trajectory and its
/// models are not DDP's; it is the usual gait interpolation of trajectory
/// libraries, good when the two gaits are close (neighbouring speeds of one
/// slope), and it lets a commanded speed change the gait in small steps
/// instead of jumping between library points.
pub fn interpolate_gait<const NX: usize, const NU: usize>(
    a: (f64, &[LocalModel<NX, NU>]),
    b: (f64, &[LocalModel<NX, NU>]),
    w: f64,
) -> Result<(f64, Vec<LocalModel<NX, NU>>), Error> {
    if !(w.is_finite() && (0.0..=1.0).contains(&w)) {
        return Err(Error::Invalid(format!("interpolation weight {w} must be in [0, 1]")));
    }
    if a.1.len() != b.1.len() || a.1.is_empty() {
        return Err(Error::Invalid(format!(
            "gaits to interpolate need grids of one non-zero length, got {} and {}",
            a.1.len(),
            b.1.len()
        )));
    }
    let dt = (1.0 - w) * a.0 + w * b.0;
    let models =
        a.1.iter()
            .zip(b.1)
            .enumerate()
            .map(|(k, (ma, mb))| LocalModel {
                x: ma.x.lerp(&mb.x, w),
                u: ma.u.lerp(&mb.u, w),
                gain: ma.gain * (1.0 - w) + mb.gain * w,
                phase: k as f64 * dt,
            })
            .collect();
    Ok((dt, models))
}

/// The distance used to pick models.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// Euclidean distance in `x` (the paper's choice; the default).
    Euclidean,
    /// Euclidean distance after scaling each state component by its weight.
    Weighted(Vec<f64>),
}

/// How models are selected.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The single nearest model (eq. 30; the default).
    Nearest,
    /// The nearest model among those whose phase is within `window` \[s\] of
    /// the time since the last impact.
    PhaseWindow {
        /// Half width of the window \[s\].
        window: f64,
    },
    /// An inverse-squared-distance blend of the `k` nearest models' controls.
    Blend {
        /// Number of models blended.
        k: usize,
    },
}

/// The local-model controller of eq. (30).
#[derive(Debug)]
pub struct LocalModelController<const NX: usize, const NU: usize> {
    models: Vec<LocalModel<NX, NU>>,
    weights: SVector<f64, NX>,
    tree: ImmutableKdTree<f64, NX>,
    selection: Selection,
    saturation: Option<f64>,
    /// Index of the model used at the last call.
    pub last_model: usize,
}

impl<const NX: usize, const NU: usize> LocalModelController<NX, NU> {
    /// The paper's controller: nearest model by Euclidean distance.
    pub fn new(models: Vec<LocalModel<NX, NU>>) -> Result<Self, Error> {
        Self::with_options(models, Metric::Euclidean, Selection::Nearest, None)
    }

    /// A controller with a chosen metric, selection rule and an optional
    /// symmetric torque saturation `|u_i| <= saturation`.
    pub fn with_options(
        models: Vec<LocalModel<NX, NU>>,
        metric: Metric,
        selection: Selection,
        saturation: Option<f64>,
    ) -> Result<Self, Error> {
        if models.is_empty() {
            return Err(Error::NoModels);
        }
        if models.iter().any(|m| !(m.x.iter().chain(m.u.iter()).chain(m.gain.iter()).all(|v| v.is_finite()))) {
            return Err(Error::Invalid("a local model has a non-finite entry".into()));
        }
        let weights = match &metric {
            Metric::Euclidean => SVector::repeat(1.0),
            Metric::Weighted(w) => {
                if w.len() != NX || w.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
                    return Err(Error::Invalid(format!("the weighted metric needs {NX} positive weights")));
                }
                SVector::from_fn(|i, _| w[i])
            }
        };
        if matches!(selection, Selection::Blend { k: 0 }) {
            return Err(Error::Invalid("blending needs k >= 1".into()));
        }
        let points: Vec<[f64; NX]> = models.iter().map(|m| std::array::from_fn(|i| m.x[i] * weights[i])).collect();
        let tree = ImmutableKdTree::new_from_slice(&points);
        Ok(Self { models, weights, tree, selection, saturation, last_model: 0 })
    }

    /// The models.
    pub fn models(&self) -> &[LocalModel<NX, NU>] {
        &self.models
    }

    fn key(&self, x: &SVector<f64, NX>) -> [f64; NX] {
        std::array::from_fn(|i| x[i] * self.weights[i])
    }

    /// Index and squared distance of the nearest model (k-d tree, exact).
    pub fn nearest(&self, x: &SVector<f64, NX>) -> (usize, f64) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&self.key(x));
        (nn.item as usize, nn.distance)
    }

    /// The control of model `i` at `x`, saturated as configured.
    pub fn control_of(&self, i: usize, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        let u = self.models[i].control(x);
        match self.saturation {
            Some(s) => u.map(|v| v.clamp(-s, s)),
            None => u,
        }
    }

    /// Squared distance (in the controller's metric) from `x` to model `i`.
    pub fn distance2(&self, i: usize, x: &SVector<f64, NX>) -> f64 {
        let m = &self.models[i];
        (0..NX).map(|j| ((m.x[j] - x[j]) * self.weights[j]).powi(2)).sum()
    }

    /// Index and squared distance of the nearest model by brute force (the reference).
    pub fn nearest_brute_force(&self, x: &SVector<f64, NX>) -> (usize, f64) {
        let q = self.key(x);
        let mut best = (0, f64::INFINITY);
        for (i, m) in self.models.iter().enumerate() {
            let d: f64 = (0..NX).map(|j| (m.x[j] * self.weights[j] - q[j]).powi(2)).sum();
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }

    /// The control at `x` with `time_since_event` for the phase window.
    pub fn control_at(&mut self, x: &SVector<f64, NX>, time_since_event: f64) -> SVector<f64, NU> {
        let u = match self.selection {
            Selection::Nearest => {
                let (i, _) = self.nearest(x);
                self.last_model = i;
                self.models[i].control(x)
            }
            Selection::PhaseWindow { window } => {
                let q = self.key(x);
                let mut best = None;
                for (i, m) in self.models.iter().enumerate() {
                    if (m.phase - time_since_event).abs() <= window {
                        let d: f64 = (0..NX).map(|j| (m.x[j] * self.weights[j] - q[j]).powi(2)).sum();
                        if best.is_none_or(|(_, bd)| d < bd) {
                            best = Some((i, d));
                        }
                    }
                }
                let i = best.map_or_else(|| self.nearest(x).0, |(i, _)| i);
                self.last_model = i;
                self.models[i].control(x)
            }
            Selection::Blend { k } => {
                let k = NonZero::new(k.min(self.models.len())).expect("k >= 1 checked at construction");
                let nn = self.tree.nearest_n::<SquaredEuclidean>(&self.key(x), k);
                self.last_model = nn[0].item as usize;
                if nn[0].distance == 0.0 {
                    self.models[nn[0].item as usize].control(x)
                } else {
                    let mut acc = SVector::<f64, NU>::zeros();
                    let mut wsum = 0.0;
                    for n in &nn {
                        let w = 1.0 / n.distance;
                        acc += self.models[n.item as usize].control(x) * w;
                        wsum += w;
                    }
                    acc / wsum
                }
            }
        };
        match self.saturation {
            Some(s) => u.map(|v| v.clamp(-s, s)),
            None => u,
        }
    }
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for LocalModelController<NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        self.control_at(x, ctx.time_since_event)
    }
}

/// Samples an inner policy every `period` seconds, counted from the last
/// event (impact), with the control held in between (the simulator splits
/// its steps at the sample times, see [`sim::Policy::next_sample`]).
///
/// The local models of DDP are optimal for the discrete system whose control
/// is held over each grid step `dt = T/N` from the impact; sampled at that
/// rate from each impact, the local-model controller applies exactly the law
/// the models were computed for. Evaluated at every 1 ms simulator step
/// instead, a state between two grid points is "corrected" by `K (x - x_bar_k)`
/// for the motion along the orbit itself, which with DDP's stiff gains is a
/// large spurious torque (see the controller crate README).
#[derive(Debug, Clone)]
pub struct SampleHold<P> {
    /// The policy sampled.
    pub inner: P,
    /// Sampling period \[s\].
    pub period: f64,
}

impl<P> SampleHold<P> {
    /// Samples `inner` every `period` seconds from each event.
    pub fn new(inner: P, period: f64) -> Self {
        Self { inner, period }
    }
}

impl<P: Policy<NX, NU>, const NX: usize, const NU: usize> Policy<NX, NU> for SampleHold<P> {
    fn control(&mut self, t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        self.inner.control(t, x, ctx)
    }

    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        Some(((time_since_event / self.period + 1e-9).floor() + 1.0) * self.period)
    }
}

/// The PD servo baseline: `u = [u_ref(tau)] + Kp (q_ref(tau) - q) + Kd (qdot_ref(tau) - qdot)`
/// on every joint, `tau` the time since the last impact, the reference
/// linearly interpolated on its grid and held at its end.
#[derive(Debug, Clone)]
pub struct PdServo<const NQ: usize, const NX: usize, const NU: usize> {
    /// Grid step of the reference \[s\].
    pub dt: f64,
    /// Reference states on the grid.
    pub states: Vec<SVector<f64, NX>>,
    /// Reference torques on the grid (used when `feedforward`).
    pub controls: Vec<SVector<f64, NU>>,
    /// Proportional gain, default 1000.
    pub kp: f64,
    /// Derivative gain, default 10.
    pub kd: f64,
    /// Add the reference torque (`pd+ff`).
    pub feedforward: bool,
}

impl<const NQ: usize, const NX: usize, const NU: usize> PdServo<NQ, NX, NU> {
    /// The reference at `tau`.
    pub fn reference(&self, tau: f64) -> (SVector<f64, NX>, SVector<f64, NU>) {
        let n = self.states.len() - 1;
        let s = (tau / self.dt).max(0.0);
        let k = (s.floor() as usize).min(n);
        if k >= n {
            return (self.states[n], *self.controls.last().expect("a reference has controls"));
        }
        let a = s - k as f64;
        let x = self.states[k] * (1.0 - a) + self.states[k + 1] * a;
        let u = self.controls[k.min(self.controls.len() - 1)];
        (x, u)
    }
}

impl<const NQ: usize, const NX: usize, const NU: usize> Policy<NX, NU> for PdServo<NQ, NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        let (xr, ur) = self.reference(ctx.time_since_event);
        let mut u = if self.feedforward { ur } else { SVector::zeros() };
        for i in 0..NU.min(NQ) {
            u[i] += self.kp * (xr[i] - x[i]) + self.kd * (xr[NQ + i] - x[NQ + i]);
        }
        u
    }
}

/// The controller of a trajectory library (the paper's section 5, future
/// work): eq. (30) over the local models of several optimal periodic
/// trajectories (gaits), each sampled on its own DDP grid.
///
/// At every sample the nearest model over *all* gaits is chosen (with the
/// inner controller's metric and selection); the next sample is taken at the
/// next grid time, counted from the last impact, of the gait that model
/// belongs to (gaits differ in period, so in grid step). With a one-gait
/// library this is exactly [`SampleHold`] of a [`LocalModelController`].
///
/// The metric matters more than for one gait: gaits of different speeds and
/// slopes lie close together in angle space and differ mostly in velocities,
/// so an unscaled Euclidean distance is dominated by velocities; the xtask
/// library controller uses the scaled metric (each component divided by the
/// width of its bounds) by default and offers the paper's Euclidean one.
#[derive(Debug)]
pub struct LibraryController<const NX: usize, const NU: usize> {
    inner: LocalModelController<NX, NU>,
    gait_of_model: Vec<usize>,
    gait_dt: Vec<f64>,
    gait_start: Vec<usize>,
    last_gait: usize,
    per_step: bool,
    step_gait: Option<(usize, usize)>,
    switch_margin: f64,
}

impl<const NX: usize, const NU: usize> LibraryController<NX, NU> {
    /// A controller over `gaits`, each `(grid step dt, its models)`, with the
    /// given metric and selection (phases are per gait: time since the impact).
    pub fn new(
        gaits: Vec<(f64, Vec<LocalModel<NX, NU>>)>,
        metric: Metric,
        selection: Selection,
        saturation: Option<f64>,
    ) -> Result<Self, Error> {
        if gaits.is_empty() {
            return Err(Error::NoModels);
        }
        let mut models = Vec::new();
        let mut gait_of_model = Vec::new();
        let mut gait_dt = Vec::new();
        let mut gait_start = Vec::new();
        for (g, (dt, ms)) in gaits.into_iter().enumerate() {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(Error::Invalid(format!("gait {g}: grid step {dt} must be positive")));
            }
            if ms.is_empty() {
                return Err(Error::Invalid(format!("gait {g} has no models")));
            }
            gait_dt.push(dt);
            gait_start.push(models.len());
            gait_of_model.extend(std::iter::repeat_n(g, ms.len()));
            models.extend(ms);
        }
        gait_start.push(models.len());
        let inner = LocalModelController::with_options(models, metric, selection, saturation)?;
        Ok(Self {
            inner,
            gait_of_model,
            gait_dt,
            gait_start,
            last_gait: 0,
            per_step: false,
            step_gait: None,
            switch_margin: 1.0,
        })
    }

    /// Per-step gait selection: at the first sample of every step (after each
    /// event, and at the start) the gait whose first model (the post-impact
    /// state of its orbit) is nearest is chosen, and for the rest of the step
    /// only that gait's models are used (nearest within the gait). Removes the
    /// chattering between gaits within a step.
    pub fn per_step(mut self) -> Self {
        self.per_step = true;
        self
    }

    /// Per-step mode with hysteresis: at each step keep the previous step's
    /// gait unless another gait's orbit start is nearer than the previous
    /// one's by more than the factor `margin` (>= 1) in distance. 1 (the
    /// default) always takes the nearest.
    pub fn switch_margin(mut self, margin: f64) -> Result<Self, Error> {
        if !(margin.is_finite() && margin >= 1.0) {
            return Err(Error::Invalid(format!("switch margin {margin} must be a number >= 1")));
        }
        self.switch_margin = margin;
        Ok(self)
    }

    /// Per-step mode: use `gait` for the step that began with event number
    /// `events` (e.g. the gait of a commanded speed), instead of the nearest.
    pub fn choose_gait(&mut self, gait: usize, events: usize) {
        self.step_gait = Some((events, gait.min(self.gait_dt.len() - 1)));
    }

    /// Number of gaits.
    pub fn num_gaits(&self) -> usize {
        self.gait_dt.len()
    }

    /// The gait of the model applied last.
    pub fn last_gait(&self) -> usize {
        self.last_gait
    }

    /// The inner controller over all models.
    pub fn models(&self) -> &LocalModelController<NX, NU> {
        &self.inner
    }
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for LibraryController<NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        if !self.per_step {
            let u = self.inner.control_at(x, ctx.time_since_event);
            self.last_gait = self.gait_of_model[self.inner.last_model];
            return u;
        }
        let gait = match self.step_gait {
            Some((events, g)) if events == ctx.events => g,
            previous => {
                let starts = &self.gait_start[..self.gait_dt.len()];
                let d2 = |g: usize| self.inner.distance2(starts[g], x);
                let nearest = (0..starts.len()).min_by(|a, b| d2(*a).total_cmp(&d2(*b))).unwrap_or(0);
                let g = match previous {
                    Some((_, prev)) if d2(prev) <= self.switch_margin * self.switch_margin * d2(nearest) => prev,
                    _ => nearest,
                };
                self.step_gait = Some((ctx.events, g));
                g
            }
        };
        let range = self.gait_start[gait]..self.gait_start[gait + 1];
        let i = range
            .min_by(|a, b| self.inner.distance2(*a, x).total_cmp(&self.inner.distance2(*b, x)))
            .unwrap_or(self.gait_start[gait]);
        self.inner.last_model = i;
        self.last_gait = gait;
        self.inner.control_of(i, x)
    }

    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        let period = self.gait_dt[self.last_gait];
        Some(((time_since_event / period + 1e-9).floor() + 1.0) * period)
    }
}
