//! The configuration check, [`Config::validate`]: one function per section, each pushing a
//! [`ConfigIssue`] per bad value, named by its key path (the server shows each message beside
//! its form field). Sections are checked in document order, so issues come out in that order.
//!
//! Range checks are written as positive containment so that NaN fails. The mechanics and
//! the bus are asked, not re-derived: D's rank is [`rank::full_row_rank`], the
//! bus load [`timing::bus_load`].

use super::{
    AxialStrain, CanConfig, Config, ConfigError, ConfigIssue, ControllerConfig, DriveConfig, MAX_TENDONS,
    ManipulatorConfig, Position, ResolverKind, ServerConfig, TendonConfig, issue,
};
use crate::can::timing;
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
        controller(&mut out, &self.controller, n, rows(spatial));
        bus(&mut out, &self.can, &self.controller, n);
        server(&mut out, &self.server, self.controller.rate_hz);
        if out.is_empty() { Ok(()) } else { Err(ConfigError::Invalid(out)) }
    }
}

/// Rows m of D: 2 planar, 3 spatial; also the fewest tendons a design needs.
fn rows(spatial: bool) -> usize {
    if spatial { 3 } else { 2 }
}

/// `[manipulator]`: the section's stiffnesses and lengths, each tendon, and D's rank.
fn manipulator(out: &mut Vec<ConfigIssue>, m: &ManipulatorConfig, spatial: bool) {
    positive(out, "manipulator.bending_stiffness", m.bending_stiffness, "N m^2");
    positive(out, "manipulator.axial_stiffness", m.axial_stiffness, "N");
    positive(out, "manipulator.bending_length", m.bending_length, "m");
    positive(out, "manipulator.axial_length", m.axial_length, "m");
    let rows = rows(spatial);
    if m.tendons.len() < rows || m.tendons.len() > MAX_TENDONS {
        out.push(issue(
            "manipulator.tendons",
            format!(
                "a {} design needs between {rows} and {MAX_TENDONS} tendons, got {}",
                if spatial { "spatial" } else { "planar" },
                m.tendons.len()
            ),
        ));
    }
    let mut positions_ok = true;
    for (i, t) in m.tendons.iter().enumerate() {
        positions_ok &= tendon(out, i, t, &m.tendons[..i], spatial);
    }
    if positions_ok && m.tendons.len() >= rows && !rank_ok(&m.tendons, spatial) {
        out.push(issue(
            "manipulator.tendons",
            if spatial {
                "D must have full row rank: the tendon positions must not all lie on one line"
            } else {
                "D must have full row rank: at least two tendons must have different positions"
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
    let within = match t.position {
        Position::Planar(d) => (-1.0..=1.0).contains(&d),
        Position::Spatial([x, y]) => (-1.0..=1.0).contains(&x) && (-1.0..=1.0).contains(&y),
    };
    if !within {
        out.push(issue(p("position"), "must be finite and within 1 m of the centroid [m]"));
        position_ok = false;
    }
    if matches!(t.position, Position::Spatial(_)) != spatial {
        out.push(issue(p("position"), "every tendon must be planar (a number) or every tendon spatial ([x, y])"));
        position_ok = false;
    }
    positive(out, &p("stiffness"), t.stiffness, "N");
    positive(out, &p("length"), t.length, "m");
    if !(1..=127).contains(&t.node_id) {
        out.push(issue(p("node_id"), format!("must be a CANopen node id 1..=127, got {}", t.node_id)));
    } else if earlier.iter().any(|o| o.node_id == t.node_id) {
        out.push(issue(p("node_id"), format!("node id {} is used by another tendon", t.node_id)));
    }
    overridable(out, &prefix, t.gear_ratio, t.counts_per_rev, t.pulley_radius, t.direction);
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
    overridable(out, "drive", Some(d.gear_ratio), Some(d.counts_per_rev), Some(d.pulley_radius), Some(d.direction));
    if !(1..=60_000).contains(&d.heartbeat_ms) {
        out.push(issue("drive.heartbeat_ms", format!("must be 1..=60000 ms, got {}", d.heartbeat_ms)));
    }
    if d.following_error_limit == 0 {
        out.push(issue("drive.following_error_limit", "must be at least 1 count"));
    }
    positive(out, "drive.max_velocity", d.max_velocity, "counts/s");
    positive(out, "drive.max_acceleration", d.max_acceleration, "counts/s^2");
}

/// The drive values a tendon may override, under `prefix` (`drive` or a tendon's path): each
/// one given is checked the same way wherever it is written (`homing_offset` takes any value).
fn overridable(
    out: &mut Vec<ConfigIssue>,
    prefix: &str,
    gear_ratio: Option<f64>,
    counts_per_rev: Option<f64>,
    pulley_radius: Option<f64>,
    direction: Option<i8>,
) {
    let p = |k: &str| format!("{prefix}.{k}");
    if let Some(v) = gear_ratio {
        positive(out, &p("gear_ratio"), v, "-");
    }
    if let Some(v) = counts_per_rev {
        positive(out, &p("counts_per_rev"), v, "counts/rev");
    }
    if let Some(v) = pulley_radius {
        positive(out, &p("pulley_radius"), v, "m");
    }
    if let Some(v) = direction {
        if v != 1 && v != -1 {
            out.push(issue(p("direction"), format!("must be +1 or -1, got {v}")));
        }
    }
}

/// `[controller]`, for `n` tendons of a design whose D has `rows` rows.
fn controller(out: &mut Vec<ConfigIssue>, c: &ControllerConfig, n: usize, rows: usize) {
    if !(1..=20_000).contains(&c.rate_hz) {
        out.push(issue("controller.rate_hz", format!("must be 1..=20000 Hz, got {}", c.rate_hz)));
    }
    if c.resolver == ResolverKind::Unique && n != rows {
        out.push(issue(
            "controller.resolver",
            format!("\"unique\" needs a square D: {rows} tendons for this design, got {n}"),
        ));
    }
    if let AxialStrain::Value(e) = c.axial_strain {
        if !(0.0..1.0).contains(&e) {
            out.push(issue("controller.axial_strain", format!("must be in [0, 1) or \"auto\", got {e}")));
        }
    }
    positive(out, "controller.max_curvature", c.max_curvature, "1/m");
    if !(c.min_tension.is_finite() && c.min_tension >= 0.0) {
        out.push(issue("controller.min_tension", format!("must be a finite number >= 0 [N], got {}", c.min_tension)));
    }
    if let Some(t) = c.max_tension {
        if !(t.is_finite() && t > 0.0) {
            out.push(issue("controller.max_tension", format!("must be a positive finite number [N], got {t}")));
        } else if c.min_tension.is_finite() && t <= c.min_tension {
            out.push(issue(
                "controller.max_tension",
                format!("must exceed controller.min_tension ({})", c.min_tension),
            ));
        }
    }
    if !(1..=600_000).contains(&c.command_timeout_ms) {
        out.push(issue(
            "controller.command_timeout_ms",
            format!("must be 1..=600000 ms, got {}", c.command_timeout_ms),
        ));
    }
    positive(out, "controller.max_tendon_speed", c.max_tendon_speed, "m/s");
    if c.rate_hz > 0 && u64::from(c.spin_margin_us) * u64::from(c.rate_hz) >= 1_000_000 {
        out.push(issue("controller.spin_margin_us", "must be shorter than one control period"));
    }
}

/// `[can]`, and the load its bitrate takes at the control rate with `n` drives (reported
/// against `controller.rate_hz`, the value an operator would lower).
fn bus(out: &mut Vec<ConfigIssue>, b: &CanConfig, c: &ControllerConfig, n: usize) {
    if b.interface.trim().is_empty() || b.interface.len() > 15 {
        out.push(issue("can.interface", "must be an interface name of 1 to 15 characters"));
    }
    if !(10_000..=1_000_000).contains(&b.bitrate) {
        out.push(issue("can.bitrate", format!("must be 10000..=1000000 bit/s, got {}", b.bitrate)));
    } else if (1..=20_000).contains(&c.rate_hz) {
        let load = timing::bus_load(n, c.rate_hz, b.bitrate);
        if !(load <= timing::MAX_BUS_LOAD) {
            out.push(issue(
                "controller.rate_hz",
                format!(
                    "CAN bus load {:.1} % at {} Hz on {} bit/s exceeds {:.0} % (SYNC + {n} RPDO1 + {n} TPDO1 per cycle)",
                    load * 100.0,
                    c.rate_hz,
                    b.bitrate,
                    timing::MAX_BUS_LOAD * 100.0,
                ),
            ));
        }
    }
}

/// `[server]`, whose telemetry may not outrun the control rate `rate_hz`.
fn server(out: &mut Vec<ConfigIssue>, s: &ServerConfig, rate_hz: u32) {
    if s.bind.parse::<SocketAddr>().is_err() {
        out.push(issue("server.bind", format!("must be an address like 127.0.0.1:8080, got {:?}", s.bind)));
    }
    for (i, o) in s.allowed_origins.iter().enumerate() {
        if !(o.starts_with("http://") || o.starts_with("https://")) {
            out.push(issue(
                format!("server.allowed_origins[{i}]"),
                format!("must be an origin like http://host:port, got {o:?}"),
            ));
        }
    }
    if !(1..=1000).contains(&s.telemetry_hz) || s.telemetry_hz > rate_hz.max(1) {
        out.push(issue(
            "server.telemetry_hz",
            format!("must be 1..=1000 Hz and at most controller.rate_hz, got {}", s.telemetry_hz),
        ));
    }
    if !(1..=10_000).contains(&s.max_clients) {
        out.push(issue("server.max_clients", format!("must be 1..=10000, got {}", s.max_clients)));
    }
}

/// Push an issue at `path` unless `v` is a positive finite number of `unit`.
fn positive(out: &mut Vec<ConfigIssue>, path: &str, v: f64, unit: &str) {
    if !(v.is_finite() && v > 0.0) {
        out.push(issue(path, format!("must be a positive finite number [{unit}], got {v}")));
    }
}
