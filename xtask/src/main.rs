//! `cargo xtask`: the command line of the workspace (SPEC section 12).
//!
//! Exit codes: 0 success; 1 a run that completed but failed its goal (the
//! partial artifact is still written); 2 bad input (bad flag, malformed or
//! unknown config key, missing gait file).

mod cli_error;
mod model_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

pub use cli_error::{CliError, bad_input};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "Optimal periodic walking of a five-link biped (Liu and Atkeson)", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate the biped model at one state and print JSON (for cross-checks).
    Model(model_cmd::ModelArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Model(a) => model_cmd::run(&a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let code = match e.downcast_ref::<CliError>() {
                Some(CliError::BadInput(_)) => 2,
                Some(CliError::GoalFailed(_)) => 1,
                None => 1,
            };
            eprintln!("error: {e:#}");
            ExitCode::from(code)
        }
    }
}
