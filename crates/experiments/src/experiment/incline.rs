//! `evaluate incline`: walking onto a slope from flat ground (Fig. 4), the
//! new limit cycle, the steepest slope walked.

use std::path::Path;

use serde::Serialize;

use crate::Reporter;
use crate::closed_loop::{CaseResult, Controller, Setup, ground_form};
use crate::sweeps::{LimitsReport, slope_limits, sweep_json};

use super::Options;
use super::scenario::*;

#[derive(Serialize)]
struct InclineArtifact {
    schema: &'static str,
    default_controller: &'static str,
    paper_pd_controller: &'static str,
    degrees: f64,
    ground: String,
    duration: f64,
    cases: Vec<CaseResult>,
    sweep: Option<serde_json::Value>,
    max_incline: Option<serde_json::Value>,
    max_incline_pinned_foot: Option<serde_json::Value>,
    new_cycle_step_period: Option<f64>,
    new_cycle_speed: Option<f64>,
    paper: serde_json::Value,
}

/// `evaluate incline` (Fig. 4).
pub fn incline(s: &Setup<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let e = &s.cfg.evaluation;
    let deg = o.degrees.unwrap_or(e.incline_degrees);
    let duration = o.horizon.unwrap_or(e.incline_duration);
    let sc = Scenario {
        name: "incline",
        case: format!("incline-{deg}"),
        slope: deg,
        pushes: Vec::new(),
        horizon: duration,
        title: format!("walking onto a {deg} degree slope"),
        mark: None,
        position_title: format!("(a) COM horizontal position rel. to the stance ankle, {deg} degree incline"),
        portrait_title: format!("(b) COM phase portrait on a {deg} degree incline"),
        cop_title: "centre of pressure along the ground (foot: +-0.1 m)",
        marks: Vec::new(),
        figures: ["fig4a.svg", "fig4b.svg"],
        written: "evaluate-incline-<controller>.csv, fig4a, fig4b (.svg, .png)",
    };
    let heading = format!(
        "steepest slope walked for {duration} s ({}; physical test in {} degree steps from 0 | pinned-foot model in {} degree steps):",
        ground_form(s.cfg),
        e.sweep_slope_resolution,
        e.sweep_slope_resolution_pinned_foot
    );
    let report = LimitsReport {
        heading,
        directions: ("uphill", "downhill"),
        unit: "deg",
        width: 5,
        paper: "PD 3 degrees, proposed 30 degrees uphill; the paper reports no downhill limit",
    };
    let (max_incline, max_incline_pinned_foot) =
        report.sweep(o.sweep, |criterion, runs| slope_limits(s, &s.controllers(), duration, criterion, runs), rep);
    if rep.wants_lines() {
        rep.line(&format!(
            "walking onto a {deg} degree slope for {duration} s from the flat gait's start ({}; survival by the physical test):",
            ground_form(s.cfg)
        ));
    }
    let (runs, cases) = scenario_runs(s, &sc, out, rep)?;
    // the new limit cycle: the last two steps of each run
    scenario_figures(
        s,
        &sc,
        &runs,
        "flat-ground limit cycle",
        |label, r, cx, cv| {
            let ev = &r.events;
            let t_from = if ev.len() >= 3 { ev[ev.len() - 3].time } else { 0.0 };
            let cycle = cx.iter().zip(cv).filter(|(a, _)| a.0 >= t_from).map(|(a, b)| (a.1, b.1)).collect();
            (format!("{label}: last two steps"), cycle, crate::plots::Style::Line)
        },
        out,
    )?;
    let ev = &runs[0].1.events;
    let period = (ev.len() >= 3).then(|| (ev[ev.len() - 1].time - ev[ev.len() - 3].time) / 2.0);
    // mean horizontal speed over the last two steps of the default controller's run
    let cycle_speed = (ev.len() >= 3).then(|| {
        let (a, b) = (&ev[ev.len() - 3], &ev[ev.len() - 1]);
        (b.frame[0] - a.frame[0]) / (b.time - a.time)
    });
    if rep.wants_lines() {
        if let (Some(p), Some(v)) = (period, cycle_speed) {
            rep.line(&format!(
                "  {}'s limit cycle on the slope (its last two steps): steps of {p:.3} s (flat ground: {:.3} s) at {v:.3} m/s horizontal",
                s.default_controller().name(),
                s.gait.period
            ));
        }
    }
    let art = InclineArtifact {
        schema: "evaluate-incline/3",
        default_controller: s.default_controller().name(),
        paper_pd_controller: Controller::PAPER_PD.name(),
        degrees: deg,
        ground: ground_form(s.cfg),
        duration,
        cases,
        sweep: o.sweep.then(|| sweep_json(s.cfg)),
        max_incline,
        max_incline_pinned_foot,
        new_cycle_step_period: period,
        new_cycle_speed: cycle_speed,
        paper: serde_json::json!({"walks": 10.0, "max_incline": {"proposed": 30.0, "pd": 3.0}}),
    };
    conclude(s, &sc, &art, &art.cases, &format!("walking onto the {deg} degree slope"), out, rep)
}

/// `evaluate incline`.
pub(super) struct InclineExperiment;

impl super::Experiment for InclineExperiment {
    fn name(&self) -> &'static str {
        "incline"
    }
    fn about(&self) -> &'static str {
        "walking onto a slope from flat ground (Fig. 4), the new limit cycle, the steepest slope"
    }
    fn run(&self, ctx: &super::Context<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
        incline(&ctx.setup()?, o, out, rep)
    }
}
