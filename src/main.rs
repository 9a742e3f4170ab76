//! `tendon-teleop`: parse the command line, run one subcommand, turn its error into one
//! line on stderr and an exit code (2 for the user's mistakes, 1 for failures).

use clap::Parser;
use std::io::IsTerminal;
use std::process::ExitCode;
use tendon_teleop::cli::{self, Cli};

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
    match cli::run(cli) {
        Ok(()) | Err(cli::CliError::OutputClosed) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tendon-teleop: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
