//! Libraries of gaits: the controller that picks a gait and a model, and
//! the blend of two neighbouring gaits.

use hybrid_core::{Policy, PolicyContext};
use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use crate::local_model::{LocalModelController, Metric, Selection};
use crate::sample_hold::next_grid_sample;
use crate::{Error, LocalModel};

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

/// The controller of a trajectory library (the paper's section 5, future
/// work): eq. (30) over the local models of several optimal periodic
/// trajectories (gaits), each sampled on its own DDP grid.
///
/// At every sample the nearest model over *all* gaits is chosen (with the
/// inner controller's metric and selection); the next sample is taken at the
/// next grid time, counted from the last impact, of the gait that model
/// belongs to (gaits differ in period, so in grid step). With a one-gait
/// library this is exactly [`SampleHold`](crate::SampleHold) of a [`LocalModelController`].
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
    /// `NEAREST_BLOCK` (8) that the compiler vectorises; the same squared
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
    /// [`LookaheadLibrary`](crate::LookaheadLibrary).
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

/// Models per block of [`LibraryController::nearest_in_gait`].
const NEAREST_BLOCK: usize = 8;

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
