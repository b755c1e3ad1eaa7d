//! The paper's experiments on the five-link biped, as a library: the
//! pipeline that optimises a periodic gait (collocation, then discounted
//! infinite-horizon DDP through the impact map), the controllers built from
//! DDP's local models, the experiments (push, incline, the PD table, the
//! comparison with a gait library, the speed change), their figures and
//! their artifacts (`gait.json`, `evaluate-*.json`, `library.json`).
//!
//! `cargo xtask` is a thin command line over this crate; the end-to-end
//! tests, the benchmarks and the examples call the same functions. Nothing
//! here prints: progress and tables go to a [`Reporter`].
//!
//! ```no_run
//! use experiments::{Quiet, config::Config, optimize};
//! let cfg = Config::default();
//! let gait = optimize::optimize_gait(&cfg, 0.5, 0.0, &Quiet)?;
//! println!("T = {} s, J = {}", gait.period, gait.collocation.cost);
//! # Ok::<(), experiments::Error>(())
//! ```

pub mod animation;
pub mod artifact;
pub mod basin;
pub mod closed_loop;
pub mod config;
pub mod controllers;
mod error;
pub mod experiment;
pub mod figures;
pub mod library;
pub mod optimize;
pub mod physical;
pub mod pipeline;
pub mod plots;
mod report;
pub mod sweeps;

pub(crate) use error::IoContext;
pub use error::{Error, Result, bad_input, goal_failed};
pub use report::{Progress, Quiet, Reporter};

/// Loads the configuration: the defaults, or a TOML file, or the `config`
/// stored in an artifact (`--config results/gait.json` reproduces a run).
pub fn load_config(path: Option<&std::path::Path>) -> Result<config::Config> {
    let Some(p) = path else {
        return Ok(config::Config::default());
    };
    let text = std::fs::read_to_string(p)
        .map_err(|e| bad_input(format!("cannot read the config file {}: {e}", p.display())))?;
    if text.trim_start().starts_with('{') {
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| bad_input(format!("{} is neither TOML nor valid JSON: {e}", p.display())))?;
        let cfg = v.get("config").and_then(|c| c.as_str()).ok_or_else(|| {
            bad_input(format!("{} is JSON without a `config` field: pass a TOML file or an artifact", p.display()))
        })?;
        return config::Config::from_toml(cfg);
    }
    config::Config::from_toml(&text)
}
