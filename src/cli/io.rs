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

/// `drive.eds` of `cfg`, resolved against the directory of the configuration file
/// `config` (the working directory for the compiled-in one), checked: every object the
/// master reads, writes or maps exists there with a compatible type and access. `Ok(None)`
/// without `drive.eds`; `Ok(Some(line))` saying what was checked; a file that cannot be
/// read or parsed, or any object that does not fit, is the user's mistake (exit 2), every
/// problem on its own line naming the object and the file.
pub fn check_eds(cfg: &Config, config: Option<&Path>) -> Result<Option<String>, CliError> {
    use crate::can::eds::{Eds, problems};
    let Some(name) = &cfg.drive.eds else { return Ok(None) };
    let dir = config.and_then(Path::parent).filter(|d| !d.as_os_str().is_empty());
    let path = match dir {
        Some(d) if Path::new(name).is_relative() => d.join(name),
        _ => std::path::PathBuf::from(name),
    };
    let eds = Eds::load(&path).map_err(|e| CliError::Usage(format!("drive.eds: {e}")))?;
    let homing = cfg.drive.homing == crate::config::Homing::Cia402;
    let found = problems(&eds, &path, homing);
    if !found.is_empty() {
        let lines: Vec<String> = found.iter().map(|p| format!("drive.eds: {p}")).collect();
        return Err(CliError::Usage(lines.join("\n")));
    }
    let n = crate::can::od::MASTER_OBJECTS.iter().filter(|u| homing || u.when == crate::can::od::When::Always).count();
    Ok(Some(format!("drive.eds {}: every object the master uses fits ({n} uses)", path.display())))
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
