//! Writing a configuration that `PUT /api/config` accepted back into its TOML file
//! (`server.persist_config`).
//!
//! Only what the change changed is written: each value in which the accepted configuration
//! differs from the running one is updated in place in the file's parsed document
//! (`toml_edit`), so the file's comments, order and spelling of every other value stay, and
//! so do the values `serve --bind` and `--can` put into the running configuration only.
//! Before anything is written, the edited text is loaded again and must give the file's
//! configuration with exactly those changes. The file is replaced atomically: a temporary
//! file in the same directory, written and synced, renamed over it, the directory synced.

use super::Config;
use serde_json::Value;
use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use toml_edit::{Array, ArrayOfTables, DocumentMut, InlineTable, Item, Table, TableLike};

/// Why a configuration could not be written back.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PersistError {
    /// The file cannot be read.
    #[error("cannot read {0}: {1}")]
    Read(String, String),
    /// The file, as it is now, does not load (edited by hand since the start?): it is left alone.
    #[error("{0} does not load as it is now, so it is left as it is: {1}")]
    Stale(String, String),
    /// The change cannot be expressed in the file's document.
    #[error("the change cannot be written into {0}: {1}")]
    Edit(String, String),
    /// Writing, syncing or renaming failed; the file is as it was.
    #[error("cannot write {0}: {1}")]
    Write(String, String),
}

/// One step of a key path: a table's key or an array's index.
#[derive(Debug, Clone, PartialEq)]
enum Seg {
    Key(String),
    Index(usize),
}

/// One change: the value at a key path, or its removal (`None`).
type Change = (Vec<Seg>, Option<Value>);

/// Write into the TOML file at `path` every value in which `accepted` differs from
/// `running`; returns whether anything had to change. The file is replaced atomically, and
/// only when its edited text loads as the file's configuration with those changes.
pub fn persist(path: &Path, running: &Config, accepted: &Config) -> Result<bool, PersistError> {
    // A symbolic link keeps pointing at its file: the file it names is the one replaced.
    let path = fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    let shown = path.display().to_string();
    let text = fs::read_to_string(&path).map_err(|e| PersistError::Read(shown.clone(), e.to_string()))?;
    match updated_toml(&text, running, accepted).map_err(|e| e.named(&shown))? {
        None => Ok(false),
        Some(new) => {
            write_atomic(&path, &new).map_err(|e| PersistError::Write(shown, e.to_string()))?;
            Ok(true)
        }
    }
}

impl PersistError {
    /// The same error about the file `shown`.
    fn named(self, shown: &str) -> PersistError {
        match self {
            PersistError::Stale(_, m) => PersistError::Stale(shown.into(), m),
            PersistError::Edit(_, m) => PersistError::Edit(shown.into(), m),
            e => e,
        }
    }
}

/// The TOML document `text` with every value in which `accepted` differs from `running`
/// set to `accepted`'s, its comments and every other value as they were; `None` when
/// nothing differs. Errors name the file "the file".
pub fn updated_toml(text: &str, running: &Config, accepted: &Config) -> Result<Option<String>, PersistError> {
    let file = Config::from_toml_str(text).map_err(|e| PersistError::Stale("the file".into(), e.to_string()))?;
    let json = |c: &Config| serde_json::to_value(c).expect("a configuration serialises");
    let mut changes = Vec::new();
    diff(&json(running), &json(accepted), &mut Vec::new(), &mut changes);
    if changes.is_empty() {
        return Ok(None);
    }
    let edit = |m: String| PersistError::Edit("the file".into(), m);
    let mut doc: DocumentMut = text.parse().map_err(|e: toml_edit::TomlError| edit(e.to_string()))?;
    let mut expect = json(&file);
    for (path, v) in &changes {
        set_toml(doc.as_table_mut(), path, v.as_ref(), false).map_err(|m| edit(format!("{}: {m}", shown(path))))?;
        set_json(&mut expect, path, v.clone()).map_err(|m| edit(format!("{}: {m}", shown(path))))?;
    }
    let new = doc.to_string();
    match Config::from_toml_str(&new) {
        Ok(back) if json(&back) == expect => Ok(Some(new)),
        Ok(_) => Err(edit("the edited file would not load as the accepted configuration".into())),
        Err(e) => Err(edit(format!("the edited file would not load ({e})"))),
    }
}

/// A key path as the configuration's issues write it (`manipulator.tendons[1].stiffness`).
fn shown(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) if s.is_empty() => s.push_str(k),
            Seg::Key(k) => {
                s.push('.');
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Push the changes that turn `old` into `new`: tables key by key, arrays of tables of the
/// same length element by element, anything else whole.
fn diff(old: &Value, new: &Value, path: &mut Vec<Seg>, out: &mut Vec<Change>) {
    if old == new {
        return;
    }
    match (old, new) {
        (Value::Object(o), Value::Object(n)) => {
            for (k, nv) in n {
                path.push(Seg::Key(k.clone()));
                match o.get(k) {
                    Some(ov) => diff(ov, nv, path, out),
                    None => out.push((path.clone(), Some(nv.clone()))),
                }
                path.pop();
            }
            for k in o.keys().filter(|k| !n.contains_key(*k)) {
                path.push(Seg::Key(k.clone()));
                out.push((path.clone(), None));
                path.pop();
            }
        }
        (Value::Array(o), Value::Array(n))
            if o.len() == n.len() && n.iter().all(Value::is_object) && !path.is_empty() =>
        {
            for (i, (ov, nv)) in o.iter().zip(n).enumerate() {
                path.push(Seg::Index(i));
                diff(ov, nv, path, out);
                path.pop();
            }
        }
        _ => out.push((path.clone(), Some(new.clone()))),
    }
}

/// Set (or, with `None`, remove) the value at `path` in the JSON document `doc`.
fn set_json(doc: &mut Value, path: &[Seg], v: Option<Value>) -> Result<(), String> {
    let Some((last, parents)) = path.split_last() else { return Err("an empty key path".into()) };
    let mut at = doc;
    for seg in parents {
        at = match seg {
            Seg::Key(k) => {
                let o = at.as_object_mut().ok_or("not a table")?;
                o.entry(k.clone()).or_insert_with(|| Value::Object(Default::default()))
            }
            Seg::Index(i) => at.get_mut(*i).ok_or("no such element")?,
        };
    }
    let (Seg::Key(k), Some(o)) = (last, at.as_object_mut()) else { return Err("not a table".into()) };
    match v {
        Some(v) => o.insert(k.clone(), v),
        None => o.remove(k),
    };
    Ok(())
}

/// Set (or remove) the value at `path` in the TOML table `t`, keeping the comments around
/// a value it replaces; `inline`: `t` is an inline table, where every value is inline too.
fn set_toml(t: &mut dyn TableLike, path: &[Seg], v: Option<&Value>, inline: bool) -> Result<(), String> {
    match path {
        [Seg::Key(k)] => {
            let Some(v) = v else {
                t.remove(k);
                return Ok(());
            };
            match t.get_mut(k) {
                Some(Item::Value(old)) => {
                    let decor = old.decor().clone();
                    let mut new = toml_value(v)?;
                    *new.decor_mut() = decor;
                    *old = new;
                }
                Some(item) => *item = toml_item(v, inline || item.is_value())?,
                None => {
                    t.insert(k, toml_item(v, inline)?);
                }
            }
            Ok(())
        }
        [Seg::Key(k), Seg::Index(i), rest @ ..] => match t.get_mut(k) {
            Some(Item::ArrayOfTables(a)) => set_toml(a.get_mut(*i).ok_or("no such element")?, rest, v, false),
            Some(Item::Value(toml_edit::Value::Array(a))) => {
                let e = a.get_mut(*i).ok_or("no such element")?;
                set_toml(e.as_inline_table_mut().ok_or("not a table")?, rest, v, true)
            }
            _ => Err("not an array of tables".into()),
        },
        [Seg::Key(k), rest @ ..] => {
            if t.get(k).is_none() {
                let empty = if inline { Item::Value(InlineTable::new().into()) } else { Item::Table(Table::new()) };
                t.insert(k, empty);
            }
            let item = t.get_mut(k).expect("inserted above");
            let inline = inline || item.is_value();
            set_toml(item.as_table_like_mut().ok_or("not a table")?, rest, v, inline)
        }
        _ => Err("not a key".into()),
    }
}

/// A JSON value as a TOML item: a table a `[table]` and an array of tables an `[[array]]`
/// unless `inline`.
fn toml_item(v: &Value, inline: bool) -> Result<Item, String> {
    match v {
        Value::Object(o) if !inline => {
            let mut t = Table::new();
            for (k, v) in o {
                t.insert(k, toml_item(v, false)?);
            }
            Ok(Item::Table(t))
        }
        Value::Array(a) if !inline && !a.is_empty() && a.iter().all(Value::is_object) => {
            let mut out = ArrayOfTables::new();
            for e in a {
                match toml_item(e, false)? {
                    Item::Table(t) => out.push(t),
                    _ => return Err("not a table".into()),
                }
            }
            Ok(Item::ArrayOfTables(out))
        }
        v => Ok(Item::Value(toml_value(v)?)),
    }
}

/// A JSON value as an inline TOML value.
fn toml_value(v: &Value) -> Result<toml_edit::Value, String> {
    Ok(match v {
        Value::Null => return Err("TOML has no null".into()),
        Value::Bool(b) => (*b).into(),
        Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) => i.into(),
            (None, Some(f)) if n.is_f64() => f.into(),
            _ => return Err(format!("{n} has no TOML number")),
        },
        Value::String(s) => s.as_str().into(),
        Value::Array(a) => {
            let mut out = Array::new();
            for e in a {
                out.push(toml_value(e)?);
            }
            out.into()
        }
        Value::Object(o) => {
            let mut out = InlineTable::new();
            for (k, e) in o {
                out.insert(k, toml_value(e)?);
            }
            out.into()
        }
    })
}

/// Replace the file at `path` with `text` atomically: a temporary file beside it (the same
/// permissions), written and synced, renamed over it, then the directory synced, so that
/// after a crash or a power cut the file is either the old one or the new one, whole. On an
/// error before the rename the file is as it was and the temporary file is removed.
pub fn write_atomic(path: &Path, text: &str) -> std::io::Result<()> {
    static NEXT: AtomicU64 = AtomicU64::new(0);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path.file_name().map_or_else(|| "config".into(), |n| n.to_string_lossy().into_owned());
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.{}.{n}.tmp", std::process::id()));
    let written = (|| {
        let mut f = OpenOptions::new().write(true).create_new(true).open(&tmp)?;
        if let Ok(meta) = fs::metadata(path) {
            f.set_permissions(meta.permissions())?;
        }
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        drop(f);
        fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = fs::remove_file(&tmp);
        return Err(e);
    }
    File::open(&dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{DEFAULT_TOML, FeedbackMode};

    /// A change of live keys is written in place: the comments and the untouched values'
    /// spelling stay, the file loads as the accepted configuration.
    #[test]
    fn changed_values_only_comments_kept() {
        let running = Config::default_config();
        let mut accepted = running.clone();
        accepted.controller.max_curvature = 80.0;
        accepted.controller.feedback = FeedbackMode::Integral;
        accepted.manipulator.tendons[1].stiffness = 4000.0;
        accepted.manipulator.tendons[2].gear_ratio = Some(58.0);
        accepted.server.allowed_origins.push("http://127.0.0.1:9000".into());
        let new = updated_toml(DEFAULT_TOML, &running, &accepted).unwrap().unwrap();
        assert_eq!(Config::from_toml_str(&new).unwrap(), accepted);
        assert!(new.contains("max_curvature = 80.0        # [1/m], [1e-3, 1e4]"), "{new}");
        assert!(new.contains("feedback = \"integral\"             # optional"), "{new}");
        assert!(new.contains("bending_stiffness = 1.0e-4   # Kb [N m^2]"), "{new}");
        let lines = |t: &str| t.lines().filter(|l| l.trim_start().starts_with('#')).count();
        assert_eq!(lines(&new), lines(DEFAULT_TOML), "every comment line stays");
        // Nothing changed: nothing to write.
        assert_eq!(updated_toml(DEFAULT_TOML, &running, &running).unwrap(), None);
        // Removing an override removes its key.
        let back = updated_toml(&new, &accepted, &running).unwrap().unwrap();
        assert_eq!(Config::from_toml_str(&back).unwrap(), running);
        assert!(!back.contains("gear_ratio = 58"), "{back}");
    }

    /// Values the command line put into the running configuration (`--bind`) are not written
    /// when the change leaves them alone; a file that no longer loads is left alone.
    #[test]
    fn only_the_change_and_never_a_stale_file() {
        // As `serve --bind 127.0.0.1:9999` runs it.
        let mut running = Config::default_config();
        running.server.bind = "127.0.0.1:9999".into();
        running.server.allowed_origins.push("http://127.0.0.1:9999".into());
        let mut accepted = running.clone();
        accepted.server.telemetry_hz = 20;
        let new = updated_toml(DEFAULT_TOML, &running, &accepted).unwrap().unwrap();
        let reread = Config::from_toml_str(&new).unwrap();
        assert_eq!(reread.server.telemetry_hz, 20);
        assert_eq!(reread.server.bind, "127.0.0.1:8080", "the file's own address stays");
        assert_eq!(reread.server.allowed_origins, Config::default_config().server.allowed_origins);
        let broken = DEFAULT_TOML.replace("rate_hz = 1000", "rate_hz = 0");
        assert!(matches!(updated_toml(&broken, &running, &accepted), Err(PersistError::Stale(..))));
    }

    /// Tendons written as an inline array of inline tables are edited as such.
    #[test]
    fn inline_tendons_are_edited_inline() {
        let (start, end) =
            (DEFAULT_TOML.find("# 2 to 16 tendons").unwrap(), DEFAULT_TOML.find("\n[drive]").unwrap() + 1);
        let tendons = "tendons = [\n  { name = \"extensor\", position = 0.001, stiffness = 5000.0, length = 0.8, node_id = 1 },\n  \
                       { name = \"centre\", position = 0.0, stiffness = 5000.0, length = 0.8, node_id = 2 },\n  \
                       { name = \"flexor\", position = -0.001, stiffness = 5000.0, length = 0.8, node_id = 3 },\n]\n\n";
        let text = format!("{}{tendons}{}", &DEFAULT_TOML[..start], &DEFAULT_TOML[end..]);
        let running = Config::from_toml_str(&text).unwrap();
        assert_eq!(running, Config::default_config());
        let mut accepted = running.clone();
        accepted.manipulator.tendons[0].length = 0.7;
        accepted.manipulator.tendons[1].homing_offset = Some(12);
        let new = updated_toml(&text, &running, &accepted).unwrap().unwrap();
        assert_eq!(Config::from_toml_str(&new).unwrap(), accepted);
        assert!(new.contains("length = 0.7, node_id = 1 }"), "{new}");
        assert!(!new.contains("[[manipulator.tendons]]"), "{new}");
    }

    /// The atomic write replaces the file and leaves no temporary file; a directory that
    /// cannot be written leaves the file as it was.
    #[test]
    fn atomic_write_replaces_or_leaves_alone() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        fs::write(&p, "a = 1\n").unwrap();
        write_atomic(&p, "a = 2\n").unwrap();
        assert_eq!(fs::read_to_string(&p).unwrap(), "a = 2\n");
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
        let missing = dir.path().join("no-such-dir").join("c.toml");
        assert!(write_atomic(&missing, "a = 3\n").is_err());
    }
}
