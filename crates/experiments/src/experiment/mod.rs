//! The experiments, one module each behind [`Experiment`], and the one
//! registry ([`EXPERIMENTS`], [`experiment`]) the command line and the
//! Python module dispatch through. Each runs on a [`Context`] (the
//! configuration and the files it was given), writes its artifact and
//! figures, and fails its goal (exit 1) when the headline controller does
//! not reach it. A new experiment is a module here and a line of
//! [`EXPERIMENTS`].

mod compare;
mod incline;
mod pd;
mod push;
mod scenario;
mod speed;

use std::path::Path;

use crate::Reporter;
use crate::artifact::{GaitFile, LibraryFile};
use crate::closed_loop::Setup;
use crate::config::Config;

pub use compare::{CompareRow, LookaheadReport, SelectionReport, compare, library_selection, lookahead_report};
pub use incline::incline;
pub use pd::{Goal, OwnSlope, diagnosis, pd_table};
pub use push::push;
pub use speed::{SpeedRun, speed_change, speed_profile};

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

/// What an experiment runs on: the configuration and the files it was given.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    /// The configuration.
    pub cfg: &'a Config,
    /// The gait (`--gait`), if one was given.
    pub gait: Option<&'a GaitFile>,
    /// The gait library (`--library`), if one was given.
    pub library: Option<&'a LibraryFile>,
    /// The paper's literal method: its configuration and gait (`--literal`).
    pub literal: Option<(&'a Config, &'a GaitFile)>,
}

impl<'a> Context<'a> {
    /// The setup of the runs on the gait (with the library and the literal
    /// method, when given); `Err` without a gait.
    pub fn setup(&self) -> crate::Result<Setup<'a>> {
        let gait = self.gait.ok_or_else(|| crate::bad_input("this experiment needs a gait (`--gait FILE`)"))?;
        let mut s = Setup::new(self.cfg, gait);
        if let Some(l) = self.library {
            s = s.with_library(l);
        }
        if let Some((c, g)) = self.literal {
            s = s.with_literal(c, g);
        }
        Ok(s)
    }
}

/// One experiment: its name on the command line and in Python, what it
/// needs, and its run, which writes `evaluate-<name>.json` (and its
/// figures) into the output directory.
pub trait Experiment: Sync {
    /// Its name (`cargo xtask evaluate <name>`).
    fn name(&self) -> &'static str;
    /// What it reproduces, in a line.
    fn about(&self) -> &'static str;
    /// Whether it runs on a gait. Default true.
    fn needs_gait(&self) -> bool {
        true
    }
    /// Whether it needs a gait library. Default false.
    fn needs_library(&self) -> bool {
        false
    }
    /// The artifact it writes into the output directory.
    fn artifact(&self) -> String {
        format!("evaluate-{}.json", self.name())
    }
    /// Runs it with the options `o` (the command line's flags), writing into
    /// `out`: `Err` for bad input, or, with the artifact written, when the
    /// headline controller misses the experiment's goal.
    fn run(&self, ctx: &Context<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()>;
}

/// Every experiment, in the order of the command line's help.
pub static EXPERIMENTS: &[&dyn Experiment] = &[
    &push::PushExperiment,
    &incline::InclineExperiment,
    &pd::PdExperiment,
    &compare::CompareExperiment,
    &speed::SpeedExperiment,
];

/// The experiment named `name`, `Err` listing the names.
pub fn experiment(name: &str) -> crate::Result<&'static dyn Experiment> {
    EXPERIMENTS.iter().copied().find(|e| e.name() == name).ok_or_else(|| {
        let names: Vec<&str> = EXPERIMENTS.iter().map(|e| e.name()).collect();
        crate::bad_input(format!("unknown experiment `{name}`; the experiments are {}", names.join(", ")))
    })
}

/// Runs the experiment named `name` on `ctx` after checking that it has
/// what it needs (a gait, a library), naming what is missing.
pub fn run(name: &str, ctx: &Context<'_>, o: &Options, out: &Path, rep: &dyn Reporter) -> crate::Result<()> {
    let e = experiment(name)?;
    o.validate()?;
    if e.needs_library() && ctx.library.is_none() {
        return Err(crate::bad_input(format!(
            "`{name}` needs a library: `--library results/library.json` on the command line (`cargo xtask library` \
             writes it), `build_library()` or `Library.load(path)` from Python"
        )));
    }
    if e.needs_gait() && ctx.gait.is_none() {
        return Err(crate::bad_input(format!("`evaluate {name}` needs `--gait FILE` (run `cargo xtask optimize`)")));
    }
    e.run(ctx, o, out, rep)
}
