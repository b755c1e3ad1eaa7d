//! The experiments of section 4: a push (Fig. 3), an incline (Fig. 4), and
//! the torque table against the PD servo, each with the proposed controller
//! (the gait's local models, eq. 30) and the four PD servos, every run
//! judged by the physical test (docs/model.md section 10) and, as a second
//! column, by the pinned-foot model's.

use biped5::{NU, NX};
use std::path::Path;

use biped5::{Biped, Ground, HipForce, WalkingProblem};
use controller::{LocalModelController, Metric, PdServo, ReferenceTiming, SampleHold, Selection};
use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;
use sim::{Policy, Push, SimSettings, Simulator, Until};

use crate::animation;
use crate::artifact::{self, GaitFile};
use crate::config::{Config, InclineGround, ModelSelection};
use crate::plots::{Figure, PALETTE, Panel, Series, Style, save};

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
#[derive(schemars::JsonSchema, Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, serde::Deserialize)]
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
    /// PD servo on the optimal trajectory timed by the clock (`t mod T`), no
    /// feedforward: the paper's words ("a stiff PD controller to track the
    /// optimal trajectory"), the table's PD column.
    #[serde(rename = "pd")]
    Pd,
    /// The clock-timed PD servo plus the optimal torque.
    #[serde(rename = "pd+ff")]
    PdFf,
    /// PD servo whose reference restarts at each impact, no feedforward.
    #[serde(rename = "pd-reset")]
    PdReset,
    /// The impact-reset PD servo plus the optimal torque.
    #[serde(rename = "pd-reset+ff")]
    PdResetFf,
    /// The paper's method taken literally (`configs/paper-literal.toml`):
    /// its own gait and local models (the ankle torque penalised instead of
    /// the hard CoP and friction constraints, proximal terms in the DDP's
    /// iterations, eqs. (25)-(26)'s `H_x` for the models) under its own
    /// configured controller (eq. 30's nearest Euclidean model on the DDP
    /// grid); present when the experiment is given that gait.
    #[serde(rename = "paper-literal")]
    PaperLiteral,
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

/// Which test judges a run (docs/model.md section 10).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Criterion {
    /// No fall, and the robot's physical limits kept: the stance contact
    /// feasible and the joints inside their ranges and speed limit (the
    /// simulator's `physical_limits`). The default of every limit, basin,
    /// table and exit code.
    Physical,
    /// No fall of the model as it is, whatever it asks of the machine: a
    /// pinned foot that may pull on the ground, joints without stops. A
    /// secondary, labelled column.
    PinnedFoot,
}

impl Criterion {
    /// The label of its columns and fields.
    pub fn label(&self) -> &'static str {
        match self {
            Self::Physical => "physical",
            Self::PinnedFoot => "pinned-foot",
        }
    }
}

/// What every run of an evaluation shares: the configuration, the gait
/// whose controllers are compared and, when given, a gait library (its
/// controllers then join every comparison) and the paper's literal method.
#[derive(Debug, Clone, Copy)]
pub struct Setup<'a> {
    /// The configuration (robot, bounds, cost, simulation, evaluation).
    pub cfg: &'a Config,
    /// The gait of the single-gait controllers and of the PD reference.
    pub gait: &'a GaitFile,
    /// The library of the library controllers.
    pub library: Option<&'a LibraryFile>,
    /// The paper's literal method: its configuration and its gait (the
    /// `paper-literal` row).
    pub literal: Option<(&'a Config, &'a GaitFile)>,
    /// The plant's actuator torque limit \[N m\] when not the
    /// configuration's `bounds.torque_limit` (infinity: none).
    pub torque_limit: Option<f64>,
}

impl<'a> Setup<'a> {
    /// A setup without a library.
    pub fn new(cfg: &'a Config, gait: &'a GaitFile) -> Self {
        Self { cfg, gait, library: None, literal: None, torque_limit: None }
    }

    /// The same setup with the library controllers of `library`.
    pub fn with_library(self, library: &'a LibraryFile) -> Self {
        Self { library: Some(library), ..self }
    }

    /// The same setup with the `paper-literal` row: the paper's method's
    /// configuration `cfg` and its gait `gait`.
    pub fn with_literal(self, cfg: &'a Config, gait: &'a GaitFile) -> Self {
        Self { literal: Some((cfg, gait)), ..self }
    }

    /// The same setup on a plant whose actuators have no torque limit.
    pub fn without_torque_limit(self) -> Self {
        Self { torque_limit: Some(f64::INFINITY), ..self }
    }

    /// The headline controller (`evaluation.controller`).
    pub fn default_controller(&self) -> Controller {
        self.cfg.evaluation.controller
    }

    /// The controllers compared: the headline one first, the rest of
    /// [`Controller::ALL`], `paper-literal` with the literal method, and the
    /// library controllers with a library.
    pub fn controllers(&self) -> Vec<Controller> {
        let d = self.default_controller();
        let mut v = vec![d];
        v.extend(Controller::ALL.into_iter().filter(|c| *c != d));
        if self.literal.is_some() && d != Controller::PaperLiteral {
            v.push(Controller::PaperLiteral);
        }
        if self.library.is_some() {
            v.extend(Controller::LIBRARY.into_iter().filter(|c| *c != d));
        }
        v
    }

    /// The policy of controller `c` for a run on a ground of `slope_deg`
    /// (only the terrain-aware library controllers use the slope).
    pub fn policy(&self, c: Controller, slope_deg: f64) -> crate::Result<Box<dyn BranchPolicy>> {
        policy_of(self, c, slope_deg)
    }

    /// The ground of a run on `slope_deg` degrees: the gait's own slope
    /// (flat ground for a flat gait) as the line through the stance ankle,
    /// where its orbit starts; any other slope as `evaluation.incline_ground`
    /// says (walked onto from flat ground by default).
    pub fn ground(&self, slope_deg: f64) -> Ground {
        let e = &self.cfg.evaluation;
        let slope = slope_deg.to_radians();
        match e.incline_ground {
            _ if slope_deg == self.gait.slope_degrees => Ground::Slope(slope),
            InclineGround::OntoSlope => Ground::OntoSlope { onset: e.incline_onset, slope },
            InclineGround::Sloped => Ground::Slope(slope),
        }
    }

    /// The robot every run simulates: the configuration's, on the ground of
    /// `slope_deg` ([`Setup::ground`]), with this setup's torque limit.
    pub fn plant(&self, slope_deg: f64) -> crate::Result<Biped> {
        let robot = pipeline::robot(self.cfg, self.gait.speed, 0.0)?.system;
        let robot = robot.with_ground(self.ground(slope_deg)).map_err(|e| crate::bad_input(e.to_string()))?;
        match self.torque_limit {
            Some(l) => robot.with_torque_limit(l).map_err(|e| crate::bad_input(e.to_string())),
            None => Ok(robot),
        }
    }

    /// The simulator's settings for a run judged by `criterion`; `record`
    /// keeps the time series.
    pub fn settings(&self, record: bool, criterion: Criterion) -> SimSettings {
        let physical_limits = match criterion {
            Criterion::Physical => self.cfg.simulation.physical_limits,
            Criterion::PinnedFoot => false,
        };
        SimSettings { record, physical_limits, ..self.cfg.simulation }
    }

    /// Simulates `c` from the gait's start for `duration` on `slope_deg` with
    /// `pushes` under the physical test (a broken limit ends the run);
    /// `record` keeps the time series.
    pub fn simulate(
        &self,
        c: Controller,
        slope_deg: f64,
        pushes: &[BipedPush],
        duration: f64,
        record: bool,
    ) -> crate::Result<BipedRun> {
        self.run(c, slope_deg, pushes, Until::time(duration), self.settings(record, Criterion::Physical))
    }

    /// The run of `c` from the gait's start to `until` on `slope_deg` with
    /// `pushes` and the simulator's `settings` ([`Setup::settings`]).
    pub fn run(
        &self,
        c: Controller,
        slope_deg: f64,
        pushes: &[BipedPush],
        until: Until,
        settings: SimSettings,
    ) -> crate::Result<BipedRun> {
        let plant = self.plant(slope_deg)?;
        let sim = Simulator::new(&plant, settings)?;
        let mut p = self.policy(c, slope_deg)?;
        Ok(sim.run_from(p.as_mut(), self.start(c), until, pushes))
    }

    /// Where every run of `c` starts: its gait's `x_0` at an impact.
    fn start(&self, c: Controller) -> sim::Start<NX> {
        let g = match (c, self.literal) {
            (Controller::PaperLiteral, Some((_, g))) => g,
            _ => self.gait,
        };
        sim::Start { state: SVector::from(g.ddp.states[0]), time_since_event: 0.0 }
    }

    /// The undisturbed walk of `c` on flat ground from the gait's start up
    /// to `time` (the simulator step boundary at or before it) with the
    /// simulator's `settings` ([`Setup::settings`]), from which runs with
    /// pushes that start at `time` or later branch ([`Walk`]).
    pub fn walk_to(&self, c: Controller, time: f64, settings: SimSettings) -> crate::Result<Walk<'_>> {
        let plant = self.plant(0.0)?;
        let mut policy = self.policy(c, 0.0)?;
        let reached = Simulator::new(&plant, settings)?.checkpoint(policy.as_mut(), self.start(c), time);
        Ok(Walk { setup: self, plant, settings, policy, reached })
    }

    /// Whether `c` survives `duration` on `slope_deg` with `pushes` by
    /// `criterion`, the run ending early once it repeats its step
    /// (`evaluation.periodic_tolerance`).
    pub fn survives(
        &self,
        c: Controller,
        slope_deg: f64,
        pushes: &[BipedPush],
        duration: f64,
        criterion: Criterion,
    ) -> crate::Result<bool> {
        let until = self.survival_until(duration);
        Ok(self.run(c, slope_deg, pushes, until, self.settings(false, criterion))?.outcome.survived())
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
    plant: Biped,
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
                Ok(Simulator::new(&self.plant, self.settings)?.resume(policy.as_mut(), c.clone(), until, pushes)?)
            }
            // it ended before any push could start
            sim::Reached::Ended(run) => Ok(run.clone()),
        }
    }

    /// Whether the run with `pushes` survives `duration` by the walk's
    /// criterion ([`Setup::survives`]).
    pub fn survives(&self, pushes: &[BipedPush], duration: f64) -> crate::Result<bool> {
        Ok(self.resume(pushes, self.setup.survival_until(duration))?.outcome.survived())
    }
}

impl Controller {
    /// The single-gait controllers, the default first.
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

    /// The four PD servos.
    pub const PD: [Controller; 4] = [Controller::Pd, Controller::PdFf, Controller::PdReset, Controller::PdResetFf];

    /// The controllers made of a gait library (they need `--library`).
    pub const LIBRARY: [Controller; 5] = [
        Controller::Library,
        Controller::LibraryEuclidean,
        Controller::LibraryTerrain,
        Controller::LibraryStep,
        Controller::LibraryLookahead,
    ];

    /// The default of `evaluation.controller`.
    pub const DEFAULT: Controller = Controller::PhaseInterpolated;

    /// The PD variant of the paper's table's PD column: the one closest to
    /// the paper's words, a stiff PD servo tracking the optimal trajectory
    /// (by the clock), without feedforward.
    pub const PAPER_PD: Controller = Controller::Pd;

    /// The controller of artifact name `name`, `Err` listing the names.
    pub fn named(name: &str) -> crate::Result<Self> {
        let all = || Self::ALL.into_iter().chain([Self::PaperLiteral]).chain(Self::LIBRARY);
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
            Self::PaperLiteral => "paper-literal",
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
        Controller::PaperLiteral => {
            let (lcfg, lgait) = s.literal.ok_or_else(|| {
                crate::bad_input("the paper-literal controller needs the literal method's gait (`--literal FILE`)")
            })?;
            let inner = lcfg.evaluation.controller;
            if inner == Controller::PaperLiteral {
                return Err(crate::bad_input(
                    "the literal method's `evaluation.controller` must name a controller of its own gait",
                ));
            }
            policy_of(&Setup { cfg: lcfg, gait: lgait, ..*s }, inner, slope_deg)?
        }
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
/// the robot model of that slope (`[library] lookahead_*` settings). The
/// predictions simulate the pinned-foot model and prefer the steps that keep
/// the physical limits (`library.lookahead_physical`,
/// [`crate::physical::PhysicalTest`]). On a ground that bends into the slope
/// the predictions still assume the slope everywhere: the controller is told
/// the slope, not where it begins.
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
    let test = crate::physical::PhysicalTest::new(&robot.system, names).filter(|_| l.lookahead_physical);
    let predictions = SimSettings { physical_limits: false, ..cfg.simulation };
    let la = controller::LookaheadLibrary::new(lc, robot.system, predictions)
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
    Ok(if let Some(test) = test {
        la.step_check(std::sync::Arc::new(move |run| test.first_violation(run).is_none()))
            .step_watch(std::sync::Arc::new(move |run| !test.failing_now(run)))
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
    /// Largest |qdot_i| [rad/s].
    pub peak_joint_speed: f64,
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
        peak_joint_speed: run.states.iter().map(|x| x.fixed_rows::<5>(5).amax()).fold(0.0, f64::max),
    }
}

/// The physical limit that ended a run, by how much, and when.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BrokenLimit {
    /// The limit broken at `time`, its quantity, value, bound and grace.
    #[serde(flatten)]
    pub violation: hybrid_core::LimitViolation,
    /// When the uninterrupted violation began \[s\].
    pub since: f64,
    /// When it had lasted longer than its grace, ending the run \[s\].
    pub time: f64,
}

impl BrokenLimit {
    /// The broken limit of a run that ended on one.
    pub fn of(run: &BipedRun) -> Option<Self> {
        match &run.outcome {
            sim::Outcome::Violated { time, since, violation } => {
                Some(Self { violation: *violation, since: *since, time: *time })
            }
            _ => None,
        }
    }
}

/// One simulated case, judged by the physical test and, in a second run
/// of the same case, by the pinned-foot model's.
#[derive(Debug, Clone, Serialize)]
pub struct CaseResult {
    /// The case name.
    pub case: String,
    /// The controller.
    pub controller: &'static str,
    /// The plant's actuator torque limit [N m] (`null`: none).
    pub torque_limit: Option<f64>,
    /// Integral of u^T u dt over the run, to its end [N^2 m^2 s].
    pub torque_cost: f64,
    /// Survived by the physical test: no fall and every physical limit kept
    /// for the whole run.
    pub survived: bool,
    /// Why the run ended early (a fall, or the physical limit it broke).
    pub fall_reason: Option<String>,
    /// When it ended early \[s\].
    pub fall_time: Option<f64>,
    /// The physical limit that ended it, if one did.
    pub broken_limit: Option<BrokenLimit>,
    /// The same case with the pinned-foot model (no physical limits): survived (no fall).
    pub survived_pinned_foot: bool,
    /// Why the pinned-foot run fell.
    pub pinned_foot_fall_reason: Option<String>,
    /// Impacts.
    pub impacts: usize,
    /// Inadmissible impacts (named contact violations).
    pub contact_violations: usize,
    /// Ground-contact feasibility along the pinned-foot run (the whole case).
    pub feasibility: Feasibility,
    /// Distance walked \[m\] (stance ankle).
    pub distance: f64,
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

/// A case's two runs, recorded: under the physical test and with the
/// pinned-foot model (the physical run itself when it survived: the limits
/// only end a run, so until then the two are the same).
fn case_runs(
    s: &Setup<'_>,
    c: Controller,
    slope_deg: f64,
    pushes: &[BipedPush],
    horizon: f64,
) -> crate::Result<(BipedRun, BipedRun)> {
    let until = Until::time(horizon);
    let physical = s.run(c, slope_deg, pushes, until, s.settings(true, Criterion::Physical))?;
    let pinned = if physical.outcome.survived() {
        physical.clone()
    } else {
        s.run(c, slope_deg, pushes, until, s.settings(true, Criterion::PinnedFoot))?
    };
    Ok((physical, pinned))
}

fn case_result(s: &Setup<'_>, case: &str, c: Controller, run: &BipedRun, pinned: &BipedRun) -> CaseResult {
    let ended = !run.outcome.survived();
    CaseResult {
        case: case.into(),
        controller: c.name(),
        torque_limit: Some(s.torque_limit.unwrap_or(s.cfg.bounds.torque_limit)).filter(|l| l.is_finite()),
        torque_cost: run.torque_cost,
        survived: run.outcome.survived(),
        fall_reason: run.outcome.reason(),
        fall_time: ended.then_some(run.final_time),
        broken_limit: BrokenLimit::of(run),
        survived_pinned_foot: pinned.outcome.survived(),
        pinned_foot_fall_reason: pinned.outcome.reason(),
        impacts: run.events.len(),
        contact_violations: run.contact_violations().len(),
        feasibility: feasibility(pinned, s.cfg),
        distance: run.events.last().map_or(0.0, |e| e.frame[0]),
        peak_commanded_torque: run.peak_commanded_control,
        peak_applied_torque: run.peak_control,
        saturation_fraction: if run.final_time > 0.0 { run.saturated_time / run.final_time } else { 0.0 },
    }
}

/// The runs of one set of limit sweeps (one push time and window, one
/// slope duration), by controller, sweep and signed magnitude, under both
/// criteria. A run that survives the physical test survives the pinned-foot
/// model (it is the same run to its end), and one that falls without the
/// physical limits fails the physical test too (it either breaks a limit
/// first or falls the same way), so such a run answers both and is
/// simulated once. Run the physical sweeps first: their survivors answer
/// the pinned-foot sweeps.
#[derive(Debug, Default)]
struct SweepRuns(std::sync::Mutex<SweepRunMap>);

/// [`SweepRuns`]' answers by (controller, slope sweep, magnitude's bits):
/// (physical, pinned-foot), each if known.
type SweepRunMap = std::collections::HashMap<(Controller, bool, u64), (Option<bool>, Option<bool>)>;

impl SweepRuns {
    /// Whether `c` survives the push (`slope`: the slope) of signed
    /// magnitude `m` by `criterion`: from an earlier run that answers it,
    /// else from `run` (a run that cannot be simulated fails).
    fn survives(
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
fn scan(max: f64, resolution: f64, ok: impl Fn(f64) -> bool + Sync) -> Limit {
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
fn push_resolution(cfg: &Config, criterion: Criterion) -> f64 {
    match criterion {
        Criterion::Physical => cfg.evaluation.sweep_push_resolution,
        Criterion::PinnedFoot => cfg.evaluation.sweep_push_resolution_pinned_foot,
    }
}

/// The step of the slope sweeps by `criterion` \[degrees\].
fn slope_resolution(cfg: &Config, criterion: Criterion) -> f64 {
    match criterion {
        Criterion::Physical => cfg.evaluation.sweep_slope_resolution,
        Criterion::PinnedFoot => cfg.evaluation.sweep_slope_resolution_pinned_foot,
    }
}

/// Each controller's limits in one sweep's two directions.
type LimitsOf = Vec<(Controller, Limit, Limit)>;

fn push_limits(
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

fn slope_limits(s: &Setup<'_>, list: &[Controller], duration: f64, criterion: Criterion, runs: &SweepRuns) -> LimitsOf {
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
fn all_limits(s: &Setup<'_>, list: &[Controller], at: f64, window: f64, slope_horizon: f64) -> [LimitsOf; 4] {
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

/// How a case ended, in words: survived, or where and why it stopped.
fn verdict(r: &CaseResult) -> String {
    match (&r.fall_reason, r.fall_time) {
        (None, _) => "survived".into(),
        (Some(why), t) => {
            let what = if r.broken_limit.is_some() { "broke a limit" } else { "fell" };
            format!("{what} at {:.3} s: {why}", t.unwrap_or(0.0))
        }
    }
}

fn print_case(r: &CaseResult, rep: &dyn Reporter) {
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

fn variants_note(cases: &[CaseResult]) -> String {
    cases[1..3]
        .iter()
        .map(|c| format!("{} {}", c.controller, if c.survived { "survived" } else { "did not survive either" }))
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
    sweep: Option<serde_json::Value>,
    max_push: Option<serde_json::Value>,
    max_push_pinned_foot: Option<serde_json::Value>,
    paper: serde_json::Value,
}

/// `{controller: {a: limit, b: limit, a_capped, b_capped}}` (capped: the
/// search's largest magnitude survived).
fn limits_json(lim: &LimitsOf, a: &str, b: &str) -> serde_json::Value {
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
fn limit_cell(l: &Limit, width: usize) -> String {
    let v = format!("{:>width$.1}", l.value);
    if l.capped { format!("{v} (cap)") } else { format!("{v}      ") }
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
    /// With `run`, the limits of every controller under the physical test
    /// and with the pinned-foot model (`limits(criterion, runs)`, the
    /// physical ones first, sharing their runs), reported and returned as
    /// JSON; without, none.
    fn sweep(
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
    fn emit(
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
fn sweep_json(cfg: &Config) -> serde_json::Value {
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

/// The incline runs' ground, in words.
fn ground_form(cfg: &Config) -> String {
    match cfg.evaluation.incline_ground {
        InclineGround::OntoSlope => {
            format!(
                "flat ground bending into the slope {} m ahead of the starting stance ankle",
                cfg.evaluation.incline_onset
            )
        }
        InclineGround::Sloped => "the ground sloped from t = 0 through the starting stance ankle".into(),
    }
}

/// Writes the animation of `runs` (one lane per controller) to `path`, on `plant`'s ground.
pub fn animate_runs(
    plant: &Biped,
    runs: &[(Controller, BipedRun)],
    title: &str,
    push: Option<animation::PushMark>,
    path: &Path,
) -> crate::Result<()> {
    let lanes: Vec<animation::Lane<'_>> = runs
        .iter()
        .map(|(c, r)| animation::Lane {
            label: c.name().to_string(),
            robot: plant,
            times: &r.times,
            states: &r.states,
            stance: &r.frames,
            outcome: r.outcome.reason().map(|why| format!("ended at {:.2} s: {why}", r.final_time)),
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

/// The runs of a scenario: every controller simulated in parallel under
/// the physical test (and again with the pinned-foot model), each reported
/// as a case, its physical run written as a CSV time series and animated.
fn scenario_runs(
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
fn conclude<A: Serialize>(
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

/// The paper's three cases (normal walking, a push of `evaluation.table_push`
/// at `at`, the incline `evaluation.table_incline`) over `horizon` for every
/// controller of `list`, in parallel, each under the physical test and with
/// the pinned-foot model.
fn paper_cases(s: &Setup<'_>, list: &[Controller], horizon: f64, at: f64) -> crate::Result<Vec<CaseResult>> {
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
    let gaits = crate::library::gaits_on(lib, Some(slope_deg));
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
    let mut p = SelectionLog { inner: crate::library::controller(lib, s.cfg, true, None)?, log: Vec::new() };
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
