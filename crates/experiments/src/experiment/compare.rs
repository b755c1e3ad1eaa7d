//! `evaluate compare`: the single gait, the library controllers and the PD
//! servos side by side, the basin figure, the library's gait selection and
//! the lookahead's gaits.

use biped5::{NU, NX};
use std::path::Path;

use biped5::HipForce;
use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;
use sim::{Policy, Push, Simulator};

use crate::Reporter;
use crate::artifact::{self};
use crate::closed_loop::{CaseResult, Controller, Criterion, Feasibility, Setup, ground_form, lookahead_controller};
use crate::pipeline::BipedPush;
use crate::sweeps::all_limits;

use super::Options;
use super::scenario::*;

/// One row of `evaluate compare`.
#[derive(Debug, Clone, Serialize)]
pub struct CompareRow {
    /// `single`, `library`, the PD servos (and the variants in `extra_rows`).
    pub controller: String,
    /// Which controller of this crate the row is.
    pub implementation: &'static str,
    /// Push forward, backward [N s], slope up, down \[degrees\]: the physical test's limits.
    pub physical: [f64; 4],
    /// The same four with the pinned-foot model (no fall).
    pub pinned_foot: [f64; 4],
    /// Integral of u^T u dt over the horizon per paper case.
    pub torque_cost: std::collections::BTreeMap<String, f64>,
    /// Whether the run of each paper case survived (physical test).
    pub survived: std::collections::BTreeMap<String, bool>,
    /// Contact feasibility of the normal-walking run.
    pub normal_feasibility: Feasibility,
}

#[derive(Serialize)]
struct CompareArtifact {
    schema: &'static str,
    default_controller: &'static str,
    paper_pd_controller: &'static str,
    horizon: f64,
    incline_ground: String,
    gaits_in_library: usize,
    rows: Vec<CompareRow>,
    extra_rows: Vec<CompareRow>,
    selection: Vec<SelectionReport>,
    lookahead: Vec<LookaheadReport>,
    basin: Vec<(String, usize, usize)>,
}

/// The gaits the lookahead library controller (the "library" row) walked
/// in one run.
#[derive(Debug, Clone, Serialize)]
pub struct LookaheadReport {
    /// What was run, e.g. "push +40 N s".
    pub case: String,
    /// Whether it survived (physical test).
    pub survived: bool,
    /// Why it ended early.
    pub fell: Option<String>,
    /// Every decision that changed the gait: time \[s\], the gait's speed
    /// [m/s] and slope \[degrees\], and whether it was taken within a step
    /// (the state had left the prediction) rather than at an impact.
    pub switches: Vec<(f64, f64, f64, bool)>,
    /// Decisions in all (one per step, plus those within steps).
    pub decisions: usize,
}

/// Runs the lookahead library controller of `s` for `duration` on
/// `slope_deg` with `pushes` (physical test) and reports the gaits it walked.
pub fn lookahead_report(
    s: &Setup<'_>,
    case: String,
    slope_deg: f64,
    pushes: &[BipedPush],
    duration: f64,
) -> crate::Result<LookaheadReport> {
    let lib = s.library.ok_or_else(|| crate::bad_input("the lookahead report needs `--library`"))?;
    let gaits = crate::closed_loop::gaits_on(lib, Some(slope_deg));
    let mut c = lookahead_controller(lib, s.gait, s.cfg, slope_deg)?;
    let plant = s.plant(slope_deg)?;
    let sim = Simulator::new(&plant, s.settings(false, Criterion::Physical))?;
    let run = sim.run(&mut c, &SVector::from(s.gait.ddp.states[0]), duration, pushes);
    let mut switches = Vec::new();
    let mut last = None;
    for d in &c.decisions {
        let Some(k) = d.gait else { continue };
        if last != Some(k) {
            let t0 = if d.events == 0 { 0.0 } else { run.events[d.events - 1].time };
            switches.push((t0 + d.time_since_event, gaits[k].speed, gaits[k].slope_degrees, d.time_since_event > 0.0));
            last = Some(k);
        }
    }
    Ok(LookaheadReport {
        case,
        survived: run.outcome.survived(),
        fell: run.outcome.reason(),
        switches,
        decisions: c.decisions.len(),
    })
}

/// Which gaits the library controller uses along one run.
#[derive(Debug, Clone, Serialize)]
pub struct SelectionReport {
    /// Ground slope of the run \[degrees\].
    pub slope: f64,
    /// Samples of the controller.
    pub samples: usize,
    /// Changes of the gait between consecutive samples.
    pub gait_switches: usize,
    /// The gait used most: speed [m/s], slope \[degrees\], fraction of the samples.
    pub most_used: (f64, f64, f64),
    /// Distinct gaits used.
    pub gaits_used: usize,
    /// Whether the run survived (physical test).
    pub survived: bool,
}

/// Logs the gait the library controller chose at every sample.
struct SelectionLog {
    inner: controller::LibraryController<NX, NU>,
    log: Vec<usize>,
}

impl Policy<NX, NU> for SelectionLog {
    fn control(&mut self, t: f64, x: &SVector<f64, 10>, ctx: &sim::PolicyContext) -> SVector<f64, 5> {
        let u = self.inner.control(t, x, ctx);
        self.log.push(self.inner.last_gait());
        u
    }
    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        self.inner.next_sample(time_since_event)
    }
}

/// Runs the (scaled) library controller of `s` on `slope_deg` (physical
/// test) and reports its gait selection.
pub fn library_selection(s: &Setup<'_>, slope_deg: f64, horizon: f64) -> crate::Result<SelectionReport> {
    let lib = s.library.ok_or_else(|| crate::bad_input("the gait selection report needs `--library`"))?;
    let plant = s.plant(slope_deg)?;
    let sim = Simulator::new(&plant, s.settings(false, Criterion::Physical))?;
    let mut p =
        SelectionLog { inner: crate::closed_loop::library_controller(lib, s.cfg, true, None)?, log: Vec::new() };
    let run = sim.run(&mut p, &SVector::from(s.gait.ddp.states[0]), horizon, &[]);
    let log = &p.log;
    let switches = log.windows(2).filter(|w| w[0] != w[1]).count();
    let mut counts = vec![0usize; lib.gaits.len()];
    for i in log {
        counts[*i] += 1;
    }
    let (best, n) = counts.iter().enumerate().max_by_key(|(_, c)| **c).map_or((0, 0), |(i, c)| (i, *c));
    Ok(SelectionReport {
        slope: slope_deg,
        samples: log.len(),
        gait_switches: switches,
        most_used: (lib.gaits[best].speed, lib.gaits[best].slope_degrees, n as f64 / log.len().max(1) as f64),
        gaits_used: counts.iter().filter(|c| **c > 0).count(),
        survived: run.outcome.survived(),
    })
}

/// Survival (physical test) over the grid of (push impulse -60..60 N s by
/// 7.5, push start within one period after `at`, by tenths) for each
/// controller of `list` ([`crate::basin`]): one panel per controller (the
/// basin figure).
fn basin_figure(
    s: &Setup<'_>,
    list: &[(&str, Controller)],
    at: f64,
    window: f64,
    path: &Path,
) -> crate::Result<Vec<(String, usize, usize)>> {
    let maps = list
        .iter()
        .map(|(_, c)| {
            let grid =
                crate::basin::BasinGrid { at, window, ..crate::basin::BasinGrid::uniform(*c, 17, 60.0, 10, s.cfg)? };
            crate::basin::BasinFile::compute(s, &grid, None, &crate::Quiet)
        })
        .collect::<crate::Result<Vec<_>>>()?;
    let named: Vec<(&str, &crate::basin::BasinFile)> = list.iter().map(|(n, _)| *n).zip(&maps).collect();
    crate::basin::figure(&named, path)?;
    Ok(named.iter().map(|(n, m)| ((*n).to_string(), m.survived_count, m.survived.len())).collect())
}

/// `evaluate compare`: the single-gait controller, the library controller and
/// the four PD servos side by side, by the physical test and with the
/// pinned-foot model. "single" is the headline single-gait controller
/// (`phase-interpolated` by default); "library" is the lookahead library
/// controller (`library-lookahead`: eq. 30 within the gait that one step of
/// lookahead chooses, over the gaits of the ground's grid slope, with the
/// scaled metric of `single-scaled`); `extra_rows` hold the paper's literal
/// method (when given), the paper's Euclidean single gait, the scaled-metric
/// single gait, eq. (30) over all gaits (`library-nearest`) and its
/// Euclidean, terrain and per-step variants. Also: the basin figure
/// (single, `library-step`, lookahead), the literal library's gait
/// selection on three slopes, and the gaits the lookahead walks after
/// pushes just beyond the single gait's limits and on the incline.
pub fn compare(s: &Setup<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let (cfg, g) = (s.cfg, s.gait);
    let lib = s.library.ok_or_else(|| crate::bad_input("`evaluate compare` needs `--library results/library.json`"))?;
    let e = &cfg.evaluation;
    let horizon = o.horizon.unwrap_or(e.torque_cost_horizon);
    let at = e.push_at.min(horizon / 2.0);
    let window = o.horizon.map_or(e.survival_window, |h| h - at);
    let slope_horizon = o.horizon.unwrap_or(e.incline_duration);
    let single = s.default_controller();
    let mut named: Vec<(&str, Controller)> = vec![
        ("single", single),
        ("library", Controller::LibraryLookahead),
        ("pd", Controller::Pd),
        ("pd+ff", Controller::PdFf),
        ("pd-reset", Controller::PdReset),
        ("pd-reset+ff", Controller::PdResetFf),
    ];
    let main_rows = named.len();
    if s.literal.is_some() {
        named.push(("paper-literal", Controller::PaperLiteral));
    }
    named.extend([
        ("single-euclidean", Controller::Proposed),
        ("single-scaled", Controller::ProposedScaled),
        ("library-nearest", Controller::Library),
        ("library-euclidean", Controller::LibraryEuclidean),
        ("library-terrain", Controller::LibraryTerrain),
        ("library-step", Controller::LibraryStep),
    ]);
    let list: Vec<Controller> = named.iter().map(|(_, c)| *c).collect();
    let basin_list = [
        ("single", single),
        ("library-step", Controller::LibraryStep),
        ("library (lookahead)", Controller::LibraryLookahead),
        ("single, scaled metric", Controller::ProposedScaled),
    ];
    // the sweeps, the basin maps and the selection runs side by side
    let ((results, [pl, sl, plp, slp]), (basin, selection)) = rayon::join(
        || rayon::join(|| paper_cases(s, &list, horizon, at), || all_limits(s, &list, at, window, slope_horizon)),
        || {
            rayon::join(
                || basin_figure(s, &basin_list, at, window, &out.join("basin.svg")),
                || {
                    [0.0, e.table_incline, e.incline_degrees]
                        .par_iter()
                        .map(|slope| library_selection(s, *slope, horizon))
                        .collect::<crate::Result<Vec<SelectionReport>>>()
                },
            )
        },
    );
    let (results, basin, selection) = (results?, basin?, selection?);
    let rows: Vec<CompareRow> = named
        .iter()
        .enumerate()
        .map(|(i, (name, c))| {
            let mine: Vec<&CaseResult> = results.iter().filter(|r| r.controller == c.name()).collect();
            CompareRow {
                controller: (*name).into(),
                implementation: c.name(),
                physical: [pl[i].1.value, pl[i].2.value, sl[i].1.value, sl[i].2.value],
                pinned_foot: [plp[i].1.value, plp[i].2.value, slp[i].1.value, slp[i].2.value],
                torque_cost: mine.iter().map(|r| (r.case.clone(), r.torque_cost)).collect(),
                survived: mine.iter().map(|r| (r.case.clone(), r.survived)).collect(),
                normal_feasibility: mine
                    .iter()
                    .find(|r| r.case == "normal")
                    .map(|r| r.feasibility)
                    .expect("every controller ran the normal case"),
            }
        })
        .collect();
    if rep.wants_lines() {
        rep.line(&format!(
            "single gait ({:.2} m/s, {} deg) vs a library of {} gaits; torque cost over {horizon} s (physical test), limits ({} N s and {} degree steps from 0; physical test | pinned-foot model; the slopes: {}):",
            g.speed,
            g.slope_degrees,
            lib.gaits.len(),
            e.sweep_push_resolution,
            e.sweep_slope_resolution,
            ground_form(cfg)
        ));
        rep.line(&format!(
            "  {:<18} {:>9} {:>9} {:>9} | {:>7} {:>7} {:>6} {:>6} | {:>7} {:>7} {:>6} {:>6} | {:>6} {:>6} {:>6}",
            "controller",
            "normal",
            "push-5",
            "incl-3",
            "push+",
            "push-",
            "up",
            "down",
            "push+",
            "push-",
            "up",
            "down",
            "pull",
            "slip",
            "CoP"
        ));
        for r in &rows {
            let tc = |k: &str| {
                let v = r.torque_cost.get(k).copied().unwrap_or(f64::NAN);
                if r.survived.get(k).copied().unwrap_or(false) { format!("{v:.0}") } else { "ended".into() }
            };
            rep.line(&format!(
                "  {:<18} {:>9} {:>9} {:>9} | {:>7.1} {:>7.1} {:>6.1} {:>6.1} | {:>7.1} {:>7.1} {:>6.1} {:>6.1} | {:>5.1}% {:>5.1}% {:>5.1}%",
                r.controller,
                tc("normal"),
                tc("push-5"),
                tc("incline-3"),
                r.physical[0],
                r.physical[1],
                r.physical[2],
                r.physical[3],
                r.pinned_foot[0],
                r.pinned_foot[1],
                r.pinned_foot[2],
                r.pinned_foot[3],
                100.0 * r.normal_feasibility.pulling,
                100.0 * r.normal_feasibility.slipping,
                100.0 * r.normal_feasibility.cop_outside
            ));
        }
        for (name, n, of) in &basin {
            rep.line(&format!(
                "basin (impulse -60..60 N s x push time over one period, physical test): {name} survived {n} of {of}"
            ));
        }
        rep.line(&format!("gait selection of the library controller (scaled metric) over {horizon} s:"));
        for r in &selection {
            rep.line(&format!(
                "  slope {:>5.1} deg: {} samples, {} gait switches, {} gaits used, most used ({:.2} m/s, {:.0} deg) {:.0}% of the samples, {}",
                r.slope,
                r.samples,
                r.gait_switches,
                r.gaits_used,
                r.most_used.0,
                r.most_used.1,
                100.0 * r.most_used.2,
                if r.survived { "survived" } else { "ended" }
            ));
        }
    }
    let beyond = |limit: f64| limit + 2.0 * e.sweep_push_resolution;
    let cases = [
        (format!("push {:+.1} N s", beyond(pl[0].1.value)), 0.0, beyond(pl[0].1.value)),
        (format!("push {:+.1} N s", -beyond(pl[0].2.value)), 0.0, -beyond(pl[0].2.value)),
        (format!("{} deg incline", e.incline_degrees), e.incline_degrees, 0.0),
    ];
    let lookahead: Vec<LookaheadReport> = cases
        .par_iter()
        .map(|(case, slope, j)| {
            let pushes: Vec<BipedPush> =
                if *j == 0.0 { vec![] } else { vec![Push::impulse(at, e.push_duration, HipForce::new(*j, 0.0))] };
            let duration = if *j == 0.0 { slope_horizon } else { at + window };
            lookahead_report(s, case.clone(), *slope, &pushes, duration)
        })
        .collect::<crate::Result<_>>()?;
    if rep.wants_lines() {
        rep.line("gaits the library controller (lookahead) walked, (speed m/s, slope deg) from time s, * = decided within a step:");
        for r in &lookahead {
            let path: Vec<String> = r
                .switches
                .iter()
                .map(|(t, v, s, mid)| format!("{t:.2}{} ({v:.1}, {s:.0})", if *mid { "*" } else { "" }))
                .collect();
            rep.line(&format!(
                "  {}: {} ({} decisions): {}",
                r.case,
                r.fell.as_deref().map_or("survived".to_string(), |f| format!("ended: {f}")),
                r.decisions,
                path.join(" -> ")
            ));
        }
    }
    let (rows, extra_rows) = {
        let mut rows = rows;
        let extra = rows.split_off(main_rows);
        (rows, extra)
    };
    let art = CompareArtifact {
        schema: "evaluate-compare/3",
        default_controller: single.name(),
        paper_pd_controller: Controller::PAPER_PD.name(),
        horizon,
        incline_ground: ground_form(cfg),
        gaits_in_library: lib.gaits.len(),
        rows,
        extra_rows,
        selection,
        lookahead,
        basin,
    };
    artifact::write_json(&out.join("evaluate-compare.json"), &art)?;
    rep.summary(&serde_json::to_value(&art)?);
    if rep.wants_lines() {
        rep.line(&format!("wrote {}/evaluate-compare.json", out.display()));
    }
    Ok(())
}

/// `evaluate compare`.
pub(super) struct CompareExperiment;

impl super::Experiment for CompareExperiment {
    fn name(&self) -> &'static str {
        "compare"
    }
    fn about(&self) -> &'static str {
        "the single gait against the library controllers and the PD servos (needs a library)"
    }
    fn needs_library(&self) -> bool {
        true
    }
    fn run(&self, ctx: &super::Context<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
        compare(&ctx.setup()?, o, out, rep)
    }
}
