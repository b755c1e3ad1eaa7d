//! The pipeline and command implementations behind `cargo xtask` (the
//! binary is a thin command line over this library, so the end-to-end tests
//! call the same code).

pub mod animation;
pub mod artifact;
pub mod cli_error;
pub mod config;
pub mod evaluate;
pub mod figures;
pub mod library;
pub mod optimize;
pub mod pipeline;
pub mod plots;

pub use cli_error::{CliError, bad_input, goal_failed};

/// How much a command prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Output {
    /// Progress tables and summaries.
    #[default]
    Normal,
    /// Only errors.
    Quiet,
    /// One JSON summary on stdout, nothing else.
    Json,
}

impl Output {
    /// Whether progress and summaries are printed.
    pub fn verbose(&self) -> bool {
        *self == Output::Normal
    }
}

/// Loads the configuration: the defaults, or a TOML file, or the `config`
/// stored in an artifact (`--config results/gait.json` reproduces a run).
pub fn load_config(path: Option<&std::path::Path>) -> anyhow::Result<config::Config> {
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
