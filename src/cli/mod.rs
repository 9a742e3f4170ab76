//! The command line: every subcommand's flags ([`Cli`]) and what it runs ([`run`]).
//! `main.rs` only parses, calls [`run`] and turns a [`CliError`] into one line on stderr
//! and an exit code: 2 for the user's mistakes (a missing file, an invalid configuration,
//! a bad flag value), 1 when the work itself failed.
//!
//! A subcommand is its flags turned into library calls. The files: `args.rs` (the flags),
//! `error.rs` ([`CliError`]), `io.rs` (the configuration of `--config`, standard output,
//! `--record`), `run.rs` ([`run`]: one subcommand each), and one per subcommand that needs
//! more than a call: [`offline`] (`solve`, `forward`, `check-config`, `sweep`), [`ik`]
//! (`ik`), [`bench`](mod@bench) (`bench` and `bench loop`), [`play`] (`play`), [`serve`] (`serve` and
//! the bus it opens, which `play` shares) and [`identify`] (`identify`). The experiments
//! `identify` and `track` run are [`crate::lab`]'s; `replay` and `export` are
//! [`crate::record`]'s; `mock-drives` runs [`crate::sim::mock`].
//!
//! Imports run one way: the subcommand files import `args`, `error` and `io`, never this
//! file or `run.rs`; `run.rs` imports them all.

mod args;
pub mod bench;
mod error;
pub mod identify;
pub mod ik;
mod io;
pub mod offline;
pub mod play;
mod run;
pub mod serve;

pub use args::{CanArg, Cli, ResolverArg, ServeArgs};
pub use error::CliError;
pub use io::load;
pub use run::run;
