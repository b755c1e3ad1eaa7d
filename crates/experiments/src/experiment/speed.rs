//! `evaluate speed`: a commanded speed change walked with the library's
//! flat gaits (and gaits interpolated between them), one gait per step.

use biped5::{NU, NX};
use std::path::Path;

use controller::{LibraryController, Metric, Selection};
use nalgebra::SVector;
use serde::Serialize;
use sim::{Policy, PolicyContext, SimSettings, Simulator};

use crate::artifact::{self, GaitFile, LibraryFile};
use crate::config::Config;
use crate::pipeline::{self};
use crate::plots::{Figure, PALETTE, Panel, Series, save};
use crate::{Reporter, bad_input};

use super::Options;

/// A commanded speed profile followed by the library controller: at every
/// impact the gait whose mean speed (step length / period) is nearest to the
/// commanded speed, but within `rate` of the last step's gait, is chosen for
/// the step (among the flat gaits and those interpolated between them), and
/// its models are used within the step; with `library.speed_veto` only a
/// gait whose step, predicted on the model, is walkable (see `veto`).
struct SpeedCommand {
    inner: LibraryController<NX, NU>,
    speeds: Vec<f64>,
    profile: fn(f64) -> f64,
    step: Option<usize>,
    /// Per step: (start time, speed of the chosen gait).
    chosen: Vec<(f64, f64)>,
    /// Largest change of the chosen gait's speed from one step to the next [m/s].
    rate: f64,
    /// `library.speed_veto`: the lookahead over the same gaits and the
    /// squared distance limit. A gait whose predicted step falls, fails the
    /// contact check or ends farther than the limit from the gaits' orbit
    /// starts is passed over for the next nearest in speed within the rate;
    /// if all are, the nearest in speed is walked.
    veto: Option<(controller::LookaheadLibrary<biped5::Biped, 10, 5>, f64)>,
    /// Steps whose nearest-speed gait the veto passed over.
    vetoed: usize,
}

/// The flat gaits sorted by mean speed, with gaits interpolated every
/// `step` m/s between neighbours (`step` = 0: none): (mean speeds, (dt,
/// models) per gait).
#[allow(clippy::type_complexity)]
fn speed_family(
    flat: &[&GaitFile],
    step: f64,
) -> crate::Result<(Vec<f64>, Vec<(f64, Vec<controller::LocalModel<NX, NU>>)>)> {
    let mut sorted: Vec<(f64, f64, Vec<controller::LocalModel<NX, NU>>)> =
        flat.iter().map(|g| (g.mean_speed, g.ddp.dt, pipeline::controller_models(g))).collect();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut speeds = Vec::new();
    let mut gaits = Vec::new();
    for (k, (v, dt, models)) in sorted.iter().enumerate() {
        speeds.push(*v);
        gaits.push((*dt, models.clone()));
        let Some((vn, dtn, next)) = sorted.get(k + 1) else { break };
        if step <= 0.0 || next.len() != models.len() {
            continue;
        }
        let n = ((vn - v) / step).round() as usize;
        for i in 1..n {
            let w = i as f64 / n as f64;
            gaits.push(controller::interpolate_gait((*dt, models), (*dtn, next), w)?);
            speeds.push(v + w * (vn - v));
        }
    }
    Ok((speeds, gaits))
}

impl Policy<NX, NU> for SpeedCommand {
    fn control(&mut self, t: f64, x: &SVector<f64, 10>, ctx: &PolicyContext) -> SVector<f64, 5> {
        if self.step != Some(ctx.events) {
            let mut v = (self.profile)(t);
            if let Some(&(_, last)) = self.chosen.last() {
                v = v.clamp(last - self.rate - 1e-9, last + self.rate + 1e-9);
            }
            let mut order: Vec<usize> = (0..self.speeds.len()).collect();
            order.sort_by(|a, b| (self.speeds[*a] - v).abs().total_cmp(&(self.speeds[*b] - v).abs()));
            let mut g = order[0];
            if let Some((la, limit)) = &mut self.veto {
                let last = self.chosen.last().map(|c| c.1);
                // the plain rule's gait first, then the others within the rate
                let within =
                    |k: &usize| *k == g || last.is_none_or(|l| (self.speeds[*k] - l).abs() <= self.rate + 1e-9);
                if let Some(k) = order.iter().copied().filter(within).find(|k| {
                    let (score, passes, _) = la.predict(*k, x, ctx.time_since_event);
                    passes && score <= *limit
                }) {
                    self.vetoed += usize::from(k != g);
                    g = k;
                }
            }
            self.inner.choose_gait(g, ctx.events);
            self.step = Some(ctx.events);
            self.chosen.push((t, self.speeds[g]));
        }
        self.inner.control(t, x, ctx)
    }
    fn next_sample(&self, time_since_event: f64) -> Option<f64> {
        self.inner.next_sample(time_since_event)
    }
}

/// The speed profile of the speed-change run: 0.4 m/s, a ramp to 0.8 m/s
/// over 4-8 s, 0.8 m/s to 12 s, a ramp back to 0.4 m/s by 16 s, then 0.4.
pub fn speed_profile(t: f64) -> f64 {
    let ramp = |a: f64, b: f64, t0: f64, t1: f64| a + (b - a) * ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
    if t < 10.0 { ramp(0.4, 0.8, 4.0, 8.0) } else { ramp(0.8, 0.4, 12.0, 16.0) }
}

/// Result of the speed-change run.
#[derive(Debug, Clone, Serialize)]
pub struct SpeedRun {
    /// `"evaluate-speed/3"` (3: `vetoed_steps`).
    pub schema: &'static str,
    /// Simulated time \[s\].
    pub duration: f64,
    /// Whether the walker completed the run, and why not.
    pub survived: bool,
    /// The fall reason, if any.
    pub fall_reason: Option<String>,
    /// Per step: (impact time \[s\], commanded speed at the step's start, mean hip speed over the step) [m/s].
    pub steps: Vec<[f64; 3]>,
    /// Per step: (start time \[s\], speed of the gait used for it [m/s]).
    pub gait_speeds: Vec<[f64; 2]>,
    /// Gaits the controller chose from (library gaits and interpolated ones).
    pub gaits: usize,
    /// Mean |commanded - actual| over the steps [m/s].
    pub mean_abs_error: f64,
    /// Torque cost of the run.
    pub torque_cost: f64,
    /// Steps on which the predicted-step veto passed over the nearest-speed gait.
    pub vetoed_steps: usize,
}

/// `cargo xtask evaluate speed --library`: the speed-change run and its figure.
pub fn speed_change(cfg: &Config, lib: &LibraryFile, out: &Path, rep: &dyn Reporter) -> crate::Result<SpeedRun> {
    let flat: Vec<&GaitFile> = lib.gaits.iter().filter(|g| g.slope_degrees.abs() < 1e-6).collect();
    let v0 = speed_profile(0.0);
    let Some(start) = flat.iter().min_by(|a, b| (a.mean_speed - v0).abs().total_cmp(&(b.mean_speed - v0).abs())) else {
        return Err(bad_input("the library has no flat-ground gait for the speed-change run"));
    };
    let (speeds, gaits) = speed_family(&flat, cfg.library.interpolation_step)?;
    let metric = Metric::Weighted(crate::closed_loop::scaled_weights(cfg));
    let inner = LibraryController::new(gaits, metric, Selection::Nearest)?.per_step();
    let robot = pipeline::robot(cfg, start.speed, 0.0)?;
    let veto = if cfg.library.speed_veto > 0.0 {
        let plant = robot.system.clone();
        let predictions = SimSettings { physical_limits: false, ..cfg.simulation };
        let la = controller::LookaheadLibrary::new(inner.clone(), robot.system.clone(), predictions)?
            .step_check(std::sync::Arc::new(move |run| crate::physical::recheck(run, &plant).is_none()));
        Some((la, cfg.library.speed_veto * cfg.library.speed_veto))
    } else {
        None
    };
    let mut policy = SpeedCommand {
        inner,
        speeds: speeds.clone(),
        profile: speed_profile,
        step: None,
        chosen: Vec::new(),
        rate: cfg.library.speed_change_rate,
        veto,
        vetoed: 0,
    };
    let sim = Simulator::new(&robot, SimSettings { record: true, ..cfg.simulation })?;
    let duration = 20.0;
    let run = sim.run(&mut policy, &SVector::from(start.ddp.states[0]), duration, &[]);
    let hip_x = run.output("hip_x").unwrap_or_default();
    let hip_v = run.output("hip_vx").unwrap_or_default();
    // mean hip speed per step: world hip displacement over the step's duration
    let world_hip: Vec<f64> = hip_x.iter().zip(&run.frames).map(|(h, s)| h + s[0]).collect();
    let mut bounds = vec![0.0];
    bounds.extend(run.events.iter().map(|e| e.time));
    let at = |t: f64| run.times.partition_point(|s| *s < t).min(run.times.len().saturating_sub(1));
    let steps: Vec<[f64; 3]> = bounds
        .windows(2)
        .filter(|w| w[1] - w[0] > 1e-3)
        .map(|w| {
            let (i, j) = (at(w[0]), at(w[1]) - 1);
            [w[1], speed_profile(w[0]), (world_hip[j] - world_hip[i]) / (run.times[j] - run.times[i])]
        })
        .collect();
    let mean_abs_error = steps.iter().map(|s| (s[1] - s[2]).abs()).sum::<f64>() / steps.len().max(1) as f64;
    let res = SpeedRun {
        schema: "evaluate-speed/3",
        duration,
        survived: run.outcome.survived(),
        fall_reason: run.outcome.reason(),
        steps,
        gait_speeds: policy.chosen.iter().map(|(t, v)| [*t, *v]).collect(),
        gaits: speeds.len(),
        mean_abs_error,
        torque_cost: run.torque_cost,
        vetoed_steps: policy.vetoed,
    };
    let command: Vec<(f64, f64)> = (0..=200).map(|k| (k as f64 * 0.1, speed_profile(k as f64 * 0.1))).collect();
    let actual: Vec<(f64, f64)> = run.times.iter().zip(&hip_v).step_by(5).map(|(t, v)| (*t, *v)).collect();
    let per_step: Vec<(f64, f64)> = res.steps.iter().map(|s| (s[0], s[2])).collect();
    let panel = Panel {
        title: format!(
            "speed change with the library controller (gait per step by commanded speed){}",
            res.fall_reason.as_ref().map(|r| format!(": fell, {r}")).unwrap_or_default()
        ),
        xlabel: "t [s]".into(),
        ylabel: "hip speed [m/s]".into(),
        series: vec![
            Series {
                label: "hip velocity".into(),
                points: actual,
                color: PALETTE[0],
                style: crate::plots::Style::Thin,
            },
            Series::line("commanded", command, PALETTE[1]),
            Series {
                label: "mean speed of the gait chosen for the step".into(),
                points: res.gait_speeds.iter().map(|p| (p[0], p[1])).collect(),
                color: PALETTE[3],
                style: crate::plots::Style::Points,
            },
            Series {
                label: "mean per step".into(),
                points: per_step,
                color: PALETTE[2],
                style: crate::plots::Style::Points,
            },
        ],
        ..Default::default()
    };
    save(&Figure { panels: vec![panel], columns: 1, panel_size: (1100, 420) }, &out.join("speed-change.svg"))?;
    artifact::write_json(&out.join("evaluate-speed.json"), &res)?;
    if rep.wants_lines() {
        rep.line(&format!(
            "speed change 0.4 -> 0.8 -> 0.4 m/s over {duration} s ({} gaits, {:.3} m/s apart at most): {}, {} steps, mean |commanded - actual| per step {:.3} m/s, torque cost {:.0}; the predicted-step veto passed over the nearest-speed gait on {} steps",
            res.gaits,
            speeds.windows(2).map(|w| w[1] - w[0]).fold(0.0, f64::max),
            if res.survived {
                "completed".to_string()
            } else {
                format!("fell ({})", res.fall_reason.clone().unwrap_or_default())
            },
            res.steps.len(),
            res.mean_abs_error,
            res.torque_cost,
            res.vetoed_steps
        ));
        rep.line(&format!("wrote {}/evaluate-speed.json, speed-change.svg, speed-change.png", out.display()));
    }
    Ok(res)
}

/// `evaluate speed`.
pub(super) struct SpeedExperiment;

impl super::Experiment for SpeedExperiment {
    fn name(&self) -> &'static str {
        "speed"
    }
    fn about(&self) -> &'static str {
        "a commanded speed change with the library's flat gaits (needs a library)"
    }
    fn needs_gait(&self) -> bool {
        false
    }
    fn needs_library(&self) -> bool {
        true
    }
    fn run(&self, ctx: &super::Context<'_>, _o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
        let lib = ctx.library.ok_or_else(|| bad_input("`evaluate speed` needs a library"))?;
        let r = speed_change(ctx.cfg, lib, out, rep)?;
        rep.summary(&serde_json::to_value(&r)?);
        if r.survived {
            Ok(())
        } else {
            Err(crate::goal_failed(
                "the speed-change run did not survive by the physical test; without the predicted-step veto \
                 (`library.speed_veto = 0`) that is expected on the default library: its flat gaits have two swing \
                 patterns that do not blend, and one family (`cargo xtask library --config \
                 configs/speed-family.toml`) walks it (RESULTS.md)",
            ))
        }
    }
}
