//! The library controller that predicts the next steps of each candidate
//! gait with the simulator before it switches.

use hybrid_core::{Policy, PolicyContext};
use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;
use sim::{SimSettings, Simulator};

use crate::Error;
use crate::library::LibraryController;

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
