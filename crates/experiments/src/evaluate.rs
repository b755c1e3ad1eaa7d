//! The experiments of section 4: a push (Fig. 3), an incline (Fig. 4), and
//! the torque table against the PD servo, each with the proposed controller
//! (the gait's local models, eq. 30), `pd` and `pd+ff`.

use biped5::{NU, NX};
use std::path::Path;

use biped5::{Biped, HipForce, WalkingProblem};
use controller::{LocalModelController, Metric, PdServo, ReferenceTiming, SampleHold, Selection};
use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;
use sim::{Policy, Push, SimSettings, Simulator, Until};

use crate::animation;
use crate::artifact::{self, GaitFile};
use crate::config::{Config, ModelSelection};
use crate::plots::{Figure, PALETTE, Panel, Series, save};

const BLACKISH: plotters::style::RGBColor = plotters::style::RGBColor(40, 40, 40);
use crate::library::LibraryFile;
use crate::pipeline::{BipedPush, BipedRun};
use crate::{Reporter, pipeline};

/// Options of an evaluation from the command line.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Push impulse [N s].
    pub impulse: Option<f64>,
    /// Push start \[s\].
    pub at: Option<f64>,
    /// Push duration \[s\].
    pub duration: Option<f64>,
    /// Push backward.
    pub backward: bool,
    /// Slope \[degrees\].
    pub degrees: Option<f64>,
    /// Run the limit sweeps.
    pub sweep: bool,
    /// Shorter simulated horizon \[s\] (tests).
    pub horizon: Option<f64>,
}

impl Options {
    /// Refuses non-finite and out-of-range values, naming the flag.
    pub fn validate(&self) -> crate::Result<()> {
        let check = |flag: &str, v: Option<f64>, ok: &dyn Fn(f64) -> bool, allowed: &str| match v {
            Some(v) if !(v.is_finite() && ok(v)) => {
                Err(crate::bad_input(format!("--{flag} must be {allowed}, got {v}")))
            }
            _ => Ok(()),
        };
        check("impulse", self.impulse, &|v| v.abs() < 1e4, "a number of N s with |impulse| < 1e4")?;
        check("at", self.at, &|v| (0.0..1e4).contains(&v), "a time in [0, 1e4) s")?;
        check("duration", self.duration, &|v| v > 0.0 && v <= 10.0, "a duration in (0, 10] s")?;
        check("degrees", self.degrees, &|v| v.abs() < 60.0, "a slope in (-60, 60) degrees")?;
        check("horizon", self.horizon, &|v| v > 0.0 && v <= 1e4, "a time in (0, 1e4] s")?;
        Ok(())
    }
}

/// The controllers compared.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
pub enum Controller {
    /// The default: eq. (30) as a function of the state alone, the local
    /// models interpolated along the orbit at the state's phase (the hip's
    /// horizontal position ahead of the stance ankle), evaluated at every
    /// simulator step (`controller::PhaseInterpolated`).
    #[serde(rename = "phase-interpolated")]
    PhaseInterpolated,
    /// The paper's literal rule: eq. (30) with the nearest local model by
    /// Euclidean distance in x (selection per `evaluation.selection`,
    /// default the nearest model), sampled on the DDP grid from each impact.
    #[serde(rename = "paper-euclidean")]
    Proposed,
    /// The local-model controller with the scaled metric: each state
    /// component divided by the width of its bounds (docs/model.md section 7), so
    /// angles and angular velocities weigh alike.
    #[serde(rename = "proposed-scaled")]
    ProposedScaled,
    /// The local-model controller choosing among the models within a window
    /// of the time since the impact (not a function of the state alone).
    #[serde(rename = "proposed-phase")]
    ProposedPhase,
    /// PD servo on the optimal trajectory timed by the clock (`t mod T`), no feedforward.
    #[serde(rename = "pd")]
    Pd,
    /// The clock-timed PD servo plus the optimal torque: the paper's PD
    /// column (it falls beyond a few N s and degrees, as the paper's).
    #[serde(rename = "pd+ff")]
    PdFf,
    /// PD servo whose reference restarts at each impact, no feedforward.
    #[serde(rename = "pd-reset")]
    PdReset,
    /// The impact-reset PD servo plus the optimal torque.
    #[serde(rename = "pd-reset+ff")]
    PdResetFf,
    /// The library controller over every gait of `--library` (scaled metric).
    #[serde(rename = "library")]
    Library,
    /// The library controller with the paper's Euclidean metric.
    #[serde(rename = "library-euclidean")]
    LibraryEuclidean,
    /// The library controller restricted to the gaits of the grid slope
    /// nearest the ground's true slope (terrain-aware; scaled metric).
    #[serde(rename = "library-terrain")]
    LibraryTerrain,
    /// The terrain-restricted library choosing one gait per step (at the
    /// impact, the gait whose orbit starts nearest), then models within it.
    #[serde(rename = "library-step")]
    LibraryStep,
    /// The terrain-restricted library choosing each step's gait by one step
    /// of lookahead on the robot model (`controller::LookaheadLibrary`).
    #[serde(rename = "library-lookahead")]
    LibraryLookahead,
}

/// What every run of an evaluation shares: the configuration, the gait
/// whose controllers are compared and, when given, a gait library (its
/// controllers then join every comparison).
#[derive(Debug, Clone, Copy)]
pub struct Setup<'a> {
    /// The configuration (robot bounds, cost, simulation, evaluation).
    pub cfg: &'a Config,
    /// The gait of the single-gait controllers and of the PD reference.
    pub gait: &'a GaitFile,
    /// The library of the library controllers.
    pub library: Option<&'a LibraryFile>,
}

impl<'a> Setup<'a> {
    /// A setup without a library.
    pub fn new(cfg: &'a Config, gait: &'a GaitFile) -> Self {
        Self { cfg, gait, library: None }
    }

    /// The same setup with the library controllers of `library`.
    pub fn with_library(self, library: &'a LibraryFile) -> Self {
        Self { library: Some(library), ..self }
    }

    /// The controllers compared: [`Controller::ALL`], plus the library
    /// controllers when a library was given.
    pub fn controllers(&self) -> Vec<Controller> {
        let mut v = Controller::ALL.to_vec();
        if self.library.is_some() {
            v.extend(Controller::LIBRARY);
        }
        v
    }

    /// The policy of controller `c` for a run on a ground of `slope_deg`
    /// (only the terrain-aware library controllers use the slope).
    pub fn policy(&self, c: Controller, slope_deg: f64) -> crate::Result<Box<dyn BranchPolicy>> {
        policy_of(self, c, slope_deg)
    }

    /// Simulates `c` from the gait's start for `duration` on `slope_deg` with
    /// `pushes`; `record` keeps the time series.
    pub fn simulate(
        &self,
        c: Controller,
        slope_deg: f64,
        pushes: &[BipedPush],
        duration: f64,
        record: bool,
    ) -> crate::Result<BipedRun> {
        self.simulate_until(c, slope_deg, pushes, Until::time(duration), record)
    }

    /// [`Setup::simulate`] to `until`.
    pub fn simulate_until(
        &self,
        c: Controller,
        slope_deg: f64,
        pushes: &[BipedPush],
        until: Until,
        record: bool,
    ) -> crate::Result<BipedRun> {
        let robot = pipeline::robot(self.cfg, self.gait.speed, slope_deg)?;
        let settings = SimSettings { record, ..self.cfg.simulation };
        let sim = Simulator::new(&robot, settings)?;
        let mut p = self.policy(c, slope_deg)?;
        Ok(sim.run_from(p.as_mut(), self.start(), until, pushes))
    }

    /// Where every run starts: the gait's `x_0` at an impact.
    fn start(&self) -> sim::Start<NX> {
        sim::Start { state: SVector::from(self.gait.ddp.states[0]), time_since_event: 0.0 }
    }

    /// The undisturbed walk of `c` on flat ground from the gait's start up
    /// to `time` (the simulator step boundary at or before it), from which
    /// runs with pushes that start at `time` or later branch ([`Walk`]);
    /// `record` as in [`Setup::simulate`].
    pub fn walk_to(&self, c: Controller, time: f64, record: bool) -> crate::Result<Walk<'_>> {
        let robot = pipeline::robot(self.cfg, self.gait.speed, 0.0)?;
        let settings = SimSettings { record, ..self.cfg.simulation };
        let mut policy = self.policy(c, 0.0)?;
        let reached = Simulator::new(&robot, settings)?.checkpoint(policy.as_mut(), self.start(), time);
        Ok(Walk { setup: self, robot, settings, policy, reached })
    }

    /// The survival test of `c` for `duration` on `slope_deg` with `pushes`,
    /// the run ending early once it repeats its step
    /// (`evaluation.periodic_tolerance`): judged by the fall criterion and,
    /// with `contact` (which records the run), the foot-aware one
    /// ([`Survival::meets`]).
    pub fn survival(
        &self,
        c: Controller,
        slope_deg: f64,
        pushes: &[BipedPush],
        duration: f64,
        contact: bool,
    ) -> crate::Result<Survival> {
        let until = self.survival_until(duration);
        Ok(Survival::of(&self.simulate_until(c, slope_deg, pushes, until, contact)?, self.cfg, contact))
    }

    /// A survival test's end: `duration`, or as soon as the run repeats its step.
    fn survival_until(&self, duration: f64) -> Until {
        let tol = self.cfg.evaluation.periodic_tolerance;
        if tol > 0.0 { Until::time(duration).or_periodic(tol) } else { Until::time(duration) }
    }
}

/// The undisturbed walk of one controller up to a checkpoint
/// ([`Setup::walk_to`]). Each run resumed from it (with a copy of the
/// controller as it was there) is bit for bit the run from the gait's start
/// with the same pushes; the walk itself is simulated once.
pub struct Walk<'s> {
    setup: &'s Setup<'s>,
    robot: WalkingProblem,
    settings: SimSettings,
    policy: Box<dyn BranchPolicy>,
    reached: sim::Reached<NX, NU, [f64; 2]>,
}

impl Walk<'_> {
    /// The run with `pushes` (each starting at the checkpoint or later) to
    /// `until`.
    pub fn resume(&self, pushes: &[BipedPush], until: Until) -> crate::Result<BipedRun> {
        match &self.reached {
            sim::Reached::Checkpoint(c) => {
                let mut policy = dyn_clone::clone_box(&*self.policy);
                Ok(Simulator::new(&self.robot, self.settings)?.resume(policy.as_mut(), c.clone(), until, pushes)?)
            }
            // it ended before any push could start
            sim::Reached::Ended(run) => Ok(run.clone()),
        }
    }

    /// Whether the run with `pushes` passes [`Setup::survival`]'s test (the
    /// walk's `record` is the foot-aware criterion's `contact`).
    pub fn survives(&self, pushes: &[BipedPush], duration: f64) -> crate::Result<bool> {
        Ok(self.survival(pushes, duration)?.meets(self.settings.record).unwrap_or(false))
    }

    /// [`Walk::survives`]'s run judged by both criteria (the foot-aware one
    /// only if the walk records).
    pub fn survival(&self, pushes: &[BipedPush], duration: f64) -> crate::Result<Survival> {
        let run = self.resume(pushes, self.setup.survival_until(duration))?;
        Ok(Survival::of(&run, self.setup.cfg, self.settings.record))
    }
}

/// A survival test's run judged by the fall criterion and, if it was
/// recorded, the foot-aware one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Survival {
    /// The run did not fall.
    pub survived: bool,
    /// Its contact stayed feasible ([`contact_failure`] with
    /// `evaluation.contact_grace`; `None`: not recorded).
    pub contact_feasible: Option<bool>,
}

impl Survival {
    fn of(run: &BipedRun, cfg: &Config, recorded: bool) -> Self {
        Self {
            survived: run.outcome.survived(),
            contact_feasible: recorded.then(|| contact_failure(run, cfg, cfg.evaluation.contact_grace).is_none()),
        }
    }

    /// Whether the run meets the fall criterion (`contact`: and the
    /// foot-aware one), if it answers that: a fall fails both.
    pub fn meets(self, contact: bool) -> Option<bool> {
        if contact && self.survived { self.contact_feasible } else { Some(self.survived) }
    }
}

impl Controller {
    /// All of them, the default first.
    pub const ALL: [Controller; 8] = [
        Controller::PhaseInterpolated,
        Controller::Proposed,
        Controller::ProposedScaled,
        Controller::ProposedPhase,
        Controller::Pd,
        Controller::PdFf,
        Controller::PdReset,
        Controller::PdResetFf,
    ];

    /// The controllers made of a gait library (they need `--library`).
    pub const LIBRARY: [Controller; 5] = [
        Controller::Library,
        Controller::LibraryEuclidean,
        Controller::LibraryTerrain,
        Controller::LibraryStep,
        Controller::LibraryLookahead,
    ];

    /// The default controller of every experiment.
    pub const DEFAULT: Controller = Controller::PhaseInterpolated;

    /// The PD variant of the paper's table's PD column.
    pub const PAPER_PD: Controller = Controller::PdFf;

    /// The controller of artifact name `name`, `Err` listing the names.
    pub fn named(name: &str) -> crate::Result<Self> {
        let all = || Self::ALL.into_iter().chain(Self::LIBRARY);
        all().find(|c| c.name() == name).ok_or_else(|| {
            let names: Vec<&str> = all().map(|c| c.name()).collect();
            crate::bad_input(format!("unknown controller `{name}`; the controllers are {}", names.join(", ")))
        })
    }

    /// The name used in artifacts.
    pub fn name(&self) -> &'static str {
        match self {
            Self::PhaseInterpolated => "phase-interpolated",
            Self::Proposed => "paper-euclidean",
            Self::ProposedScaled => "proposed-scaled",
            Self::ProposedPhase => "proposed-phase",
            Self::Pd => "pd",
            Self::PdFf => "pd+ff",
            Self::PdReset => "pd-reset",
            Self::PdResetFf => "pd-reset+ff",
            Self::Library => "library",
            Self::LibraryEuclidean => "library-euclidean",
            Self::LibraryTerrain => "library-terrain",
            Self::LibraryStep => "library-step",
            Self::LibraryLookahead => "library-lookahead",
        }
    }
}

/// A policy of a gait file on flat ground (no library).
pub fn policy(g: &GaitFile, cfg: &Config, c: Controller) -> crate::Result<Box<dyn BranchPolicy>> {
    Setup::new(cfg, g).policy(c, 0.0)
}

/// A controller of the experiments, boxed: a [`Policy`] that can be cloned
/// through its box, so that the runs branching from one walk
/// ([`Setup::walk_to`]) each continue a copy of it as it was there.
pub trait BranchPolicy: Policy<NX, NU> + dyn_clone::DynClone + Send + Sync {}

impl<T: Policy<NX, NU> + Clone + Send + Sync> BranchPolicy for T {}

dyn_clone::clone_trait_object!(BranchPolicy);

fn policy_of(s: &Setup<'_>, c: Controller, slope_deg: f64) -> crate::Result<Box<dyn BranchPolicy>> {
    let (g, cfg) = (s.gait, s.cfg);
    let library =
        || s.library.ok_or_else(|| crate::bad_input("the library controllers need `--library results/library.json`"));
    Ok(match c {
        Controller::PhaseInterpolated => {
            let robot = pipeline::robot(cfg, g.speed, slope_deg)?;
            let phase: controller::PhaseCoordinate<10> = std::sync::Arc::new(move |x| robot.system.hip_position(x)[0]);
            let end =
                SVector::from(*g.ddp.states.last().ok_or_else(|| crate::bad_input("the gait has no DDP states"))?);
            Box::new(controller::PhaseInterpolated::new(pipeline::controller_models(g), phase)?.ending_at(end)?)
        }
        Controller::Proposed | Controller::ProposedScaled | Controller::ProposedPhase => {
            let name =
                if c == Controller::ProposedPhase { ModelSelection::PhaseWindow } else { cfg.evaluation.selection };
            let selection = match name {
                ModelSelection::PhaseWindow => {
                    Selection::PhaseWindow { window: cfg.evaluation.phase_window_steps * g.ddp.dt }
                }
                ModelSelection::Blend => Selection::Blend { k: cfg.evaluation.blend_k },
                ModelSelection::Nearest => Selection::Nearest,
            };
            let metric = if c == Controller::ProposedScaled {
                Metric::Weighted(scaled_weights(cfg))
            } else if cfg.evaluation.metric_weights.is_empty() {
                Metric::Euclidean
            } else {
                Metric::Weighted(cfg.evaluation.metric_weights.clone())
            };
            let c = LocalModelController::with_options(pipeline::controller_models(g), metric, selection)?;
            if cfg.evaluation.sample_at_ddp_grid { Box::new(SampleHold::new(c, g.ddp.dt)) } else { Box::new(c) }
        }
        Controller::LibraryLookahead => {
            let lib = library()?;
            Box::new(lookahead_controller(lib, g, cfg, slope_deg)?)
        }
        Controller::Library | Controller::LibraryEuclidean | Controller::LibraryTerrain | Controller::LibraryStep => {
            let lib = library()?;
            let terrain = matches!(c, Controller::LibraryTerrain | Controller::LibraryStep).then_some(slope_deg);
            let lc = crate::library::controller(lib, cfg, c != Controller::LibraryEuclidean, terrain)?;
            if c == Controller::LibraryStep {
                Box::new(
                    lc.per_step()
                        .switch_margin(cfg.library.switch_margin)
                        .map_err(|e| crate::bad_input(e.to_string()))?,
                )
            } else {
                Box::new(lc)
            }
        }
        Controller::Pd | Controller::PdFf | Controller::PdReset | Controller::PdResetFf => {
            Box::new(PdServo::<5, 10, 5> {
                dt: g.ddp.dt,
                states: g.ddp.states.iter().map(|x| SVector::from(*x)).collect(),
                controls: g.ddp.controls.iter().map(|u| SVector::from(*u)).collect(),
                kp: cfg.evaluation.pd_kp,
                kd: cfg.evaluation.pd_kd,
                feedforward: matches!(c, Controller::PdFf | Controller::PdResetFf),
                timing: if matches!(c, Controller::Pd | Controller::PdFf) {
                    ReferenceTiming::Clock { period: g.ddp.dt * g.ddp.controls.len() as f64 }
                } else {
                    ReferenceTiming::SinceImpact
                },
            })
        }
    })
}

/// `library-lookahead` on a ground of `slope_deg`: the gaits of the grid
/// slope nearest to it, each step's gait chosen by one step of lookahead on
/// the robot model of that ground (`[library] lookahead_*` settings).
pub fn lookahead_controller(
    lib: &crate::library::LibraryFile,
    g: &GaitFile,
    cfg: &Config,
    slope_deg: f64,
) -> crate::Result<controller::LookaheadLibrary<Biped, 10, 5>> {
    let l = &cfg.library;
    let lc = crate::library::controller(lib, cfg, true, Some(slope_deg))?;
    let robot = pipeline::robot(cfg, g.speed, slope_deg)?;
    let names = hybrid_core::SimulationModel::output_names(&robot.system);
    let contact = ContactTest::new(names, cfg).filter(|_| l.lookahead_contact);
    let la = controller::LookaheadLibrary::new(lc, robot.system, cfg.simulation)
        .and_then(|c| c.switch_margin(l.lookahead_margin))
        .and_then(|c| c.redecide((l.lookahead_redecide > 0.0).then_some(l.lookahead_redecide)))
        .and_then(|c| {
            if l.lookahead_home > 0.0 {
                let gaits = crate::library::gaits_on(lib, Some(slope_deg));
                let mut order: Vec<usize> = (0..gaits.len()).collect();
                order.sort_by(|a, b| (gaits[*a].speed - g.speed).abs().total_cmp(&(gaits[*b].speed - g.speed).abs()));
                c.prefer(order, l.lookahead_home * l.lookahead_home)
            } else {
                Ok(c)
            }
        })
        .map_err(|e| crate::bad_input(e.to_string()))?;
    let k = l.lookahead_steps_per_sample;
    let la = la.steps_per_sample(k).map_err(|e| {
        crate::bad_input(format!("config key `library.lookahead_steps_per_sample` = {k} is out of range: {e}"))
    })?;
    Ok(if let Some(test) = contact {
        let grace = cfg.evaluation.contact_grace;
        la.step_check(std::sync::Arc::new(move |run| test.first_failure(run, grace).is_none()))
            .step_watch(std::sync::Arc::new(move |run| !test.failing_now(run, grace)))
    } else {
        la
    })
}

/// The scaled metric: the inverse of each state component's bound width.
pub fn scaled_weights(cfg: &Config) -> Vec<f64> {
    let (lo, hi) = cfg.bounds.state_bounds();
    (0..10).map(|i| 1.0 / (hi[i] - lo[i]).max(1e-6)).collect()
}

/// Ground-contact feasibility along a run (the model has no feet).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Feasibility {
    /// Fraction of time with f_n <= 0 (the foot would lift).
    pub pulling: f64,
    /// Fraction of time with |f_t| > mu f_n (the foot would slip).
    pub slipping: f64,
    /// Fraction of time with |x_cop| > the foot half length (the foot would roll).
    pub cop_outside: f64,
    /// Largest |u_i| [N m].
    pub peak_torque: f64,
}

/// The feasibility fractions of a recorded run.
pub fn feasibility(run: &BipedRun, cfg: &Config) -> Feasibility {
    let fnorm = run.output("f_normal").unwrap_or_default();
    let ftan = run.output("f_tangential").unwrap_or_default();
    let cop = run.output("cop").unwrap_or_default();
    let n = fnorm.len().max(1) as f64;
    let mu = cfg.bounds.friction;
    let d = cfg.bounds.cop_limit;
    Feasibility {
        pulling: fnorm.iter().filter(|f| **f <= 0.0).count() as f64 / n,
        slipping: fnorm.iter().zip(&ftan).filter(|(f, t)| t.abs() > mu * f.max(0.0)).count() as f64 / n,
        cop_outside: fnorm.iter().zip(&cop).filter(|(f, c)| **f <= 0.0 || c.abs() > d).count() as f64 / n,
        peak_torque: run.peak_control,
    }
}

/// The first time at which the stance contact has been infeasible (f_n <= 0,
/// outside the friction cone, or the CoP outside the foot) for longer than
/// `grace` seconds without interruption: with a real foot it would have
/// lifted, slipped or rolled. `None` if never.
pub fn contact_failure(run: &BipedRun, cfg: &Config, grace: f64) -> Option<f64> {
    ContactTest::new(run.output_names, cfg)?.first_failure(run, grace)
}

/// The contact test of one sample: the foot pulling (`f_n <= 0`), slipping
/// (`|f_t| > mu f_n`) or rolling (`|x_cop| >` the foot's half length).
#[derive(Debug, Clone, Copy)]
struct ContactTest {
    columns: [usize; 3],
    mu: f64,
    cop_limit: f64,
}

impl ContactTest {
    /// The test on runs with the outputs `names`; `None` without the contact outputs.
    fn new(names: &[&str], cfg: &Config) -> Option<Self> {
        let col = |name: &str| names.iter().position(|n| *n == name);
        Some(Self {
            columns: [col("f_normal")?, col("f_tangential")?, col("cop")?],
            mu: cfg.bounds.friction,
            cop_limit: cfg.bounds.cop_limit,
        })
    }

    /// Whether the contact at sample `k` is infeasible.
    fn at(&self, run: &BipedRun, k: usize) -> bool {
        let row = &run.outputs[k * run.output_names.len()..];
        let [fnorm, ftan, cop] = self.columns.map(|c| row[c]);
        fnorm <= 0.0 || ftan.abs() > self.mu * fnorm || cop.abs() > self.cop_limit
    }

    /// [`contact_failure`].
    fn first_failure(&self, run: &BipedRun, grace: f64) -> Option<f64> {
        let mut since: Option<f64> = None;
        for k in 0..run.times.len() {
            let t = run.times[k];
            match (self.at(run, k), since) {
                (true, None) => since = Some(t),
                (true, Some(t0)) if t - t0 > grace => return Some(t),
                (false, _) => since = None,
                _ => {}
            }
        }
        None
    }

    /// Whether the last sample of `run` ends a stretch of infeasible contact
    /// longer than `grace`: the time [`contact_failure`] reports, seen as the
    /// run is recorded, after which the run fails the test whatever follows.
    fn failing_now(&self, run: &BipedRun, grace: f64) -> bool {
        let Some(k) = run.times.len().checked_sub(1) else { return false };
        if !self.at(run, k) {
            return false;
        }
        let mut j = k;
        while j > 0 && self.at(run, j - 1) {
            j -= 1;
        }
        run.times[k] - run.times[j] > grace
    }
}

/// One simulated case.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// The case name.
    pub case: String,
    /// The controller.
    pub controller: &'static str,
    /// Integral of u^T u dt over the run [N^2 m^2 s].
    pub torque_cost: f64,
    /// No fall for the whole run.
    pub survived: bool,
    /// Why it fell, if it did.
    pub fall_reason: Option<String>,
    /// Time of the fall \[s\].
    pub fall_time: Option<f64>,
    /// Impacts.
    pub impacts: usize,
    /// Inadmissible impacts (named contact violations).
    pub contact_violations: usize,
    /// Ground-contact feasibility.
    pub feasibility: Feasibility,
    /// Distance walked \[m\] (stance ankle).
    pub distance: f64,
    /// Survived and the contact stayed feasible (no infeasible stretch longer
    /// than `evaluation.contact_grace`): the stricter, foot-aware criterion.
    pub survived_contact: bool,
    /// When the contact became persistently infeasible \[s\].
    pub contact_failure_time: Option<f64>,
    /// Largest `|u_i|` the controller commanded [N m].
    pub peak_commanded_torque: f64,
    /// Largest `|u_i|` that reached the robot, after its actuator limit [N m].
    pub peak_applied_torque: f64,
    /// Fraction of the run with some joint torque saturated.
    pub saturation_fraction: f64,
}

/// [`Setup::simulate`] without a library.
pub fn simulate(
    cfg: &Config,
    g: &GaitFile,
    c: Controller,
    slope_deg: f64,
    pushes: &[BipedPush],
    duration: f64,
    record: bool,
) -> crate::Result<BipedRun> {
    Setup::new(cfg, g).simulate(c, slope_deg, pushes, duration, record)
}

fn case_result(case: &str, c: Controller, run: &BipedRun, cfg: &Config) -> CaseResult {
    CaseResult {
        case: case.into(),
        controller: c.name(),
        torque_cost: run.torque_cost,
        survived: run.outcome.survived(),
        fall_reason: run.outcome.reason().map(str::to_string),
        fall_time: (!run.outcome.survived()).then_some(run.final_time),
        impacts: run.events.len(),
        contact_violations: run.contact_violations().len(),
        feasibility: feasibility(run, cfg),
        distance: run.events.last().map_or(0.0, |e| e.frame[0]),
        survived_contact: run.outcome.survived() && contact_failure(run, cfg, cfg.evaluation.contact_grace).is_none(),
        contact_failure_time: contact_failure(run, cfg, cfg.evaluation.contact_grace),
        peak_commanded_torque: run.peak_commanded_control,
        peak_applied_torque: run.peak_control,
        saturation_fraction: if run.final_time > 0.0 { run.saturated_time / run.final_time } else { 0.0 },
    }
}

/// The runs of one set of limit sweeps (one push time and window, one
/// slope duration), by controller, sweep and signed magnitude. The sweeps
/// with and without the foot-aware criterion probe many of the same runs
/// (the first bisection steps, where both criteria agree): a recorded run
/// answers both, and a fall answers both, so such a run is simulated once.
/// Run the foot-aware sweeps first: their runs answer the others'.
#[derive(Debug, Default)]
struct SweepRuns(std::sync::Mutex<SweepRunMap>);

/// [`SweepRuns`]' answers by (controller, slope sweep, magnitude's bits).
type SweepRunMap = std::collections::HashMap<(Controller, bool, u64), Survival>;

impl SweepRuns {
    /// Whether `c` survives the push (`slope`: the slope) of signed
    /// magnitude `m`, by `contact`'s criterion: from an earlier run that
    /// answers it, else from `run` (a run that cannot be simulated fails).
    fn survives(
        &self,
        c: Controller,
        slope: bool,
        m: f64,
        contact: bool,
        run: impl FnOnce() -> crate::Result<Survival>,
    ) -> bool {
        let key = (c, slope, m.to_bits());
        let known = self.lock().get(&key).and_then(|v| v.meets(contact));
        if let Some(ok) = known {
            return ok;
        }
        let Ok(v) = run() else { return false };
        self.lock()
            .entry(key)
            .and_modify(|old| old.contact_feasible = old.contact_feasible.or(v.contact_feasible))
            .or_insert(v);
        v.meets(contact).unwrap_or(false)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, SweepRunMap> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// The largest value in [0, max] up to which `ok` holds, by bisection to
/// `resolution`. `ok(0)` is assumed. Survival need not be monotone in the
/// magnitude (a library controller may fall on 3 degrees and walk 20), so
/// the bisection's answer is checked at the seven magnitudes 1/8 to 7/8 of
/// it; at the first failure the boundary is bisected again below it. The
/// result is then the first failure found, not a lucky survivor above one.
/// The checks below it run side by side (the first failure in order is the
/// one taken, whichever finishes first).
fn bisect(max: f64, resolution: f64, ok: impl Fn(f64) -> bool + Sync) -> f64 {
    let between = |mut lo: f64, mut hi: f64| {
        while hi - lo > resolution {
            let m = 0.5 * (lo + hi);
            if ok(m) {
                lo = m;
            } else {
                hi = m;
            }
        }
        lo
    };
    let top = if ok(max) { max } else { between(0.0, max) };
    let below = |i: usize| top * i as f64 / 8.0;
    match (1..8).into_par_iter().position_first(|i| below(i) > resolution && !ok(below(i))) {
        Some(k) => between(below(k), below(k + 1)),
        None => top,
    }
}

/// Limits of each controller: largest forward/backward push, steepest up/down slope.
#[derive(Debug, Clone, Serialize)]
pub struct Limits {
    /// Largest forward push survived [N s].
    pub forward: f64,
    /// Largest backward push survived [N s].
    pub backward: f64,
    /// Steepest uphill slope walked \[degrees\].
    pub uphill: f64,
    /// Steepest downhill slope walked \[degrees\].
    pub downhill: f64,
}

fn push_limits(
    s: &Setup<'_>,
    list: &[Controller],
    at: f64,
    window: f64,
    contact: bool,
    runs: &SweepRuns,
) -> Vec<(Controller, f64, f64)> {
    let e = &s.cfg.evaluation;
    let jobs: Vec<(Controller, f64)> = list.iter().flat_map(|c| [(*c, 1.0), (*c, -1.0)]).collect();
    let res: Vec<f64> = jobs
        .par_iter()
        .map(|(c, sign)| {
            // every probe branches from the same walk up to the push
            let Ok(walk) = s.walk_to(*c, at, contact) else { return 0.0 };
            bisect(e.sweep_push_max, e.sweep_push_resolution, |j| {
                runs.survives(*c, false, sign * j, contact, || {
                    walk.survival(&[Push::impulse(at, e.push_duration, HipForce::new(sign * j, 0.0))], at + window)
                })
            })
        })
        .collect();
    list.iter().enumerate().map(|(i, c)| (*c, res[2 * i], res[2 * i + 1])).collect()
}

fn slope_limits(
    s: &Setup<'_>,
    list: &[Controller],
    duration: f64,
    contact: bool,
    runs: &SweepRuns,
) -> Vec<(Controller, f64, f64)> {
    let e = &s.cfg.evaluation;
    let jobs: Vec<(Controller, f64)> = list.iter().flat_map(|c| [(*c, 1.0), (*c, -1.0)]).collect();
    let res: Vec<f64> = jobs
        .par_iter()
        .map(|(c, sign)| {
            bisect(e.sweep_slope_max, e.sweep_slope_resolution, |d| {
                runs.survives(*c, true, sign * d, contact, || s.survival(*c, sign * d, &[], duration, contact))
            })
        })
        .collect();
    list.iter().enumerate().map(|(i, c)| (*c, res[2 * i], res[2 * i + 1])).collect()
}

/// Each controller's two limits of one sweep.
type LimitsOf = Vec<(Controller, f64, f64)>;

/// Every controller's limits: [`push_limits`] and [`slope_limits`], without
/// and with the foot-aware criterion, the pushes beside the slopes, each
/// foot-aware sweep before the plain one ([`SweepRuns`]).
fn all_limits(s: &Setup<'_>, list: &[Controller], at: f64, window: f64, slope_horizon: f64) -> [LimitsOf; 4] {
    let runs = SweepRuns::default();
    let ((pl, plc), (sl, slc)) = rayon::join(
        || {
            let plc = push_limits(s, list, at, window, true, &runs);
            (push_limits(s, list, at, window, false, &runs), plc)
        },
        || {
            let slc = slope_limits(s, list, slope_horizon, true, &runs);
            (slope_limits(s, list, slope_horizon, false, &runs), slc)
        },
    );
    [pl, sl, plc, slc]
}

/// COM horizontal position and velocity relative to the stance ankle and the
/// CoP of a run, as (t, value) series.
fn com_series(run: &BipedRun) -> (Vec<(f64, f64)>, Vec<(f64, f64)>, Vec<(f64, f64)>) {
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
fn nominal_cycle(cfg: &Config, g: &GaitFile, slope: f64) -> crate::Result<Vec<(f64, f64)>> {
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

fn time_series_csv(run: &BipedRun, path: &Path) -> crate::Result<()> {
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

fn print_case(r: &CaseResult, rep: &dyn Reporter) {
    rep.line(&format!(
        "  {:<9} {:<18} survived {:<5} {:>10.0} N^2 m^2 s  impacts {:>3}  f_n<=0 {:>5.1}%  slip {:>5.1}%  CoP out {:>5.1}%  peak |u| commanded {:>7.1}, applied {:>5.1} N m ({:>4.1}% saturated){}",
        r.case,
        r.controller,
        r.survived,
        r.torque_cost,
        r.impacts,
        100.0 * r.feasibility.pulling,
        100.0 * r.feasibility.slipping,
        100.0 * r.feasibility.cop_outside,
        r.peak_commanded_torque,
        r.peak_applied_torque,
        100.0 * r.saturation_fraction,
        r.fall_reason.as_ref().map_or(String::new(), |f| format!("  fell at {:.2} s: {f}", r.fall_time.unwrap_or(0.0)))
    ));
}

fn variants_note(cases: &[CaseResult]) -> String {
    cases[1..3]
        .iter()
        .map(|c| format!("{} {}", c.controller, if c.survived { "survived" } else { "fell too" }))
        .collect::<Vec<_>>()
        .join(", ")
}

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
    max_push: Option<serde_json::Value>,
    max_push_contact: Option<serde_json::Value>,
    paper: serde_json::Value,
}

fn limits_json(lim: &[(Controller, f64, f64)], a: &str, b: &str) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    for (c, x, y) in lim {
        let mut e = serde_json::Map::new();
        e.insert(a.to_string(), serde_json::json!(x));
        e.insert(b.to_string(), serde_json::json!(y));
        m.insert(c.name().to_string(), serde_json::Value::Object(e));
    }
    serde_json::Value::Object(m)
}

/// How a sweep's limits are printed: the heading, the two directions, the
/// unit, the number width and the paper's values.
struct LimitsReport<'a> {
    heading: String,
    directions: (&'a str, &'a str),
    unit: &'a str,
    width: usize,
    paper: &'a str,
}

impl LimitsReport<'_> {
    /// With `run`, the limits of every controller under the fall criterion
    /// and under the feasible-contact one (`limits(contact, runs)`, the
    /// latter first, sharing their runs), reported and returned as JSON;
    /// without, none.
    fn sweep(
        &self,
        run: bool,
        limits: impl Fn(bool, &SweepRuns) -> Vec<(Controller, f64, f64)>,
        rep: &dyn Reporter,
    ) -> (Option<serde_json::Value>, Option<serde_json::Value>) {
        if !run {
            return (None, None);
        }
        let runs = SweepRuns::default();
        let limc = limits(true, &runs);
        self.emit(&limits(false, &runs), &limc, rep)
    }

    /// Reports the limits under the fall criterion beside those
    /// keeping the contact feasible, and returns both as JSON.
    fn emit(
        &self,
        lim: &[(Controller, f64, f64)],
        limc: &[(Controller, f64, f64)],
        rep: &dyn Reporter,
    ) -> (Option<serde_json::Value>, Option<serde_json::Value>) {
        let (a, b, u, w) = (self.directions.0, self.directions.1, self.unit, self.width);
        if rep.wants_lines() {
            rep.line(&self.heading);
            for ((c, x, y), (_, xc, yc)) in lim.iter().zip(limc) {
                rep.line(&format!(
                    "  {:<15} {a} {x:>w$.1} {u}  {b} {y:>w$.1} {u} | {a} {xc:>w$.1} {u}  {b} {yc:>w$.1} {u}",
                    c.name()
                ));
            }
            rep.line(&format!("  (paper: {})", self.paper));
        }
        (Some(limits_json(lim, a, b)), Some(limits_json(limc, a, b)))
    }
}

/// Writes the animation of `runs` (one lane per controller) to `path`.
pub fn animate_runs(
    cfg: &Config,
    g: &GaitFile,
    slope_deg: f64,
    runs: &[(Controller, BipedRun)],
    title: &str,
    push: Option<animation::PushMark>,
    path: &Path,
) -> crate::Result<()> {
    let robot = pipeline::robot(cfg, g.speed, slope_deg)?;
    let lanes: Vec<animation::Lane<'_>> = runs
        .iter()
        .map(|(c, r)| animation::Lane {
            label: c.name().to_string(),
            robot: &robot.system,
            times: &r.times,
            states: &r.states,
            stance: &r.frames,
            outcome: r.outcome.reason().map(|why| format!("fell at {:.2} s: {why}", r.final_time)),
        })
        .collect();
    animation::write_svg(path, title, &lanes, push)?;
    let stem = path.file_stem().map_or("animation".into(), |s| s.to_string_lossy().into_owned());
    animation::write_filmstrip(&path.with_file_name(format!("{stem}-frames.svg")), title, &lanes, 0.25)
}

/// One disturbance of the paper's section 4 as data: what every controller
/// is run through, and how its runs are named, animated and plotted.
struct Scenario {
    /// `push` or `incline`: the names of the artifact, the CSVs and the animation.
    name: &'static str,
    /// The case label of the runs (`push-30`, `incline-10`).
    case: String,
    slope: f64,
    pushes: Vec<BipedPush>,
    horizon: f64,
    /// The animation's title and push marker.
    title: String,
    mark: Option<animation::PushMark>,
    /// Panel titles: COM position, COM phase portrait, CoP.
    position_title: String,
    portrait_title: String,
    cop_title: &'static str,
    /// Vertical marks of the time panels.
    marks: Vec<(f64, String)>,
    /// The two figure files (time series, phase portrait).
    figures: [&'static str; 2],
    /// The other files written, for the closing line.
    written: &'static str,
}

/// The runs of a scenario: every controller simulated in parallel, each run
/// reported as a case, written as a CSV time series and animated.
fn scenario_runs(
    s: &Setup<'_>,
    sc: &Scenario,
    out: &Path,
    rep: &dyn Reporter,
) -> crate::Result<(Vec<(Controller, BipedRun)>, Vec<CaseResult>)> {
    let runs: Vec<(Controller, BipedRun)> = s
        .controllers()
        .par_iter()
        .map(|c| s.simulate(*c, sc.slope, &sc.pushes, sc.horizon, true).map(|r| (*c, r)))
        .collect::<crate::Result<_>>()?;
    let cases: Vec<CaseResult> = runs.iter().map(|(c, r)| case_result(&sc.case, *c, r, s.cfg)).collect();
    if rep.wants_lines() {
        for c in &cases {
            print_case(c, rep);
        }
    }
    for (c, r) in &runs {
        time_series_csv(r, &out.join(format!("evaluate-{}-{}.csv", sc.name, c.name())))?;
    }
    let svg = out.join(format!("evaluate-{}.svg", sc.name));
    animate_runs(s.cfg, s.gait, sc.slope, &runs, &sc.title, sc.mark, &svg)?;
    Ok((runs, cases))
}

/// The scenario's two figures for the first three controllers: COM position,
/// velocity and CoP against time, and the COM phase portrait (`portrait`
/// picks each run's part of it) beside the flat-ground limit cycle.
fn scenario_figures(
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
        let label = format!("{}{}", c.name(), if r.outcome.survived() { "" } else { " (fell)" });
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
/// when the default controller (the first case) fell: `what` names the
/// disturbance in that message.
fn conclude<A: Serialize>(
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
            "the default controller ({}) fell {what}: {}; {}",
            Controller::DEFAULT.name(),
            cases[0].fall_reason.clone().unwrap_or_default(),
            variants_note(cases)
        )));
    }
    Ok(())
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
    if rep.wants_lines() {
        rep.line(&format!(
            "push of {impulse} N s ({:.0} N for {duration} s) at t = {at} s on the hip; {window} s of walking after it",
            impulse / duration
        ));
    }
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
    let (max_push, max_push_contact) = LimitsReport {
        heading: format!(
            "largest push survived (bisection to {} N s, {window} s after the push; fall criterion | also keeping the contact feasible):",
            e.sweep_push_resolution
        ),
        directions: ("forward", "backward"),
        unit: "N s",
        width: 6,
        paper: "PD 5 N s, proposed 36 N s",
    }
    .sweep(o.sweep, |contact, runs| push_limits(s, &s.controllers(), at, window, contact, runs), rep);
    let art = PushArtifact {
        schema: "evaluate-push/2",
        default_controller: Controller::DEFAULT.name(),
        paper_pd_controller: Controller::PAPER_PD.name(),
        gait: format!("speed {} m/s, period {:.4} s", g.speed, g.period),
        impulse,
        at,
        duration,
        direction: if o.backward { "backward" } else { "forward" },
        cases,
        max_push,
        max_push_contact,
        paper: serde_json::json!({"recovers_from": 30.0, "max_push": {"proposed": 36.0, "pd": 5.0}}),
    };
    conclude(&sc, &art, &art.cases, &format!("after the {impulse} N s push"), out, rep)
}

#[derive(Serialize)]
struct InclineArtifact {
    schema: &'static str,
    default_controller: &'static str,
    paper_pd_controller: &'static str,
    degrees: f64,
    duration: f64,
    cases: Vec<CaseResult>,
    max_incline: Option<serde_json::Value>,
    max_incline_contact: Option<serde_json::Value>,
    new_cycle_step_period: Option<f64>,
    new_cycle_speed: Option<f64>,
    paper: serde_json::Value,
}

/// `evaluate incline` (Fig. 4).
pub fn incline(s: &Setup<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let e = &s.cfg.evaluation;
    let deg = o.degrees.unwrap_or(e.incline_degrees);
    let duration = o.horizon.unwrap_or(e.incline_duration);
    if rep.wants_lines() {
        rep.line(&format!("walking onto a {deg} degree slope for {duration} s from the flat gait's start"));
    }
    let sc = Scenario {
        name: "incline",
        case: format!("incline-{deg}"),
        slope: deg,
        pushes: Vec::new(),
        horizon: duration,
        title: format!("walking a {deg} degree slope"),
        mark: None,
        position_title: format!("(a) COM horizontal position rel. to the stance ankle, {deg} degree incline"),
        portrait_title: format!("(b) COM phase portrait on a {deg} degree incline"),
        cop_title: "centre of pressure along the ground (foot: +-0.1 m)",
        marks: Vec::new(),
        figures: ["fig4a.svg", "fig4b.svg"],
        written: "evaluate-incline-<controller>.csv, fig4a, fig4b (.svg, .png)",
    };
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
    let (max_incline, max_incline_contact) = LimitsReport {
        heading: format!(
            "steepest slope walked for {duration} s (bisection to {} degrees; fall criterion | also keeping the contact feasible):",
            e.sweep_slope_resolution
        ),
        directions: ("uphill", "downhill"),
        unit: "deg",
        width: 5,
        paper: "PD 3 degrees, proposed 30 degrees",
    }
    .sweep(o.sweep, |contact, runs| slope_limits(s, &s.controllers(), duration, contact, runs), rep);
    let art = InclineArtifact {
        schema: "evaluate-incline/2",
        default_controller: Controller::DEFAULT.name(),
        paper_pd_controller: Controller::PAPER_PD.name(),
        degrees: deg,
        duration,
        cases,
        max_incline,
        max_incline_contact,
        new_cycle_step_period: period,
        new_cycle_speed: cycle_speed,
        paper: serde_json::json!({"walks": 10.0, "max_incline": {"proposed": 30.0, "pd": 3.0}}),
    };
    conclude(&sc, &art, &art.cases, &format!("on the {deg} degree incline"), out, rep)
}

#[derive(Serialize)]
struct PdArtifact {
    schema: &'static str,
    default_controller: &'static str,
    paper_pd_controller: &'static str,
    horizon: f64,
    cases: Vec<CaseResult>,
    max_push: serde_json::Value,
    max_incline: serde_json::Value,
    max_push_contact: serde_json::Value,
    max_incline_contact: serde_json::Value,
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

/// The paper's three cases (normal walking, a 5 N s push at `at`, a 3 degree
/// incline) over `horizon` for every controller of `list`, in parallel.
fn paper_cases(s: &Setup<'_>, list: &[Controller], horizon: f64, at: f64) -> crate::Result<Vec<CaseResult>> {
    let (cfg, e) = (s.cfg, &s.cfg.evaluation);
    let jobs: Vec<(&str, Controller)> =
        ["normal", "push-5", "incline-3"].iter().flat_map(|case| list.iter().map(move |c| (*case, *c))).collect();
    jobs.par_iter()
        .map(|(case, c)| {
            let (slope, pushes) = match *case {
                "push-5" => (0.0, vec![Push::impulse(at, e.push_duration, HipForce::new(e.table_push, 0.0))]),
                "incline-3" => (e.table_incline, vec![]),
                _ => (0.0, vec![]),
            };
            s.simulate(*c, slope, &pushes, horizon, true).map(|r| case_result(case, *c, &r, cfg))
        })
        .collect()
}

/// `evaluate pd`: the torque table of section 4 and each controller's limits.
pub fn pd_table(s: &Setup<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let (cfg, g) = (s.cfg, s.gait);
    let e = &cfg.evaluation;
    let horizon = o.horizon.unwrap_or(e.torque_cost_horizon);
    let at = e.push_at.min(horizon / 2.0);
    let v = rep.wants_lines();
    let window = o.horizon.map_or(e.survival_window, |h| h - at);
    let (results, [pl, sl, plc, slc]) = rayon::join(
        || paper_cases(s, &s.controllers(), horizon, at),
        || all_limits(s, &s.controllers(), at, window, o.horizon.unwrap_or(e.incline_duration)),
    );
    let results = results?;
    let diag = diagnosis(g, cfg)?;
    let paper = serde_json::json!({
        "normal": {"pd": 16270.0, "proposed": 4588.0},
        "push-5": {"pd": 22676.0, "proposed": 4714.0},
        "incline-3": {"pd": 29299.0, "proposed": 4901.0},
        "max_push": {"pd": 5.0, "proposed": 36.0},
        "max_incline": {"pd": 3.0, "proposed": 30.0},
    });
    if v {
        rep.line(&format!(
            "integral of u^T u dt over {horizon} s from the gait's start (paper's numbers beside ours):"
        ));
        let list = s.controllers();
        let (dflt, ppd) = (Controller::DEFAULT.name(), Controller::PAPER_PD.name());
        let mut head = format!("  {:<10}", "case");
        for c in &list {
            head.push_str(&format!(" {:>19}", c.name()));
        }
        head.push_str(&format!(" | {:>8} {:>8} | {:>8} {:>7}", "paper PD", "paper", "ours PD/", "paper"));
        rep.line(&head);
        for case in ["normal", "push-5", "incline-3"] {
            let get = |c: &str| results.iter().find(|r| r.case == case && r.controller == c);
            let mut line = format!("  {case:<10}");
            for c in &list {
                let cell = get(c.name()).map_or("-".to_string(), |r| {
                    if r.survived { format!("{:.0}", r.torque_cost) } else { format!("{:.0} (fell)", r.torque_cost) }
                });
                line.push_str(&format!(" {cell:>19}"));
            }
            let pp = paper[case]["proposed"].as_f64().unwrap_or(f64::NAN);
            let pdp = paper[case]["pd"].as_f64().unwrap_or(f64::NAN);
            let ratio = match (get(ppd), get(dflt)) {
                (Some(p), Some(d)) => p.torque_cost / d.torque_cost,
                _ => f64::NAN,
            };
            line.push_str(&format!(" | {pdp:>8.0} {pp:>8.0} | {ratio:>8.2} {:>7.2}", pdp / pp));
            rep.line(&line);
        }
        rep.line(&format!("  (the paper's PD column is {ppd}; the proposed column is the default, {dflt})"));
        for (name, d) in [("Euclidean", &diag["euclidean"]), ("scaled", &diag["scaled"])] {
            rep.line(&format!(
                "  nearest-model diagnosis, {name} metric: consecutive models {:.3} apart (median), models more than 3 grid steps apart as close as {:.3} ({})",
                d["median_consecutive"].as_f64().unwrap_or(f64::NAN),
                d["closest_far"].as_f64().unwrap_or(f64::NAN),
                d["closest_far_pair"]
            ));
        }
        rep.line("  limits, no fall (paper: PD 5 N s and 3 deg; proposed 36 N s and 30 deg):");
        for ((c, f, b), (_, up, down)) in pl.iter().zip(&sl) {
            rep.line(&format!(
                "  {:<15} push forward {:>6.1} N s, backward {:>6.1} N s; slope up {:>5.1} deg, down {:>5.1} deg",
                c.name(),
                f,
                b,
                up,
                down
            ));
        }
        rep.line(&format!(
            "  limits, survival with a feasible contact (no stretch > {} s with f_n <= 0, slip or CoP off the foot):",
            e.contact_grace
        ));
        for ((c, f, b), (_, up, down)) in plc.iter().zip(&slc) {
            rep.line(&format!(
                "  {:<15} push forward {:>6.1} N s, backward {:>6.1} N s; slope up {:>5.1} deg, down {:>5.1} deg",
                c.name(),
                f,
                b,
                up,
                down
            ));
        }
        rep.line("  contact feasibility of the table's runs:");
        for r in &results {
            print_case(r, rep);
        }
    }
    let art = PdArtifact {
        schema: "evaluate-pd/2",
        default_controller: Controller::DEFAULT.name(),
        paper_pd_controller: Controller::PAPER_PD.name(),
        horizon,
        cases: results,
        max_push: limits_json(&pl, "forward", "backward"),
        max_incline: limits_json(&sl, "uphill", "downhill"),
        max_push_contact: limits_json(&plc, "forward", "backward"),
        max_incline_contact: limits_json(&slc, "uphill", "downhill"),
        selection_diagnosis: diag,
        paper,
    };
    artifact::write_json(&out.join("evaluate-pd.json"), &art)?;
    rep.summary(&serde_json::to_value(&art)?);
    if v {
        rep.line(&format!("wrote {}/evaluate-pd.json", out.display()));
    }
    let fell: Vec<String> = art
        .cases
        .iter()
        .filter(|c| c.controller == art.default_controller && !c.survived)
        .map(|c| format!("{}: {}", c.case, c.fall_reason.clone().unwrap_or_default()))
        .collect();
    if !fell.is_empty() {
        return Err(crate::goal_failed(format!(
            "the default controller ({}) fell in the table's cases: {}",
            art.default_controller,
            fell.join("; ")
        )));
    }
    Ok(())
}

/// One row of `evaluate compare`.
#[derive(Debug, Clone, Serialize)]
pub struct CompareRow {
    /// `single`, `library`, `pd`, `pd+ff` (and the Euclidean variants in `extra_rows`).
    pub controller: String,
    /// Which controller of this crate the row is.
    pub implementation: &'static str,
    /// Largest forward push survived [N s] (fall criterion).
    pub max_push_forward: f64,
    /// Largest backward push survived [N s].
    pub max_push_backward: f64,
    /// Steepest uphill slope walked \[degrees\].
    pub max_uphill: f64,
    /// Steepest downhill slope walked \[degrees\].
    pub max_downhill: f64,
    /// The same four limits keeping the contact feasible.
    pub feasible_contact: [f64; 4],
    /// Integral of u^T u dt over the horizon per paper case.
    pub torque_cost: std::collections::BTreeMap<String, f64>,
    /// Whether the run of each paper case survived.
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
    /// Whether it survived (fall criterion).
    pub survived: bool,
    /// Why it fell.
    pub fell: Option<String>,
    /// Every decision that changed the gait: time \[s\], the gait's speed
    /// [m/s] and slope \[degrees\], and whether it was taken within a step
    /// (the state had left the prediction) rather than at an impact.
    pub switches: Vec<(f64, f64, f64, bool)>,
    /// Decisions in all (one per step, plus those within steps).
    pub decisions: usize,
}

/// Runs the lookahead library controller for `duration` on `slope_deg` with
/// `pushes` and reports the gaits it walked.
pub fn lookahead_report(
    cfg: &Config,
    g: &GaitFile,
    lib: &crate::library::LibraryFile,
    case: String,
    slope_deg: f64,
    pushes: &[BipedPush],
    duration: f64,
) -> crate::Result<LookaheadReport> {
    let gaits = crate::library::gaits_on(lib, Some(slope_deg));
    let mut c = lookahead_controller(lib, g, cfg, slope_deg)?;
    let robot = pipeline::robot(cfg, g.speed, slope_deg)?;
    let sim = Simulator::new(&robot, SimSettings { record: false, ..cfg.simulation })?;
    let run = sim.run(&mut c, &SVector::from(g.ddp.states[0]), duration, pushes);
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
        fell: run.outcome.reason().map(str::to_string),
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
    /// Whether the run survived.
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

/// Runs the (scaled) library controller on `slope_deg` and reports its gait selection.
pub fn library_selection(
    cfg: &Config,
    g: &GaitFile,
    lib: &crate::library::LibraryFile,
    slope_deg: f64,
    horizon: f64,
) -> crate::Result<SelectionReport> {
    let robot = pipeline::robot(cfg, g.speed, slope_deg)?;
    let sim = Simulator::new(&robot, SimSettings { record: false, ..cfg.simulation })?;
    let mut p = SelectionLog { inner: crate::library::controller(lib, cfg, true, None)?, log: Vec::new() };
    let run = sim.run(&mut p, &SVector::from(g.ddp.states[0]), horizon, &[]);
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

/// Survival over the grid of (push impulse -60..60 N s by 7.5, push start
/// within one period after `at`, by tenths) for each controller of `list`
/// ([`crate::basin`]): one panel per controller (the basin figure).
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
/// the clock-timed PD variants side by side. "single" is the default
/// single-gait controller (`phase-interpolated`); "library" is the lookahead library
/// controller (`library-lookahead`: eq. 30 within the gait that one step of
/// lookahead chooses, over the gaits of the ground's grid slope, with the
/// scaled metric of `single-scaled`); `extra_rows` hold the paper's Euclidean single gait, the
/// scaled-metric single gait, eq.
/// (30) over all gaits (`library-nearest`) and its Euclidean, terrain and
/// per-step variants. Also: the basin figure (single, `library-step`,
/// lookahead), the literal library's gait selection on three slopes, and
/// the gaits the lookahead walks after pushes just beyond the single
/// gait's limits and on the incline.
pub fn compare(s: &Setup<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let (cfg, g) = (s.cfg, s.gait);
    let lib = s.library.ok_or_else(|| crate::bad_input("`evaluate compare` needs `--library results/library.json`"))?;
    let e = &cfg.evaluation;
    let horizon = o.horizon.unwrap_or(e.torque_cost_horizon);
    let at = e.push_at.min(horizon / 2.0);
    let window = o.horizon.map_or(e.survival_window, |h| h - at);
    let slope_horizon = o.horizon.unwrap_or(e.incline_duration);
    let named: [(&str, Controller); 10] = [
        ("single", Controller::DEFAULT),
        ("library", Controller::LibraryLookahead),
        ("pd", Controller::Pd),
        ("pd+ff", Controller::PdFf),
        ("single-euclidean", Controller::Proposed),
        ("single-scaled", Controller::ProposedScaled),
        ("library-nearest", Controller::Library),
        ("library-euclidean", Controller::LibraryEuclidean),
        ("library-terrain", Controller::LibraryTerrain),
        ("library-step", Controller::LibraryStep),
    ];
    let list: Vec<Controller> = named.iter().map(|(_, c)| *c).collect();
    let basin_list = [
        ("single", Controller::DEFAULT),
        ("library-step", Controller::LibraryStep),
        ("library (lookahead)", Controller::LibraryLookahead),
        ("single, scaled metric", Controller::ProposedScaled),
    ];
    // the sweeps, the basin maps and the selection runs side by side
    let ((results, [pl, sl, plc, slc]), (basin, selection)) = rayon::join(
        || rayon::join(|| paper_cases(s, &list, horizon, at), || all_limits(s, &list, at, window, slope_horizon)),
        || {
            rayon::join(
                || basin_figure(s, &basin_list, at, window, &out.join("basin.svg")),
                || {
                    [0.0, e.table_incline, e.incline_degrees]
                        .par_iter()
                        .map(|s| library_selection(cfg, g, lib, *s, horizon))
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
                max_push_forward: pl[i].1,
                max_push_backward: pl[i].2,
                max_uphill: sl[i].1,
                max_downhill: sl[i].2,
                feasible_contact: [plc[i].1, plc[i].2, slc[i].1, slc[i].2],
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
            "single gait ({:.2} m/s, {} deg) vs a library of {} gaits; torque cost over {horizon} s, limits by bisection (no fall | feasible contact):",
            g.speed,
            g.slope_degrees,
            lib.gaits.len()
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
                if r.survived.get(k).copied().unwrap_or(false) { format!("{v:.0}") } else { "fell".into() }
            };
            rep.line(&format!(
                "  {:<18} {:>9} {:>9} {:>9} | {:>7.1} {:>7.1} {:>6.1} {:>6.1} | {:>7.1} {:>7.1} {:>6.1} {:>6.1} | {:>5.1}% {:>5.1}% {:>5.1}%",
                r.controller,
                tc("normal"),
                tc("push-5"),
                tc("incline-3"),
                r.max_push_forward,
                r.max_push_backward,
                r.max_uphill,
                r.max_downhill,
                r.feasible_contact[0],
                r.feasible_contact[1],
                r.feasible_contact[2],
                r.feasible_contact[3],
                100.0 * r.normal_feasibility.pulling,
                100.0 * r.normal_feasibility.slipping,
                100.0 * r.normal_feasibility.cop_outside
            ));
        }
    }
    if rep.wants_lines() {
        for (name, n, of) in &basin {
            rep.line(&format!("basin (impulse -60..60 N s x push time over one period): {name} survived {n} of {of}"));
        }
    }
    if rep.wants_lines() {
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
                if r.survived { "survived" } else { "fell" }
            ));
        }
    }
    let beyond = |limit: f64| limit + 2.0 * e.sweep_push_resolution;
    let cases = [
        (format!("push {:+.1} N s", beyond(pl[0].1)), 0.0, beyond(pl[0].1)),
        (format!("push {:+.1} N s", -beyond(pl[0].2)), 0.0, -beyond(pl[0].2)),
        (format!("{} deg incline", e.incline_degrees), e.incline_degrees, 0.0),
    ];
    let lookahead: Vec<LookaheadReport> = cases
        .par_iter()
        .map(|(case, slope, j)| {
            let pushes: Vec<BipedPush> =
                if *j == 0.0 { vec![] } else { vec![Push::impulse(at, e.push_duration, HipForce::new(*j, 0.0))] };
            let duration = if *j == 0.0 { slope_horizon } else { at + window };
            lookahead_report(cfg, g, lib, case.clone(), *slope, &pushes, duration)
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
                r.fell.as_deref().map_or("survived".to_string(), |f| format!("fell: {f}")),
                r.decisions,
                path.join(" -> ")
            ));
        }
    }
    let (rows, extra_rows) = {
        let mut rows = rows;
        let extra = rows.split_off(4);
        (rows, extra)
    };
    let art = CompareArtifact {
        schema: "evaluate-compare/2",
        default_controller: Controller::DEFAULT.name(),
        paper_pd_controller: Controller::PAPER_PD.name(),
        horizon,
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A recorded run whose samples are `bad` (pulling) or not, every 1 ms.
    fn run_of(bad: &[bool]) -> BipedRun {
        let names = hybrid_core::SimulationModel::output_names(&biped5::Biped::default());
        let fnorm = names.iter().position(|n| *n == "f_normal").expect("the biped's outputs");
        let outputs = bad
            .iter()
            // a bad sample pulls (f_n = -1 N), a good one stands on 500 N
            .flat_map(|b| {
                (0..names.len()).map(move |i| match (i == fnorm, *b) {
                    (true, true) => -1.0,
                    (true, false) => 500.0,
                    _ => 0.0,
                })
            })
            .collect();
        sim::Run {
            times: (0..bad.len()).map(|k| k as f64 * 1e-3).collect(),
            states: vec![SVector::zeros(); bad.len()],
            controls: vec![SVector::zeros(); bad.len()],
            outputs,
            output_names: names,
            frames: vec![[0.0; 2]; bad.len()],
            events: Vec::new(),
            outcome: sim::Outcome::Completed,
            final_time: 0.0,
            final_state: SVector::zeros(),
            torque_cost: 0.0,
            peak_control: 0.0,
            peak_commanded_control: 0.0,
            saturated_time: 0.0,
        }
    }

    /// A run of the foot-aware sweep answers the plain one; a fall answers
    /// both; a plain survivor does not answer the foot-aware sweep; each
    /// controller, sweep and signed magnitude is its own run.
    #[test]
    fn the_sweeps_share_the_runs_that_answer_both_criteria() {
        let runs = SweepRuns::default();
        let count = std::cell::Cell::new(0);
        let run = |survived: bool, contact_feasible: Option<bool>| {
            let count = &count;
            move || {
                count.set(count.get() + 1);
                Ok(Survival { survived, contact_feasible })
            }
        };
        let c = Controller::DEFAULT;
        // survives, but its contact fails: the plain sweep's answer is true
        assert!(!runs.survives(c, false, 30.0, true, run(true, Some(false))));
        assert!(runs.survives(c, false, 30.0, false, run(true, None)));
        // the same magnitude backward, or as a slope, or another controller: new runs
        assert!(runs.survives(c, false, -30.0, false, run(true, None)));
        assert!(!runs.survives(c, true, 30.0, false, run(false, None)));
        assert!(runs.survives(Controller::Pd, false, 30.0, false, run(true, None)));
        assert_eq!(count.get(), 4);
        // a fall answers the foot-aware sweep without a recorded run
        assert!(!runs.survives(c, true, 30.0, true, run(true, Some(true))));
        assert_eq!(count.get(), 4);
        // a plain survivor does not: its run is recorded now, and kept
        assert!(runs.survives(c, false, -30.0, true, run(true, Some(true))));
        assert_eq!(count.get(), 5);
        assert!(runs.survives(c, false, -30.0, true, run(false, Some(false))));
        assert_eq!(count.get(), 5);
        // a run that cannot be simulated fails, and is not kept
        assert!(!runs.survives(c, false, 5.0, false, || Err(crate::bad_input("no robot"))));
        assert!(runs.survives(c, false, 5.0, false, run(true, None)));
        assert_eq!(count.get(), 6);
    }

    proptest! {
        #![proptest_config(ProptestConfig {
            cases: 300,
            failure_persistence: None,
            rng_seed: proptest::test_runner::RngSeed::Fixed(5),
            ..ProptestConfig::default()
        })]
        /// Against falls on random intervals of magnitudes (each wider than
        /// the resolution; survival not monotone): the limit survives (or is
        /// 0), a fall lies within one resolution above it unless it is the
        /// maximum, and it is the limit of the checks made one after the
        /// other, the first failing one rebisected.
        #[test]
        fn the_limit_is_a_survivor_with_a_fall_just_above_it(
            falls in proptest::collection::vec((0.0f64..100.0, 0.6f64..30.0), 0..4),
        ) {
            let (max, resolution) = (100.0, 0.5);
            let ok = |x: f64| !falls.iter().any(|(a, w)| (*a..=a + w).contains(&x));
            let limit = bisect(max, resolution, ok);
            prop_assert!((0.0..=max).contains(&limit));
            prop_assert!(limit == 0.0 || ok(limit), "the limit {} falls", limit);
            if limit < max {
                let above = (1..=100).map(|k| limit + resolution * k as f64 / 100.0);
                prop_assert!(above.clone().any(|x| !ok(x)), "no fall within {} above {}", resolution, limit);
            }
            let between = |mut lo: f64, mut hi: f64| {
                while hi - lo > resolution {
                    let m = 0.5 * (lo + hi);
                    if ok(m) { lo = m } else { hi = m }
                }
                lo
            };
            let top = if ok(max) { max } else { between(0.0, max) };
            let below = |i: usize| top * i as f64 / 8.0;
            let first = (1..8).find(|i| below(*i) > resolution && !ok(below(*i)));
            prop_assert_eq!(limit, first.map_or(top, |i| between(below(i - 1), below(i))));
        }

        /// The step watch fires first at the sample whose time the whole-run
        /// test reports, and never for a run that passes it.
        #[test]
        fn the_contact_watch_fires_where_the_contact_test_fails(bad in proptest::collection::vec(any::<bool>(), 0..80), grace_ms in 0usize..6) {
            let cfg = Config::default();
            let grace = grace_ms as f64 * 1e-3 + 5e-4;
            let full = run_of(&bad);
            let test = ContactTest::new(full.output_names, &cfg).expect("the biped's outputs");
            let first = (1..=bad.len()).find(|k| test.failing_now(&run_of(&bad[..*k]), grace)).map(|k| full.times[k - 1]);
            prop_assert_eq!(first, contact_failure(&full, &cfg, grace));
        }
    }
}
