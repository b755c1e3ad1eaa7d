//! The single configuration file of every experiment (TOML), with the
//! defaults of docs/model.md for everything absent. Unknown keys, wrong types and
//! out-of-range values are refused with a message naming the key.

use biped5::{BipedParams, CostWeights, GaitBounds, MechanicalLimits};
use collocation::SqpSettings;
pub use controller::GaitChoice;
use ddp::DdpSettings;
use serde::{Deserialize, Serialize};
use sim::SimSettings;

use crate::bad_input;

/// Settings of the periodic trajectory optimisation (docs/model.md section 7).
#[derive(schemars::JsonSchema, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CollocationConfig {
    /// Intervals of the step, default 20.
    pub intervals: usize,
    /// RK4 substeps per interval, default 4.
    pub substeps: usize,
    /// Typical joint angle \[rad\] (variable scaling), default 0.5.
    pub angle_scale: f64,
    /// Typical joint velocity [rad/s], default 2.
    pub velocity_scale: f64,
    /// Typical torque [N m], default 30.
    pub torque_scale: f64,
    /// Evaluate the intervals in parallel, default false (the problem is small).
    pub parallel: bool,
    /// Solve from several structured starts in parallel and keep the best
    /// converged optimum (`cargo xtask optimize`, and every library point,
    /// where the neighbour's gait joins them), default true; false: the
    /// inverse-dynamics guess alone (or the neighbour's gait alone), which
    /// at 0.5 m/s converges in 14 iterations to the same optimum J =
    /// 7.178630 that all four starts reach; at 0.4 m/s the multi-start finds
    /// two (J = 5.979269 and 6.000545), and
    /// in the library keeps the better where the neighbour's gait alone
    /// reaches the worse (17 of the 35 gaits of the default grid, up to
    /// 26% lower J).
    pub multi_start: bool,
    /// Speed offsets [m/s] of the continuation starts of the multi-start:
    /// the gait at `v + dv` from its default guess, then at `v` from that.
    /// Default empty: at 0.5 m/s the continuation from 0.6 m/s reaches the
    /// same optimum as the raised-swing-foot start in twice the time.
    pub continuation_starts: Vec<f64>,
    /// The SQP solver.
    pub solver: SqpSettings,
}

impl Default for CollocationConfig {
    fn default() -> Self {
        Self {
            intervals: 20,
            substeps: 4,
            angle_scale: 0.5,
            velocity_scale: 2.0,
            torque_scale: 30.0,
            parallel: false,
            multi_start: true,
            continuation_starts: Vec::new(),
            solver: SqpSettings::default(),
        }
    }
}

/// Settings of the DDP refinement (docs/model.md section 8).
#[derive(schemars::JsonSchema, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DdpConfig {
    /// Grid points of the period, default 100 (a multiple of the collocation intervals).
    pub grid: usize,
    /// The DDP solver.
    pub solver: DdpSettings,
}

impl Default for DdpConfig {
    fn default() -> Self {
        Self { grid: 100, solver: DdpSettings::default() }
    }
}

/// The model selection of the `paper-euclidean` controller.
#[derive(schemars::JsonSchema, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelSelection {
    /// The nearest model (eq. 30, the paper's).
    Nearest,
    /// The nearest among the models within `phase_window_steps` grid steps
    /// of the time since the impact.
    PhaseWindow,
    /// The inverse-distance blend of the `blend_k` nearest models.
    Blend,
}

/// The ground of the incline runs (docs/model.md section 11).
#[derive(schemars::JsonSchema, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InclineGround {
    /// Flat ground that bends into the slope `evaluation.incline_onset`
    /// ahead of the starting stance ankle: the robot walks onto the slope.
    OntoSlope,
    /// The ground sloped from t = 0, through the starting stance ankle (the
    /// flat gait's trailing foot then starts inside a downslope).
    Sloped,
}

/// How the library's gaits are warm-started.
#[derive(schemars::JsonSchema, Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Continuation {
    /// Rings outward from the desired speed on flat ground, each point from
    /// its nearest solved neighbour (with `collocation.multi_start`, that
    /// gait and the structured starts, the best kept).
    Always,
    /// Every point from the default guess, all at once, then from its
    /// nearest solved neighbour where that fails: faster, but it keeps other
    /// local optima (RESULTS.md).
    Fallback,
}

/// Settings of the experiments (docs/model.md section 11).
#[derive(schemars::JsonSchema, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvaluationConfig {
    /// Push impulse [N s], default 30.
    pub push_impulse: f64,
    /// Push start \[s\], default 3.0.
    pub push_at: f64,
    /// Push duration \[s\], default 0.01.
    pub push_duration: f64,
    /// Run length after the push starts \[s\] (survival window), default 10.
    pub survival_window: f64,
    /// Incline \[degrees\], default 10.
    pub incline_degrees: f64,
    /// The ground of every incline run (Fig. 4, the slope sweeps, the
    /// table's incline). Default `onto_slope`.
    pub incline_ground: InclineGround,
    /// Where the ground bends into the slope \[m\] ahead of the starting
    /// stance ankle, for `onto_slope`: default 0.5, so the first step lands
    /// on flat ground (about 0.30 m ahead) and the second beyond the bend.
    pub incline_onset: f64,
    /// Length of incline runs \[s\], default 10.
    pub incline_duration: f64,
    /// Horizon of the torque cost (integral of u^T u) \[s\], default 6.
    pub torque_cost_horizon: f64,
    /// Push of the PD table [N s], default 5.
    pub table_push: f64,
    /// Incline of the PD table \[degrees\], default 3.
    pub table_incline: f64,
    /// PD proportional gain, default 1000.
    pub pd_kp: f64,
    /// PD derivative gain, default 10.
    pub pd_kd: f64,
    /// Largest push a sweep tries [N s], default 120.
    pub sweep_push_max: f64,
    /// Steepest slope a sweep tries \[degrees\], default 45.
    pub sweep_slope_max: f64,
    /// Step of the push sweeps [N s]: every multiple of it is tried from
    /// the smallest up, and a limit is the last one below the first failure.
    /// Default 0.5.
    pub sweep_push_resolution: f64,
    /// Step of the slope sweeps \[degrees\], as the pushes'. Default 0.5.
    pub sweep_slope_resolution: f64,
    /// Step of the push sweeps of the pinned-foot model [N s], the
    /// secondary column (its survivors run the whole window, the physical
    /// test's end at their first broken limit). Default 2.
    pub sweep_push_resolution_pinned_foot: f64,
    /// Step of the slope sweeps of the pinned-foot model \[degrees\]. Default 2.
    pub sweep_slope_resolution_pinned_foot: f64,
    /// Sample the nearest-model controllers of eq. (30) (`paper-euclidean`,
    /// `proposed-scaled`, `proposed-phase`) at the DDP grid step from each
    /// impact (held in between), the
    /// rate its local models were computed for; false evaluates it at every
    /// simulator step. Default true. The default controller,
    /// `phase-interpolated`, is a function of the state alone and always
    /// runs at every simulator step. Evaluated at every step, the nearest
    /// model switches within a grid step and injects `K (x - x_bar)` for a
    /// whole step's motion along the orbit (RESULTS.md, "Why the paper's
    /// Euclidean rule fails").
    pub sample_at_ddp_grid: bool,
    /// Model selection of the `paper-euclidean` controller. Default `nearest`.
    pub selection: ModelSelection,
    /// Half width of the phase window in DDP grid steps, default 2.5.
    pub phase_window_steps: f64,
    /// Models blended by "blend", default 3.
    pub blend_k: usize,
    /// Weights of the state components in the model-selection distance
    /// (10 positive numbers); empty (the default) is the paper's Euclidean distance.
    pub metric_weights: Vec<f64>,
    /// The controller whose results are the headline of every experiment
    /// (the first row, the goals, the exit code). Default
    /// `phase-interpolated`.
    pub controller: crate::controllers::Controller,
    /// The survival tests (the sweeps, the basin maps) end a
    /// run once it repeats its step: three successive post-impact states
    /// agree to this tolerance (max norm) and the two steps' durations to
    /// this many seconds, after the push. Such a run survives, as its
    /// periodic rest would. 0 simulates every run to its end. Default 1e-4.
    pub periodic_tolerance: f64,
}

impl Default for EvaluationConfig {
    fn default() -> Self {
        Self {
            push_impulse: 30.0,
            push_at: 3.0,
            push_duration: 0.01,
            survival_window: 10.0,
            incline_degrees: 10.0,
            incline_ground: InclineGround::OntoSlope,
            incline_onset: 0.5,
            incline_duration: 10.0,
            torque_cost_horizon: 6.0,
            table_push: 5.0,
            table_incline: 3.0,
            pd_kp: 1000.0,
            pd_kd: 10.0,
            sweep_push_max: 120.0,
            sweep_slope_max: 45.0,
            sweep_push_resolution: 0.5,
            sweep_slope_resolution: 0.5,
            sweep_push_resolution_pinned_foot: 2.0,
            sweep_slope_resolution_pinned_foot: 2.0,
            sample_at_ddp_grid: true,
            selection: ModelSelection::Nearest,
            phase_window_steps: 2.5,
            blend_k: 3,
            metric_weights: Vec::new(),
            controller: crate::controllers::Controller::PhaseInterpolated,
            periodic_tolerance: 1e-4,
        }
    }
}

/// Settings of the trajectory library.
#[derive(schemars::JsonSchema, Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LibraryConfig {
    /// Walking speeds [m/s], default 0.3 to 0.9 in 7 steps.
    pub speeds: Vec<f64>,
    /// Ground slopes \[degrees\], default -10 to 30 in 5 steps.
    pub slopes: Vec<f64>,
    /// Spacing [m/s] of the gaits interpolated between neighbouring
    /// flat-ground library gaits for the speed-change run
    /// (`controller::interpolate_gait`); 0 uses the library gaits only.
    /// Default 0.01.
    pub interpolation_step: f64,
    /// Largest change of the gait's mean speed from one step to the next in
    /// the speed-change run [m/s per step]. Default 0.04.
    pub speed_change_rate: f64,
    /// The speed-change run tries the gaits in order of speed (within the
    /// rate) and walks the first whose step, predicted on the model, keeps
    /// a feasible contact and ends within this distance (scaled metric) of
    /// a gait's orbit start; 0: no prediction, the nearest speed. Default
    /// 0.1: on the default library the run then completes (it falls without,
    /// RESULTS.md); on one gait family nothing is vetoed.
    pub speed_veto: f64,
    /// Hysteresis of the per-step gait choice (`library-step`): keep the
    /// last step's gait unless another gait's orbit start is nearer by more
    /// than this factor (1: always the nearest). Default 3: with 1 the
    /// controller switches speed gaits after pushes (RESULTS.md, "Beyond the
    /// paper").
    pub switch_margin: f64,
    /// How `library-step` chooses the gait of each step (in the scaled
    /// metric for `nearest_start`). Default `nearest_start`.
    pub gait_choice: GaitChoice,
    /// Hysteresis of `library-lookahead`: keep the last step's gait unless
    /// another's predicted score is lower by more than this factor squared.
    /// Default 1 (none).
    pub lookahead_margin: f64,
    /// `library-lookahead` prefers predicted steps that keep the robot
    /// within its physical limits (`physical::PhysicalTest` on the
    /// predicted step of the pinned-foot model: the stance contact and the
    /// joints, `[limits]`); among those that do not, the best-scored step
    /// that does not fall. Default true.
    pub lookahead_physical: bool,
    /// `library-lookahead` decides again within a step when the state has
    /// left the chosen gait's prediction by more than this (scaled metric);
    /// 0: only at impacts. Default 0.05, below the 0.065 between
    /// neighbouring flat gaits' orbit starts (RESULTS.md has the sweep 0 to
    /// 0.2).
    pub lookahead_redecide: f64,
    /// `library-lookahead` walks the gait nearest to the single gait's speed
    /// whose predicted step ends within this distance (scaled) of an orbit
    /// start, so that it returns to the nominal speed after a push; 0: the
    /// best-scored gait always. Default 0.
    pub lookahead_home: f64,
    /// `library-lookahead` simulates each gait's prediction at this many
    /// steps per sample of that gait's grid (its models' interval, a period
    /// / `ddp.grid`: 6.3 ms at 0.5 m/s; stage one's own RK4 steps are 7.9
    /// ms); 0: at the plant's `simulation.dt`. Default 0. With 1
    /// (`configs/lookahead-grid.toml`) a decision is about five times
    /// cheaper and the predicted scores agree with the 1 ms ones to about
    /// 1e-4 of themselves, but the lookahead's decisions and results change
    /// (BENCHMARKS.md, "The lookahead's prediction step").
    pub lookahead_steps_per_sample: usize,
    /// How gaits are warm-started. Default `always`.
    pub continuation: Continuation,
}

impl Default for LibraryConfig {
    fn default() -> Self {
        Self {
            speeds: vec![0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9],
            slopes: vec![-10.0, 0.0, 10.0, 20.0, 30.0],
            interpolation_step: 0.01,
            speed_change_rate: 0.04,
            speed_veto: 0.1,
            switch_margin: 3.0,
            gait_choice: GaitChoice::NearestStart,
            lookahead_margin: 1.0,
            lookahead_physical: true,
            lookahead_redecide: 0.05,
            lookahead_home: 0.0,
            lookahead_steps_per_sample: 0,
            continuation: Continuation::Always,
        }
    }
}

/// Every experiment parameter.
#[derive(schemars::JsonSchema, Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The robot (Table 1).
    pub robot: BipedParams,
    /// The robot's mechanical limits and how long a contact or speed
    /// violation may last (docs/model.md section 10).
    pub limits: MechanicalLimits,
    /// The cost weights, discount and desired speed (Table 2).
    pub cost: CostWeights,
    /// Joint, velocity, torque, period and contact bounds (docs/model.md section 7).
    pub bounds: GaitBounds,
    /// The periodic trajectory optimisation.
    pub collocation: CollocationConfig,
    /// The DDP refinement.
    pub ddp: DdpConfig,
    /// The simulator.
    pub simulation: SimSettings,
    /// The experiments.
    pub evaluation: EvaluationConfig,
    /// The trajectory library.
    pub library: LibraryConfig,
}

fn range(key: &str, v: f64, ok: bool, allowed: &str) -> crate::Result<()> {
    if v.is_finite() && ok {
        Ok(())
    } else {
        Err(bad_input(format!("config key `{key}` = {v} is out of range: {allowed}")))
    }
}

impl Config {
    /// The paper's method taken literally where this configuration departs
    /// from it (`configs/paper-literal.toml` is this applied to the
    /// defaults): the centre of pressure and the friction cone kept by the
    /// cost's penalties on the ankle torque and the horizontal ground force,
    /// not by hard constraints (section 3.3); proximal terms on the
    /// deviation from the start in the DDP's iterations (section 2.3:
    /// states 1e-3, controls 1e-6); eqs. (25)-(26)'s `H_x` for the local
    /// models instead of the saltation matrix; eq. (30)'s nearest Euclidean
    /// model, sampled on the DDP grid, as the controller.
    pub fn paper_literal(&self) -> Self {
        let mut c = self.clone();
        c.bounds.cop_and_friction = biped5::CopAndFriction::Penalised;
        c.ddp.solver.penalties.deviation_state = 1e-3;
        c.ddp.solver.penalties.deviation_control = 1e-6;
        c.ddp.solver.impact_jacobian = ddp::ImpactJacobian::Reset;
        c.evaluation.controller = crate::controllers::Controller::Proposed;
        c.evaluation.selection = ModelSelection::Nearest;
        c.evaluation.metric_weights = Vec::new();
        c.evaluation.sample_at_ddp_grid = true;
        c
    }

    /// Whether this configuration is already the paper's method taken literally.
    pub fn is_paper_literal(&self) -> bool {
        *self == self.paper_literal()
    }

    /// Parses a TOML text, naming any unknown key or wrong type.
    pub fn from_toml(text: &str) -> crate::Result<Self> {
        let cfg: Config = serde_path_to_error::deserialize(toml::Deserializer::new(text)).map_err(|e| {
            let path = e.path().to_string();
            match path.as_str() {
                "" | "." => bad_input(format!("bad configuration: {}", e.into_inner())),
                _ => bad_input(format!("bad configuration, key `{path}`: {}", e.into_inner())),
            }
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as TOML.
    pub fn to_toml(&self) -> String {
        // every field is a plain value: serialisation cannot fail
        toml::to_string(self).expect("the configuration serialises to TOML")
    }

    /// Checks every range, naming the key.
    pub fn validate(&self) -> crate::Result<()> {
        let pre = |sec: &str, e: &dyn std::fmt::Display| bad_input(format!("config section `{sec}`: {e}"));
        self.robot.validate().map_err(|e| pre("robot", &e))?;
        self.limits.validate().map_err(|e| pre("limits", &e))?;
        self.cost.validate().map_err(|e| pre("cost", &e))?;
        self.bounds.validate().map_err(|e| pre("bounds", &e))?;
        let c = &self.collocation;
        if c.intervals < 2 {
            return Err(bad_input(format!("config key `collocation.intervals` = {} must be >= 2", c.intervals)));
        }
        if c.substeps < 1 {
            return Err(bad_input("config key `collocation.substeps` must be >= 1".to_string()));
        }
        range("collocation.angle_scale", c.angle_scale, c.angle_scale > 0.0, "> 0")?;
        range("collocation.velocity_scale", c.velocity_scale, c.velocity_scale > 0.0, "> 0")?;
        range("collocation.torque_scale", c.torque_scale, c.torque_scale > 0.0, "> 0")?;
        c.solver.validate().map_err(|e| pre("collocation.solver", &e))?;
        for dv in &c.continuation_starts {
            range(
                "collocation.continuation_starts",
                *dv,
                dv.abs() > 0.0 && dv.abs() < 1.0,
                "each in (-1, 1) m/s, not 0",
            )?;
        }
        if self.ddp.grid < c.intervals || !self.ddp.grid.is_multiple_of(c.intervals) {
            return Err(bad_input(format!(
                "config key `ddp.grid` = {} must be a multiple of `collocation.intervals` = {}",
                self.ddp.grid, c.intervals
            )));
        }
        self.ddp.solver.validate().map_err(|e| pre("ddp.solver", &e))?;
        self.simulation.validate().map_err(|e| pre("simulation", &e))?;
        let e = &self.evaluation;
        range("evaluation.push_impulse", e.push_impulse, e.push_impulse.abs() < 1e4, "|impulse| < 1e4 N s")?;
        range("evaluation.push_at", e.push_at, e.push_at >= 0.0, ">= 0 s")?;
        range("evaluation.push_duration", e.push_duration, e.push_duration > 0.0, "> 0 s")?;
        range("evaluation.survival_window", e.survival_window, e.survival_window > 0.0, "> 0 s")?;
        range("evaluation.incline_degrees", e.incline_degrees, e.incline_degrees.abs() < 60.0, "(-60, 60) degrees")?;
        range("evaluation.incline_duration", e.incline_duration, e.incline_duration > 0.0, "> 0 s")?;
        range("evaluation.torque_cost_horizon", e.torque_cost_horizon, e.torque_cost_horizon > 0.0, "> 0 s")?;
        range("evaluation.table_push", e.table_push, e.table_push.abs() < 1e4, "|impulse| < 1e4 N s")?;
        range("evaluation.table_incline", e.table_incline, e.table_incline.abs() < 60.0, "(-60, 60) degrees")?;
        range("evaluation.pd_kp", e.pd_kp, e.pd_kp >= 0.0, ">= 0")?;
        range("evaluation.pd_kd", e.pd_kd, e.pd_kd >= 0.0, ">= 0")?;
        range("evaluation.sweep_push_max", e.sweep_push_max, e.sweep_push_max > 0.0, "> 0 N s")?;
        range(
            "evaluation.sweep_slope_max",
            e.sweep_slope_max,
            e.sweep_slope_max > 0.0 && e.sweep_slope_max < 60.0,
            "(0, 60) degrees",
        )?;
        range("evaluation.sweep_push_resolution", e.sweep_push_resolution, e.sweep_push_resolution > 0.0, "> 0 N s")?;
        range(
            "evaluation.sweep_push_resolution_pinned_foot",
            e.sweep_push_resolution_pinned_foot,
            e.sweep_push_resolution_pinned_foot > 0.0,
            "> 0 N s",
        )?;
        range(
            "evaluation.sweep_slope_resolution_pinned_foot",
            e.sweep_slope_resolution_pinned_foot,
            e.sweep_slope_resolution_pinned_foot > 0.0,
            "> 0 degrees",
        )?;
        range(
            "evaluation.sweep_slope_resolution",
            e.sweep_slope_resolution,
            e.sweep_slope_resolution > 0.0,
            "> 0 degrees",
        )?;
        range("evaluation.phase_window_steps", e.phase_window_steps, e.phase_window_steps > 0.0, "> 0 grid steps")?;
        if !e.metric_weights.is_empty()
            && (e.metric_weights.len() != 10 || e.metric_weights.iter().any(|w| !(w.is_finite() && *w > 0.0)))
        {
            return Err(bad_input(format!(
                "config key `evaluation.metric_weights` must be empty or 10 positive numbers, got {:?}",
                e.metric_weights
            )));
        }
        range(
            "evaluation.incline_onset",
            e.incline_onset,
            e.incline_onset.abs() < 1e3,
            "a position in (-1000, 1000) m",
        )?;
        range("evaluation.periodic_tolerance", e.periodic_tolerance, e.periodic_tolerance >= 0.0, ">= 0 (0: off)")?;
        if e.blend_k == 0 {
            return Err(bad_input("config key `evaluation.blend_k` must be >= 1".to_string()));
        }
        let l = &self.library;
        if l.speeds.is_empty() || l.slopes.is_empty() {
            return Err(bad_input("config keys `library.speeds` and `library.slopes` must not be empty".to_string()));
        }
        for v in &l.speeds {
            range("library.speeds", *v, *v > 0.05 && *v < 3.0, "each in (0.05, 3) m/s")?;
        }
        for v in &l.slopes {
            range("library.slopes", *v, v.abs() < 45.0, "each in (-45, 45) degrees")?;
        }
        range("library.speed_veto", l.speed_veto, l.speed_veto >= 0.0, ">= 0 (0: off)")?;
        range("library.speed_change_rate", l.speed_change_rate, l.speed_change_rate > 0.0, "> 0 m/s per step")?;
        range("library.switch_margin", l.switch_margin, l.switch_margin >= 1.0, ">= 1")?;
        range("library.lookahead_home", l.lookahead_home, l.lookahead_home >= 0.0, ">= 0 (0: off)")?;
        range("library.lookahead_redecide", l.lookahead_redecide, l.lookahead_redecide >= 0.0, ">= 0 (0: off)")?;
        range("library.lookahead_margin", l.lookahead_margin, l.lookahead_margin >= 1.0, ">= 1")?;
        range(
            "library.interpolation_step",
            l.interpolation_step,
            (0.0..=1.0).contains(&l.interpolation_step),
            "in [0, 1] m/s (0: no interpolation)",
        )?;
        Ok(())
    }

    /// The default configuration as TOML with the documentation of every
    /// section and key above it: the doc comments of the configuration
    /// types, through their JSON schema (one source of truth).
    pub fn default_commented() -> String {
        let docs = field_docs();
        let text = Config::default().to_toml();
        let mut out = String::from(
            "# Configuration of every experiment (defaults of docs/model.md). Pass with --config FILE.\n\
             # Every key is optional; absent keys take the value shown here.\n\n",
        );
        let mut section = String::new();
        for line in text.lines() {
            let t = line.trim();
            if t.starts_with('[') {
                section = t.trim_matches(|c| c == '[' || c == ']').to_string();
                comment(&mut out, docs.get(&section));
                out.push_str(line);
                out.push('\n');
                continue;
            }
            if let Some((key, _)) = t.split_once(" = ") {
                let full = if section.is_empty() { key.to_string() } else { format!("{section}.{key}") };
                comment(&mut out, docs.get(&full));
            }
            out.push_str(line);
            out.push('\n');
        }
        out
    }
}

/// `doc` as comment lines.
fn comment(out: &mut String, doc: Option<&String>) {
    for line in doc.into_iter().flat_map(|d| d.lines()) {
        let line = line.trim_end();
        out.push_str(if line.is_empty() { "#\n" } else { "# " });
        if !line.is_empty() {
            out.push_str(line);
            out.push('\n');
        }
    }
}

/// The documentation of every key of [`Config`] by its dotted path
/// (`collocation.solver.max_iterations`), from the JSON schema of the
/// configuration types; a key whose value is an enum also lists the
/// allowed values with their own documentation.
pub fn field_docs() -> std::collections::BTreeMap<String, String> {
    // the serialising contract: the types as written, not the raw forms they deserialise from
    let generator = schemars::generate::SchemaSettings::default().for_serialize().into_generator();
    let schema = serde_json::to_value(generator.into_root_schema_for::<Config>()).unwrap_or_default();
    let mut docs = std::collections::BTreeMap::new();
    walk(&schema, &schema, "", &mut docs);
    docs
}

fn resolve<'a>(root: &'a serde_json::Value, node: &'a serde_json::Value) -> &'a serde_json::Value {
    // a plain reference, or the referenced branch of an `Option` (`anyOf`) or of a documented field (`allOf`)
    let branches = ["allOf", "anyOf"].into_iter().filter_map(|k| node.get(k).and_then(|a| a.as_array())).flatten();
    let target = node.get("$ref").or_else(|| branches.filter_map(|b| b.get("$ref")).next());
    match target.and_then(|r| r.as_str()).and_then(|r| r.strip_prefix("#/$defs/")) {
        Some(name) => root.get("$defs").and_then(|d| d.get(name)).unwrap_or(node),
        None => node,
    }
}

fn walk(
    root: &serde_json::Value,
    node: &serde_json::Value,
    prefix: &str,
    docs: &mut std::collections::BTreeMap<String, String>,
) {
    let Some(props) = resolve(root, node).get("properties").and_then(|p| p.as_object()) else { return };
    for (key, field) in props {
        let path = if prefix.is_empty() { key.clone() } else { format!("{prefix}.{key}") };
        let target = resolve(root, field);
        let mut doc = field
            .get("description")
            .or_else(|| target.get("description"))
            .and_then(|d| d.as_str())
            .unwrap_or_default()
            .to_string();
        if let Some(variants) = target.get("oneOf").and_then(|v| v.as_array()) {
            for v in variants {
                let name = v.get("const").or_else(|| v.get("enum").and_then(|e| e.get(0)));
                if let Some(name) = name.and_then(|n| n.as_str()) {
                    let what = v.get("description").and_then(|d| d.as_str()).unwrap_or_default();
                    doc.push_str(&format!("\n  \"{name}\": {}", what.replace('\n', " ")));
                }
            }
        }
        if !doc.is_empty() {
            // rustdoc's escaped brackets read as plain brackets in a comment
            docs.insert(path.clone(), doc.replace("\\[", "[").replace("\\]", "]"));
        }
        walk(root, target, &path, docs);
    }
}
