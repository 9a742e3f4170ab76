//! The configuration check, [`Config::validate`]: one function per section, each pushing a
//! [`ConfigIssue`] per bad value, named by its key path (the server shows each message beside
//! its form field). Sections are checked in document order, so issues come out in that order.
//!
//! Every numeric key has a physical range (generous for real catheters and lab rigs), taken
//! with its unit from the table of keys ([`super::keys`]), and checked as positive
//! containment so that NaN fails. Beyond the single values, `targets` refuses a design
//! whose motor targets could leave the drives' i32 position range. The mechanics and the
//! bus are asked, not re-derived: D's rank is [`rank::full_row_rank`], the bus load
//! [`timing::bus_load`].

use super::error::issue;
use super::keys::{
    Key, MAX_SECTIONS, MAX_TENDONS, can as can_keys, controller as ck, drive as dk, manipulator as mk, ros2 as rk,
    section as sk, server as svk, simulation as simk, tendon as tk,
};
use super::reference::bound;
use super::{
    AxialStrain, Config, ConfigError, ConfigIssue, ControllerConfig, DriveConfig, ManipulatorConfig, Position,
    ResolverKind, Ros2Config, ServerConfig, SimulationConfig, TendonConfig,
};
use crate::can::{MAX_BUSES, timing};
use crate::model::rank;
use std::net::SocketAddr;

impl Config {
    /// Check every value; report each bad one by its key path.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut out = Vec::new();
        let n = self.n_tendons();
        let spatial = self.is_spatial();
        manipulator(&mut out, &self.manipulator, spatial);
        drive(&mut out, &self.drive);
        controller(&mut out, &self.controller, n, rows(spatial) * self.n_sections());
        if out.is_empty() {
            targets(&mut out, self);
        }
        if out.is_empty() {
            ceiling_holds_straight(&mut out, self);
        }
        bus(&mut out, self);
        server(&mut out, &self.server, self.controller.rate_hz);
        simulation(&mut out, &self.simulation);
        ros2(&mut out, &self.ros2, self.controller.rate_hz);
        if out.is_empty() { Ok(()) } else { Err(ConfigError::Invalid(out)) }
    }
}

pub use super::keys::TARGET_LIMIT;

// The ranges of the table of keys under the names validation has always given them
// (`config::validate::MAX_TIP_STEP`): each is the table's, nothing more.

/// `manipulator.bending_stiffness` Kb [N m^2].
pub const BENDING_STIFFNESS: (f64, f64) = mk::BENDING_STIFFNESS.range();
/// `manipulator.axial_stiffness` Ka \[N\].
pub const AXIAL_STIFFNESS: (f64, f64) = mk::AXIAL_STIFFNESS.range();
/// `manipulator.bending_length`, `manipulator.axial_length`, `tendons[].length` \[m\].
pub const LENGTH: (f64, f64) = mk::BENDING_LENGTH.range();
/// Each coordinate of `tendons[].position` \[m\].
pub const POSITION: (f64, f64) = tk::POSITION.range();
/// `tendons[].stiffness` Kt, the tendon's EA \[N\].
pub const TENDON_STIFFNESS: (f64, f64) = tk::STIFFNESS.range();
/// `gear_ratio` [motor turns per pulley turn].
pub const GEAR_RATIO: (f64, f64) = dk::GEAR_RATIO.range();
/// `counts_per_rev` [counts/rev].
pub const COUNTS_PER_REV: (f64, f64) = dk::COUNTS_PER_REV.range();
/// `pulley_radius` \[m\].
pub const PULLEY_RADIUS: (f64, f64) = dk::PULLEY_RADIUS.range();
/// `drive.heartbeat_ms` \[ms\].
pub const HEARTBEAT_MS: (i64, i64) = dk::HEARTBEAT_MS.int_range();
/// `drive.following_error_limit` \[counts\].
pub const FOLLOWING_ERROR: (i64, i64) = dk::FOLLOWING_ERROR_LIMIT.int_range();
/// `drive.max_velocity` [counts/s].
pub const MAX_VELOCITY: (f64, f64) = dk::MAX_VELOCITY.range();
/// `drive.max_acceleration` [counts/s^2].
pub const MAX_ACCELERATION: (f64, f64) = dk::MAX_ACCELERATION.range();
/// `controller.rate_hz` \[Hz\].
pub const RATE_HZ: (i64, i64) = ck::RATE_HZ.int_range();
/// `controller.axial_strain` [-], half-open [lo, hi).
pub const AXIAL_STRAIN: (f64, f64) = ck::AXIAL_STRAIN.range();
/// `controller.max_curvature` [1/m].
pub const MAX_CURVATURE: (f64, f64) = ck::MAX_CURVATURE.range();
/// `controller.min_tension` \[N\].
pub const MIN_TENSION: (f64, f64) = ck::MIN_TENSION.range();
/// `controller.max_tension` \[N\] (or "none").
pub const MAX_TENSION: (f64, f64) = ck::MAX_TENSION.range();
/// `controller.command_timeout_ms` \[ms\].
pub const COMMAND_TIMEOUT_MS: (i64, i64) = ck::COMMAND_TIMEOUT_MS.int_range();
/// `controller.max_tendon_speed` [m/s].
pub const MAX_TENDON_SPEED: (f64, f64) = ck::MAX_TENDON_SPEED.range();
/// `simulation.friction` \[N\].
pub const FRICTION: (f64, f64) = simk::FRICTION.range();
/// `simulation.capstan_mu` [-].
pub const CAPSTAN_MU: (f64, f64) = simk::CAPSTAN_MU.range();
/// `simulation.shaft_bend` \[rad\]: up to four full turns of shaft.
pub const SHAFT_BEND: (f64, f64) = simk::SHAFT_BEND.range();
/// `simulation.stiffness_error` [-]: below 1, so every plant stiffness stays positive.
pub const STIFFNESS_ERROR: (f64, f64) = simk::STIFFNESS_ERROR.range();
/// `simulation.sensor_hz` \[Hz\].
pub const SENSOR_HZ: (f64, f64) = simk::SENSOR_HZ.range();
/// `simulation.sensor_noise` [1/m, -].
pub const SENSOR_NOISE: [(f64, f64); 2] = [simk::SENSOR_NOISE_KAPPA.range(), simk::SENSOR_NOISE_EPS.range()];
/// `controller.feedback_gain` [1/s].
pub const FEEDBACK_GAIN: (f64, f64) = ck::FEEDBACK_GAIN.range();
/// `controller.feedback_limit` [1/m, -].
pub const FEEDBACK_LIMIT: [(f64, f64); 2] = [ck::FEEDBACK_LIMIT_KAPPA.range(), ck::FEEDBACK_LIMIT_EPS.range()];
/// `controller.sensor_timeout_ms` \[ms\].
pub const SENSOR_TIMEOUT_MS: (i64, i64) = ck::SENSOR_TIMEOUT_MS.int_range();
/// `controller.motion_scale` [-].
pub const MOTION_SCALE: (f64, f64) = ck::MOTION_SCALE.range();
/// `controller.max_tip_step` \[m\].
pub const MAX_TIP_STEP: (f64, f64) = ck::MAX_TIP_STEP.range();
/// `controller.ik_budget_us` \[us\].
pub const IK_BUDGET_US: (i64, i64) = ck::IK_BUDGET_US.int_range();
/// `controller.sensor_filter_ms` \[ms\].
pub const SENSOR_FILTER_MS: (i64, i64) = ck::SENSOR_FILTER_MS.int_range();
/// `controller.sensor_max_rate` [1/m per s, 1/s].
pub const SENSOR_MAX_RATE: [(f64, f64); 2] = [ck::SENSOR_MAX_RATE_KAPPA.range(), ck::SENSOR_MAX_RATE_EPS.range()];
/// `controller.sensor_max_error` [1/m, -].
pub const SENSOR_MAX_ERROR: [(f64, f64); 2] = [ck::SENSOR_MAX_ERROR_KAPPA.range(), ck::SENSOR_MAX_ERROR_EPS.range()];
/// `server.telemetry_hz` \[Hz\].
pub const TELEMETRY_HZ: (i64, i64) = svk::TELEMETRY_HZ.int_range();
/// `server.max_clients`.
pub const MAX_CLIENTS: (i64, i64) = svk::MAX_CLIENTS.int_range();
/// `server.recordings_dir`: the longest path \[bytes\] (Linux's PATH_MAX).
pub const RECORDINGS_DIR_BYTES: usize = svk::RECORDINGS_DIR_BYTES;

/// `pattern` (a key path with `[]`) at element `i`: `manipulator.sections[1].axial_length`.
fn at(pattern: &str, i: usize) -> String {
    pattern.replacen("[]", &format!("[{i}]"), 1)
}

/// Rows m of D: 2 planar, 3 spatial; also the fewest tendons a design needs.
fn rows(spatial: bool) -> usize {
    if spatial { 3 } else { 2 }
}

/// `[manipulator]`: the one-section scalars or the list of sections (never both), each
/// tendon, and D's rank section by section.
fn manipulator(out: &mut Vec<ConfigIssue>, m: &ManipulatorConfig, spatial: bool) {
    let scalars = [m.bending_stiffness, m.axial_stiffness, m.bending_length, m.axial_length];
    let keys = [mk::BENDING_STIFFNESS, mk::AXIAL_STIFFNESS, mk::BENDING_LENGTH, mk::AXIAL_LENGTH];
    let section_keys = [sk::BENDING_STIFFNESS, sk::AXIAL_STIFFNESS, sk::BENDING_LENGTH, sk::AXIAL_LENGTH];
    if m.sections.is_empty() {
        for (v, key) in scalars.into_iter().zip(&keys) {
            match v {
                Some(v) => number(out, key, v),
                None => out.push(issue(key.path, "missing key (or give [[manipulator.sections]])")),
            }
        }
    } else {
        for (key, v) in keys.iter().zip(scalars) {
            if v.is_some() {
                out.push(issue(
                    key.path,
                    "give either the [manipulator] scalars (one section) or [[manipulator.sections]], not both",
                ));
            }
        }
        if m.sections.len() > MAX_SECTIONS {
            out.push(issue(
                "manipulator.sections",
                format!("at most {MAX_SECTIONS} sections, got {}", m.sections.len()),
            ));
        }
        for (j, sec) in m.sections.iter().enumerate() {
            let p = |k: &str| format!("manipulator.sections[{j}].{k}");
            let values = [sec.bending_stiffness, sec.axial_stiffness, sec.bending_length, sec.axial_length];
            for (v, key) in values.into_iter().zip(&section_keys) {
                within(out, &at(key.path, j), v, key);
            }
            if let Some(k) = sec.max_curvature {
                within(out, &p("max_curvature"), k, &sk::MAX_CURVATURE);
            }
            if sec.name.as_deref().is_some_and(|n| n.trim().is_empty()) {
                out.push(issue(p("name"), "must not be empty (or leave it out)"));
            }
        }
    }
    let k = m.n_sections();
    let rows = rows(spatial);
    if m.tendons.len() < rows * k.min(MAX_SECTIONS) || m.tendons.len() > MAX_TENDONS {
        out.push(issue(
            "manipulator.tendons",
            format!(
                "a {} design of {k} section{} needs between {} and {MAX_TENDONS} tendons, got {}",
                if spatial { "spatial" } else { "planar" },
                if k == 1 { "" } else { "s" },
                rows * k,
                m.tendons.len()
            ),
        ));
    }
    let mut positions_ok = true;
    for (i, t) in m.tendons.iter().enumerate() {
        positions_ok &= tendon(out, i, t, &m.tendons[..i], spatial);
        if let Some(s) = t.section {
            if !(1..=k).contains(&usize::from(s)) {
                let list = if m.sections.is_empty() { "a one-section design has only section 1" } else { "" };
                out.push(issue(
                    format!("manipulator.tendons[{i}].section"),
                    if list.is_empty() {
                        format!("must be a section 1..={k} (1 is the base), got {s}")
                    } else {
                        format!("{list}, got {s}")
                    },
                ));
                positions_ok = false;
            }
        }
    }
    if !positions_ok || m.tendons.len() < rows {
        return;
    }
    // D is block upper triangular in the sections (a tendon loads its own section and every
    // one before it), so it has full row rank exactly when each section's own tendons give
    // that section's rows full rank.
    for j in 1..=k {
        let own: Vec<TendonConfig> =
            m.tendons.iter().enumerate().filter(|(i, _)| m.section_of(*i) == j).map(|(_, t)| t.clone()).collect();
        if own.len() >= rows && rank_ok(&own, spatial) {
            continue;
        }
        let (path, what) = if m.sections.is_empty() {
            ("manipulator.tendons".to_string(), "D must have full row rank:")
        } else {
            (format!("manipulator.sections[{}]", j - 1), "needs tendons that span its curvature and strain:")
        };
        out.push(issue(
            path,
            if spatial {
                format!("{what} at least three of the tendons that end in it, not all on one line")
            } else {
                format!("{what} at least two of the tendons that end in it, at different positions")
            },
        ));
    }
}

/// `[[manipulator.tendons]]` number `i` (after `earlier`); false when its position is unusable.
fn tendon(out: &mut Vec<ConfigIssue>, i: usize, t: &TendonConfig, earlier: &[TendonConfig], spatial: bool) -> bool {
    let prefix = format!("manipulator.tendons[{i}]");
    let p = |k: &str| format!("{prefix}.{k}");
    if t.name.trim().is_empty() {
        out.push(issue(p("name"), "must not be empty"));
    } else if earlier.iter().any(|o| o.name == t.name) {
        out.push(issue(p("name"), format!("duplicate tendon name {:?}", t.name)));
    }
    let mut position_ok = true;
    let (lo, hi) = tk::POSITION.range();
    let coords = match t.position {
        Position::Planar(d) => vec![d],
        Position::Spatial([x, y]) => vec![x, y],
    };
    if let Some(bad) = coords.iter().find(|c| !(lo..=hi).contains(*c)) {
        out.push(issue(
            p("position"),
            format!(
                "each coordinate must be in [{}, {}] {} of the centroid, got {bad}",
                bound(lo),
                bound(hi),
                tk::POSITION.unit
            ),
        ));
        position_ok = false;
    }
    if matches!(t.position, Position::Spatial(_)) != spatial {
        out.push(issue(p("position"), "every tendon must be planar (a number) or every tendon spatial ([x, y])"));
        position_ok = false;
    }
    within(out, &p("stiffness"), t.stiffness, &tk::STIFFNESS);
    within(out, &p("length"), t.length, &tk::LENGTH);
    let (lo, hi) = tk::NODE_ID.int_range();
    if !(lo..=hi).contains(&i64::from(t.node_id)) {
        out.push(issue(p("node_id"), format!("must be a CANopen node id {lo}..={hi}, got {}", t.node_id)));
    } else if earlier.iter().any(|o| o.node_id == t.node_id) {
        out.push(issue(p("node_id"), format!("node id {} is used by another tendon", t.node_id)));
    }
    overridable(out, &prefix, t.gear_ratio, t.counts_per_rev, t.pulley_radius, t.direction, t.homing_offset);
    eds_name(out, &format!("{prefix}.eds"), t.eds.as_deref());
    position_ok
}

/// Whether the tendons' positions give D full row rank (see [`rank::full_row_rank`]).
fn rank_ok(tendons: &[TendonConfig], spatial: bool) -> bool {
    let pts: Vec<[f64; 2]> = tendons
        .iter()
        .map(|t| match t.position {
            Position::Planar(d) => [d, 0.0],
            Position::Spatial(p) => p,
        })
        .collect();
    rank::full_row_rank(&pts, spatial)
}

/// `[drive]`: the defaults every tendon may override, then the drive-wide limits.
fn drive(out: &mut Vec<ConfigIssue>, d: &DriveConfig) {
    overridable(
        out,
        "drive",
        Some(d.gear_ratio),
        Some(d.counts_per_rev),
        Some(d.pulley_radius),
        Some(d.direction),
        Some(d.homing_offset),
    );
    whole(out, &dk::HEARTBEAT_MS, d.heartbeat_ms.into());
    whole(out, &dk::FOLLOWING_ERROR_LIMIT, d.following_error_limit.into());
    number(out, &dk::MAX_VELOCITY, d.max_velocity);
    number(out, &dk::MAX_ACCELERATION, d.max_acceleration);
    whole(out, &dk::SDO_TIMEOUT_MS, d.sdo_timeout_ms.into());
    whole(out, &dk::BOOT_TIMEOUT_MS, d.boot_timeout_ms.into());
    whole(out, &dk::HOMING_TIMEOUT_MS, d.homing_timeout_ms.into());
    eds_name(out, dk::EDS.path, d.eds.as_deref());
}

/// An EDS file name at `path` (`drive.eds` or a tendon's), when given.
fn eds_name(out: &mut Vec<ConfigIssue>, path: &str, eds: Option<&str>) {
    if let Some(eds) = eds {
        if eds.trim().is_empty() || eds.len() > 4096 || eds.chars().any(char::is_control) {
            out.push(issue(path, "must be a file name or path of at most 4096 bytes, no control characters"));
        }
    }
}

/// The drive values a tendon may override, under `prefix` (`drive` or a tendon's path): each
/// one given is checked the same way wherever it is written.
fn overridable(
    out: &mut Vec<ConfigIssue>,
    prefix: &str,
    gear_ratio: Option<f64>,
    counts_per_rev: Option<f64>,
    pulley_radius: Option<f64>,
    direction: Option<i8>,
    homing_offset: Option<i32>,
) {
    let p = |k: &str| format!("{prefix}.{k}");
    if let Some(v) = gear_ratio {
        within(out, &p("gear_ratio"), v, &dk::GEAR_RATIO);
    }
    if let Some(v) = counts_per_rev {
        within(out, &p("counts_per_rev"), v, &dk::COUNTS_PER_REV);
    }
    if let Some(v) = pulley_radius {
        within(out, &p("pulley_radius"), v, &dk::PULLEY_RADIUS);
    }
    if let Some(v) = direction {
        if v != 1 && v != -1 {
            out.push(issue(p("direction"), format!("must be +1 or -1, got {v}")));
        }
    }
    if let Some(v) = homing_offset {
        within_int(out, &p("homing_offset"), v.into(), &dk::HOMING_OFFSET);
    }
}

/// `[controller]`, for `n` tendons of a design whose D has `rows` rows.
fn controller(out: &mut Vec<ConfigIssue>, c: &ControllerConfig, n: usize, rows: usize) {
    whole(out, &ck::RATE_HZ, c.rate_hz.into());
    if c.resolver == ResolverKind::Unique && n != rows {
        out.push(issue(
            "controller.resolver",
            format!("\"unique\" needs a square D: {rows} tendons for this design, got {n}"),
        ));
    }
    if let AxialStrain::Value(e) = c.axial_strain {
        let (lo, hi) = ck::AXIAL_STRAIN.range();
        if !(lo..hi).contains(&e) {
            out.push(issue(
                ck::AXIAL_STRAIN.path,
                format!("must be in [{}, {}) or \"auto\", got {e}", bound(lo), bound(hi)),
            ));
        }
    }
    number(out, &ck::MAX_CURVATURE, c.max_curvature);
    number(out, &ck::MIN_TENSION, c.min_tension);
    if let Some(t) = c.max_tension {
        let (lo, hi) = ck::MAX_TENSION.range();
        if !(lo..=hi).contains(&t) {
            out.push(issue(
                ck::MAX_TENSION.path,
                format!(
                    "must be in [{}, {}] {} or \"none\" (no ceiling), got {t}",
                    bound(lo),
                    bound(hi),
                    ck::MAX_TENSION.unit
                ),
            ));
        } else if c.min_tension.is_finite() && t <= c.min_tension {
            out.push(issue(
                "controller.max_tension",
                format!("must exceed controller.min_tension ({})", c.min_tension),
            ));
        }
    }
    whole(out, &ck::COMMAND_TIMEOUT_MS, c.command_timeout_ms.into());
    number(out, &ck::MAX_TENDON_SPEED, c.max_tendon_speed);
    number(out, &ck::FEEDBACK_GAIN, c.feedback_gain);
    number(out, &ck::FEEDBACK_LIMIT_KAPPA, c.feedback_limit[0]);
    number(out, &ck::FEEDBACK_LIMIT_EPS, c.feedback_limit[1]);
    whole(out, &ck::SENSOR_TIMEOUT_MS, c.sensor_timeout_ms.into());
    number(out, &ck::SENSOR_MAX_RATE_KAPPA, c.sensor_max_rate[0]);
    number(out, &ck::SENSOR_MAX_RATE_EPS, c.sensor_max_rate[1]);
    number(out, &ck::SENSOR_MAX_ERROR_KAPPA, c.sensor_max_error[0]);
    number(out, &ck::SENSOR_MAX_ERROR_EPS, c.sensor_max_error[1]);
    whole(out, &ck::SENSOR_FILTER_MS, c.sensor_filter_ms.into());
    number(out, &ck::FEEDBACK_DEADBAND_KAPPA, c.feedback_deadband[0]);
    number(out, &ck::FEEDBACK_DEADBAND_EPS, c.feedback_deadband[1]);
    number(out, &ck::MOTION_SCALE, c.motion_scale);
    number(out, &ck::MAX_TIP_STEP, c.max_tip_step);
    whole(out, &ck::IK_BUDGET_US, c.ik_budget_us.into());
    if c.rate_hz > 0 && u64::from(c.spin_margin_us) * u64::from(c.rate_hz) >= 1_000_000 {
        out.push(issue(
            ck::SPIN_MARGIN_US.path,
            format!("must be shorter than one control period, in [0, 1e6 / rate_hz) us, got {}", c.spin_margin_us),
        ));
    }
}

/// `[simulation]`: the plant's non-idealities.
fn simulation(out: &mut Vec<ConfigIssue>, s: &SimulationConfig) {
    number(out, &simk::FRICTION, s.friction);
    number(out, &simk::CAPSTAN_MU, s.capstan_mu);
    number(out, &simk::SHAFT_BEND, s.shaft_bend);
    number(out, &simk::STIFFNESS_ERROR, s.stiffness_error);
    number(out, &simk::SENSOR_HZ, s.sensor_hz);
    number(out, &simk::SENSOR_NOISE_KAPPA, s.sensor_noise[0]);
    number(out, &simk::SENSOR_NOISE_EPS, s.sensor_noise[1]);
}

/// Every tendon's motor targets must stay inside the drives' i32 position range with margin:
/// the largest tendon travel the mechanics can ask (eq. 28 bounded term by term: bending
/// |position| max_curvature bending_length, a section compressed by at most its whole
/// axial_length, a tendon stretched by at most its own length) times its counts per metre,
/// plus its homing offset, must be at most [`TARGET_LIMIT`]. Reported at the tendon when it
/// overrides a drive value, else once at `drive` for the worst tendon.
fn targets(out: &mut Vec<ConfigIssue>, cfg: &Config) {
    let m = &cfg.manipulator;
    let sections = m.section_configs();
    let mut shared: Option<(usize, f64, f64, f64)> = None;
    for (i, t) in m.tendons.iter().enumerate() {
        let r = match t.position {
            Position::Planar(d) => d.abs(),
            Position::Spatial([x, y]) => x.hypot(y),
        };
        // Through every section it runs through, base to its own.
        let travel = sections[..m.section_of(i)]
            .iter()
            .map(|s| r * s.max_curvature.unwrap_or(cfg.controller.max_curvature) * s.bending_length + s.axial_length)
            .sum::<f64>()
            + t.length;
        let d = cfg.drive_params(i);
        let cpm = d.counts_per_metre().abs();
        let reach = (travel * cpm).ceil() + f64::from(d.homing_offset).abs();
        if (0.0..=f64::from(TARGET_LIMIT)).contains(&reach) {
            continue;
        }
        let overrides = t.gear_ratio.is_some()
            || t.counts_per_rev.is_some()
            || t.pulley_radius.is_some()
            || t.homing_offset.is_some();
        if overrides {
            out.push(issue(format!("manipulator.tendons[{i}]"), reach_message(travel, cpm, d.homing_offset, reach)));
        } else if shared.is_none_or(|(_, _, _, worst)| reach > worst) {
            shared = Some((i, travel, cpm, reach));
        }
    }
    if let Some((i, travel, cpm, reach)) = shared {
        let msg = reach_message(travel, cpm, cfg.drive.homing_offset, reach);
        out.push(issue("drive", format!("{msg} (tendon {i}, {:?})", m.tendons[i].name)));
    }
}

/// `controller.max_tension` must hold the straight pose: with `min_tension` on a section
/// whose tendons all lie on one side, the floor alone bends it, and holding the design
/// straight (or as straight as it can be, at its least strains) may need more than the
/// ceiling. The input filter's last resort is that pose, so such a ceiling would be
/// exceeded at rest, and is refused here instead.
fn ceiling_holds_straight(out: &mut Vec<ConfigIssue>, cfg: &Config) {
    let c = &cfg.controller;
    let Some(hi) = c.max_tension else { return };
    if !(c.min_tension > 0.0) {
        return; // tau = 0 holds the straight pose
    }
    // A model that cannot be built or solved is reported where it is used (e.g. the
    // `unique` resolver on a design with n != m).
    let Ok(mut model) = crate::model::Model::from_config(cfg, None) else { return };
    let straight = crate::model::Q::zeros_sections(model.man.k, model.man.sec_m);
    let Ok(s) = model.solve(&straight) else { return };
    if s.max_tension > hi * (1.0 + 1e-9) {
        out.push(issue(
            "controller.max_tension",
            format!(
                "{hi} N cannot be held: this design needs {:.4} N when straight (min_tension {} N pulls on a \
                 section whose tendons all lie on one side, and other tendons must hold it); raise max_tension \
                 above that or lower min_tension",
                s.max_tension, c.min_tension
            ),
        ));
    }
}

fn reach_message(travel: f64, cpm: f64, home: i32, reach: f64) -> String {
    format!(
        "motor targets could reach {reach:.3e} counts (travel {travel:.4} m = |position| max_curvature \
         bending_length + axial_length + length, times {cpm:.4e} counts/m = gear_ratio counts_per_rev / \
         (2 pi pulley_radius), plus |homing_offset| {}), beyond the limit of {TARGET_LIMIT} counts (half \
         the drives' i32 range): lower gear_ratio or counts_per_rev, or raise pulley_radius",
        home.unsigned_abs()
    )
}

/// `[can]`: one of `interface` / `interfaces`, every tendon's `bus` within the list, and
/// the load each bus takes at the control rate with its drives (reported against
/// `controller.rate_hz`, the value an operator would lower).
fn bus(out: &mut Vec<ConfigIssue>, cfg: &Config) {
    let (b, c) = (&cfg.can, &cfg.controller);
    const IFNAME: usize = can_keys::IFNAME_BYTES;
    let name_ok = |s: &str| !s.trim().is_empty() && s.len() <= IFNAME;
    let mut names_ok = true;
    match (&b.interface, &b.interfaces) {
        (Some(_), Some(_)) => {
            names_ok = false;
            out.push(issue(
                can_keys::INTERFACES.path,
                "give can.interface (one bus) or can.interfaces (several), not both",
            ));
        }
        (None, None) => {
            names_ok = false;
            out.push(issue(
                can_keys::INTERFACE.path,
                "missing: give can.interface (one bus) or can.interfaces (several)",
            ));
        }
        (Some(one), None) => {
            if !name_ok(one) {
                out.push(issue(
                    can_keys::INTERFACE.path,
                    format!("must be an interface name of 1 to {IFNAME} characters"),
                ));
            }
        }
        (None, Some(list)) => {
            if !(1..=MAX_BUSES).contains(&list.len()) {
                names_ok = false;
                out.push(issue(
                    can_keys::INTERFACES.path,
                    format!("must list 1 to {MAX_BUSES} interfaces, got {}", list.len()),
                ));
            }
            for (i, n) in list.iter().enumerate().take(MAX_BUSES) {
                if !name_ok(n) {
                    out.push(issue(
                        format!("can.interfaces[{i}]"),
                        format!("must be an interface name of 1 to {IFNAME} characters"),
                    ));
                } else if list[..i].contains(n) {
                    out.push(issue(
                        format!("can.interfaces[{i}]"),
                        format!("{n:?} is listed twice: one bus per interface"),
                    ));
                }
            }
        }
    }
    let n_buses = b.interfaces.as_ref().map_or(1, Vec::len);
    let mut buses_ok = names_ok;
    for (i, t) in cfg.manipulator.tendons.iter().enumerate() {
        if let Some(bus) = t.bus.filter(|&bus| usize::from(bus) >= n_buses) {
            buses_ok = false;
            let has = match &b.interfaces {
                Some(_) if n_buses == 0 => "can.interfaces lists none".to_string(),
                Some(_) => format!("can.interfaces has {n_buses}, so 0 to {}", n_buses - 1),
                None => "can.interface is one bus, bus 0; list several in can.interfaces".to_string(),
            };
            out.push(issue(format!("manipulator.tendons[{i}].bus"), format!("bus {bus} has no interface ({has})")));
        }
    }
    let (lo, hi) = can_keys::MASTER_NODE_ID.int_range();
    if !(lo..=hi).contains(&i64::from(b.master_node_id)) {
        out.push(issue(can_keys::MASTER_NODE_ID.path, format!("must be in [{lo}, {hi}], got {}", b.master_node_id)));
    } else if let Some(i) = cfg.manipulator.tendons.iter().position(|t| t.node_id == b.master_node_id) {
        out.push(issue(
            can_keys::MASTER_NODE_ID.path,
            format!(
                "{} is the node id of manipulator.tendons[{i}]'s drive: the master needs a node id of its own",
                b.master_node_id
            ),
        ));
    }
    let (lo, hi) = can_keys::BITRATE.int_range();
    let (rate_lo, rate_hi) = ck::RATE_HZ.int_range();
    if !(lo..=hi).contains(&i64::from(b.bitrate)) {
        out.push(issue(
            can_keys::BITRATE.path,
            format!("must be in [{lo}, {hi}] {}, got {}", can_keys::BITRATE.unit, b.bitrate),
        ));
    } else if (rate_lo..=rate_hi).contains(&i64::from(c.rate_hz)) && buses_ok {
        let names = b.names();
        for (j, n) in cfg.drives_per_bus().into_iter().enumerate() {
            let load = timing::bus_load(n, c.rate_hz, b.bitrate);
            if !(load <= timing::MAX_BUS_LOAD) {
                let on = if n_buses > 1 { format!(" on bus {j} ({})", names[j]) } else { String::new() };
                out.push(issue(
                    ck::RATE_HZ.path,
                    format!(
                        "CAN bus load {:.1} %{on} at {} Hz on {} bit/s exceeds {:.0} % (SYNC + {n} RPDO1 + {n} TPDO1 per cycle){}",
                        load * 100.0,
                        c.rate_hz,
                        b.bitrate,
                        timing::MAX_BUS_LOAD * 100.0,
                        if n > 3 { ": spread the drives over more buses (can.interfaces, a tendon's bus)" } else { "" },
                    ),
                ));
            }
        }
    }
}

/// `[server]`, whose telemetry may not outrun the control rate `rate_hz`.
fn server(out: &mut Vec<ConfigIssue>, s: &ServerConfig, rate_hz: u32) {
    if s.bind.parse::<SocketAddr>().is_err() {
        out.push(issue(svk::BIND.path, format!("must be an address like 127.0.0.1:8080, got {:?}", s.bind)));
    }
    for (i, o) in s.allowed_origins.iter().enumerate() {
        if !(o.starts_with("http://") || o.starts_with("https://")) {
            out.push(issue(
                format!("server.allowed_origins[{i}]"),
                format!("must be an origin like http://host:port, got {o:?}"),
            ));
        }
    }
    let key = &svk::TELEMETRY_HZ;
    let (lo, hi) = key.int_range();
    if !(lo..=hi).contains(&i64::from(s.telemetry_hz)) || s.telemetry_hz > rate_hz.max(1) {
        out.push(issue(
            key.path,
            format!("must be in [{lo}, {hi}] {} and at most controller.rate_hz, got {}", key.unit, s.telemetry_hz),
        ));
    }
    whole(out, &svk::MAX_CLIENTS, s.max_clients.into());
    let d = &s.recordings_dir;
    if d.is_empty() || d.len() > RECORDINGS_DIR_BYTES || d.chars().any(char::is_control) {
        let shown: String = d.chars().take(64).collect();
        out.push(issue(
            svk::RECORDINGS_DIR.path,
            format!(
                "must be a directory path of 1 to {RECORDINGS_DIR_BYTES} bytes without control characters, got {shown:?}{}",
                if d.chars().count() > 64 { "..." } else { "" }
            ),
        ));
    }
}

/// Push an issue at `path` (the number `key` names, or one element's of a list) unless `v`
/// is in `key`'s range; the message gives the range and the unit, and a range whose lower
/// end is positive says so (the value must be a positive number).
fn within(out: &mut Vec<ConfigIssue>, path: &str, v: f64, key: &Key) {
    let (lo, hi) = key.range();
    if !(lo..=hi).contains(&v) {
        let what = if lo > 0.0 { "a positive number " } else { "" };
        out.push(issue(
            path,
            format!("must be {what}in [{}, {}] {}, got {}", bound(lo), bound(hi), key.unit, bound(v)),
        ));
    }
}

/// [`within`] for a whole-number key.
fn within_int(out: &mut Vec<ConfigIssue>, path: &str, v: i64, key: &Key) {
    let (lo, hi) = key.int_range();
    if !(lo..=hi).contains(&v) {
        out.push(issue(path, format!("must be in [{lo}, {hi}] {}, got {v}", key.unit)));
    }
}

/// `[ros2]`: the domain, the namespace (an absolute ROS name: `/` then names of letters,
/// digits and `_`, each not starting with a digit, joined by single `/`), and a publishing
/// rate in range, and (with the node on) no faster than the loop: a slow loop with the
/// node off is not refused for the default rate.
fn ros2(out: &mut Vec<ConfigIssue>, r: &Ros2Config, rate_hz: u32) {
    whole(out, &rk::DOMAIN_ID, r.domain_id.into());
    if let Err(why) = namespace(&r.namespace) {
        let shown: String = r.namespace.chars().take(64).collect();
        out.push(issue(rk::NAMESPACE.path, format!("{why}, got {shown:?}")));
    }
    let key = &rk::RATE_HZ;
    let (lo, hi) = key.int_range();
    if !(lo..=hi).contains(&i64::from(r.rate_hz)) || (r.enabled && r.rate_hz > rate_hz.max(1)) {
        out.push(issue(
            key.path,
            format!("must be in [{lo}, {hi}] {} and at most controller.rate_hz, got {}", key.unit, r.rate_hz),
        ));
    }
}

/// Why `ns` is not an absolute ROS namespace of at most [`rk::NAMESPACE_BYTES`] bytes.
pub fn namespace(ns: &str) -> Result<(), &'static str> {
    const SHAPE: &str = "must be an absolute ROS namespace like /catheter or /lab/catheter_2";
    if ns.len() > rk::NAMESPACE_BYTES {
        return Err("must be at most 128 bytes");
    }
    let Some(rest) = ns.strip_prefix('/') else { return Err(SHAPE) };
    let token_ok = |t: &str| {
        t.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && t.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !t.contains("__")
    };
    if rest.is_empty() || !rest.split('/').all(token_ok) { Err(SHAPE) } else { Ok(()) }
}

/// [`within`] at `key`'s own path.
fn number(out: &mut Vec<ConfigIssue>, key: &Key, v: f64) {
    within(out, key.path, v, key);
}

/// [`within_int`] at `key`'s own path.
fn whole(out: &mut Vec<ConfigIssue>, key: &Key, v: i64) {
    within_int(out, key.path, v, key);
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{Value, json};

    /// The default document as JSON with the value at dotted `path` set to `v`.
    fn with(path: &str, v: Value) -> String {
        set(&serde_json::to_value(Config::default_config()).unwrap(), path, v)
    }

    fn paths(doc: &str) -> Vec<String> {
        match Config::from_json_str(doc) {
            Ok(_) => vec![],
            Err(e) => e.issues().into_iter().map(|i| i.path).collect(),
        }
    }

    /// An empty `can.interfaces` under tendons that name a bus: refused by both keys, in
    /// words (the message once computed `0 - 1` buses, a panic in a debug build).
    #[test]
    fn an_empty_interface_list_under_tendons_on_buses_is_refused_in_words() {
        let mut d = serde_json::to_value(Config::from_toml_str(include_str!("../../config/two-section.toml")).unwrap())
            .unwrap();
        d["can"]["interfaces"] = json!([]);
        let issues = Config::from_json_str(&d.to_string()).unwrap_err().issues();
        let said = |path: &str| issues.iter().find(|i| i.path == path).map(|i| i.message.clone());
        assert_eq!(said("can.interfaces").as_deref(), Some("must list 1 to 8 interfaces, got 0"), "{issues:?}");
        let bus = said("manipulator.tendons[0].bus").expect("the tendon's bus is named");
        assert_eq!(bus, "bus 0 has no interface (can.interfaces lists none)");
    }

    /// Every numeric key refuses a value past each end of its range (and NaN-like
    /// extremes), by its own key path; the shipped value is accepted.
    #[test]
    fn every_numeric_key_has_a_physical_range() {
        let t = "manipulator.tendons.1";
        let cases: Vec<(String, Vec<Value>)> = vec![
            ("manipulator.bending_stiffness".into(), vec![json!(0.0), json!(1e-12), json!(1e6)]),
            ("manipulator.axial_stiffness".into(), vec![json!(-1.0), json!(1e-6), json!(1e12)]),
            ("manipulator.bending_length".into(), vec![json!(0.0), json!(1e-5), json!(100.0)]),
            ("manipulator.axial_length".into(), vec![json!(0.0), json!(1e-5), json!(100.0)]),
            (format!("{t}.position"), vec![json!(2.0), json!(-1.5)]),
            (format!("{t}.stiffness"), vec![json!(0.5), json!(1e12)]),
            (format!("{t}.length"), vec![json!(1e-4), json!(11.0)]),
            (format!("{t}.gear_ratio"), vec![json!(1e-4), json!(1e6), json!(1e300)]),
            (format!("{t}.counts_per_rev"), vec![json!(0.5), json!(1e9)]),
            (format!("{t}.pulley_radius"), vec![json!(1e-5), json!(2.0), json!(1e-300)]),
            (format!("{t}.direction"), vec![json!(0), json!(2)]),
            (format!("{t}.homing_offset"), vec![json!(1_073_741_825), json!(-1_073_741_825)]),
            ("drive.gear_ratio".into(), vec![json!(1e-4), json!(1e6)]),
            ("drive.counts_per_rev".into(), vec![json!(0.0), json!(1e9)]),
            ("drive.pulley_radius".into(), vec![json!(5e-5), json!(1.5)]),
            ("drive.direction".into(), vec![json!(0)]),
            ("drive.homing_offset".into(), vec![json!(2_000_000_000)]),
            ("drive.heartbeat_ms".into(), vec![json!(0), json!(60_001)]),
            ("drive.following_error_limit".into(), vec![json!(0), json!(2_000_000_000u32)]),
            ("drive.max_velocity".into(), vec![json!(0.5), json!(1e10)]),
            ("drive.max_acceleration".into(), vec![json!(0.5), json!(1e13)]),
            ("controller.rate_hz".into(), vec![json!(0), json!(20_001)]),
            ("controller.axial_strain".into(), vec![json!(-0.1), json!(1.0)]),
            ("controller.max_curvature".into(), vec![json!(1e-4), json!(1e5)]),
            ("controller.min_tension".into(), vec![json!(-1.0), json!(1e5)]),
            ("controller.max_tension".into(), vec![json!(1e-4), json!(1e6)]),
            ("controller.command_timeout_ms".into(), vec![json!(0), json!(600_001)]),
            ("controller.max_tendon_speed".into(), vec![json!(1e-7), json!(2.0)]),
            ("controller.spin_margin_us".into(), vec![json!(1000)]),
            ("can.bitrate".into(), vec![json!(9_999), json!(1_000_001)]),
            ("server.telemetry_hz".into(), vec![json!(0), json!(1001)]),
            ("server.max_clients".into(), vec![json!(0), json!(10_001)]),
        ];
        for (path, bad) in &cases {
            let key = path.replace(".1.", "[1].");
            for v in bad {
                let got = paths(&with(path, v.clone()));
                assert!(got.contains(&key), "{key} = {v}: {got:?}");
            }
        }
        // The message form: key path, range, unit, the value.
        let e = Config::from_json_str(&with("manipulator.tendons.1.stiffness", json!(-5.0))).unwrap_err();
        assert_eq!(e.to_string(), "manipulator.tendons[1].stiffness: must be a positive number in [1, 1e9] N, got -5");
        let e = Config::from_json_str(&with("drive.pulley_radius", json!(1e-300))).unwrap_err();
        assert_eq!(e.to_string(), "drive.pulley_radius: must be a positive number in [1e-4, 1] m, got 1e-300");
    }

    /// The reach check: in range one by one, a product that overflows i32 is refused with the figure.
    #[test]
    fn targets_beyond_i32_with_margin_are_refused() {
        let mut c = Config::default_config();
        c.drive.gear_ratio = 1e5;
        c.drive.counts_per_rev = 1e6;
        c.drive.pulley_radius = 1e-4;
        let e = c.validate().unwrap_err().issues();
        assert_eq!(e.len(), 1, "{e:?}");
        assert_eq!(e[0].path, "drive");
        assert!(e[0].message.contains("1.361e14") && e[0].message.contains("\"extensor\""), "{}", e[0].message);
        // Just inside: the shipped catheter at 2^30 counts of reach is fine, one count over is not.
        let mut c = Config::default_config();
        let cpm = c.drive_params(0).counts_per_metre();
        let travel = 0.001 * 100.0 * 0.05 + 0.05 + 0.8;
        c.drive.homing_offset = TARGET_LIMIT - (travel * cpm).ceil() as i32;
        assert!(c.validate().is_ok(), "{:?}", c.validate());
        c.drive.homing_offset += 1;
        assert_eq!(c.validate().unwrap_err().issues()[0].path, "drive");
        // A tendon's own override is named at the tendon.
        let mut c = Config::default_config();
        c.manipulator.tendons[2].counts_per_rev = Some(1e8);
        let e = c.validate().unwrap_err().issues();
        assert_eq!(e[0].path, "manipulator.tendons[2]", "{e:?}");
    }

    /// Files may leave out the added keys (documented defaults), not the core ones and not
    /// `max_tension`; `"none"` is the one spelling of no ceiling, in TOML and JSON.
    #[test]
    fn files_may_omit_only_the_added_keys() {
        let full = crate::config::DEFAULT_TOML;
        for line in [
            "heartbeat_ms = 100",
            "max_clients = 128",
            "recordings_dir = \"recordings\"",
            "spin_margin_us = 200",
            "max_velocity = 2.0e6",
        ] {
            let t = full.lines().filter(|l| !l.starts_with(line)).collect::<Vec<_>>().join("\n");
            assert_eq!(Config::from_toml_str(&t).unwrap(), Config::default_config(), "{line}");
        }
        for (line, path) in [
            ("max_tension = 50.0", "controller.max_tension"),
            ("rate_hz = 1000", "controller"),
            ("bitrate = 1000000", "can"),
            ("gear_ratio = 116.0", "drive"),
        ] {
            let t = full.lines().filter(|l| !l.starts_with(line)).collect::<Vec<_>>().join("\n");
            let e = Config::from_toml_str(&t).unwrap_err().issues();
            assert!(e[0].path.starts_with(path) && e[0].message.contains("missing"), "{line}: {e:?}");
        }
        let t = full.replace("max_tension = 50.0", "max_tension = \"none\"");
        let c = Config::from_toml_str(&t).unwrap();
        assert_eq!(c.controller.max_tension, None);
        let j = serde_json::to_value(&c).unwrap();
        assert_eq!(j["controller"]["max_tension"], "none");
        assert_eq!(Config::from_json_str(&j.to_string()).unwrap(), c);
        let t = full.replace("max_tension = 50.0", "max_tension = \"off\"");
        assert_eq!(Config::from_toml_str(&t).unwrap_err().issues()[0].path, "controller.max_tension");
        // A tendon's override, absent in GET, may stay absent in PUT (it means the [drive] value).
        let j = serde_json::to_value(Config::default_config()).unwrap();
        assert!(j["manipulator"]["tendons"][0].get("gear_ratio").is_none());
        assert!(Config::from_json_str(&j.to_string()).is_ok());
    }

    /// A ceiling below what the straight pose needs is refused by key path: the distal
    /// section's tendons (at -1.5 and -0.77 mm) all lie on one side, so min_tension = 0.44 N
    /// bends it with a moment of 0.44 (1.5 + 0.77) mm N, and the proximal section, held
    /// straight, carries that moment on its own tendons at +-0.27 mm: one of them at
    /// 0.44 + 0.44 * 2.27 / 0.27 = 4.139 N. A ceiling above that, or no floor, is accepted.
    #[test]
    fn a_ceiling_the_straight_pose_exceeds_is_refused() {
        use crate::config::SectionConfig;
        let mut c = Config::default_config();
        let tendon = |i: usize, d: f64, section: u8| {
            let mut t = TendonConfig::new(format!("t{i}"), Position::Planar(d), 1e5, 1.0, i as u8 + 1);
            t.section = Some(section);
            t
        };
        c.manipulator = ManipulatorConfig::coupled(
            vec![SectionConfig::new(3e-4, 900.0, 0.03, 0.03), SectionConfig::new(6.6e-4, 7700.0, 0.05, 0.05)],
            vec![tendon(0, 2.7e-4, 1), tendon(1, -2.7e-4, 1), tendon(2, -1.5e-3, 2), tendon(3, -7.7e-4, 2)],
        );
        c.controller.rate_hz = 500; // four drives on the one bus
        c.controller.min_tension = 0.44;
        c.controller.max_tension = Some(50.0);
        c.validate().unwrap();
        let mut model = crate::model::Model::from_config(&c, None).unwrap();
        let rest = 0.44 + 0.44 * 2.27e-3 / 2.7e-4;
        let solved = model.solve(&crate::model::Q::zeros_sections(2, 2)).unwrap().max_tension;
        assert!((solved - rest).abs() <= 1e-9 * rest, "{solved} vs {rest} by hand");
        c.controller.max_tension = Some(0.9 * rest);
        let e = c.validate().unwrap_err().issues();
        assert_eq!(e.len(), 1, "{e:?}");
        assert_eq!(e[0].path, "controller.max_tension");
        assert!(e[0].message.contains("cannot be held") && e[0].message.contains(&format!("{rest:.4} N")), "{e:?}");
        c.controller.max_tension = Some(1.01 * rest);
        c.validate().unwrap();
        c.controller.max_tension = Some(0.9 * rest);
        c.controller.min_tension = 0.0;
        c.validate().unwrap();
    }

    /// Restart-only keys are listed by path, and only they.
    #[test]
    fn restart_only_changes_names_the_keys() {
        let a = Config::default_config();
        let mut b = a.clone();
        assert!(b.restart_only_changes(&a).is_empty());
        b.server.bind = "127.0.0.1:1".into();
        b.can.bitrate = 500_000;
        b.controller.max_curvature = 10.0;
        b.server.telemetry_hz = 10;
        assert_eq!(b.restart_only_changes(&a), vec!["server.bind", "can.bitrate"]);
    }

    /// The several-section form: never with the scalars, a tendon's section within the
    /// list, each section spanned by its own tendons; every refusal names its key path.
    #[test]
    fn sections_are_checked_by_key_path() {
        let two = include_str!("../../config/two-section.toml");
        assert!(Config::from_toml_str(two).is_ok());
        let issues = |toml: &str| -> Vec<(String, String)> {
            match Config::from_toml_str(toml) {
                Err(ConfigError::Invalid(v)) => v.into_iter().map(|i| (i.path, i.message)).collect(),
                other => panic!("expected issues, got {other:?}"),
            }
        };
        // Both forms.
        let both = two.replacen(
            "[[manipulator.sections]]",
            "[manipulator]\nbending_stiffness = 1e-3\n\n[[manipulator.sections]]",
            1,
        );
        let e = issues(&both);
        assert_eq!(e[0].0, "manipulator.bending_stiffness", "{e:?}");
        assert!(e[0].1.contains("not both"), "{e:?}");
        // A section past the last, and 0.
        let e = issues(&two.replacen("section = 2 ", "section = 3 ", 1));
        assert!(e.iter().any(|(p, m)| p == "manipulator.tendons[4].section" && m.contains("1..=2")), "{e:?}");
        let e = issues(&two.replacen("section = 1 ", "section = 0 ", 1));
        assert!(e.iter().any(|(p, _)| p == "manipulator.tendons[0].section"), "{e:?}");
        // The distal section with only two tendons of its own: its rows lack rank.
        let fewer = two.replacen("section = 2 ", "section = 1 ", 2);
        let e = issues(&fewer);
        assert!(
            e.iter().any(|(p, m)| p == "manipulator.sections[1]" && m.contains("span its curvature and strain")),
            "{e:?}"
        );
        // A section's own curvature limit is ranged like controller.max_curvature.
        let e = issues(&two.replacen("max_curvature = 40.0", "max_curvature = -1.0", 1));
        assert!(e.iter().any(|(p, _)| p == "manipulator.sections[0].max_curvature"), "{e:?}");
        // The one-section form still needs its scalars.
        let one = include_str!("../../config/default.toml").replacen("bending_stiffness", "# bending_stiffness", 1);
        let e = issues(&one);
        assert!(e.iter().any(|(p, m)| p == "manipulator.bending_stiffness" && m.contains("missing")), "{e:?}");
    }

    /// `server.recordings_dir`: a path of 1 to 4096 bytes without control characters; the
    /// default `recordings` (relative to the working directory), and an absolute one, pass.
    #[test]
    fn recordings_dir_is_a_bounded_path() {
        assert_eq!(Config::default_config().server.recordings_dir, "recordings");
        for good in ["/var/lib/tendon-teleop/recordings", "runs", "a b/c"] {
            assert!(paths(&with("server.recordings_dir", json!(good))).is_empty(), "{good}");
        }
        let long = "d/".repeat(2049);
        for bad in ["", "runs\n", "a\u{0}b", long.as_str()] {
            let got = paths(&with("server.recordings_dir", json!(bad)));
            assert_eq!(got, vec!["server.recordings_dir".to_string()], "{bad:?}");
        }
        let e = Config::from_json_str(&with("server.recordings_dir", json!(""))).unwrap_err();
        assert!(e.to_string().contains("1 to 4096 bytes"), "{e}");
    }

    /// The JSON of `config/two-section.toml` (the several-section form).
    fn two_sections() -> Value {
        let two = Config::from_toml_str(include_str!("../../config/two-section.toml")).unwrap();
        serde_json::to_value(two).unwrap()
    }

    /// `doc` with the value at dotted `path` (numbers index arrays) set to `v`.
    fn set(doc: &Value, path: &str, v: Value) -> String {
        let mut d = doc.clone();
        let mut p = &mut d;
        let keys: Vec<&str> = path.split('.').collect();
        for k in &keys[..keys.len() - 1] {
            p = match k.parse::<usize>() {
                Ok(i) => &mut p[i],
                Err(_) => &mut p[*k],
            };
        }
        match keys[keys.len() - 1].parse::<usize>() {
            Ok(i) => p[i] = v,
            Err(_) => p[keys[keys.len() - 1]] = v,
        }
        d.to_string()
    }

    /// Every range of the table of keys is the one validation holds: a value just past
    /// either end of each number key is refused at that key's path (a list's key at its
    /// second element, a pair's at its component), in the document form the key belongs to.
    #[test]
    fn every_range_in_the_table_is_enforced() {
        use crate::config::keys::{KEYS, Kind};
        let (one, two) = (serde_json::to_value(Config::default_config()).unwrap(), two_sections());
        let mut checked = 0;
        for key in KEYS {
            let past: Vec<Value> = match key.kind {
                Kind::Float { lo, hi, open, .. } => {
                    let below = if lo == 0.0 { -1e-9 } else { lo - lo.abs() * 1e-6 };
                    let above = if open { hi } else { hi + hi.abs() * 1e-6 };
                    vec![json!(below), json!(above)]
                }
                Kind::Int { lo, hi } => vec![json!(lo - 1), json!(hi + 1)],
                Kind::Sign => vec![json!(0), json!(2)],
                _ => continue,
            };
            let doc = if key.path.starts_with("manipulator.sections[]") { &two } else { &one };
            let issue_path = key.path.replace("[]", "[1]");
            let json_path = issue_path.replace('[', ".").replace(']', "");
            for v in past {
                let e = match Config::from_json_str(&set(doc, &json_path, v.clone())) {
                    Ok(_) => vec![],
                    Err(e) => e.issues().into_iter().map(|i| i.path).collect(),
                };
                assert!(e.contains(&issue_path), "{} = {v}: refused at {e:?}, not at {issue_path}", key.path);
                checked += 1;
            }
        }
        assert!(checked > 100, "only {checked} values checked");
    }

    /// Every key validation names is in the table of keys: each issue that a wrong value of
    /// any key of the shipped documents (one section and several; one bus and several)
    /// gives is at a key of the table, or at a table of the document (`drive`, a tendon).
    #[test]
    fn every_key_validation_names_is_in_the_table() {
        use crate::config::keys::KEYS;
        use crate::config::reference::key_of;
        /// `manipulator.tendons[2]` as `manipulator.tendons[]`.
        fn general(path: &str) -> String {
            let mut out = String::new();
            let mut digits = false;
            for c in path.chars() {
                if c.is_ascii_digit() && out.ends_with('[') || digits && c.is_ascii_digit() {
                    digits = true;
                    continue;
                }
                digits = false;
                out.push(c);
            }
            out
        }
        fn leaves(v: &Value, path: &str, out: &mut Vec<(String, Value)>) {
            let at = |k: &str| if path.is_empty() { k.to_string() } else { format!("{path}.{k}") };
            match v {
                Value::Object(o) => o.iter().for_each(|(k, v)| leaves(v, &at(k), out)),
                Value::Array(a) if !a.is_empty() && a.iter().all(|x| x.is_object() || x.is_number()) => {
                    a.iter().enumerate().for_each(|(i, v)| leaves(v, &at(&i.to_string()), out))
                }
                _ => out.push((path.to_string(), v.clone())),
            }
        }
        let wrong = |v: &Value| -> Vec<Value> {
            match v {
                Value::Number(_) => vec![json!(0), json!(-1), json!(0.5), json!(1e300), json!(-1e300)],
                Value::String(_) => {
                    vec![json!(""), json!(" "), json!("x\u{1}"), json!("d/".repeat(2049)), json!("none")]
                }
                // `[]` with a tendon on a bus once underflowed the message's `n_buses - 1`.
                Value::Array(_) => vec![json!([]), json!([""]), json!(["", ""]), Value::Array(vec![json!("a"); 9])],
                _ => vec![],
            }
        };
        // The tables of the document: every path a key's path continues with a `.` after.
        let tables: Vec<&str> =
            KEYS.iter().flat_map(|k| k.path.match_indices('.').map(|(n, _)| &k.path[..n])).collect();
        let mut buses = serde_json::to_value(Config::default_config()).unwrap();
        let can = buses["can"].as_object_mut().unwrap();
        can.remove("interface");
        can.insert("interfaces".into(), json!(["can0", "can1"]));
        let docs = [serde_json::to_value(Config::default_config()).unwrap(), two_sections(), buses];
        let mut named = std::collections::BTreeSet::new();
        for doc in &docs {
            let mut found = Vec::new();
            leaves(doc, "", &mut found);
            // And the keys these documents leave out: the scalars beside the sections, a
            // tendon's section and bus, its drive overrides.
            for k in ["bending_stiffness", "tendons.1.section", "tendons.1.bus", "tendons.1.gear_ratio"] {
                found.push((format!("manipulator.{k}"), json!(1.0)));
            }
            for (path, v) in found {
                for w in wrong(&v) {
                    let Err(e) = Config::from_json_str(&set(doc, &path, w.clone())) else { continue };
                    for i in e.issues() {
                        let known = key_of(&i.path).is_some() || tables.contains(&general(&i.path).as_str());
                        assert!(
                            known,
                            "{path} = {w}: validation names {:?}, not in the table of keys: {}",
                            i.path, i.message
                        );
                        named.insert(key_of(&i.path).map_or(general(&i.path), |k| k.path.to_string()));
                    }
                }
            }
        }
        assert!(named.len() > 50, "only {} keys and tables named: {named:?}", named.len());
    }

    /// `[ros2]`: ROS's namespace rules; a publishing rate above the loop's refused only with
    /// the node on (a 5 Hz design with the node off keeps the default 100).
    #[test]
    fn ros2_namespace_and_rate() {
        for ok in ["/catheter", "/lab/catheter_2", "/_a"] {
            assert_eq!(namespace(ok), Ok(()), "{ok}");
        }
        for bad in ["catheter", "/", "/catheter/", "//a", "/2cath", "/a__b", "/a b", "/a-b"] {
            assert!(namespace(bad).is_err(), "{bad}");
        }
        assert!(namespace(&format!("/{}", "a".repeat(200))).is_err());
        let mut c = Config::default_config();
        c.controller.rate_hz = 5;
        c.server.telemetry_hz = 5;
        assert_eq!(c.validate(), Ok(()), "the node off: its default rate is no matter");
        c.ros2.enabled = true;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("ros2.rate_hz") && e.contains("at most controller.rate_hz"), "{e}");
        c.ros2.rate_hz = 5;
        assert_eq!(c.validate(), Ok(()));
        c.ros2.namespace = "/bad ns".into();
        assert!(c.validate().unwrap_err().to_string().contains("ros2.namespace"));
        c.ros2.namespace = "/catheter".into();
        c.ros2.domain_id = 233;
        assert!(c.validate().unwrap_err().to_string().contains("ros2.domain_id"));
    }
}
