//! `cargo xtask`: the command line of the workspace, a thin layer over the
//! `experiments` crate: it parses, loads the configuration, calls the
//! experiment and reports (docs/model.md, "The command line").
//!
//! Exit codes: 0 success; 1 a run that completed but failed its goal (the
//! partial artifact is still written); 2 bad input (bad flag, malformed or
//! unknown config key, missing gait file); 3 an internal error (a panic: one
//! line on the terminal, the backtrace in a file).

// clap shows these doc comments as help text, where units are written `[s]`
#![allow(rustdoc::broken_intra_doc_links)]

mod model_cmd;
mod reporters;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};
use experiments::{Error, closed_loop::Setup};
use reporters::Output;

#[derive(Parser)]
#[command(name = "cargo xtask", about = "Optimal periodic walking of a five-link biped (Liu and Atkeson)", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args, Debug, Clone)]
struct Common {
    /// Configuration file (TOML), or an artifact whose stored configuration is reused.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    /// Output directory.
    #[arg(long, default_value = "results", global = true)]
    out: PathBuf,
    /// Print only errors.
    #[arg(long, global = true)]
    quiet: bool,
    /// Print one JSON summary on stdout and nothing else.
    #[arg(long, global = true)]
    json: bool,
}

impl Common {
    fn output(&self) -> Output {
        if self.json {
            Output::Json
        } else if self.quiet {
            Output::Quiet
        } else {
            Output::Normal
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate the biped model at one state and print JSON (for cross-checks).
    Model(model_cmd::ModelArgs),
    /// Optimize the periodic gait (collocation, then DDP) and write results/gait.json and Fig. 2.
    Optimize {
        /// Walking speed v_d [m/s] (default: cost.desired_speed of the config, 0.5).
        #[arg(long, allow_hyphen_values = true)]
        speed: Option<f64>,
        /// Ground slope [degrees], uphill positive (default 0: the paper's flat gait).
        #[arg(long, allow_hyphen_values = true, default_value_t = 0.0)]
        slope: f64,
        #[command(flatten)]
        common: Common,
    },
    /// Run an experiment with the gait's controllers (push, incline, pd), judged by
    /// the physical test (the robot's contact and joint limits), the pinned-foot
    /// model beside it.
    Evaluate {
        /// Which experiment.
        #[arg(value_parser = experiment_names())]
        which: String,
        /// The gait file.
        #[arg(long, default_value = "results/gait.json")]
        gait: PathBuf,
        /// Push impulse [N s] (push).
        #[arg(long, allow_hyphen_values = true)]
        impulse: Option<f64>,
        /// Push start [s] (push).
        #[arg(long)]
        at: Option<f64>,
        /// Push duration [s] (push).
        #[arg(long)]
        duration: Option<f64>,
        /// Push direction (push).
        #[arg(long, value_enum, default_value_t = Direction::Forward)]
        direction: Direction,
        /// Slope [degrees] (incline), uphill positive.
        #[arg(long, allow_hyphen_values = true)]
        degrees: Option<f64>,
        /// Also find each controller's limits, by the physical test and with the
        /// pinned-foot model, scanning upward from 0 (push, incline; `pd` always does).
        #[arg(long)]
        sweep: bool,
        /// Simulated time [s] of the runs (shortens the experiments, e.g. for tests).
        #[arg(long)]
        horizon: Option<f64>,
        /// A gait library (`cargo xtask library`): its controllers join the comparison.
        #[arg(long)]
        library: Option<PathBuf>,
        /// The paper's literal method's gait (its row `paper-literal`); default
        /// gait-paper-literal.json beside --gait, which `cargo xtask optimize` writes.
        #[arg(long)]
        literal: Option<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Optimize a library of gaits over the speeds and slopes of `[library]` in the config.
    Library {
        /// Solve only the points of shard i of n (e.g. `2/4`), sharing the
        /// checkpoints of --out with the other shards; then `--merge`.
        #[arg(long)]
        shard: Option<experiments::library::Shard>,
        /// With --shard: wait up to this long [s] for the other shards' points it needs.
        #[arg(long, default_value_t = 0.0, requires = "shard")]
        wait: f64,
        #[command(flatten)]
        common: Common,
    },
    /// A basin-of-attraction map: survival of one controller over a grid of
    /// (push impulse, push start within one period after evaluation.push_at).
    Basin {
        /// The controller (`cargo xtask basin --controller list` is refused with the names).
        #[arg(long, default_value = "phase-interpolated")]
        controller: String,
        /// Impulses, evenly from -max-impulse to +max-impulse.
        #[arg(long, default_value_t = 17)]
        impulses: usize,
        /// Largest impulse [N s].
        #[arg(long, default_value_t = 60.0)]
        max_impulse: f64,
        /// Push starts, evenly over one period.
        #[arg(long, default_value_t = 10)]
        phases: usize,
        /// Run only the runs of shard i of n (e.g. `2/4`), into basin-shard-i-of-n.json; then `merge basin`.
        #[arg(long)]
        shard: Option<experiments::library::Shard>,
        /// The gait file.
        #[arg(long, default_value = "results/gait.json")]
        gait: PathBuf,
        /// A gait library, for the library controllers.
        #[arg(long)]
        library: Option<PathBuf>,
        #[command(flatten)]
        common: Common,
    },
    /// Merge the shards in --out: of a library build (its checkpoints) or of a basin map.
    Merge {
        /// What to merge.
        what: Merged,
        #[command(flatten)]
        common: Common,
    },
    /// Configuration helpers.
    Config {
        /// Print the full default configuration with a comment per field.
        #[arg(long)]
        print_default: bool,
        /// Check a configuration file and print the resolved configuration.
        #[arg(long)]
        check: Option<PathBuf>,
    },
}

/// The experiments of the registry (`experiments::experiment::EXPERIMENTS`), as clap's values.
fn experiment_names() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(
        experiments::experiment::EXPERIMENTS
            .iter()
            .map(|e| clap::builder::PossibleValue::new(e.name()).help(e.about())),
    )
}

/// What `merge` assembles.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Merged {
    /// library.json from the checkpoints of `library --shard i/n`.
    Library,
    /// basin.json from the files of `basin --shard i/n`.
    Basin,
}

/// Push direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Direction {
    /// Along +x.
    Forward,
    /// Along -x.
    Backward,
}

/// A bad-input error (exit 2).
pub(crate) fn bad_input(msg: impl Into<String>) -> anyhow::Error {
    experiments::bad_input(msg).into()
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Model(a) => model_cmd::run(&a),
        Command::Optimize { speed, slope, common } => {
            let cfg = experiments::load_config(common.config.as_deref())?;
            let _lock = experiments::artifact::OutputLock::acquire(&common.out)?;
            let speed = speed.unwrap_or(cfg.cost.desired_speed);
            experiments::optimize::check_target(speed, slope, ["--speed", "--slope"])?;
            let rep = common.output().reporter();
            let g = experiments::optimize::optimize_gait(&cfg, speed, slope, rep.as_ref())?;
            let res = experiments::optimize::write_gait(&g, &cfg, &common.out, rep.as_ref());
            experiments::optimize::write_literal_gait(&cfg, speed, slope, &common.out, rep.as_ref())?;
            if common.json {
                println!(
                    "{}",
                    serde_json::json!({
                        "gait": common.out.join("gait.json"),
                        "period": g.period, "step_length": g.step_length, "mean_speed": g.mean_speed,
                        "collocation": {"status": g.collocation.status, "cost": g.collocation.cost, "iterations": g.collocation.iterations, "seconds": g.collocation.seconds},
                        "ddp": {"status": g.ddp.status, "value": g.ddp.value, "note": g.ddp.note, "iterations": g.ddp.iterations, "seconds": g.ddp.seconds, "floquet_multipliers": g.ddp.floquet_multipliers},
                    })
                );
            }
            Ok(res?)
        }
        Command::Library { shard: Some(shard), wait, common, .. } => {
            let cfg = experiments::load_config(common.config.as_deref())?;
            if !(wait.is_finite() && wait >= 0.0) {
                return Err(bad_input(format!("--wait {wait} must be a number of seconds >= 0")));
            }
            let lock = format!("xtask-shard-{}-of-{}", shard.index, shard.count);
            let _lock = experiments::artifact::OutputLock::acquire_named(&common.out, &lock)?;
            let rep = common.output().reporter();
            let checkpoints = experiments::library::Checkpoints::open(&common.out, &cfg)?;
            let wait = std::time::Duration::from_secs_f64(wait);
            let r = experiments::library::build_shard(&cfg, shard, &checkpoints, wait, rep.as_ref())?;
            rep.summary(&serde_json::to_value(&r)?);
            if rep.wants_lines() {
                rep.line(&format!(
                    "shard {}: solved {}, read {} of the other shards; {}",
                    r.shard,
                    r.solved,
                    r.read,
                    if r.remaining == 0 {
                        "all its points done".to_string()
                    } else {
                        format!(
                            "{} open, waiting for the other shards' points (m/s, deg) {:?}: run it again, or with --wait",
                            r.remaining, r.waiting_for
                        )
                    }
                ));
            }
            Ok(())
        }
        Command::Basin { controller, impulses, max_impulse, phases, shard, gait, library, common } => {
            let cfg = experiments::load_config(common.config.as_deref())?;
            let c = experiments::closed_loop::Controller::named(&controller)?;
            let grid = experiments::basin::BasinGrid::uniform(c, impulses, max_impulse, phases, &cfg)?;
            let lock = match shard {
                Some(s) => format!("xtask-basin-{}-of-{}", s.index, s.count),
                None => "xtask".into(),
            };
            let _lock = experiments::artifact::OutputLock::acquire_named(&common.out, &lock)?;
            let g = experiments::artifact::read_gait(&gait)?;
            let lib = library.as_deref().map(experiments::artifact::read_library).transpose()?;
            let setup = match &lib {
                Some(l) => Setup::new(&cfg, &g).with_library(l),
                None => Setup::new(&cfg, &g),
            };
            let rep = common.output().reporter();
            let runs = shard.map_or(grid.runs(), |s| grid.runs_of(s).len());
            if rep.wants_lines() {
                rep.line(&format!(
                    "basin map of {}: {impulses} impulses x {phases} push starts, {runs} runs{}",
                    grid.controller,
                    shard.map_or(String::new(), |s| format!(" (shard {s})"))
                ));
            }
            let map = experiments::basin::BasinFile::compute(&setup, &grid, shard, rep.as_ref())?;
            write_basin(&map, shard, &common.out, rep.as_ref())
        }
        Command::Merge { what: Merged::Basin, common } => {
            let _lock = experiments::artifact::OutputLock::acquire(&common.out)?;
            let shards = experiments::basin::read_shards(&common.out)?;
            let map = experiments::basin::merge(&shards)?;
            write_basin(&map, None, &common.out, common.output().reporter().as_ref())
        }
        Command::Library { common, .. } => library(&common, false),
        Command::Merge { what: Merged::Library, common } => library(&common, true),
        Command::Evaluate {
            which,
            gait,
            impulse,
            at,
            duration,
            direction,
            degrees,
            sweep,
            horizon,
            library,
            literal,
            common,
        } => {
            let cfg = experiments::load_config(common.config.as_deref())?;
            let opts = experiments::experiment::Options {
                impulse,
                at,
                duration,
                backward: direction == Direction::Backward,
                degrees,
                sweep,
                horizon,
            };
            let rep = common.output().reporter();
            opts.validate()?;
            let experiment = experiments::experiment::experiment(&which)?;
            let _lock = experiments::artifact::OutputLock::acquire(&common.out)?;
            if experiment.needs_library() && library.is_none() {
                return Err(bad_input(format!(
                    "`evaluate {which}` needs `--library results/library.json` (run `cargo xtask library`)"
                )));
            }
            let lib = library.as_deref().map(experiments::artifact::read_library).transpose()?;
            let g = experiment.needs_gait().then(|| experiments::artifact::read_gait(&gait)).transpose()?;
            let literal = match g {
                Some(_) => experiments::artifact::read_literal(&gait, literal.as_deref(), &cfg)?,
                None => None,
            };
            if g.is_some() && literal.is_none() && rep.wants_lines() && !cfg.is_paper_literal() {
                rep.line(&format!(
                    "(no `paper-literal` row: {} is missing beside the gait; `cargo xtask optimize` writes it)",
                    experiments::artifact::LITERAL_GAIT
                ));
            }
            let ctx = experiments::experiment::Context {
                cfg: &cfg,
                gait: g.as_ref(),
                library: lib.as_ref(),
                literal: literal.as_ref().map(|(c, g)| (c, g)),
            };
            Ok(experiments::experiment::run(&which, &ctx, &opts, &common.out, rep.as_ref())?)
        }
        Command::Config { print_default, check } => {
            if let Some(p) = check {
                let cfg = experiments::load_config(Some(&p))?;
                print!("{}", cfg.to_toml());
                return Ok(());
            }
            if print_default {
                print!("{}", experiments::config::Config::default_commented());
                return Ok(());
            }
            Err(bad_input("`cargo xtask config` needs --print-default or --check FILE"))
        }
    }
}

/// `library` (a whole build) or `merge library`.
fn library(common: &Common, merge: bool) -> anyhow::Result<()> {
    let cfg = experiments::load_config(common.config.as_deref())?;
    let _lock = experiments::artifact::OutputLock::acquire(&common.out)?;
    let rep = common.output().reporter();
    let lib = if merge {
        experiments::library::run_merge(&cfg, &common.out, rep.as_ref())?
    } else {
        experiments::library::run(&cfg, &common.out, rep.as_ref())?
    };
    if common.json {
        let rows: Vec<serde_json::Value> = lib
                .gaits
                .iter()
                .map(|g| serde_json::json!({"speed": g.speed, "slope": g.slope_degrees, "period": g.period, "step_length": g.step_length, "cost": g.collocation.cost, "ddp_iterations": g.ddp.iterations}))
                .collect();
        println!(
            "{}",
            serde_json::json!({"library": common.out.join("library.json"), "gaits": rows, "failures": lib.failures, "seconds": lib.seconds})
        );
    }
    if lib.gaits.is_empty() {
        return Err(experiments::goal_failed("no gait of the grid converged; see the failures above").into());
    }
    Ok(())
}

/// Writes a basin map (or a shard) and its figure, and reports it.
fn write_basin(
    map: &experiments::basin::BasinFile,
    shard: Option<experiments::library::Shard>,
    out: &std::path::Path,
    rep: &dyn experiments::Reporter,
) -> anyhow::Result<()> {
    let path = out.join(experiments::basin::BasinFile::file_name(shard));
    experiments::artifact::write_json(&path, map)?;
    if shard.is_none() {
        experiments::basin::figure(&[(map.grid.controller.as_str(), map)], &out.join("basin.svg"))?;
    }
    rep.summary(&serde_json::json!({"basin": path, "runs": map.runs.len(), "survived": map.survived_count, "seconds": map.seconds}));
    if rep.wants_lines() {
        rep.line(&format!(
            "{} of {} runs survived ({:.1} s); wrote {}{}",
            map.survived_count,
            map.runs.len(),
            map.seconds,
            path.display(),
            if shard.is_none() { ", basin.svg, basin.png" } else { "" }
        ));
    }
    Ok(())
}

/// Turns any panic into one line on the terminal and its backtrace into a
/// file (`xtask-panic-<pid>.txt` in the system's temporary directory); the
/// process then exits 3.
fn install_panic_hook() {
    std::panic::set_hook(Box::new(|info| {
        let path = std::env::temp_dir().join(format!("xtask-panic-{}.txt", std::process::id()));
        let backtrace = std::backtrace::Backtrace::force_capture();
        let written = std::fs::write(&path, format!("{info}\n\n{backtrace}\n")).is_ok();
        let message = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic".into());
        let place = info.location().map_or(String::new(), |l| format!(" at {}:{}", l.file(), l.line()));
        if written {
            eprintln!("internal error: {message}{place} (backtrace in {}); please report it", path.display());
        } else {
            eprintln!("internal error: {message}{place}; please report it");
        }
    }));
}

fn main() -> ExitCode {
    install_panic_hook();
    let cli = Cli::parse();
    match std::panic::catch_unwind(|| run(cli)) {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            let code = match e.downcast_ref::<Error>() {
                Some(Error::BadInput(_)) => 2,
                _ => 1,
            };
            eprintln!("error: {e:#}");
            ExitCode::from(code)
        }
        Err(_) => ExitCode::from(3),
    }
}

#[cfg(test)]
mod tests {
    /// clap's own consistency checks of every subcommand's flags (which it
    /// runs only in debug builds, at the first parse of that subcommand).
    #[test]
    fn the_command_line_is_consistent() {
        <super::Cli as clap::CommandFactory>::command().debug_assert();
    }
}
