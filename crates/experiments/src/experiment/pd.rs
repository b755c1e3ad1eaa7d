//! `evaluate pd`: the paper's torque table against the four PD servos (and
//! again without the torque limit), every controller's limits, the table's
//! incline against the slope's own gait, the goals.

use std::path::Path;

use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;

use crate::Reporter;
use crate::artifact::{self, GaitFile};
use crate::closed_loop::{CaseResult, Controller, Setup, ground_form, scaled_weights};
use crate::config::Config;
use crate::pipeline::{self};
use crate::plots::{Figure, PALETTE, Panel, Series, Style, save};
use crate::sweeps::{LimitsOf, all_limits, limit_cell, limits_json, sweep_json};

use super::Options;
use super::scenario::*;

#[derive(Serialize)]
struct PdArtifact {
    schema: &'static str,
    default_controller: &'static str,
    paper_pd_controller: &'static str,
    horizon: f64,
    incline_ground: String,
    cases: Vec<CaseResult>,
    sweep: serde_json::Value,
    max_push: serde_json::Value,
    max_incline: serde_json::Value,
    max_push_pinned_foot: serde_json::Value,
    max_incline_pinned_foot: serde_json::Value,
    /// The PD servos on a plant without the torque limit.
    no_torque_limit: serde_json::Value,
    /// The table's incline against the gait optimised for that slope, and the cost against slope.
    own_slope: OwnSlope,
    goals: Vec<Goal>,
    selection_diagnosis: serde_json::Value,
    paper: serde_json::Value,
}

/// The diagnosis of the nearest-model rule on the gait's models
/// (`controller::selection_diagnosis`, models more than 3 grid steps apart)
/// in the paper's Euclidean metric and in the scaled one.
pub fn diagnosis(g: &GaitFile, cfg: &Config) -> crate::Result<serde_json::Value> {
    let models = pipeline::controller_models(g);
    let euclid = controller::selection_diagnosis(&models, &SVector::repeat(1.0), 3)?;
    let w = scaled_weights(cfg);
    let scaled = controller::selection_diagnosis(&models, &SVector::from_fn(|i, _| w[i]), 3)?;
    Ok(serde_json::json!({"euclidean": euclid, "scaled": scaled}))
}

/// The table's incline walked by the headline controller of the flat gait
/// against the gait optimised for each slope on its own slope.
#[derive(Debug, Clone, Serialize)]
pub struct OwnSlope {
    /// The slopes \[degrees\].
    pub slopes: Vec<f64>,
    /// Torque cost of the flat gait's controller on each (the incline runs' ground), `null` where it did not survive.
    pub flat_gait: Vec<Option<f64>>,
    /// Torque cost of each slope's own optimal gait's controller on its own slope from its own orbit start,
    /// `null` where it did not survive or did not converge.
    pub own_gait: Vec<Option<f64>>,
    /// The table's incline \[degrees\].
    pub table_incline: f64,
    /// `flat_gait / own_gait` at the table's incline.
    pub ratio: Option<f64>,
}

/// [`OwnSlope`] on the slopes -3..=3 degrees (and the table's incline), and its figure.
fn own_slope(s: &Setup<'_>, horizon: f64, path: &Path) -> crate::Result<OwnSlope> {
    let (cfg, e) = (s.cfg, &s.cfg.evaluation);
    let mut slopes: Vec<f64> = (-3..=3).map(f64::from).collect();
    if !slopes.contains(&e.table_incline) {
        slopes.push(e.table_incline);
        slopes.sort_by(f64::total_cmp);
    }
    let d = s.default_controller();
    let cost = |setup: &Setup<'_>, slope: f64| -> crate::Result<Option<f64>> {
        let run = setup.simulate(d, slope, &[], horizon, false)?;
        Ok(run.outcome.survived().then_some(run.torque_cost))
    };
    // each gait on its own slope: the line ground through its stance ankle, from its own orbit start
    let rows: Vec<(Option<f64>, Option<f64>)> = slopes
        .par_iter()
        .map(|slope| {
            let flat = cost(s, *slope)?;
            let own = if *slope == s.gait.slope_degrees {
                flat
            } else {
                let gait = crate::optimize::optimize_gait(cfg, s.gait.speed, *slope, &crate::Quiet)?;
                let converged = gait.collocation.status == collocation::SqpStatus::Converged;
                if converged { cost(&Setup { gait: &gait, ..*s }, *slope)? } else { None }
            };
            Ok((flat, own))
        })
        .collect::<crate::Result<_>>()?;
    let (flat_gait, own_gait): (Vec<_>, Vec<_>) = rows.into_iter().unzip();
    let at = slopes.iter().position(|v| *v == e.table_incline);
    let ratio = at.and_then(|i| Some(flat_gait[i]? / own_gait[i]?));
    let points = |v: &[Option<f64>]| slopes.iter().zip(v).filter_map(|(x, y)| y.map(|y| (*x, y))).collect();
    let panel = Panel {
        title: format!("torque cost over {horizon} s against slope, {} controller", d.name()),
        xlabel: "slope [degrees]".into(),
        ylabel: "integral of u^T u dt".into(),
        series: vec![
            Series {
                label: "the flat gait, walked onto the slope".into(),
                points: points(&flat_gait),
                color: PALETTE[0],
                style: Style::Line,
            },
            Series {
                label: "the slope's own gait, on its own slope".into(),
                points: points(&own_gait),
                color: PALETTE[1],
                style: Style::Line,
            },
        ],
        ..Default::default()
    };
    save(&Figure { panels: vec![panel], columns: 1, panel_size: (760, 480) }, path)?;
    Ok(OwnSlope { slopes, flat_gait, own_gait, table_incline: e.table_incline, ratio })
}

/// One of the experiments' goals, with what was measured.
#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    /// The goal, in words.
    pub goal: String,
    /// What was measured.
    pub measured: String,
    /// Whether it is met.
    pub met: bool,
}

/// `evaluate pd`: the torque table of section 4, every controller's limits
/// (the PD servos also without the torque limit), the table's incline
/// against the slope's own gait, and the goals.
pub fn pd_table(s: &Setup<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let (cfg, g) = (s.cfg, s.gait);
    let e = &cfg.evaluation;
    let horizon = o.horizon.unwrap_or(e.torque_cost_horizon);
    let at = e.push_at.min(horizon / 2.0);
    let v = rep.wants_lines();
    let window = o.horizon.map_or(e.survival_window, |h| h - at);
    let slope_horizon = o.horizon.unwrap_or(e.incline_duration);
    let free = s.without_torque_limit();
    let list = s.controllers();
    let (((results, free_results), own), ([pl, sl, plp, slp], free_limits)) = rayon::join(
        || {
            rayon::join(
                || {
                    rayon::join(
                        || paper_cases(s, &list, horizon, at),
                        || paper_cases(&free, &Controller::PD, horizon, at),
                    )
                },
                || own_slope(s, horizon, &out.join("cost-slope.svg")),
            )
        },
        || {
            rayon::join(
                || all_limits(s, &list, at, window, slope_horizon),
                || all_limits(&free, &Controller::PD, at, window, slope_horizon),
            )
        },
    );
    let (results, free_results, own) = (results?, free_results?, own?);
    let diag = diagnosis(g, cfg)?;
    let paper = serde_json::json!({
        "normal": {"pd": 16270.0, "proposed": 4588.0},
        "push-5": {"pd": 22676.0, "proposed": 4714.0},
        "incline-3": {"pd": 29299.0, "proposed": 4901.0},
        "max_push": {"pd": 5.0, "proposed": 36.0},
        "max_incline": {"pd": 3.0, "proposed": 30.0},
    });
    let (dflt, ppd) = (s.default_controller(), Controller::PAPER_PD);
    let get = |list: &[CaseResult], case: &str, c: Controller| {
        list.iter().find(|r| r.case == case && r.controller == c.name()).cloned()
    };
    let goals = goals(s, &results, &own, &pl, &sl);
    if v {
        let limits_block = |title: &str, pl: &LimitsOf, sl: &LimitsOf| {
            rep.line(title);
            for ((c, f, b), (_, up, down)) in pl.iter().zip(sl) {
                rep.line(&format!(
                    "  {:<19} push forward {} N s, backward {} N s; slope up {} deg, down {} deg",
                    c.name(),
                    limit_cell(f, 6),
                    limit_cell(b, 6),
                    limit_cell(up, 5),
                    limit_cell(down, 5)
                ));
            }
        };
        limits_block(
            &format!(
                "limits by the physical test: no fall, the stance contact feasible (f_n > 0, |f_t| <= {} f_n, |CoP| <= {} m) and the joints inside their ranges and speed limit, violations of the contact or speed no longer than {} s (pushes of {} N s steps from 0 at t = {at} s; slopes of {} degree steps, {}):",
                cfg.bounds.friction,
                cfg.bounds.cop_limit,
                cfg.limits.grace,
                e.sweep_push_resolution,
                e.sweep_slope_resolution,
                ground_form(cfg)
            ),
            &pl,
            &sl,
        );
        rep.line(
            "  (paper: PD 5 N s and 3 deg; proposed 36 N s and 30 deg; (cap): the search's largest magnitude survived)",
        );
        rep.line(&format!(
            "integral of u^T u dt over {horizon} s from the gait's start, by the physical test (paper's numbers beside ours; the incline: {}):",
            ground_form(cfg)
        ));
        let mut head = format!("  {:<10}", "case");
        for c in &list {
            head.push_str(&format!(" {:>19}", c.name()));
        }
        head.push_str(&format!(" | {:>8} {:>8} | {:>8} {:>7}", "paper PD", "paper", "ours PD/", "paper"));
        rep.line(&head);
        let cell = |r: &CaseResult| {
            let cost = format!("{:.0}", r.torque_cost);
            match (&r.broken_limit, r.survived) {
                (_, true) => cost,
                (Some(_), false) => format!("{cost} (limit)"),
                (None, false) => format!("{cost} (fell)"),
            }
        };
        for case in ["normal", "push-5", "incline-3"] {
            let mut line = format!("  {case:<10}");
            for c in &list {
                line.push_str(&format!(" {:>19}", get(&results, case, *c).map_or("-".to_string(), |r| cell(&r))));
            }
            let pp = paper[case]["proposed"].as_f64().unwrap_or(f64::NAN);
            let pdp = paper[case]["pd"].as_f64().unwrap_or(f64::NAN);
            let ratio = match (get(&results, case, ppd), get(&results, case, dflt)) {
                (Some(p), Some(d)) if p.survived => p.torque_cost / d.torque_cost,
                _ => f64::NAN,
            };
            line.push_str(&format!(" | {pdp:>8.0} {pp:>8.0} | {ratio:>8.2} {:>7.2}", pdp / pp));
            rep.line(&line);
        }
        rep.line(&format!(
            "  (the paper's PD column is {}: a stiff PD servo tracking the optimal trajectory by the clock, no feedforward; the proposed column is the default, {}; (limit): the run broke a physical limit and ended, (fell): it fell; the ratio is blank where the PD did not survive)",
            ppd.name(),
            dflt.name()
        ));
        rep.line(&format!(
            "the PD servos with the torque limit lifted ({} N m against none), costs over {horizon} s:",
            cfg.bounds.torque_limit
        ));
        for c in Controller::PD {
            let mut line = format!("  {:<12}", c.name());
            for case in ["normal", "push-5", "incline-3"] {
                let (a, b) = (get(&results, case, c), get(&free_results, case, c));
                line.push_str(&format!(
                    "  {case}: {} | {}",
                    a.map_or("-".into(), |r| cell(&r)),
                    b.map_or("-".into(), |r| format!("{} (peak {:.0} N m)", cell(&r), r.peak_applied_torque))
                ));
            }
            rep.line(&line);
        }
        let (fpl, fsl, fplp, fslp) = (&free_limits[0], &free_limits[1], &free_limits[2], &free_limits[3]);
        limits_block("  their limits without the torque limit, physical test:", fpl, fsl);
        let pinned_steps = format!(
            "{} N s and {} degree steps",
            e.sweep_push_resolution_pinned_foot, e.sweep_slope_resolution_pinned_foot
        );
        limits_block(&format!("  and with the pinned-foot model ({pinned_steps}):"), fplp, fslp);
        rep.line(&format!(
            "the table's incline ({} degrees) against the gait optimised for it, on its own slope from its own orbit start: {} against {} (ratio {}; goal <= 1.15); the paper's 4901 is not reproduced (results/cost-slope.png: the cost from -3 to +3 degrees)",
            own.table_incline,
            own.slopes.iter().position(|x| *x == own.table_incline).and_then(|i| own.flat_gait[i]).map_or("-".into(), |c| format!("{c:.0}")),
            own.slopes.iter().position(|x| *x == own.table_incline).and_then(|i| own.own_gait[i]).map_or("-".into(), |c| format!("{c:.0}")),
            own.ratio.map_or("-".into(), |r| format!("{r:.3}"))
        ));
        for (name, d) in [("Euclidean", &diag["euclidean"]), ("scaled", &diag["scaled"])] {
            rep.line(&format!(
                "nearest-model diagnosis, {name} metric: consecutive models {:.3} apart (median), models more than 3 grid steps apart as close as {:.3} ({})",
                d["median_consecutive"].as_f64().unwrap_or(f64::NAN),
                d["closest_far"].as_f64().unwrap_or(f64::NAN),
                d["closest_far_pair"]
            ));
        }
        limits_block(
            &format!(
                "limits with the pinned-foot model (no fall; the foot may pull on the ground, no joint stops; {pinned_steps}):"
            ),
            &plp,
            &slp,
        );
        rep.line("the table's runs (the physical run's verdict; the contact fractions of the pinned-foot run):");
        for r in results.iter().chain(&free_results) {
            print_case(r, rep);
        }
        rep.line("goals:");
        for goal in &goals {
            rep.line(&format!("  [{}] {}: {}", if goal.met { "met" } else { "missed" }, goal.goal, goal.measured));
        }
    }
    let [fpl, fsl, fplp, fslp] = &free_limits;
    let art = PdArtifact {
        schema: "evaluate-pd/3",
        default_controller: dflt.name(),
        paper_pd_controller: ppd.name(),
        horizon,
        incline_ground: ground_form(cfg),
        cases: results,
        sweep: sweep_json(cfg),
        max_push: limits_json(&pl, "forward", "backward"),
        max_incline: limits_json(&sl, "uphill", "downhill"),
        max_push_pinned_foot: limits_json(&plp, "forward", "backward"),
        max_incline_pinned_foot: limits_json(&slp, "uphill", "downhill"),
        no_torque_limit: serde_json::json!({
            "cases": free_results,
            "max_push": limits_json(fpl, "forward", "backward"),
            "max_incline": limits_json(fsl, "uphill", "downhill"),
            "max_push_pinned_foot": limits_json(fplp, "forward", "backward"),
            "max_incline_pinned_foot": limits_json(fslp, "uphill", "downhill"),
        }),
        own_slope: own,
        goals,
        selection_diagnosis: diag,
        paper,
    };
    artifact::write_json(&out.join("evaluate-pd.json"), &art)?;
    rep.summary(&serde_json::to_value(&art)?);
    if v {
        rep.line(&format!("wrote {}/evaluate-pd.json, cost-slope (.svg, .png)", out.display()));
    }
    let fell: Vec<String> = art
        .cases
        .iter()
        .filter(|c| c.controller == art.default_controller && !c.survived)
        .map(|c| format!("{}: {}", c.case, verdict(c)))
        .collect();
    if !fell.is_empty() {
        return Err(crate::goal_failed(format!(
            "the default controller ({}) did not survive the table's cases by the physical test: {}",
            art.default_controller,
            fell.join("; ")
        )));
    }
    Ok(())
}

/// The goals of the table against the paper (docs/model.md section 11), measured.
fn goals(s: &Setup<'_>, results: &[CaseResult], own: &OwnSlope, pl: &LimitsOf, sl: &LimitsOf) -> Vec<Goal> {
    let d = s.default_controller();
    let case = |name: &str, c: Controller| results.iter().find(|r| r.case == name && r.controller == c.name());
    let within = |name: &str, paper: f64, tol: f64| {
        let r = case(name, d);
        let measured = r.map_or("not run".into(), |r| {
            format!("{:.0} ({:+.1}%), {}", r.torque_cost, 100.0 * (r.torque_cost / paper - 1.0), verdict(r))
        });
        let met = r.is_some_and(|r| r.survived && (r.torque_cost / paper - 1.0).abs() <= tol);
        Goal { goal: format!("{name}: within {:.0}% of the paper's {paper}", 100.0 * tol), measured, met }
    };
    let mut goals = vec![within("normal", 4588.0, 0.03), within("push-5", 4714.0, 0.05)];
    let incline = case("incline-3", d);
    goals.push(Goal {
        goal: format!(
            "the {} degree incline walked, at most 1.15 x the cost of the gait optimised for it on its own slope",
            s.cfg.evaluation.table_incline
        ),
        measured: format!(
            "{}; ratio {}",
            incline.map_or("not run".into(), verdict),
            own.ratio.map_or("-".into(), |r| format!("{r:.3}"))
        ),
        met: incline.is_some_and(|r| r.survived) && own.ratio.is_some_and(|r| r <= 1.15),
    });
    let worse: Vec<String> = ["normal", "push-5", "incline-3"]
        .iter()
        .flat_map(|name| Controller::PD.map(|p| (*name, p)))
        .filter(|(name, p)| match (case(name, d), case(name, *p)) {
            (Some(dc), Some(pc)) => !dc.survived || (pc.survived && pc.torque_cost <= dc.torque_cost),
            _ => true,
        })
        .map(|(name, p)| format!("{} in {name}", p.name()))
        .collect();
    goals.push(Goal {
        goal: "the default cheaper than every PD variant in all three cases (a PD run that does not survive counts as dearer)"
            .into(),
        measured: if worse.is_empty() { "cheaper than all four in all three".into() } else { format!("not cheaper than {}", worse.join(", ")) },
        met: worse.is_empty(),
    });
    if let (Some((_, f, b)), Some((_, up, down))) = (pl.iter().find(|r| r.0 == d), sl.iter().find(|r| r.0 == d)) {
        goals.push(Goal {
            goal: "pushes of at least 36 N s survived forward and backward".into(),
            measured: format!("{:.1} / {:.1} N s", f.value, b.value),
            met: f.value >= 36.0 && b.value >= 36.0,
        });
        goals.push(Goal {
            goal: format!(
                "the {} degree incline of Fig. 4 walked (the steepest slope walked up, down)",
                s.cfg.evaluation.incline_degrees
            ),
            measured: format!("{:.1} degrees up, {:.1} down (the paper's aim: 30 up)", up.value, down.value),
            met: up.value >= s.cfg.evaluation.incline_degrees,
        });
    }
    goals
}

/// `evaluate pd`.
pub(super) struct PdExperiment;

impl super::Experiment for PdExperiment {
    fn name(&self) -> &'static str {
        "pd"
    }
    fn about(&self) -> &'static str {
        "the torque table against the PD servos, every controller's limits, the goals"
    }
    fn run(&self, ctx: &super::Context<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
        pd_table(&ctx.setup()?, o, out, rep)
    }
}
