//! # controller
//!
//! Feedback laws for periodic tasks, as [`hybrid_core::Policy`]s (DDP's
//! local models to a walking compass gait under pushes: `cargo run --release
//! -p experiments --example compass_gait`):
//!
//! * [`PhaseInterpolated`]: eq. (30) as a function of the state alone: the
//!   local models of eq. (29) interpolated along the orbit at the phase of
//!   the state (a [`PhaseCoordinate`]), evaluated at every simulator step;
//!   [`selection_diagnosis`] measures why the nearest-model rule below can
//!   pick models of the wrong phase.
//! * [`LocalModelController`]: the paper's literal controller, eq. (30): the local
//!   linear models `u = u_bar - K (x - x_bar)` of DDP (eq. 29), of which the
//!   one nearest to the current state (Euclidean distance in `x`, the paper's
//!   choice, by default) is applied. The nearest neighbour is found exactly by
//!   a k-d tree ([`kiddo`]), which stays fast for tens of thousands of
//!   models. Clearly named alternatives, never the default: a weighted
//!   metric ([`Metric::Weighted`]), a phase window that only admits models
//!   near the expected phase of the step ([`Selection::PhaseWindow`]), and an
//!   inverse-distance blend of the `k` nearest models ([`Selection::Blend`]).
//! * [`PdServo`]: the baseline of the paper's comparison, a stiff PD on every
//!   joint tracking the optimal trajectory timed by the clock or by the time
//!   since the last impact ([`ReferenceTiming`]), with or without the optimal
//!   torque as feedforward (the paper says neither).

use std::num::NonZero;

use hybrid_core::{Policy, PolicyContext};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{SMatrix, SVector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sim::{SimSettings, Simulator};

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

pub use ddp::LocalModel;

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
                v_x: ma.v_x.lerp(&mb.v_x, w),
                v_xx: ma.v_xx * (1.0 - w) + mb.v_xx * w,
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
#[derive(Debug, Clone)]
pub struct LocalModelController<const NX: usize, const NU: usize> {
    /// The models and their tree, shared by the clones (a policy is cloned
    /// for every run branched from a walk).
    models: std::sync::Arc<[LocalModel<NX, NU>]>,
    weights: SVector<f64, NX>,
    tree: std::sync::Arc<ImmutableKdTree<f64, NX>>,
    selection: Selection,
    /// Index of the model used at the last call.
    pub last_model: usize,
}

impl<const NX: usize, const NU: usize> LocalModelController<NX, NU> {
    /// The paper's controller: nearest model by Euclidean distance.
    pub fn new(models: Vec<LocalModel<NX, NU>>) -> Result<Self, Error> {
        Self::with_options(models, Metric::Euclidean, Selection::Nearest)
    }

    /// A controller with a chosen metric and selection rule (the actuator
    /// limits belong to the simulated robot, `SimulationModel::saturate`).
    pub fn with_options(models: Vec<LocalModel<NX, NU>>, metric: Metric, selection: Selection) -> Result<Self, Error> {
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
        let tree = std::sync::Arc::new(ImmutableKdTree::new_from_slice(&points));
        Ok(Self { models: models.into(), weights, tree, selection, last_model: 0 })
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

    /// The control of model `i` at `x`.
    pub fn control_of(&self, i: usize, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        self.models[i].control(x)
    }

    /// Squared distance of two states in the controller's metric.
    pub fn metric_distance2(&self, a: &SVector<f64, NX>, b: &SVector<f64, NX>) -> f64 {
        (0..NX).map(|j| ((a[j] - b[j]) * self.weights[j]).powi(2)).sum()
    }

    /// Squared distance (in the controller's metric) from `x` to model `i`.
    pub fn distance2(&self, i: usize, x: &SVector<f64, NX>) -> f64 {
        self.metric_distance2(&self.models[i].x, x)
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
        match self.selection {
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
        }
    }
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for LocalModelController<NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        self.control_at(x, ctx.time_since_event)
    }
}

/// A phase coordinate: a scalar function of the state alone that increases
/// monotonically along one step of the orbit (for a walker, the hip's
/// horizontal position ahead of the stance ankle).
pub type PhaseCoordinate<const NX: usize> = std::sync::Arc<dyn Fn(&SVector<f64, NX>) -> f64 + Send + Sync>;

/// Eq. (30) with the models chosen by the phase of the state: a
/// time-invariant controller, `u = u_bar(s) - K(s) (x - x_bar(s))` with
/// `s = phase(x)` and the local models of eq. (29) linearly interpolated
/// between the two neighbours along the orbit whose phase coordinates
/// bracket `s` (held at the first or the last model outside their range).
/// With [`PhaseInterpolated::ending_at`], the last model's `x_bar` moves on
/// to the orbit's end state (the pre-impact state `x_N`) over its interval.
///
/// It knows no time, no clock and no time since the impact: the same state
/// always gets the same torque, so it is evaluated at every simulator step.
/// The interpolation moves `x_bar` along the orbit with the state, so the
/// feedback acts on the deviation from the orbit, not on the motion along
/// it (the paper's nearest-model rule applied at every step jumps from
/// model to model, and `K (x - x_bar_k)` then "corrects" the motion along
/// the orbit; RESULTS.md, "Why the paper's Euclidean rule fails here").
#[derive(Clone)]
pub struct PhaseInterpolated<const NX: usize, const NU: usize> {
    /// Shared by the clones, as [`LocalModelController`]'s.
    models: std::sync::Arc<[LocalModel<NX, NU>]>,
    coordinates: std::sync::Arc<[f64]>,
    phase: PhaseCoordinate<NX>,
    held_feedforward: bool,
    end: Option<(SVector<f64, NX>, f64)>,
    /// Index of the lower bracketing model at the last call.
    pub last_model: usize,
}

impl<const NX: usize, const NU: usize> std::fmt::Debug for PhaseInterpolated<NX, NU> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PhaseInterpolated")
            .field("models", &self.models.len())
            .field("coordinates", &self.coordinates)
            .finish_non_exhaustive()
    }
}

impl<const NX: usize, const NU: usize> PhaseInterpolated<NX, NU> {
    /// The controller of `models`, in order along the orbit, whose phase
    /// coordinates `phase(x_bar_k)` must increase strictly (`Err` naming the
    /// first pair that does not, or a non-finite coordinate).
    pub fn new(models: Vec<LocalModel<NX, NU>>, phase: PhaseCoordinate<NX>) -> Result<Self, Error> {
        if models.is_empty() {
            return Err(Error::NoModels);
        }
        if models.iter().any(|m| !(m.x.iter().chain(m.u.iter()).chain(m.gain.iter()).all(|v| v.is_finite()))) {
            return Err(Error::Invalid("a local model has a non-finite entry".into()));
        }
        let coordinates: Vec<f64> = models.iter().map(|m| phase(&m.x)).collect();
        if let Some(k) = coordinates.iter().position(|c| !c.is_finite()) {
            return Err(Error::Invalid(format!("the phase coordinate of model {k} is not finite")));
        }
        if let Some(k) = coordinates.windows(2).position(|w| !(w[1] > w[0])) {
            return Err(Error::Invalid(format!(
                "the phase coordinate must increase along the models: model {} has {} after {}",
                k + 1,
                coordinates[k + 1],
                coordinates[k]
            )));
        }
        Ok(Self {
            models: models.into(),
            coordinates: coordinates.into(),
            phase,
            held_feedforward: true,
            end: None,
            last_model: 0,
        })
    }

    /// The orbit ends at `x_end` (the state after the last model's
    /// interval, `x_N` before the impact): between the last model's phase
    /// and `phase(x_end)`, `x_bar` is interpolated towards `x_end` with the
    /// last model's `u_bar` and `K`, instead of being held at the last model
    /// while the state moves on. `Err` if `phase(x_end)` does not lie beyond
    /// the last model's.
    pub fn ending_at(mut self, x_end: SVector<f64, NX>) -> Result<Self, Error> {
        let s = (self.phase)(&x_end);
        let last = *self.coordinates.last().expect("at least one model");
        if !(s.is_finite() && s > last) {
            return Err(Error::Invalid(format!(
                "the end state's phase coordinate {s} must lie beyond the last model's {last}"
            )));
        }
        self.end = Some((x_end, s));
        Ok(self)
    }

    /// Whether the feedforward `u_bar` is held at the lower bracketing
    /// model's (the default, true: the zero-order hold of DDP's discrete
    /// model, so that on the orbit the optimal controls are applied
    /// unchanged) or interpolated like `x_bar` and `K` (false).
    pub fn held_feedforward(mut self, held: bool) -> Self {
        self.held_feedforward = held;
        self
    }

    /// The models.
    pub fn models(&self) -> &[LocalModel<NX, NU>] {
        &self.models
    }

    /// The phase coordinates of the models' states.
    pub fn coordinates(&self) -> &[f64] {
        &self.coordinates
    }

    /// The lower bracketing model `k` and the weight `w` in `[0, 1)` of
    /// model `k + 1` at the phase coordinate `s`.
    pub fn bracket(&self, s: f64) -> (usize, f64) {
        let c = &self.coordinates;
        let n = c.len();
        if n == 1 || !(s > c[0]) {
            return (0, 0.0);
        }
        if s >= c[n - 1] {
            return (n - 1, 0.0);
        }
        let k = c.partition_point(|v| *v <= s) - 1;
        (k, (s - c[k]) / (c[k + 1] - c[k]))
    }

    /// The interpolated local model at the phase of `x` (its value model
    /// interpolated too).
    pub fn model_at(&self, x: &SVector<f64, NX>) -> LocalModel<NX, NU> {
        let s = (self.phase)(x);
        let (k, w) = self.bracket(s);
        let (x_bar, u, gain) = self.law_at_phase(s).1;
        let (a, b) = (&self.models[k], &self.models[(k + 1).min(self.models.len() - 1)]);
        let w = if k + 1 == self.models.len() { 0.0 } else { w };
        LocalModel {
            x: x_bar,
            u,
            gain,
            v_x: a.v_x.lerp(&b.v_x, w),
            v_xx: a.v_xx * (1.0 - w) + b.v_xx * w,
            phase: a.phase * (1.0 - w) + b.phase * w,
        }
    }

    /// The lower bracketing model and the interpolated feedback law `(x_bar,
    /// u_bar, K)` at the phase coordinate `s` (the value model is not needed
    /// for the control, so the hot path leaves it alone).
    #[allow(clippy::type_complexity)]
    fn law_at_phase(&self, s: f64) -> (usize, (SVector<f64, NX>, SVector<f64, NU>, SMatrix<f64, NU, NX>)) {
        let (k, w) = self.bracket(s);
        let a = &self.models[k];
        if k + 1 == self.models.len() {
            let x = match self.end {
                Some((x_end, s_end)) => {
                    let last = self.coordinates[k];
                    let w = ((s - last) / (s_end - last)).clamp(0.0, 1.0);
                    a.x.lerp(&x_end, w)
                }
                None => a.x,
            };
            return (k, (x, a.u, a.gain));
        }
        if w == 0.0 {
            return (k, (a.x, a.u, a.gain));
        }
        let b = &self.models[k + 1];
        let u = if self.held_feedforward { a.u } else { a.u.lerp(&b.u, w) };
        (k, (a.x.lerp(&b.x, w), u, a.gain * (1.0 - w) + b.gain * w))
    }

    /// The control at `x`: a function of `x` alone.
    pub fn control_at(&mut self, x: &SVector<f64, NX>) -> SVector<f64, NU> {
        let (k, (x_bar, u, gain)) = self.law_at_phase((self.phase)(x));
        self.last_model = k;
        u - gain * (x - x_bar)
    }
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for PhaseInterpolated<NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, _ctx: &PolicyContext) -> SVector<f64, NU> {
        self.control_at(x)
    }
}

/// Why the nearest-model rule of eq. (30) can pick a model of the wrong
/// phase: the spacing of consecutive models along the orbit against the
/// distance between models far apart along it, in one metric.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SelectionDiagnosis {
    /// Median distance between consecutive models `k`, `k + 1`.
    pub median_consecutive: f64,
    /// Smallest distance between two models more than `separation` grid steps apart.
    pub closest_far: f64,
    /// The pair of models at `closest_far`.
    pub closest_far_pair: (usize, usize),
    /// The separation in grid steps.
    pub separation: usize,
}

/// The [`SelectionDiagnosis`] of `models` (in order along the orbit) in the
/// metric with per-component `weights` (all ones: Euclidean). When
/// `closest_far < median_consecutive / 2`, a state half a grid step off the
/// orbit can be nearer to a model of another phase than to its own
/// neighbours. `Err` with fewer than `separation + 2` models or weights that
/// are not positive.
pub fn selection_diagnosis<const NX: usize, const NU: usize>(
    models: &[LocalModel<NX, NU>],
    weights: &SVector<f64, NX>,
    separation: usize,
) -> Result<SelectionDiagnosis, Error> {
    if models.len() < separation + 2 {
        return Err(Error::Invalid(format!(
            "the diagnosis needs more than {} models, got {}",
            separation + 1,
            models.len()
        )));
    }
    if weights.iter().any(|w| !(w.is_finite() && *w > 0.0)) {
        return Err(Error::Invalid("the metric's weights must be positive".into()));
    }
    let d = |a: &LocalModel<NX, NU>, b: &LocalModel<NX, NU>| (a.x - b.x).component_mul(weights).norm();
    let mut steps: Vec<f64> = models.windows(2).map(|w| d(&w[0], &w[1])).collect();
    steps.sort_by(f64::total_cmp);
    let n = steps.len();
    let median_consecutive = if n % 2 == 1 { steps[n / 2] } else { 0.5 * (steps[n / 2 - 1] + steps[n / 2]) };
    let mut closest_far = f64::INFINITY;
    let mut closest_far_pair = (0, 0);
    for i in 0..models.len() {
        for j in i + separation + 1..models.len() {
            let dij = d(&models[i], &models[j]);
            if dij < closest_far {
                closest_far = dij;
                closest_far_pair = (i, j);
            }
        }
    }
    Ok(SelectionDiagnosis { median_consecutive, closest_far, closest_far_pair, separation })
}

/// Samples an inner policy every `period` seconds, counted from the last
/// event (impact), with the control held in between (the simulator splits
/// its steps at the sample times, see [`hybrid_core::Policy::next_sample`]).
///
/// The local models of DDP are optimal for the discrete system whose control
/// is held over each grid step `dt = T/N` from the impact; sampled at that
/// rate from each impact, the local-model controller applies exactly the law
/// the models were computed for. Evaluated at every 1 ms simulator step
/// instead, a state between two grid points is "corrected" by `K (x - x_bar_k)`
/// for the motion along the orbit itself, which with DDP's stiff gains is a
/// large spurious torque.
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
        Some(next_grid_sample(time_since_event, self.period))
    }
}

/// How the PD servo's reference is timed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceTiming {
    /// `tau = t mod period`: the optimal trajectory as a function of the
    /// clock, started on the orbit at `t = 0` (the plain reading of "a stiff
    /// PD controller to track the optimal trajectory"). A disturbance that
    /// delays or advances the step is not forgiven.
    Clock {
        /// The period of the reference \[s\].
        period: f64,
    },
    /// `tau` = the time since the last impact: the reference restarts at
    /// each impact, so the servo re-synchronises with the robot every step.
    SinceImpact,
}

/// The PD servo baseline: `u = [u_ref(tau)] + Kp (q_ref(tau) - q) + Kd (qdot_ref(tau) - qdot)`
/// on every joint, `tau` per [`ReferenceTiming`], the reference linearly
/// interpolated on its grid and held at its end.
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
    /// How `tau` is timed.
    pub timing: ReferenceTiming,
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
    fn control(&mut self, t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        let tau = match self.timing {
            ReferenceTiming::Clock { period } => t.rem_euclid(period),
            ReferenceTiming::SinceImpact => ctx.time_since_event,
        };
        let (xr, ur) = self.reference(tau);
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
#[derive(Debug, Clone)]
pub struct LibraryController<const NX: usize, const NU: usize> {
    inner: LocalModelController<NX, NU>,
    /// The models' states by component (`columns[j * n + i]` is component
    /// `j` of model `i`), for the within-gait nearest search.
    columns: std::sync::Arc<[f64]>,
    /// Per gait, computed at its first search and shared by the clones:
    /// `reach[c * blocks + b]`, the least distance (the metric's, not
    /// squared) from model `c` of the gait to a model of its block `b`.
    reach: std::sync::Arc<[std::sync::OnceLock<Vec<f64>>]>,
    gait_of_model: Vec<usize>,
    gait_dt: Vec<f64>,
    gait_start: Vec<usize>,
    last_gait: usize,
    per_step: bool,
    step_gait: Option<(usize, usize)>,
    switch_margin: f64,
    gait_choice: GaitChoice,
    start_values: Vec<StartValue<NX>>,
}

/// How the per-step mode of [`LibraryController`] chooses the gait of a step.
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaitChoice {
    /// The gait whose orbit start (post-impact state) is nearest in the
    /// controller's metric (the default).
    #[default]
    NearestStart,
    /// The gait whose DDP value Hessian at the orbit start rates the state's
    /// deviation cheapest: `1/2 dx^T V_xx dx` (the excess cost-to-go of the
    /// quadratic value model, a metric made by the cost itself).
    ValueMetric,
    /// The gait with the lowest predicted cost-to-go `V + V_x dx + 1/2 dx^T
    /// V_xx dx` (DDP's local value model at the orbit start): the library's
    /// value function as the minimum over its trajectories.
    CostToGo,
}

/// DDP's quadratic value model at a gait's orbit start: `V(x_bar + dx) ~ V +
/// V_x dx + 1/2 dx^T V_xx dx`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StartValue<const NX: usize> {
    /// Value at the orbit start.
    pub value: f64,
    /// Its gradient.
    pub gradient: SVector<f64, NX>,
    /// Its Hessian.
    pub hessian: SMatrix<f64, NX, NX>,
}

impl<const NX: usize> StartValue<NX> {
    /// `1/2 dx^T V_xx dx`.
    pub fn excess(&self, dx: &SVector<f64, NX>) -> f64 {
        0.5 * (self.hessian * dx).dot(dx)
    }

    /// `V + V_x dx + 1/2 dx^T V_xx dx`.
    pub fn cost_to_go(&self, dx: &SVector<f64, NX>) -> f64 {
        self.value + self.gradient.dot(dx) + self.excess(dx)
    }
}

impl<const NX: usize, const NU: usize> LibraryController<NX, NU> {
    /// A controller over `gaits`, each `(grid step dt, its models)`, with the
    /// given metric and selection (phases are per gait: time since the impact).
    pub fn new(
        gaits: Vec<(f64, Vec<LocalModel<NX, NU>>)>,
        metric: Metric,
        selection: Selection,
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
        let inner = LocalModelController::with_options(models, metric, selection)?;
        let columns = (0..NX).flat_map(|j| inner.models.iter().map(move |m| m.x[j])).collect();
        let reach = (0..gait_dt.len()).map(|_| std::sync::OnceLock::new()).collect();
        Ok(Self {
            inner,
            columns,
            reach,
            gait_of_model,
            gait_dt,
            gait_start,
            last_gait: 0,
            per_step: false,
            step_gait: None,
            switch_margin: 1.0,
            gait_choice: GaitChoice::NearestStart,
            start_values: Vec::new(),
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

    /// Per-step mode: choose each step's gait by `choice` from the value
    /// models at the gaits' orbit starts (one per gait, in the order of the
    /// gaits). [`GaitChoice::NearestStart`] needs none.
    pub fn gait_choice(mut self, choice: GaitChoice, start_values: Vec<StartValue<NX>>) -> Result<Self, Error> {
        if choice != GaitChoice::NearestStart && start_values.len() != self.gait_dt.len() {
            return Err(Error::Invalid(format!(
                "{choice:?} needs one start value per gait: {} for {} gaits",
                start_values.len(),
                self.gait_dt.len()
            )));
        }
        if start_values
            .iter()
            .any(|v| !(v.value.is_finite() && v.gradient.iter().chain(v.hessian.iter()).all(|e| e.is_finite())))
        {
            return Err(Error::Invalid("a start value has a non-finite entry".into()));
        }
        self.gait_choice = choice;
        self.start_values = start_values;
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

    /// Grid step of gait `g` \[s\]: the interval between its models, at which
    /// the controller samples while walking it.
    pub fn gait_dt(&self, g: usize) -> f64 {
        self.gait_dt[g]
    }

    /// Period of gait `g` \[s\] (its grid step times its number of models).
    pub fn gait_period(&self, g: usize) -> f64 {
        self.gait_dt[g] * (self.gait_start[g + 1] - self.gait_start[g]) as f64
    }

    /// How far `x` is from gait `g`'s orbit start in the per-step mode's
    /// [`GaitChoice`]: the squared distance in the controller's metric, the
    /// value excess `1/2 dx^T V_xx dx`, or the predicted cost-to-go.
    pub fn start_score(&self, g: usize, x: &SVector<f64, NX>) -> f64 {
        let start = self.gait_start[g];
        match (&self.gait_choice, self.start_values.get(g)) {
            (GaitChoice::NearestStart, _) | (_, None) => self.inner.distance2(start, x),
            (GaitChoice::ValueMetric, Some(v)) => v.excess(&(x - self.inner.models[start].x)),
            (GaitChoice::CostToGo, Some(v)) => v.cost_to_go(&(x - self.inner.models[start].x)),
        }
    }

    /// The least [`Self::start_score`] over the gaits.
    pub fn nearest_start_score(&self, x: &SVector<f64, NX>) -> f64 {
        (0..self.num_gaits()).map(|g| self.start_score(g, x)).fold(f64::INFINITY, f64::min)
    }

    /// The model of gait `g` nearest to `x` in the controller's metric (the
    /// first of equally near ones): [`Self::nearest_in_gait_from`] the gait's
    /// first model.
    pub fn nearest_in_gait(&self, g: usize, x: &SVector<f64, NX>) -> usize {
        self.nearest_in_gait_from(g, x, self.gait_start[g])
    }

    /// The model of gait `g` nearest to `x` in the controller's metric (the
    /// first of equally near ones), over the gait's models in blocks of
    /// [`NEAREST_BLOCK`] that the compiler vectorises; the same squared
    /// distances as [`LocalModelController::distance2`], bit for bit.
    ///
    /// `candidate` (a model index, clamped into the gait) only saves work.
    /// Its block is searched first; with `p` the nearest model found there
    /// and `r` the least distance found so far, a block all of whose models
    /// are farther than `|x - p| + r` from `p` holds no model nearer than `r`
    /// (the triangle inequality) and is skipped. The bound carries a
    /// relative margin of 1e-9 and an absolute one of 1e-150, far above the
    /// rounding of the distances, so the model found is the one of the search
    /// over every block.
    pub fn nearest_in_gait_from(&self, g: usize, x: &SVector<f64, NX>, candidate: usize) -> usize {
        let (start, end) = (self.gait_start[g], self.gait_start[g + 1]);
        let blocks = (end - start).div_ceil(NEAREST_BLOCK);
        let first_block = (candidate.clamp(start, end - 1) - start) / NEAREST_BLOCK;
        // the least (squared distance, index), the distances ordered by `total_cmp`
        let mut best = (f64::INFINITY, usize::MAX);
        let search = |b: usize, best: &mut (f64, usize)| {
            let (i0, acc) = self.block_distances(start, end, b, x);
            for (k, d) in acc.iter().enumerate().take(end - i0) {
                if best.1 == usize::MAX || d.total_cmp(&best.0).then((i0 + k).cmp(&best.1)).is_lt() {
                    *best = (*d, i0 + k);
                }
            }
        };
        search(first_block, &mut best);
        let pivot = best.1;
        let reach = &self.gait_reach(g)[(pivot - start) * blocks..(pivot - start + 1) * blocks];
        // NaN for a non-finite x: then no block is skipped
        let to_pivot = best.0.sqrt();
        let mut bound = 2.0 * to_pivot * (1.0 + 1e-9) + 1e-150;
        for (b, far) in reach.iter().enumerate() {
            if b == first_block || *far > bound {
                continue;
            }
            let before = best.1;
            search(b, &mut best);
            if best.1 != before {
                bound = (to_pivot + best.0.sqrt()) * (1.0 + 1e-9) + 1e-150;
            }
        }
        best.1
    }

    /// The first index of block `b` of the gait's models `start..end` and
    /// the squared distances from `x` to them (a short last block padded
    /// with `x` itself, distance 0).
    fn block_distances(
        &self,
        start: usize,
        end: usize,
        b: usize,
        x: &SVector<f64, NX>,
    ) -> (usize, [f64; NEAREST_BLOCK]) {
        let n = self.inner.models.len();
        let w = &self.inner.weights;
        let i0 = start + b * NEAREST_BLOCK;
        let len = (end - i0).min(NEAREST_BLOCK);
        let mut acc = [0.0f64; NEAREST_BLOCK];
        for j in 0..NX {
            let col = &self.columns[j * n + i0..j * n + i0 + len];
            let mut padded = [x[j]; NEAREST_BLOCK];
            let block: &[f64; NEAREST_BLOCK] = match col.try_into() {
                Ok(b) => b,
                Err(_) => {
                    padded[..len].copy_from_slice(col);
                    &padded
                }
            };
            let (xj, wj) = (x[j], w[j]);
            for k in 0..NEAREST_BLOCK {
                let d = (block[k] - xj) * wj;
                acc[k] += d * d;
            }
        }
        (i0, acc)
    }

    /// The model of gait `g` at `time_since_event` on its grid (wrapped
    /// over the period): the candidate of the within-gait search.
    fn model_at_phase(&self, g: usize, time_since_event: f64) -> usize {
        let len = self.gait_start[g + 1] - self.gait_start[g];
        // saturating: a negative or NaN time gives the first model
        self.gait_start[g] + ((time_since_event / self.gait_dt[g]).round() as usize) % len
    }

    /// The model after `i` along gait `g`'s orbit (its first after its last).
    fn next_in_gait(&self, g: usize, i: usize) -> usize {
        if i + 1 < self.gait_start[g + 1] { i + 1 } else { self.gait_start[g] }
    }

    /// The table of gait `g` that [`Self::nearest_in_gait_from`] skips by.
    fn gait_reach(&self, g: usize) -> &[f64] {
        self.reach[g].get_or_init(|| {
            let (start, end) = (self.gait_start[g], self.gait_start[g + 1]);
            let blocks = (end - start).div_ceil(NEAREST_BLOCK);
            let mut reach = vec![f64::INFINITY; (end - start) * blocks];
            for c in start..end {
                for k in start..end {
                    let d = self.inner.metric_distance2(&self.inner.models[c].x, &self.inner.models[k].x).sqrt();
                    let r = &mut reach[(c - start) * blocks + (k - start) / NEAREST_BLOCK];
                    *r = r.min(d);
                }
            }
            reach
        })
    }

    /// A policy that walks gait `g` (nearest model within it, sampled at the
    /// gait's grid step) whatever the state, as the per-step mode does after
    /// [`Self::choose_gait`], borrowing the library: the predictions of
    /// [`LookaheadLibrary`].
    pub fn walk_gait(&self, g: usize) -> GaitWalker<'_, NX, NU> {
        GaitWalker { library: self, gait: g.min(self.gait_dt.len() - 1), last: None }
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
                let d2 = |g: usize| self.start_score(g, x);
                let nearest = (0..self.num_gaits()).min_by(|a, b| d2(*a).total_cmp(&d2(*b))).unwrap_or(0);
                let g = match previous {
                    Some((_, prev)) if d2(prev) <= self.switch_margin * self.switch_margin * d2(nearest) => prev,
                    _ => nearest,
                };
                self.step_gait = Some((ctx.events, g));
                g
            }
        };
        let last = self.inner.last_model;
        let candidate = if self.last_gait == gait && self.gait_of_model.get(last) == Some(&gait) {
            self.next_in_gait(gait, last)
        } else {
            self.model_at_phase(gait, ctx.time_since_event)
        };
        let i = self.nearest_in_gait_from(gait, x, candidate);
        self.inner.last_model = i;
        self.last_gait = gait;
        self.inner.control_of(i, x)
    }

    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        Some(next_grid_sample(time_since_event, self.gait_dt[self.last_gait]))
    }
}

/// The first multiple of `period` after `time_since_event` (a sample
/// exactly on the grid, to 1e-9 of a period, counts as taken).
fn next_grid_sample(time_since_event: f64, period: f64) -> f64 {
    ((time_since_event / period + 1e-9).floor() + 1.0) * period
}

/// Models per block of [`LibraryController::nearest_in_gait`].
pub const NEAREST_BLOCK: usize = 8;

/// One gait of a [`LibraryController`], walked whatever the state
/// ([`LibraryController::walk_gait`]).
#[derive(Debug, Clone, Copy)]
pub struct GaitWalker<'a, const NX: usize, const NU: usize> {
    library: &'a LibraryController<NX, NU>,
    gait: usize,
    last: Option<usize>,
}

impl<const NX: usize, const NU: usize> Policy<NX, NU> for GaitWalker<'_, NX, NU> {
    fn control(&mut self, _t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        let candidate = match self.last {
            Some(i) => self.library.next_in_gait(self.gait, i),
            None => self.library.model_at_phase(self.gait, ctx.time_since_event),
        };
        let i = self.library.nearest_in_gait_from(self.gait, x, candidate);
        self.last = Some(i);
        self.library.inner.control_of(i, x)
    }

    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        Some(next_grid_sample(time_since_event, self.library.gait_dt[self.gait]))
    }
}

/// A library controller that chooses each step's gait by one step of
/// lookahead on a model of the plant (not part of the paper).
///
/// At the first sample of every step (after each impact, and at the start)
/// the step is simulated, on `system` without disturbances, once with the
/// models of every gait of the library (each as [`LibraryController::choose_gait`]
/// would walk it) up to the next impact; the gait whose predicted next
/// post-impact state is nearest to the library (the least
/// [`LibraryController::nearest_start_score`] over all gaits) is walked. A
/// prediction that falls, or has no impact within
/// [`LookaheadLibrary::horizon_periods`] periods of its gait, scores
/// infinity; if every prediction does, the library's own per-step choice is
/// kept. [`LookaheadLibrary::switch_margin`] keeps the last step's gait
/// unless another's score is lower by more than the factor squared (the
/// scores are squared distances).
///
/// The nearest-start choice of the per-step [`LibraryController`] looks at
/// the state only; after a push the state is far from every orbit start
/// (for the biped after a 50 N s push: 0.335 to 0.461 in the scaled
/// metric, against 0.065 between neighbouring gaits' starts) and the nearest
/// start is not the gait that recovers (0.5 m/s, 0.335 away, falls; 0.6 m/s,
/// 0.339 away, recovers). The lookahead asks which gait's step brings the walker
/// back near the library.
#[derive(Clone)]
pub struct LookaheadLibrary<Sys: hybrid_core::SimulationModel<NX, NU>, const NX: usize, const NU: usize> {
    applied: LibraryController<NX, NU>,
    system: Sys,
    settings: SimSettings,
    decided_at: Option<usize>,
    last_choice: Option<usize>,
    margin: f64,
    /// Longest predicted step, in periods of its gait, default 3.
    pub horizon_periods: f64,
    /// Every decision, in order.
    pub decisions: Vec<LookaheadDecision>,
    step_check: Option<StepCheck<NX, NU, Sys::Frame>>,
    step_watch: Option<StepCheck<NX, NU, Sys::Frame>>,
    redecide_threshold: Option<f64>,
    /// The chosen gait's prediction: its start (time since the event), its
    /// simulator step and its states at those steps.
    plan: Option<(f64, f64, Vec<SVector<f64, NX>>)>,
    preference: Option<(Vec<usize>, f64)>,
    steps_per_sample: usize,
}

/// One gait choice of [`LookaheadLibrary`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LookaheadDecision {
    /// Events before the step.
    pub events: usize,
    /// Time since the last event at the decision \[s\] (0: at the impact).
    pub time_since_event: f64,
    /// The gait chosen (`None`: every prediction fell; the library's own choice).
    pub gait: Option<usize>,
    /// Every gait's score (infinity: the prediction fell or failed the step check).
    pub scores: Vec<f64>,
}

/// A test of a predicted step (a recorded [`sim::Run`] of a model whose
/// reference frame is a `Frame`): `true` if admissible.
pub type StepCheck<const NX: usize, const NU: usize, Frame> =
    std::sync::Arc<dyn Fn(&sim::Run<NX, NU, Frame>) -> bool + Send + Sync>;

impl<Sys: hybrid_core::SimulationModel<NX, NU>, const NX: usize, const NU: usize> std::fmt::Debug
    for LookaheadLibrary<Sys, NX, NU>
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LookaheadLibrary")
            .field("gaits", &self.applied.num_gaits())
            .field("margin", &self.margin)
            .field("horizon_periods", &self.horizon_periods)
            .field("step_check", &self.step_check.is_some())
            .field("step_watch", &self.step_watch.is_some())
            .field("decisions", &self.decisions.len())
            .field("redecide_threshold", &self.redecide_threshold)
            .field("preference", &self.preference)
            .finish()
    }
}

impl<Sys, const NX: usize, const NU: usize> LookaheadLibrary<Sys, NX, NU>
where
    Sys: hybrid_core::SimulationModel<NX, NU>,
{
    /// Lookahead over `library` (its per-step mode's gait choice scores the
    /// predictions), simulating `system` with `settings` (without recording,
    /// unless [`Self::step_check`] or [`Self::redecide`] need the predicted
    /// states). Each decision allocates its predictions' records; the
    /// decisions are kept in [`Self::decisions`] (one per step and per
    /// mid-step decision, for the experiments' reports).
    pub fn new(library: LibraryController<NX, NU>, system: Sys, settings: SimSettings) -> Result<Self, Error> {
        settings.validate().map_err(|e| Error::Invalid(e.to_string()))?;
        let applied = library.per_step();
        Ok(Self {
            applied,
            system,
            settings: SimSettings { record: false, ..settings },
            decided_at: None,
            last_choice: None,
            margin: 1.0,
            horizon_periods: 3.0,
            decisions: Vec::new(),
            step_check: None,
            step_watch: None,
            redecide_threshold: None,
            plan: None,
            preference: None,
            steps_per_sample: 0,
        })
    }

    /// Prefer predicted steps that pass `check` (run on the recorded
    /// prediction, e.g. a contact-feasibility test): the gait is chosen among
    /// those first, and among the steps that do not fall only if none passes.
    pub fn step_check(mut self, check: StepCheck<NX, NU, Sys::Frame>) -> Self {
        self.settings.record = true;
        self.step_check = Some(check);
        self
    }

    /// The step check's early form, shown the recorded prediction after
    /// every sample ([`Simulator::run_watched`]): `false` stops the
    /// prediction as one that fails the check. It must return `false` only
    /// for a run that [`Self::step_check`] fails whatever the rest of the
    /// step (e.g. a contact violation that has already lasted too long).
    /// A stopped step cannot be chosen while another passes the check, and
    /// if none passes, the stopped ones are simulated again to the end for
    /// their scores: the decisions are those of the check alone.
    pub fn step_watch(mut self, watch: StepCheck<NX, NU, Sys::Frame>) -> Self {
        self.step_watch = Some(watch);
        self
    }

    /// Decide again within a step when the state has left the chosen gait's
    /// prediction by more than `threshold` in the controller's metric (a
    /// disturbance: the prediction knows no pushes); `None` (the default):
    /// only at the impacts.
    pub fn redecide(mut self, threshold: Option<f64>) -> Result<Self, Error> {
        if threshold.is_some_and(|d| !(d.is_finite() && d > 0.0)) {
            return Err(Error::Invalid(format!("redecision threshold {threshold:?} must be > 0")));
        }
        if threshold.is_some() {
            self.settings.record = true;
        }
        self.redecide_threshold = threshold;
        Ok(self)
    }

    /// Walk the first gait of `order` (most preferred first, e.g. by the
    /// distance of its speed from the nominal one) whose predicted step
    /// passes the step check and scores at most `limit` (a squared distance,
    /// like the scores): when the walker is back near the library it returns
    /// to the preferred gaits; otherwise (after a push) the best-scored gait
    /// as without a preference.
    pub fn prefer(mut self, order: Vec<usize>, limit: f64) -> Result<Self, Error> {
        if order.iter().any(|g| *g >= self.applied.num_gaits()) || !(limit.is_finite() && limit >= 0.0) {
            return Err(Error::Invalid(format!(
                "a preference needs gait indices below {} and a limit >= 0, got {order:?} and {limit}",
                self.applied.num_gaits()
            )));
        }
        self.preference = Some((order, limit));
        Ok(self)
    }

    /// Simulate each gait's prediction at `k` steps per sample of that
    /// gait's grid ([`LibraryController::gait_dt`] / `k`) instead of at the
    /// simulator step of the settings (`k` = 0, the default): the control
    /// is held between samples, and a prediction that starts on the grid (at
    /// an impact, or at a sample) then steps from sample to sample. Refused
    /// when a gait's step fails [`SimSettings::validate`].
    pub fn steps_per_sample(mut self, k: usize) -> Result<Self, Error> {
        self.steps_per_sample = k;
        for g in 0..self.applied.num_gaits() {
            self.prediction_settings(g)
                .validate()
                .map_err(|e| Error::Invalid(format!("gait {g} at {k} steps per sample: {e}")))?;
        }
        Ok(self)
    }

    /// The simulator settings of gait `g`'s predictions.
    fn prediction_settings(&self, g: usize) -> SimSettings {
        match self.steps_per_sample {
            0 => self.settings,
            k => SimSettings { dt: self.applied.gait_dt(g) / k as f64, ..self.settings },
        }
    }

    /// Hysteresis (>= 1; default 1): see the type's docs.
    pub fn switch_margin(mut self, margin: f64) -> Result<Self, Error> {
        if !(margin.is_finite() && margin >= 1.0) {
            return Err(Error::Invalid(format!("switch margin {margin} must be a number >= 1")));
        }
        self.margin = margin;
        Ok(self)
    }

    /// The library controller that walks the chosen gaits.
    pub fn library(&self) -> &LibraryController<NX, NU> {
        &self.applied
    }

    /// The predicted score of walking the rest of the step from `x`, reached
    /// `time_since_event` after the impact, with gait `g` (infinity if it
    /// falls), whether it passes the step check, and the predicted states at
    /// the simulator's steps (empty unless recording).
    pub fn predict(&self, g: usize, x: &SVector<f64, NX>, time_since_event: f64) -> (f64, bool, Vec<SVector<f64, NX>>) {
        let (score, passes, states, _) = self.prediction(g, x, time_since_event, false);
        (score, passes, states)
    }

    /// [`Self::predict`], and whether the step watch stopped it (`watched`
    /// and a watch set).
    fn prediction(
        &self,
        g: usize,
        x: &SVector<f64, NX>,
        time_since_event: f64,
        watched: bool,
    ) -> (f64, bool, Vec<SVector<f64, NX>>, bool) {
        let Ok(sim) = Simulator::new(&self.system, self.prediction_settings(g)) else {
            return (f64::INFINITY, false, Vec::new(), false);
        };
        let horizon = self.horizon_periods * self.applied.gait_period(g);
        let start = sim::Start { state: *x, time_since_event };
        let until = sim::Until::next_event(horizon);
        let mut walker = self.applied.walk_gait(g);
        let run = match self.step_watch.as_ref().filter(|_| watched) {
            Some(w) => sim.run_watched(&mut walker, start, until, &[], &mut |run| w(run)),
            None => sim.run_from(&mut walker, start, until, &[]),
        };
        if matches!(run.outcome, sim::Outcome::Stopped { .. }) {
            (f64::INFINITY, false, Vec::new(), true)
        } else if run.outcome.survived() && run.events.len() == 1 {
            let passes = self.step_check.as_ref().is_none_or(|c| c(&run));
            (self.applied.nearest_start_score(&run.final_state), passes, run.states, false)
        } else {
            (f64::INFINITY, false, Vec::new(), false)
        }
    }

    fn choose(&mut self, x: &SVector<f64, NX>, ctx: &PolicyContext) -> Option<usize> {
        let tse = ctx.time_since_event;
        let watched: Vec<_> =
            (0..self.applied.num_gaits()).into_par_iter().map(|g| self.prediction(g, x, tse, true)).collect();
        let any_passes = watched.iter().any(|p| p.1);
        // with no step passing, the scores of the stopped ones decide: simulate them to the end
        let mut predicted: Vec<(f64, bool, Vec<SVector<f64, NX>>)> = watched
            .into_par_iter()
            .enumerate()
            .map(
                |(g, (score, passes, states, stopped))| {
                    if stopped && !any_passes { self.predict(g, x, tse) } else { (score, passes, states) }
                },
            )
            .collect();
        // a step that fails the check counts as falling when another passes it
        let scores: Vec<f64> =
            predicted.iter().map(|(s, p, _)| if *p || !any_passes { *s } else { f64::INFINITY }).collect();
        let best =
            (0..scores.len()).filter(|g| scores[*g].is_finite()).min_by(|a, b| scores[*a].total_cmp(&scores[*b]));
        let preferred = self
            .preference
            .as_ref()
            .and_then(|(order, limit)| order.iter().copied().find(|g| predicted[*g].1 && scores[*g] <= *limit));
        let choice = match (preferred, best, self.last_choice) {
            (Some(p), _, _) => Some(p),
            (None, Some(b), Some(prev)) if scores[prev] <= self.margin * self.margin * scores[b] => Some(prev),
            (None, b, _) => b,
        };
        self.plan =
            choice.map(|g| (ctx.time_since_event, self.prediction_settings(g).dt, std::mem::take(&mut predicted[g].2)));
        self.decisions.push(LookaheadDecision {
            events: ctx.events,
            time_since_event: ctx.time_since_event,
            gait: choice,
            scores,
        });
        choice
    }

    /// Scaled distance of `x` from the chosen gait's predicted state at
    /// `time_since_event` (linear between the simulator's steps); `None`
    /// without a plan or past its end.
    fn deviation(&self, x: &SVector<f64, NX>, time_since_event: f64) -> Option<f64> {
        let (t0, dt, states) = self.plan.as_ref()?;
        let s = (time_since_event - t0) / dt;
        let k = s.floor();
        if !(k >= 0.0) || k as usize + 1 >= states.len() {
            return None;
        }
        let (k, a) = (k as usize, s - k);
        let predicted = states[k] * (1.0 - a) + states[k + 1] * a;
        Some(self.applied.models().metric_distance2(x, &predicted).sqrt())
    }
}

impl<Sys, const NX: usize, const NU: usize> Policy<NX, NU> for LookaheadLibrary<Sys, NX, NU>
where
    Sys: hybrid_core::SimulationModel<NX, NU>,
{
    fn control(&mut self, t: f64, x: &SVector<f64, NX>, ctx: &PolicyContext) -> SVector<f64, NU> {
        let disturbed = self.redecide_threshold.is_some_and(|d| {
            self.decided_at == Some(ctx.events) && self.deviation(x, ctx.time_since_event).is_some_and(|e| e > d)
        });
        if self.decided_at != Some(ctx.events) || disturbed {
            self.decided_at = Some(ctx.events);
            if let Some(g) = self.choose(x, ctx) {
                self.applied.choose_gait(g, ctx.events);
            }
        }
        let u = self.applied.control(t, x, ctx);
        self.last_choice = Some(self.applied.last_gait());
        u
    }

    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        self.applied.next_sample(time_since_event)
    }
}
