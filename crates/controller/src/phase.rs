//! Eq. (30) as a function of the state alone: the local models
//! interpolated along the orbit at the phase of the state.

use hybrid_core::{Policy, PolicyContext};
use nalgebra::{SMatrix, SVector};
use serde::Serialize;

use crate::{Error, LocalModel};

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
