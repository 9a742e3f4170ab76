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

/// Every drive's EDS of `cfg` (`drive.eds`, or a tendon's own `eds`), each file resolved
/// against the directory of the configuration file `config` (the working directory for the
/// compiled-in one) and checked once: every object the master reads, writes or maps exists
/// there with a compatible type and access (the homing objects too when a drive using the
/// file homes by CiA 402). `Ok(None)` when no drive names one; `Ok(Some(lines))` saying
/// what was checked, a line per file; a file that cannot be read or parsed, or any object
/// that does not fit, is the user's mistake (exit 2), every problem on its own line naming
/// the key, the object and the file.
pub fn check_eds(cfg: &Config, config: Option<&Path>) -> Result<Option<String>, CliError> {
    use crate::can::eds::{Eds, problems};
    // (key, file name, whether a drive using it homes by CiA 402), first use first.
    let mut files: Vec<(String, String, bool)> = Vec::new();
    for (i, t) in cfg.manipulator.tendons.iter().enumerate() {
        let d = cfg.drive_params(i);
        let Some(name) = d.eds else { continue };
        let homing = d.homing == crate::config::Homing::Cia402;
        match files.iter_mut().find(|(_, n, _)| *n == name) {
            Some(f) => f.2 |= homing,
            None => {
                let key = if t.eds.is_some() { format!("manipulator.tendons[{i}].eds") } else { "drive.eds".into() };
                files.push((key, name, homing));
            }
        }
    }
    if files.is_empty() {
        return Ok(None);
    }
    let dir = config.and_then(Path::parent).filter(|d| !d.as_os_str().is_empty());
    let mut said = Vec::new();
    let mut wrong = Vec::new();
    for (key, name, homing) in files {
        let path = match dir {
            Some(d) if Path::new(&name).is_relative() => d.join(&name),
            _ => std::path::PathBuf::from(&name),
        };
        let eds = match Eds::load(&path) {
            Ok(e) => e,
            Err(e) => {
                wrong.push(format!("{key}: {e}"));
                continue;
            }
        };
        let found = problems(&eds, &path, homing);
        if found.is_empty() {
            let n = crate::can::od::MASTER_OBJECTS
                .iter()
                .filter(|u| homing || u.when == crate::can::od::When::Always)
                .count();
            said.push(format!("{key} {}: every object the master uses fits ({n} uses)", path.display()));
        }
        wrong.extend(found.iter().map(|p| format!("{key}: {p}")));
    }
    if !wrong.is_empty() {
        return Err(CliError::Usage(wrong.join("\n")));
    }
    Ok(Some(said.join("\n")))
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
