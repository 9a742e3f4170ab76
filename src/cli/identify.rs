//! `identify [--data FILE.csv] [--out DIR]`: the paper's stiffness identification
//! (Section II-C, Fig. 6) of [`crate::lab::identify`], on the points of a CSV file or of
//! the protocol run on the simulated plant ([`crate::lab::protocol`]).

use super::error::CliError;
use super::io::{load, say};
use crate::lab::LabError;
use crate::lab::identify::{fit, read_csv, write_outputs};
use crate::lab::protocol::identify_on_plant;
use std::path::Path;

/// The points of `data` ([`read_csv`]) or, without it, of the protocol run on the
/// simulated plant of the configuration at `config` (or the compiled-in default);
/// [`fit`]ted, written to `out` when given ([`write_outputs`]), and printed on stdout as
/// one JSON object ([`Identified`](crate::lab::identify::Identified)). A fit error names
/// the file.
pub fn identify(config: Option<&Path>, data: Option<&Path>, out: Option<&Path>) -> Result<(), CliError> {
    let (points, source) = match data {
        Some(path) => (read_csv(path)?, path.display().to_string()),
        None => {
            let cfg = load(config)?;
            (identify_on_plant(&cfg)?, "the simulated plant".to_string())
        }
    };
    let fitted = fit(&points).map_err(|e| match e {
        LabError::Input(m) => LabError::Input(format!("{source}: {m}")),
        e => e,
    })?;
    if let Some(dir) = out {
        write_outputs(dir, &points, &fitted)?;
    }
    say(&(serde_json::to_string(&fitted).expect("an identification serialises") + "\n"))
}
