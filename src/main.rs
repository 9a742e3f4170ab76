//! `tendon-teleop`: parse the command line, run one subcommand, turn its error into one
//! line on stderr and an exit code (2 for the user's mistakes, 1 for failures).

use clap::Parser;
use std::io::IsTerminal;
use std::process::ExitCode;
use tendon_teleop::cli::{self, Cli};

fn main() -> ExitCode {
    // A bad flag is one line and exit 2, as every other mistake of the user's; --help and
    // --version print as clap writes them.
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if !e.use_stderr() => e.exit(),
        Err(e) => {
            // clap's first paragraph (the error and what it names), on one line.
            let text = e.to_string();
            let para: Vec<&str> = text.lines().map(str::trim).take_while(|l| !l.is_empty()).collect();
            eprintln!("tendon-teleop: {} (see --help)", para.join(" ").trim_start_matches("error: "));
            return ExitCode::from(2);
        }
    };
    // RUST_LOG (default info), less the WebSocket library's frame dumps (they carry tokens).
    use tracing_subscriber::layer::SubscriberExt;
    use tracing_subscriber::util::SubscriberInitExt;
    use tracing_subscriber::{Layer, fmt};
    let stderr = fmt::layer().with_ansi(std::io::stderr().is_terminal()).with_writer(std::io::stderr);
    tracing_subscriber::registry().with(stderr.with_filter(tendon_teleop::server::log_filter())).init();
    match cli::run(cli) {
        Ok(()) | Err(cli::CliError::OutputClosed) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tendon-teleop: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
