//! `export`: a recording as one CSV per channel, SI units (as recorded), a header row.
//!
//! Each message's JSON object is flattened: nested objects join their keys with `.`, arrays
//! index theirs (`tensions.0`, `q.sections.1.kappa.0`), so a spreadsheet or pandas reads
//! every value in a column of its own. The columns of a channel are the union of its
//! messages' keys, in first-seen order; a value a message lacks is an empty cell. The
//! `/scene` channel (Foxglove drawing primitives) is left out: `/telemetry` has its q.

use super::replay::{ReplayError, messages, read_bounded};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// Channels written, with their file names.
const CHANNELS: [(&str, &str); 5] = [
    ("/telemetry", "telemetry.csv"),
    ("/command", "command.csv"),
    ("/can", "can.csv"),
    ("/config", "config.csv"),
    ("/event", "event.csv"),
];

/// What `export` wrote.
#[derive(Debug, serde::Serialize)]
pub struct Exported {
    /// Per file: its name and rows.
    pub files: BTreeMap<String, u64>,
    /// Where the file was cut short, if it was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truncated: Option<String>,
}

/// One channel's table: its columns in first-seen order, their index, and each row's cells.
type Table = (Vec<String>, std::collections::HashMap<String, usize>, Vec<Vec<(usize, String)>>);

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&p, x, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten(&format!("{prefix}.{i}"), x, out);
            }
        }
        Value::String(s) => out.push((prefix.to_string(), s.clone())),
        Value::Null => out.push((prefix.to_string(), String::new())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

/// Export the recording at `path` into `dir` (created if missing).
pub fn export(path: &Path, dir: &Path) -> Result<Exported, ReplayError> {
    let shown = path.display().to_string();
    let bytes = read_bounded(path)?;
    // Per channel: the column order, and the rows as key -> value.
    let mut tables: BTreeMap<&str, Table> = BTreeMap::new();
    let mut truncated = None;
    let mut read = 0u64;
    for m in messages(&bytes) {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                truncated = Some(format!("after {read} messages: {e}"));
                break;
            }
        };
        read += 1;
        let Some(&(topic, _)) = CHANNELS.iter().find(|(t, _)| *t == &*m.topic) else { continue };
        let Ok(v) = serde_json::from_slice::<Value>(&m.data) else { continue };
        let mut cells = vec![("log_time_ns".to_string(), m.log_time.to_string())];
        flatten("", &v, &mut cells);
        let (cols, index, rows) = tables.entry(topic).or_default();
        let row = cells
            .into_iter()
            .map(|(k, x)| {
                let i = *index.entry(k.clone()).or_insert_with(|| {
                    cols.push(k);
                    cols.len() - 1
                });
                (i, x)
            })
            .collect();
        rows.push(row);
    }
    if read == 0 {
        let why = truncated.map_or_else(|| "no messages".to_string(), |t| t.replace("after 0 messages: ", ""));
        return Err(ReplayError::Foreign(shown, format!("not an MCAP file with messages ({why})")));
    }
    std::fs::create_dir_all(dir).map_err(|e| ReplayError::Read(dir.display().to_string(), e.to_string()))?;
    let mut files = BTreeMap::new();
    for (topic, name) in CHANNELS {
        let p = dir.join(name);
        let write = || -> std::io::Result<u64> {
            let mut w = std::io::BufWriter::new(std::fs::File::create(&p)?);
            let Some((cols, _, rows)) = tables.get(topic) else {
                writeln!(w, "log_time_ns")?;
                return Ok(0);
            };
            writeln!(w, "{}", cols.iter().map(|c| cell(c)).collect::<Vec<_>>().join(","))?;
            let mut line = vec![String::new(); cols.len()];
            for r in rows {
                line.iter_mut().for_each(String::clear);
                for (i, x) in r {
                    line[*i] = cell(x);
                }
                writeln!(w, "{}", line.join(","))?;
            }
            w.flush()?;
            Ok(rows.len() as u64)
        };
        let n = write().map_err(|e| ReplayError::Read(p.display().to_string(), e.to_string()))?;
        files.insert(name.to_string(), n);
    }
    Ok(Exported { files, truncated })
}
