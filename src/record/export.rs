//! `export`: a recording as one CSV per channel, SI units (as recorded), a header row.
//!
//! Each message's JSON object is flattened: nested objects join their keys with `.`, arrays
//! index theirs (`tensions.0`, `q.sections.1.kappa.0`), so a spreadsheet or pandas reads
//! every value in a column of its own. The columns of a channel are its messages' keys in
//! first-seen order, at most [`MAX_COLUMNS`] of them; the keys of a row beyond those go,
//! as one JSON object, into a last column `extra` (so the output grows with the input,
//! never with the product of rows and distinct keys). A value a message lacks is an empty
//! cell. The `/scene` channel (Foxglove drawing primitives) is left out: `/telemetry` has
//! its q.

use super::replay::ReplayError;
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

/// The most columns a channel's CSV has before `extra`: the first keys seen. Our widest
/// channel, `/config` of a 16-tendon design of four sections with every optional key, has
/// 295 (a test keeps it within), `/telemetry` under 250 (100 for eight tendons on two sections); the rest
/// of a row's keys go into `extra`.
pub const MAX_COLUMNS: usize = 512;

/// One message's row: (column, cell text) for its keys that have a column, and its keys
/// past [`MAX_COLUMNS`] with their values.
struct Row {
    cells: Vec<(usize, String)>,
    extra: Option<serde_json::Map<String, Value>>,
}

/// One channel's table: its columns in first-seen order, their index, and its rows.
#[derive(Default)]
struct Table {
    cols: Vec<String>,
    index: std::collections::HashMap<String, usize>,
    rows: Vec<Row>,
}

impl Table {
    fn push(&mut self, cells: Vec<(String, Value)>) {
        let mut row_cells = Vec::with_capacity(cells.len());
        let mut extra: Option<serde_json::Map<String, Value>> = None;
        for (k, v) in cells {
            let i = match self.index.get(&k) {
                Some(&i) => Some(i),
                None if self.cols.len() < MAX_COLUMNS => {
                    self.cols.push(k.clone());
                    self.index.insert(k.clone(), self.cols.len() - 1);
                    Some(self.cols.len() - 1)
                }
                None => None,
            };
            match i {
                Some(i) => row_cells.push((i, text(&v))),
                None => {
                    extra.get_or_insert_with(serde_json::Map::new).insert(k, v);
                }
            }
        }
        self.rows.push(Row { cells: row_cells, extra });
    }

    /// The name of the `extra` column: `extra`, or with `_` before it while a key has that name.
    fn extra_name(&self) -> String {
        let mut name = "extra".to_string();
        while self.index.contains_key(&name) {
            name.insert(0, '_');
        }
        name
    }
}

/// `v` as a list of (flattened key, scalar value).
fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, Value)>) {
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
        other => out.push((prefix.to_string(), other.clone())),
    }
}

/// A scalar's cell text: a string as it is, null empty, a number or a boolean as JSON writes it.
fn text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Null => String::new(),
        other => other.to_string(),
    }
}

fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

/// Export the recording at `path` into `dir` (created if missing).
pub fn export(path: &Path, dir: &Path) -> Result<Exported, ReplayError> {
    // Per channel: the columns, and the rows.
    let mut tables: BTreeMap<&str, Table> = BTreeMap::new();
    let pass = super::reader::messages(path, |topic, log_time, data| {
        let Some(&(topic, _)) = CHANNELS.iter().find(|(t, _)| *t == topic) else { return Ok(()) };
        let Ok(v) = serde_json::from_slice::<Value>(data) else { return Ok(()) };
        let mut cells = vec![("log_time_ns".to_string(), Value::from(log_time))];
        flatten("", &v, &mut cells);
        tables.entry(topic).or_default().push(cells);
        Ok(())
    })?;
    std::fs::create_dir_all(dir).map_err(|e| ReplayError::Read(dir.display().to_string(), e.to_string()))?;
    let mut files = BTreeMap::new();
    for (topic, name) in CHANNELS {
        let p = dir.join(name);
        let write = || -> std::io::Result<u64> {
            let mut w = std::io::BufWriter::new(std::fs::File::create(&p)?);
            let Some(t) = tables.get(topic) else {
                writeln!(w, "log_time_ns")?;
                return Ok(0);
            };
            let extra = t.rows.iter().any(|r| r.extra.is_some());
            let mut header: Vec<String> = t.cols.iter().map(|c| cell(c)).collect();
            if extra {
                header.push(cell(&t.extra_name()));
            }
            writeln!(w, "{}", header.join(","))?;
            let mut line = vec![String::new(); t.cols.len() + usize::from(extra)];
            for r in &t.rows {
                line.iter_mut().for_each(String::clear);
                for (i, v) in &r.cells {
                    line[*i] = cell(v);
                }
                if let Some(x) = &r.extra {
                    line[t.cols.len()] = cell(&serde_json::to_string(x).map_err(std::io::Error::other)?);
                }
                writeln!(w, "{}", line.join(","))?;
            }
            w.flush()?;
            Ok(t.rows.len() as u64)
        };
        let n = write().map_err(|e| ReplayError::Read(p.display().to_string(), e.to_string()))?;
        files.insert(name.to_string(), n);
    }
    Ok(Exported { files, truncated: pass.truncated })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// Every key of our widest channel has a column of its own: `/config` of a design of 16
    /// tendons with every optional key, four sections and eight buses, the plant on.
    #[test]
    fn our_widest_channel_fits_in_the_columns() {
        let mut c = serde_json::to_value(crate::config::Config::default_config()).unwrap();
        let tendon = json!({"name": "t", "position": [0.001, -0.001], "stiffness": 5000.0, "length": 0.8,
            "node_id": 1, "section": 4, "bus": 7, "gear_ratio": 116.0, "counts_per_rev": 4000.0,
            "pulley_radius": 0.004, "direction": -1, "homing_offset": 10});
        let section = json!({"name": "s", "bending_stiffness": 1e-4, "axial_stiffness": 100.0,
            "bending_length": 0.05, "axial_length": 0.05, "max_curvature": 40.0});
        c["manipulator"]["tendons"] = json!(vec![tendon; crate::config::MAX_TENDONS]);
        c["manipulator"]["sections"] = json!(vec![section; crate::config::MAX_SECTIONS]);
        c["can"]["interfaces"] = json!(["can0", "can1", "can2", "can3", "can4", "can5", "can6", "can7"]);
        c["simulation"] = json!({"friction": 0.1, "capstan_mu": 0.1, "shaft_bend": 1.0, "stiffness_error": 0.1,
            "sensor_hz": 40.0, "sensor_noise": [0.5, 0.0005], "seed": 1});
        let mut cells = vec![("log_time_ns".to_string(), json!(0))];
        flatten("", &json!({"cycle": 0, "config": c}), &mut cells);
        assert!(cells.len() > 250 && cells.len() < MAX_COLUMNS, "{} columns", cells.len());
        let mut t = Table::default();
        t.push(cells);
        assert!(t.rows[0].extra.is_none(), "no key of ours in extra");
    }

    /// Past [`MAX_COLUMNS`] distinct keys a row's further keys land in its `extra` object.
    #[test]
    fn keys_past_the_columns_go_into_extra() {
        let mut t = Table::default();
        for i in 0..MAX_COLUMNS + 10 {
            let mut cells = Vec::new();
            flatten("", &json!({"cycle": i, format!("k{i}"): i}), &mut cells);
            t.push(cells);
        }
        assert_eq!(t.cols.len(), MAX_COLUMNS);
        assert_eq!(t.extra_name(), "extra");
        let last = t.rows.last().unwrap();
        assert_eq!(last.cells.len(), 1, "cycle has its column");
        let k = format!("k{}", MAX_COLUMNS + 9);
        assert_eq!(last.extra.as_ref().unwrap()[&k], json!(MAX_COLUMNS + 9));
        assert!(t.rows[0].extra.is_none());
    }
}
