//! The closed loop of the experiments, below every experiment: what the
//! runs of an evaluation share ([`Setup`]: the configuration, the gait, a
//! library, the paper's literal method), the plant of a run (its ground, its
//! torque limit), the controllers built from the gaits' local models, the
//! survival criteria ([`Criterion`]: the physical test, the pinned-foot
//! model), the walk that runs with later pushes branch from ([`Walk`]), and
//! one case's result ([`CaseResult`]).

use biped5::{NU, NX};

use biped5::{Biped, Ground};
use controller::{
    LibraryController, LocalModelController, Metric, PdServo, ReferenceTiming, SampleHold, Selection, StartValue,
};
use nalgebra::{SMatrix, SVector};
use serde::Serialize;
use sim::{Policy, SimSettings, Simulator, Until};

use crate::artifact::{GaitFile, LibraryFile};
use crate::bad_input;
use crate::config::{Config, InclineGround, ModelSelection};
pub use crate::controllers::Controller;
use crate::pipeline::{self, BipedPush, BipedRun};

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

pub(crate) fn policy_of(s: &Setup<'_>, c: Controller, slope_deg: f64) -> crate::Result<Box<dyn BranchPolicy>> {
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
            let lc = crate::closed_loop::library_controller(lib, cfg, c != Controller::LibraryEuclidean, terrain)?;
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
    lib: &crate::artifact::LibraryFile,
    g: &GaitFile,
    cfg: &Config,
    slope_deg: f64,
) -> crate::Result<controller::LookaheadLibrary<Biped, 10, 5>> {
    let l = &cfg.library;
    let lc = crate::closed_loop::library_controller(lib, cfg, true, Some(slope_deg))?;
    let robot = pipeline::robot(cfg, g.speed, slope_deg)?;
    let names = hybrid_core::SimulationModel::output_names(&robot.system);
    let test = crate::physical::PhysicalTest::new(&robot.system, names).filter(|_| l.lookahead_physical);
    let predictions = SimSettings { physical_limits: false, ..cfg.simulation };
    let la = controller::LookaheadLibrary::new(lc, robot.system, predictions)
        .and_then(|c| c.switch_margin(l.lookahead_margin))
        .and_then(|c| c.redecide((l.lookahead_redecide > 0.0).then_some(l.lookahead_redecide)))
        .and_then(|c| {
            if l.lookahead_home > 0.0 {
                let gaits = crate::closed_loop::gaits_on(lib, Some(slope_deg));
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
pub(crate) fn case_runs(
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

pub(crate) fn case_result(s: &Setup<'_>, case: &str, c: Controller, run: &BipedRun, pinned: &BipedRun) -> CaseResult {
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

/// The incline runs' ground, in words.
pub(crate) fn ground_form(cfg: &Config) -> String {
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

/// The library controller over every gait (see [`LibraryController`]):
/// `scaled` selects with each state component divided by its bound width,
/// otherwise by the paper's Euclidean distance. With `terrain = Some(slope)`
/// only the gaits of the grid slope nearest `slope` are used (the state of
/// the model does not contain the slope, so gaits of different slopes are
/// told apart only by their velocities; a robot that knows its ground can
/// restrict the choice).
pub fn library_controller(
    lib: &LibraryFile,
    cfg: &Config,
    scaled: bool,
    terrain: Option<f64>,
) -> crate::Result<LibraryController<NX, NU>> {
    let chosen = gaits_on(lib, terrain);
    let gaits = chosen.iter().map(|g| (g.ddp.dt, pipeline::controller_models(g))).collect();
    let metric = if scaled { Metric::Weighted(crate::closed_loop::scaled_weights(cfg)) } else { Metric::Euclidean };
    let choice = cfg.library.gait_choice;
    let values = chosen.iter().map(|g| start_value(g)).collect::<crate::Result<Vec<_>>>()?;
    Ok(LibraryController::new(gaits, metric, Selection::Nearest)?.gait_choice(choice, values)?)
}

/// The gaits of the grid slope nearest to `terrain` (all gaits for `None`),
/// in the library's order: the gaits of [`library_controller`].
pub fn gaits_on(lib: &LibraryFile, terrain: Option<f64>) -> Vec<&GaitFile> {
    let nearest_slope = terrain.map(|s| {
        lib.gaits
            .iter()
            .map(|g| g.slope_degrees)
            .fold(f64::NAN, |best, v| if best.is_nan() || (v - s).abs() < (best - s).abs() { v } else { best })
    });
    lib.gaits.iter().filter(|g| nearest_slope.is_none_or(|s| g.slope_degrees == s)).collect()
}

/// DDP's value model at the gait's orbit start (its `ddp.value`, `value_gradients[0]`, `value_hessians[0]`).
pub(crate) fn start_value(g: &GaitFile) -> crate::Result<StartValue<10>> {
    let (Some(value), Some(gradient), Some(hessian)) =
        (g.ddp.value, g.ddp.value_gradients.first(), g.ddp.value_hessians.first())
    else {
        return Err(bad_input(format!(
            "the library gait ({} m/s, {} deg) has no DDP value model; rebuild the library",
            g.speed, g.slope_degrees
        )));
    };
    Ok(StartValue { value, gradient: SVector::from(*gradient), hessian: SMatrix::from_fn(|i, j| hessian[i][j]) })
}
