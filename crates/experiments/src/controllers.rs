//! The controllers an experiment compares, by name: the closed loop's
//! vocabulary shared by the configuration (`evaluation.controller`), the
//! artifacts and the command line. What each is built from is
//! [`crate::closed_loop`]'s.

use serde::Serialize;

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
