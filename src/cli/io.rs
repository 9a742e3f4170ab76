//! What the subcommands share: the configuration they load, standard output, and how
//! `--record FILE` opens FILE.

use super::error::CliError;
use crate::config::Config;
use std::io::Write;
use std::path::Path;

/// The configuration of `--config`, or the compiled-in default.
pub fn load(path: Option<&Path>) -> Result<Config, CliError> {
    match path {
        None => Ok(Config::default_config()),
        Some(p) => Config::load(p).map_err(|e| match e {
            crate::config::ConfigError::Io(m) => CliError::Usage(m),
            e => CliError::Config { path: p.to_path_buf(), issues: e.issues() },
        }),
    }
}

/// Write `text` to stdout; a reader that went away (`| head`) is [`CliError::OutputClosed`].
pub(crate) fn say(text: &str) -> Result<(), CliError> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).map_err(CliError::from)
}

/// How `--record FILE` opens FILE: created new, or replaced with `--overwrite`.
pub(crate) fn record_create(overwrite: bool) -> crate::record::Create {
    if overwrite { crate::record::Create::Overwrite } else { crate::record::Create::New }
}

/// A `--record` that cannot start, as one line for the user (exit 2).
pub(crate) fn record_error(e: crate::record::RecordError) -> CliError {
    match e {
        crate::record::RecordError::Exists(p) => {
            CliError::Usage(format!("--record: {p} already exists: name a new file, or give --overwrite to replace it"))
        }
        e => CliError::Usage(format!("--record: {e}")),
    }
}

pub(super) fn read(path: &Path) -> Result<String, CliError> {
    std::fs::read_to_string(path).map_err(|e| CliError::Usage(format!("cannot read {}: {e}", path.display())))
}
