//! `evaluate push`: a push on the hip (Fig. 3), the largest push survived.

use std::path::Path;

use biped5::HipForce;
use serde::Serialize;
use sim::Push;

use crate::Reporter;
use crate::animation;
use crate::closed_loop::{CaseResult, Controller, Setup};
use crate::sweeps::{LimitsReport, push_limits, sweep_json};

use super::Options;
use super::scenario::*;

#[derive(Serialize)]
struct PushArtifact {
    schema: &'static str,
    default_controller: &'static str,
    paper_pd_controller: &'static str,
    gait: String,
    impulse: f64,
    at: f64,
    duration: f64,
    direction: &'static str,
    cases: Vec<CaseResult>,
    sweep: Option<serde_json::Value>,
    max_push: Option<serde_json::Value>,
    max_push_pinned_foot: Option<serde_json::Value>,
    paper: serde_json::Value,
}

/// `evaluate push` (Fig. 3).
pub fn push(s: &Setup<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let (cfg, g) = (s.cfg, s.gait);
    let e = &cfg.evaluation;
    let mut at = o.at.unwrap_or(e.push_at);
    let mut window = e.survival_window;
    if let Some(h) = o.horizon {
        at = at.min(h / 3.0);
        window = h - at;
    }
    let duration = o.duration.unwrap_or(e.push_duration);
    let magnitude = o.impulse.unwrap_or(e.push_impulse);
    let impulse = if o.backward { -magnitude } else { magnitude };
    let sc = Scenario {
        name: "push",
        case: format!("push-{magnitude}"),
        slope: 0.0,
        pushes: vec![Push::impulse(at, duration, HipForce::new(impulse, 0.0))],
        horizon: at + window,
        title: format!("{impulse} N s push on the hip at t = {at} s"),
        mark: Some(animation::PushMark { start: at, duration, impulse }),
        position_title: "(a) COM horizontal position rel. to the stance ankle".into(),
        portrait_title: format!("(b) COM phase portrait, {impulse} N s push"),
        cop_title: "centre of pressure rel. to the ankle (foot: +-0.1 m)",
        marks: vec![(at, "push".to_string()), (at + duration, String::new())],
        figures: ["fig3a.svg", "fig3b.svg"],
        written: "evaluate-push-<controller>.csv, fig3a, fig3b (.svg, .png)",
    };
    let heading = format!(
        "largest push survived ({window} s after the push; physical test in {} N s steps from 0 | pinned-foot model in {} N s steps):",
        e.sweep_push_resolution, e.sweep_push_resolution_pinned_foot
    );
    let report = LimitsReport {
        heading,
        directions: ("forward", "backward"),
        unit: "N s",
        width: 6,
        paper: "PD 5 N s, proposed 36 N s",
    };
    // the physical limits first
    let (max_push, max_push_pinned_foot) =
        report.sweep(o.sweep, |criterion, runs| push_limits(s, &s.controllers(), at, window, criterion, runs), rep);
    if rep.wants_lines() {
        rep.line(&format!(
            "push of {impulse} N s ({:.0} N for {duration} s) at t = {at} s on the hip; {window} s of walking after it (survival by the physical test):",
            impulse / duration
        ));
    }
    let (runs, cases) = scenario_runs(s, &sc, out, rep)?;
    scenario_figures(
        s,
        &sc,
        &runs,
        "nominal limit cycle",
        |label, _, cx, cv| {
            let phase = cx.iter().zip(cv).map(|(a, b)| (a.1, b.1)).collect();
            (label.to_string(), phase, crate::plots::Style::Thin)
        },
        out,
    )?;
    let art = PushArtifact {
        schema: "evaluate-push/3",
        default_controller: s.default_controller().name(),
        paper_pd_controller: Controller::PAPER_PD.name(),
        gait: format!("speed {} m/s, period {:.4} s", g.speed, g.period),
        impulse,
        at,
        duration,
        direction: if o.backward { "backward" } else { "forward" },
        cases,
        sweep: o.sweep.then(|| sweep_json(cfg)),
        max_push,
        max_push_pinned_foot,
        paper: serde_json::json!({"recovers_from": 30.0, "max_push": {"proposed": 36.0, "pd": 5.0}}),
    };
    conclude(s, &sc, &art, &art.cases, &format!("the {impulse} N s push"), out, rep)
}

/// `evaluate push`.
pub(super) struct PushExperiment;

impl super::Experiment for PushExperiment {
    fn name(&self) -> &'static str {
        "push"
    }
    fn about(&self) -> &'static str {
        "a push on the hip (Fig. 3), the largest push survived"
    }
    fn run(&self, ctx: &super::Context<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
        push(&ctx.setup()?, o, out, rep)
    }
}
