//! `track SCRIPT [--config FILE] [--out DIR]`: the paper's tracking experiment (Fig. 13).
//!
//! The script's poses (a `play` script: `{"t": 0, "kappa": ..., "eps": ...}` a line) go
//! through the real controller and virtual bus to the simulated plant ([`SimRun`], in
//! simulated time). Each pose is held until the next one's `t` (the last for one second);
//! at the end of its hold the commanded q (the operator's filtered q, without feedback's
//! correction), the plant's true q and the shape sensor's q are taken. The RMS tracking
//! error is of the true q against the commanded: curvature as the norm of the kappa
//! vector's error [1/m], eps [-], over every pose and section.

use super::LabError;
use super::plot::{Scatter, scatter_fit_svg};
use super::simrun::SimRun;
use crate::config::Config;
use crate::model::Q;
use crate::wire::{QJson, ScriptLine};
use serde::Serialize;
use std::path::Path;

/// How long the last pose is held [s].
const LAST_HOLD_S: f64 = 1.0;

/// One pose's outcome.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// When the pose was commanded \[s\].
    pub t: f64,
    /// The commanded configuration (filtered, without feedback's correction).
    pub q_cmd: Q,
    /// The plant's true configuration at the end of the hold.
    pub q_true: Q,
    /// The shape sensor's last sample at the end of the hold.
    pub q_sensor: Q,
}

/// RMS tracking error of the true q against the commanded.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Rms {
    /// Curvature [1/m] (norm of each section's kappa error).
    pub kappa: f64,
    /// Axial strain [-].
    pub eps: f64,
}

/// Play `script` on `cfg`'s simulated plant; the poses in script order.
pub fn track(cfg: &Config, script: &[ScriptLine]) -> Result<Vec<Pose>, LabError> {
    if script.is_empty() {
        return Err(LabError::Input("the script has no poses".into()));
    }
    if script.iter().any(|l| matches!(l.command.goal, crate::wire::Goal::Tendons(_))) {
        return Err(LabError::Input("track takes curvature poses only (no \"displacements\" lines)".into()));
    }
    let mut run = SimRun::new(cfg)?;
    let t0 = run.t();
    let mut poses = Vec::with_capacity(script.len());
    for (i, line) in script.iter().enumerate() {
        // Wait for the pose's time, then command it.
        run.run(t0 + line.t - run.t());
        run.command(line.command);
        let until = script.get(i + 1).map_or(line.t + LAST_HOLD_S, |n| n.t);
        run.run(t0 + until - run.t());
        let tel = run.telemetry();
        if let Some((_, e)) = tel.command_error {
            return Err(LabError::Failed(format!("pose {} (t = {} s): {e}", i + 1, line.t)));
        }
        let mut q_cmd = tel.q;
        for j in 0..q_cmd.m {
            q_cmd.v[j] -= tel.q_correction.v[j];
        }
        poses.push(Pose { t: line.t, q_cmd, q_true: tel.measured.q, q_sensor: tel.sensor_q });
    }
    Ok(poses)
}

/// The RMS error of `poses`.
pub fn rms(poses: &[Pose]) -> Rms {
    let (mut sk, mut se, mut nk) = (0.0, 0.0, 0usize);
    for p in poses {
        let sm = p.q_cmd.sec_m();
        for j in 0..p.q_cmd.k {
            let (c, t) = (p.q_cmd.section(j, sm), p.q_true.section(j, sm));
            let (kc, kt) = (c.kappa(), t.kappa());
            sk += (kc[0] - kt[0]).powi(2) + (kc[1] - kt[1]).powi(2);
            se += (c.eps() - t.eps()).powi(2);
            nk += 1;
        }
    }
    let n = nk.max(1) as f64;
    Rms { kappa: (sk / n).sqrt(), eps: (se / n).sqrt() }
}

#[derive(Serialize)]
struct PoseJson {
    t: f64,
    q_cmd: QJson,
    q_true: QJson,
    q_sensor: QJson,
}

/// The JSON report: `{"poses": [{"t", "q_cmd", "q_true", "q_sensor"}], "rms": {"kappa", "eps"}}`.
pub fn report(poses: &[Pose]) -> serde_json::Value {
    let list: Vec<PoseJson> = poses
        .iter()
        .map(|p| PoseJson {
            t: p.t,
            q_cmd: QJson::from(&p.q_cmd),
            q_true: QJson::from(&p.q_true),
            q_sensor: QJson::from(&p.q_sensor),
        })
        .collect();
    serde_json::json!({"poses": list, "rms": rms(poses)})
}

/// `track.csv` (one row per pose, section and component) and Fig. 13-style plots in `dir`:
/// `track_kappa.svg` and `track_eps.svg`, the plant's true and the sensor's value against
/// the commanded, with the line of perfect tracking.
pub fn write_outputs(dir: &Path, poses: &[Pose], title: &str) -> Result<(), LabError> {
    std::fs::create_dir_all(dir).map_err(|e| LabError::Input(format!("--out {}: {e}", dir.display())))?;
    let Some(first) = poses.first() else { return Ok(()) };
    let (k, sm) = (first.q_cmd.k, first.q_cmd.sec_m());
    let mut csv = String::from("pose,t,section,component,commanded,true,sensor\n");
    let comps: &[&str] = if sm == 3 { &["kappa_x", "kappa_y", "eps"] } else { &["kappa", "eps"] };
    for (i, p) in poses.iter().enumerate() {
        for j in 0..k {
            for (r, name) in comps.iter().enumerate() {
                let at = j * sm + r;
                csv.push_str(&format!(
                    "{},{},{},{name},{},{},{}\n",
                    i + 1,
                    p.t,
                    j + 1,
                    p.q_cmd.v[at],
                    p.q_true.v[at],
                    p.q_sensor.v[at]
                ));
            }
        }
    }
    let path = dir.join("track.csv");
    std::fs::write(&path, csv).map_err(|e| LabError::failed(path.display(), e))?;
    // Fig. 13: measured against commanded, every pose, section and component pooled, with
    // the line of perfect tracking.
    for (file, what, unit, eps_rows) in
        [("track_kappa.svg", "curvature", "[1/m]", false), ("track_eps.svg", "axial strain eps", "[-]", true)]
    {
        let (mut x, mut yt, mut ys) = (Vec::new(), Vec::new(), Vec::new());
        for p in poses {
            for at in 0..p.q_cmd.m {
                if (at % sm == sm - 1) == eps_rows {
                    x.push(p.q_cmd.v[at]);
                    yt.push(p.q_true.v[at]);
                    ys.push(p.q_sensor.v[at]);
                }
            }
        }
        let r = rms(poses);
        let err = if eps_rows { format!("{:.2e}", r.eps) } else { format!("{:.3} 1/m", r.kappa) };
        let groups = [
            Scatter { name: &format!("plant (true), RMS error {err}"), x: &x, y: &yt, line: (1.0, 0.0) },
            Scatter { name: "shape sensor (line: perfect tracking)", x: &x, y: &ys, line: (1.0, 0.0) },
        ];
        let path = dir.join(file);
        scatter_fit_svg(
            &path,
            &format!("{title}: {what}"),
            &format!("commanded {what} {unit}"),
            &format!("measured {what} {unit}"),
            &groups,
        )
        .map_err(|e| LabError::failed(path.display(), e))?;
    }
    Ok(())
}
