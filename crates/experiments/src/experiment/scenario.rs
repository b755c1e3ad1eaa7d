//! What the experiments share: a disturbance run through every controller
//! (its CSVs, animation and two figures), the paper's three cases, and how a
//! case is printed.

use std::path::Path;

use biped5::{HipForce, WalkingProblem};
use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;
use sim::Push;

use crate::Reporter;
use crate::animation::{self, animate_runs};
use crate::artifact::{self, GaitFile};
use crate::closed_loop::{CaseResult, Controller, Setup, case_result, case_runs};
use crate::config::Config;
use crate::pipeline::{self, BipedPush, BipedRun};
use crate::plots::{Figure, PALETTE, Panel, Series, save};

pub(crate) const BLACKISH: plotters::style::RGBColor = plotters::style::RGBColor(40, 40, 40);

/// COM horizontal position and velocity relative to the stance ankle and the
/// CoP of a run, as (t, value) series.
pub(crate) fn com_series(run: &BipedRun) -> (Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<(f64, f64)>) {
    let cx = run.output("com_x").unwrap_or_default();
    let cv = run.output("com_vx").unwrap_or_default();
    let cop = run.output("cop").unwrap_or_default();
    let (mut a, mut b, mut c) = (Vec::new(), Vec::new(), Vec::new());
    let gap = (f64::NAN, f64::NAN);
    for (k, t) in run.times.iter().enumerate() {
        // break the lines at every impact (the stance ankle moves)
        if k > 0 && run.frames[k] != run.frames[k - 1] {
            a.push(gap);
            b.push(gap);
            c.push(gap);
        }
        a.push((*t, cx[k]));
        b.push((*t, cv[k]));
        c.push((*t, cop[k].clamp(-0.5, 0.5)));
    }
    (a, b, c)
}

/// The nominal limit cycle in the COM phase plane (x, xdot relative to the ankle).
pub(crate) fn nominal_cycle(cfg: &Config, g: &GaitFile, slope: f64) -> crate::Result<Vec<(f64, f64)>> {
    let robot: WalkingProblem = pipeline::robot(cfg, g.speed, slope)?;
    Ok(g.ddp
        .states
        .iter()
        .map(|x| {
            let k = robot.system.kinematics(&SVector::from(*x));
            (k.com.pos[0], k.com.vel[0])
        })
        .collect())
}

pub(crate) fn time_series_csv(run: &BipedRun, path: &Path) -> crate::Result<()> {
    let mut header = vec![
        "t", "q1", "q2", "q3", "q4", "q5", "qd1", "qd2", "qd3", "qd4", "qd5", "u1", "u2", "u3", "u4", "u5", "stance_x",
        "stance_y",
    ];
    header.extend_from_slice(run.output_names);
    let n = run.output_names.len();
    let rows: Vec<Vec<f64>> = (0..run.times.len())
        .map(|k| {
            let mut r = vec![run.times[k]];
            r.extend(run.states[k].iter());
            r.extend(run.controls[k].iter());
            r.extend(run.frames[k]);
            r.extend_from_slice(&run.outputs[k * n..(k + 1) * n]);
            r
        })
        .collect();
    artifact::write_csv(path, &header, &rows)
}

/// How a case ended, in words: survived, or where and why it stopped.
pub(crate) fn verdict(r: &CaseResult) -> String {
    match (&r.fall_reason, r.fall_time) {
        (None, _) => "survived".into(),
        (Some(why), t) => {
            let what = if r.broken_limit.is_some() { "broke a limit" } else { "fell" };
            format!("{what} at {:.3} s: {why}", t.unwrap_or(0.0))
        }
    }
}

pub(crate) fn print_case(r: &CaseResult, rep: &dyn Reporter) {
    rep.line(&format!(
        "  {:<9} {:<18} {:>10.0} N^2 m^2 s  impacts {:>3}  pinned-foot {:<8}  f_n<=0 {:>5.1}%  slip {:>5.1}%  CoP out {:>5.1}%  peak |qdot| {:>5.1} rad/s  peak |u| commanded {:>7.1}, applied {:>5.1} N m ({:>4.1}% saturated)  {}",
        r.case,
        r.controller,
        r.torque_cost,
        r.impacts,
        if r.survived_pinned_foot { "walks" } else { "falls" },
        100.0 * r.feasibility.pulling,
        100.0 * r.feasibility.slipping,
        100.0 * r.feasibility.cop_outside,
        r.feasibility.peak_joint_speed,
        r.peak_commanded_torque,
        r.peak_applied_torque,
        100.0 * r.saturation_fraction,
        verdict(r),
    ));
}

pub(crate) fn variants_note(cases: &[CaseResult]) -> String {
    cases[1..3]
        .iter()
        .map(|c| format!("{} {}", c.controller, if c.survived { "survived" } else { "did not survive either" }))
        .collect::<Vec<_>>()
        .join(", ")
}

/// One disturbance of the paper's section 4 as data: what every controller
/// is run through, and how its runs are named, animated and plotted.
pub(crate) struct Scenario {
    /// `push` or `incline`: the names of the artifact, the CSVs and the animation.
    pub(crate) name: &'static str,
    /// The case label of the runs (`push-30`, `incline-10`).
    pub(crate) case: String,
    pub(crate) slope: f64,
    pub(crate) pushes: Vec<BipedPush>,
    pub(crate) horizon: f64,
    /// The animation's title and push marker.
    pub(crate) title: String,
    pub(crate) mark: Option<animation::PushMark>,
    /// Panel titles: COM position, COM phase portrait, CoP.
    pub(crate) position_title: String,
    pub(crate) portrait_title: String,
    pub(crate) cop_title: &'static str,
    /// Vertical marks of the time panels.
    pub(crate) marks: Vec<(f64, String)>,
    /// The two figure files (time series, phase portrait).
    pub(crate) figures: [&'static str; 2],
    /// The other files written, for the closing line.
    pub(crate) written: &'static str,
}

/// The runs of a scenario: every controller simulated in parallel under
/// the physical test (and again with the pinned-foot model), each reported
/// as a case, its physical run written as a CSV time series and animated.
pub(crate) fn scenario_runs(
    s: &Setup<'_>,
    sc: &Scenario,
    out: &Path,
    rep: &dyn Reporter,
) -> crate::Result<(Vec<(Controller, BipedRun)>, Vec<CaseResult>)> {
    let both: Vec<(Controller, BipedRun, BipedRun)> = s
        .controllers()
        .par_iter()
        .map(|c| case_runs(s, *c, sc.slope, &sc.pushes, sc.horizon).map(|(r, p)| (*c, r, p)))
        .collect::<crate::Result<_>>()?;
    let cases: Vec<CaseResult> = both.iter().map(|(c, r, p)| case_result(s, &sc.case, *c, r, p)).collect();
    if rep.wants_lines() {
        for c in &cases {
            print_case(c, rep);
        }
    }
    let runs: Vec<(Controller, BipedRun)> = both.into_iter().map(|(c, r, _)| (c, r)).collect();
    for (c, r) in &runs {
        time_series_csv(r, &out.join(format!("evaluate-{}-{}.csv", sc.name, c.name())))?;
    }
    let svg = out.join(format!("evaluate-{}.svg", sc.name));
    animate_runs(&s.plant(sc.slope)?, &runs, &sc.title, sc.mark, &svg)?;
    Ok((runs, cases))
}

/// The scenario's two figures for the first three controllers: COM position,
/// velocity and CoP against time, and the COM phase portrait (`portrait`
/// picks each run's part of it) beside the flat-ground limit cycle.
pub(crate) fn scenario_figures(
    s: &Setup<'_>,
    sc: &Scenario,
    runs: &[(Controller, BipedRun)],
    nominal_label: &str,
    portrait: impl Fn(&str, &BipedRun, &[(f64, f64)], &[(f64, f64)]) -> (String, Vec<(f64, f64)>, crate::plots::Style),
    out: &Path,
) -> crate::Result<()> {
    let time_panel = |title: String, ylabel: &str| Panel {
        title,
        xlabel: "t [s]".into(),
        ylabel: ylabel.into(),
        vlines: sc.marks.clone(),
        ..Default::default()
    };
    let mut pa = time_panel(sc.position_title.clone(), "x_com [m]");
    let mut pv = time_panel("COM horizontal velocity".into(), "xdot_com [m/s]");
    let mut pc = time_panel(sc.cop_title.into(), "x_cop [m]");
    let mut pp = Panel {
        title: sc.portrait_title.clone(),
        xlabel: "x_com rel. to the stance ankle [m]".into(),
        ylabel: "xdot_com [m/s]".into(),
        ..Default::default()
    };
    for (i, (c, r)) in runs.iter().take(3).enumerate() {
        let (cx, cv, cop) = com_series(r);
        let label = format!("{}{}", c.name(), if r.outcome.survived() { "" } else { " (ended)" });
        pa.series.push(Series::line(label.clone(), cx.clone(), PALETTE[i]));
        pv.series.push(Series::line(label.clone(), cv.clone(), PALETTE[i]));
        pc.series.push(Series::line(label.clone(), cop, PALETTE[i]));
        let (label, points, style) = portrait(&label, r, &cx, &cv);
        pp.series.push(Series { label, points, color: PALETTE[i], style });
    }
    pp.series.push(Series::line(nominal_label, nominal_cycle(s.cfg, s.gait, 0.0)?, BLACKISH));
    save(&Figure { panels: vec![pa, pv, pc], columns: 1, panel_size: (900, 300) }, &out.join(sc.figures[0]))?;
    save(&Figure { panels: vec![pp], columns: 1, panel_size: (760, 560) }, &out.join(sc.figures[1]))
}

/// Writes the scenario's artifact, reports it, and fails the goal (exit 1)
/// when the default controller (the first case) did not survive by the
/// physical test: `what` names the disturbance in that message.
pub(crate) fn conclude<A: Serialize>(
    s: &Setup<'_>,
    sc: &Scenario,
    art: &A,
    cases: &[CaseResult],
    what: &str,
    out: &Path,
    rep: &dyn Reporter,
) -> crate::Result<()> {
    artifact::write_json(&out.join(format!("evaluate-{}.json", sc.name)), art)?;
    rep.summary(&serde_json::to_value(art)?);
    if rep.wants_lines() {
        rep.line(&format!("wrote {}/evaluate-{}.json, {}", out.display(), sc.name, sc.written));
    }
    if !cases[0].survived {
        return Err(crate::goal_failed(format!(
            "the default controller ({}) did not survive {what} by the physical test: {}; {}",
            s.default_controller().name(),
            verdict(&cases[0]),
            variants_note(cases)
        )));
    }
    Ok(())
}

/// The paper's three cases (normal walking, a push of `evaluation.table_push`
/// at `at`, the incline `evaluation.table_incline`) over `horizon` for every
/// controller of `list`, in parallel, each under the physical test and with
/// the pinned-foot model.
pub(crate) fn paper_cases(s: &Setup<'_>, list: &[Controller], horizon: f64, at: f64) -> crate::Result<Vec<CaseResult>> {
    let e = &s.cfg.evaluation;
    let jobs: Vec<(&str, Controller)> =
        ["normal", "push-5", "incline-3"].iter().flat_map(|case| list.iter().map(move |c| (*case, *c))).collect();
    jobs.par_iter()
        .map(|(case, c)| {
            let (slope, pushes) = match *case {
                "push-5" => (0.0, vec![Push::impulse(at, e.push_duration, HipForce::new(e.table_push, 0.0))]),
                "incline-3" => (e.table_incline, vec![]),
                _ => (0.0, vec![]),
            };
            let (run, pinned) = case_runs(s, *c, slope, &pushes, horizon)?;
            Ok(case_result(s, case, *c, &run, &pinned))
        })
        .collect()
}
