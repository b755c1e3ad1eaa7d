//! The limit sweeps: each controller's largest push and steepest slope,
//! scanned upward so that a survival that is not monotone never reports a
//! limit above a failure (docs/model.md section 11), by the physical test
//! and with the pinned-foot model, the runs that answer both shared.

use biped5::HipForce;
use rayon::prelude::*;
use serde::Serialize;
use sim::Push;

use crate::Reporter;
use crate::closed_loop::{Controller, Criterion, Setup, ground_form};
use crate::config::Config;

/// The runs of one set of limit sweeps (one push time and window, one
/// slope duration), by controller, sweep and signed magnitude, under both
/// criteria. A run that survives the physical test survives the pinned-foot
/// model (it is the same run to its end), and one that falls without the
/// physical limits fails the physical test too (it either breaks a limit
/// first or falls the same way), so such a run answers both and is
/// simulated once. Run the physical sweeps first: their survivors answer
/// the pinned-foot sweeps.
#[derive(Debug, Default)]
pub(crate) struct SweepRuns(std::sync::Mutex<SweepRunMap>);

/// [`SweepRuns`]' answers by (controller, slope sweep, magnitude's bits):
/// (physical, pinned-foot), each if known.
pub(crate) type SweepRunMap = std::collections::HashMap<(Controller, bool, u64), (Option<bool>, Option<bool>)>;

impl SweepRuns {
    /// Whether `c` survives the push (`slope`: the slope) of signed
    /// magnitude `m` by `criterion`: from an earlier run that answers it,
    /// else from `run` (a run that cannot be simulated fails).
    pub(crate) fn survives(
        &self,
        c: Controller,
        slope: bool,
        m: f64,
        criterion: Criterion,
        run: impl FnOnce() -> crate::Result<bool>,
    ) -> bool {
        let key = (c, slope, m.to_bits());
        let known = self.lock().get(&key).copied().and_then(|(physical, pinned)| match criterion {
            Criterion::Physical => physical.or(pinned.filter(|p| !p)),
            Criterion::PinnedFoot => pinned.or(physical.filter(|p| *p)),
        });
        if let Some(ok) = known {
            return ok;
        }
        let Ok(v) = run() else { return false };
        let mut map = self.lock();
        let entry = map.entry(key).or_default();
        match criterion {
            Criterion::Physical => entry.0 = Some(v),
            Criterion::PinnedFoot => entry.1 = Some(v),
        }
        v
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, SweepRunMap> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// A limit found by [`scan`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Limit {
    /// The largest magnitude below the first failure \[N s or degrees\] (0 if
    /// the first tried fails).
    pub value: f64,
    /// No magnitude up to the search's largest failed: the limit is the
    /// search range's, not the controller's.
    pub capped: bool,
}

/// The limit of `ok` on the grid `resolution, 2 resolution, ..` up to
/// `max` (and `max` itself): the largest magnitude below the first one that
/// fails, scanned upward in parallel batches. Survival need not be monotone
/// in the magnitude, and a limit found so is never above a failure on the
/// grid: every magnitude below it survived. `ok(0)` is assumed.
pub(crate) fn scan(max: f64, resolution: f64, ok: impl Fn(f64) -> bool + Sync) -> Limit {
    let n = (max / resolution + 1e-9).floor() as usize;
    let mut grid: Vec<f64> = (1..=n).map(|k| k as f64 * resolution).collect();
    if grid.last().is_none_or(|m| max - m > 1e-9 * max) {
        grid.push(max);
    }
    let batch = 2 * rayon::current_num_threads().max(1);
    for (b, chunk) in grid.chunks(batch).enumerate() {
        if let Some(i) = chunk.par_iter().position_first(|m| !ok(*m)) {
            let k = b * batch + i;
            return Limit { value: if k == 0 { 0.0 } else { grid[k - 1] }, capped: false };
        }
    }
    Limit { value: max, capped: true }
}

/// The step of the push sweeps by `criterion` [N s].
pub(crate) fn push_resolution(cfg: &Config, criterion: Criterion) -> f64 {
    match criterion {
        Criterion::Physical => cfg.evaluation.sweep_push_resolution,
        Criterion::PinnedFoot => cfg.evaluation.sweep_push_resolution_pinned_foot,
    }
}

/// The step of the slope sweeps by `criterion` \[degrees\].
pub(crate) fn slope_resolution(cfg: &Config, criterion: Criterion) -> f64 {
    match criterion {
        Criterion::Physical => cfg.evaluation.sweep_slope_resolution,
        Criterion::PinnedFoot => cfg.evaluation.sweep_slope_resolution_pinned_foot,
    }
}

/// Each controller's limits in one sweep's two directions.
pub(crate) type LimitsOf = Vec<(Controller, Limit, Limit)>;

pub(crate) fn push_limits(
    s: &Setup<'_>,
    list: &[Controller],
    at: f64,
    window: f64,
    criterion: Criterion,
    runs: &SweepRuns,
) -> LimitsOf {
    let e = &s.cfg.evaluation;
    let jobs: Vec<(Controller, f64)> = list.iter().flat_map(|c| [(*c, 1.0), (*c, -1.0)]).collect();
    let res: Vec<Limit> = jobs
        .par_iter()
        .map(|(c, sign)| {
            // every probe branches from the same walk up to the push
            let Ok(walk) = s.walk_to(*c, at, s.settings(false, criterion)) else {
                return Limit { value: 0.0, capped: false };
            };
            scan(e.sweep_push_max, push_resolution(s.cfg, criterion), |j| {
                runs.survives(*c, false, sign * j, criterion, || {
                    walk.survives(&[Push::impulse(at, e.push_duration, HipForce::new(sign * j, 0.0))], at + window)
                })
            })
        })
        .collect();
    list.iter().enumerate().map(|(i, c)| (*c, res[2 * i], res[2 * i + 1])).collect()
}

pub(crate) fn slope_limits(
    s: &Setup<'_>,
    list: &[Controller],
    duration: f64,
    criterion: Criterion,
    runs: &SweepRuns,
) -> LimitsOf {
    let e = &s.cfg.evaluation;
    let jobs: Vec<(Controller, f64)> = list.iter().flat_map(|c| [(*c, 1.0), (*c, -1.0)]).collect();
    let res: Vec<Limit> = jobs
        .par_iter()
        .map(|(c, sign)| {
            scan(e.sweep_slope_max, slope_resolution(s.cfg, criterion), |d| {
                runs.survives(*c, true, sign * d, criterion, || s.survives(*c, sign * d, &[], duration, criterion))
            })
        })
        .collect();
    list.iter().enumerate().map(|(i, c)| (*c, res[2 * i], res[2 * i + 1])).collect()
}

/// Every controller's limits: [`push_limits`] and [`slope_limits`] under
/// the physical test and with the pinned-foot model (`[push, slope, push
/// pinned, slope pinned]`), the pushes beside the slopes, each physical
/// sweep before the pinned one ([`SweepRuns`]).
pub(crate) fn all_limits(
    s: &Setup<'_>,
    list: &[Controller],
    at: f64,
    window: f64,
    slope_horizon: f64,
) -> [LimitsOf; 4] {
    let runs = SweepRuns::default();
    let ((pl, plp), (sl, slp)) = rayon::join(
        || {
            let pl = push_limits(s, list, at, window, Criterion::Physical, &runs);
            (pl, push_limits(s, list, at, window, Criterion::PinnedFoot, &runs))
        },
        || {
            let sl = slope_limits(s, list, slope_horizon, Criterion::Physical, &runs);
            (sl, slope_limits(s, list, slope_horizon, Criterion::PinnedFoot, &runs))
        },
    );
    [pl, sl, plp, slp]
}

/// `{controller: {a: limit, b: limit, a_capped, b_capped}}` (capped: the
/// search's largest magnitude survived).
pub(crate) fn limits_json(lim: &LimitsOf, a: &str, b: &str) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    for (c, x, y) in lim {
        m.insert(
            c.name().to_string(),
            serde_json::json!({a: x.value, b: y.value, format!("{a}_capped"): x.capped, format!("{b}_capped"): y.capped}),
        );
    }
    serde_json::Value::Object(m)
}

/// A limit as printed: its value, `(cap)` when the search's largest magnitude survived.
pub(crate) fn limit_cell(l: &Limit, width: usize) -> String {
    let v = format!("{:>width$.1}", l.value);
    if l.capped { format!("{v} (cap)") } else { format!("{v}      ") }
}

/// How a sweep's limits are printed: the heading, the two directions, the
/// unit, the number width and the paper's values.
pub(crate) struct LimitsReport<'a> {
    pub(crate) heading: String,
    pub(crate) directions: (&'a str, &'a str),
    pub(crate) unit: &'a str,
    pub(crate) width: usize,
    pub(crate) paper: &'a str,
}

impl LimitsReport<'_> {
    /// With `run`, the limits of every controller under the physical test
    /// and with the pinned-foot model (`limits(criterion, runs)`, the
    /// physical ones first, sharing their runs), reported and returned as
    /// JSON; without, none.
    pub(crate) fn sweep(
        &self,
        run: bool,
        limits: impl Fn(Criterion, &SweepRuns) -> LimitsOf,
        rep: &dyn Reporter,
    ) -> (Option<serde_json::Value>, Option<serde_json::Value>) {
        if !run {
            return (None, None);
        }
        let runs = SweepRuns::default();
        let physical = limits(Criterion::Physical, &runs);
        self.emit(&physical, &limits(Criterion::PinnedFoot, &runs), rep)
    }

    /// Reports the physical limits beside the pinned-foot ones, and returns both as JSON.
    pub(crate) fn emit(
        &self,
        physical: &LimitsOf,
        pinned: &LimitsOf,
        rep: &dyn Reporter,
    ) -> (Option<serde_json::Value>, Option<serde_json::Value>) {
        let (a, b, u, w) = (self.directions.0, self.directions.1, self.unit, self.width);
        if rep.wants_lines() {
            rep.line(&self.heading);
            rep.line(&format!(
                "  {:<19} physical (the robot's limits kept)        | pinned-foot (no fall)",
                "controller"
            ));
            for ((c, x, y), (_, xp, yp)) in physical.iter().zip(pinned) {
                rep.line(&format!(
                    "  {:<19} {a} {} {u}  {b} {} {u} | {a} {} {u}  {b} {} {u}",
                    c.name(),
                    limit_cell(x, w),
                    limit_cell(y, w),
                    limit_cell(xp, w),
                    limit_cell(yp, w),
                ));
            }
            rep.line(&format!(
                "  (paper: {}; (cap): the largest magnitude searched was survived, so the limit is the search's)",
                self.paper
            ));
        }
        (Some(limits_json(physical, a, b)), Some(limits_json(pinned, a, b)))
    }
}

/// The sweeps' grid, as stored beside their limits.
pub(crate) fn sweep_json(cfg: &Config) -> serde_json::Value {
    let e = &cfg.evaluation;
    serde_json::json!({
        "search": "upward from the resolution in steps of it; the limit is the last magnitude below the first failure",
        "push_max": e.sweep_push_max,
        "push_resolution": e.sweep_push_resolution,
        "push_resolution_pinned_foot": e.sweep_push_resolution_pinned_foot,
        "slope_max": e.sweep_slope_max,
        "slope_resolution": e.sweep_slope_resolution,
        "slope_resolution_pinned_foot": e.sweep_slope_resolution_pinned_foot,
        "slope_ground": ground_form(cfg),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A run that survives the physical test answers the pinned-foot sweep;
    /// a pinned-foot fall answers the physical sweep; neither answers the
    /// other way round; each controller, sweep and signed magnitude is its
    /// own run.
    #[test]
    fn the_sweeps_share_the_runs_that_answer_both_criteria() {
        let runs = SweepRuns::default();
        let count = std::cell::Cell::new(0);
        let run = |survived: bool| {
            let count = &count;
            move || {
                count.set(count.get() + 1);
                Ok(survived)
            }
        };
        let (c, physical, pinned) = (Controller::DEFAULT, Criterion::Physical, Criterion::PinnedFoot);
        // physical survivor: the pinned-foot answer is known
        assert!(runs.survives(c, false, 30.0, physical, run(true)));
        assert!(runs.survives(c, false, 30.0, pinned, run(false)));
        assert_eq!(count.get(), 1);
        // a physical failure says nothing of the pinned foot
        assert!(!runs.survives(c, false, 40.0, physical, run(false)));
        assert!(runs.survives(c, false, 40.0, pinned, run(true)));
        assert_eq!(count.get(), 3);
        // a pinned-foot fall: the physical answer is known
        assert!(!runs.survives(c, false, 50.0, pinned, run(false)));
        assert!(!runs.survives(c, false, 50.0, physical, run(true)));
        assert_eq!(count.get(), 4);
        // a pinned-foot survivor says nothing of the physical test
        assert!(runs.survives(c, false, 60.0, pinned, run(true)));
        assert!(!runs.survives(c, false, 60.0, physical, run(false)));
        assert_eq!(count.get(), 6);
        // the same magnitude backward, as a slope, or of another controller: new runs
        assert!(runs.survives(c, false, -30.0, physical, run(true)));
        assert!(!runs.survives(c, true, 30.0, physical, run(false)));
        assert!(runs.survives(Controller::Pd, false, 30.0, physical, run(true)));
        assert_eq!(count.get(), 9);
        // a run that cannot be simulated fails, and is not kept
        assert!(!runs.survives(c, false, 5.0, physical, || Err(crate::bad_input("no robot"))));
        assert!(runs.survives(c, false, 5.0, physical, run(true)));
        assert_eq!(count.get(), 10);
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 300,
            failure_persistence: None,
            rng_seed: proptest::test_runner::RngSeed::Fixed(5),
            ..ProptestConfig::default()
        })]
        /// Against falls on random intervals of magnitudes (survival not
        /// monotone): every grid magnitude up to the limit survives, the
        /// next one fails unless the limit is the search's largest
        /// (`capped`), and the limit is the one a plain upward loop finds.
        #[test]
        fn the_limit_is_below_the_first_failure_on_the_grid(
            falls in proptest::collection::vec((0.0f64..100.0, 0.0f64..30.0), 0..4),
            resolution in prop_oneof![Just(0.5), Just(0.7), Just(2.0)],
        ) {
            let max = 100.0;
            let ok = |x: f64| !falls.iter().any(|(a, w)| (*a..=a + w).contains(&x));
            let limit = scan(max, resolution, ok);
            let mut grid: Vec<f64> = (1..).map(|k| k as f64 * resolution).take_while(|m| *m <= max + 1e-9).collect();
            if grid.last().is_none_or(|m| max - m > 1e-9) {
                grid.push(max);
            }
            let below: Vec<&f64> = grid.iter().filter(|m| **m <= limit.value).collect();
            prop_assert!(below.iter().all(|m| ok(**m)), "a magnitude below the limit {:?} fails", limit);
            match grid.iter().find(|m| **m > limit.value) {
                Some(next) => prop_assert!(!limit.capped && !ok(*next), "{:?}: {} survives", limit, next),
                None => prop_assert!(limit.capped && limit.value == max),
            }
            let mut plain = Limit { value: max, capped: true };
            let mut last = 0.0;
            for m in &grid {
                if !ok(*m) {
                    plain = Limit { value: last, capped: false };
                    break;
                }
                last = *m;
            }
            prop_assert_eq!(limit, plain);
        }
    }
}
