//! Every key of the configuration, in one table ([`KEYS`]): its path, unit, the values it
//! takes, what it is when left out, and one line of what it is. This is the one place these
//! facts live: [`super::validate`] takes its ranges and units from here, the optional keys
//! take their defaults from here (`schema.rs`), `tendon-teleop config-keys` and
//! `docs/src/config-keys.md` render it ([`super::reference`]), and `GET /api/config/keys` serves
//! it to the dashboard (its JSON shape is `wire::ConfigKeys`).
//!
//! A path names one key: `controller.max_tip_step`; `manipulator.tendons[].stiffness` is
//! that key in every element of the list; `controller.feedback_limit[0]` is the first
//! component of a pair (each component has its own unit and range).

use crate::can::MAX_BUSES;

/// Most tendons a design may have, over all its sections (fixed-size arrays on the hot path).
pub const MAX_TENDONS: usize = 16;
/// Most sections a design may have.
pub const MAX_SECTIONS: usize = 4;
/// Largest |motor target| a design may reach \[counts\]: 2^30, half the drives' i32 range,
/// so the following error and the rate limit's steps never wrap.
pub const TARGET_LIMIT: i32 = 1 << 30;

pub use super::key_kinds::{Absent, Key, Kind, Value};
use super::key_kinds::{float, int, optional, per_design, required, same_as};

/// The keys a running server cannot change: `PUT /api/config` refuses a change of any of
/// them (409, naming it), and a restart with the new file applies it. The listening
/// socket, the client limit and the recordings' directory; the bus and its bit rate; the
/// simulated drives' limits and every `simulation` key; and what the enabled drives and the
/// operator's commands are shaped by: the tendons, their drives' node ids, the sections and
/// where each tendon ends, the control rate. Every other key applies at the next control
/// cycle.
pub const RESTART_ONLY: &[&str] = &[
    "manipulator.sections",
    "manipulator.tendons",
    "manipulator.tendons[].node_id",
    "manipulator.tendons[].section",
    "manipulator.tendons[].bus",
    "manipulator.tendons[].vendor_id",
    "manipulator.tendons[].product_code",
    "manipulator.tendons[].homing",
    "manipulator.tendons[].homing_method",
    "manipulator.tendons[].eds",
    "drive.max_velocity",
    "drive.max_acceleration",
    "drive.sdo_timeout_ms",
    "drive.boot_timeout_ms",
    "drive.vendor_id",
    "drive.product_code",
    "drive.homing",
    "drive.homing_method",
    "drive.homing_timeout_ms",
    "drive.eds",
    "controller.rate_hz",
    "ros2.enabled",
    "ros2.domain_id",
    "ros2.namespace",
    "ros2.commands",
    "can.backend",
    "can.interface",
    "can.interfaces",
    "can.bitrate",
    "can.master_node_id",
    "server.bind",
    "server.max_clients",
    "server.recordings_dir",
];

impl Key {
    /// True when a running server takes a change of it (at the next cycle); false when
    /// the change needs a restart ([`RESTART_ONLY`], every `simulation` key).
    pub fn applies_live(&self) -> bool {
        !(RESTART_ONLY.contains(&self.path) || self.path.starts_with("simulation."))
    }

    /// The range [lo, hi] of a number key (a compile-time error in a constant of any other kind).
    pub const fn range(&self) -> (f64, f64) {
        match self.kind {
            Kind::Float { lo, hi, .. } => (lo, hi),
            _ => panic!("not a number key"),
        }
    }

    /// The range [lo, hi] of a whole-number key.
    pub const fn int_range(&self) -> (i64, i64) {
        match self.kind {
            Kind::Int { lo, hi } => (lo, hi),
            _ => panic!("not a whole-number key"),
        }
    }

    /// The default of a number key.
    pub const fn default_f64(&self) -> f64 {
        match self.absent {
            Absent::Default(Value::Float(v)) => v,
            _ => panic!("no number default"),
        }
    }

    /// The default of a whole-number key.
    pub const fn default_i64(&self) -> i64 {
        match self.absent {
            Absent::Default(Value::Int(v)) => v,
            _ => panic!("no whole-number default"),
        }
    }

    /// The default of a word or text key.
    pub const fn default_str(&self) -> &'static str {
        match self.absent {
            Absent::Default(Value::Str(v)) => v,
            _ => panic!("no text default"),
        }
    }

    /// The default of a `true`/`false` key.
    pub const fn default_bool(&self) -> bool {
        match self.absent {
            Absent::Default(Value::Bool(v)) => v,
            _ => panic!("no true/false default"),
        }
    }
}

/// `[manipulator]`: the one-section form's scalars and the two lists.
pub mod manipulator {
    use super::{Key, Kind, MAX_SECTIONS, MAX_TENDONS, float, per_design, required};

    /// Kb [N m^2].
    pub const BENDING_STIFFNESS: Key = required(
        "manipulator.bending_stiffness",
        "N m^2",
        float(1e-9, 1e3),
        "Kb, bending stiffness of the one section (never with manipulator.sections)",
    );
    /// Ka \[N\].
    pub const AXIAL_STIFFNESS: Key = required(
        "manipulator.axial_stiffness",
        "N",
        float(1e-3, 1e8),
        "Ka, axial stiffness of the one section (never with manipulator.sections)",
    );
    /// lb \[m\].
    pub const BENDING_LENGTH: Key = required(
        "manipulator.bending_length",
        "m",
        float(1e-3, 10.0),
        "lb, articulating length of the one section (never with manipulator.sections)",
    );
    /// la \[m\].
    pub const AXIAL_LENGTH: Key = required(
        "manipulator.axial_length",
        "m",
        BENDING_LENGTH.kind,
        "la, length that compresses, of the one section (never with manipulator.sections)",
    );
    /// The sections of a coupled design.
    pub const SECTIONS: Key = per_design(
        "manipulator.sections",
        "-",
        Kind::Tables { min: 1, max: MAX_SECTIONS },
        "one section: the four scalars above",
        "coupled sections, base first, instead of the four scalars (never both)",
    );
    /// The tendons.
    pub const TENDONS: Key = required(
        "manipulator.tendons",
        "-",
        Kind::Tables { min: 2, max: MAX_TENDONS },
        "the tendons in order: at least 2 per section planar, 3 spatial; D must have full row rank",
    );
}

/// `[[manipulator.sections]]`: one section of a coupled design.
pub mod section {
    use super::manipulator as m;
    use super::{Absent, Key, Kind, same_as};

    /// The section's name.
    pub const NAME: Key = Key {
        path: "manipulator.sections[].name",
        unit: "-",
        kind: Kind::Text { max_bytes: None },
        absent: Absent::PerDesign("\"section j\""),
        doc: "name shown on the dashboard",
    };
    /// Kb_j [N m^2].
    pub const BENDING_STIFFNESS: Key = same_as(
        m::BENDING_STIFFNESS,
        "manipulator.sections[].bending_stiffness",
        Absent::Required,
        "Kb_j, bending stiffness of section j",
    );
    /// Ka_j \[N\].
    pub const AXIAL_STIFFNESS: Key = same_as(
        m::AXIAL_STIFFNESS,
        "manipulator.sections[].axial_stiffness",
        Absent::Required,
        "Ka_j, axial stiffness of section j",
    );
    /// lb_j \[m\].
    pub const BENDING_LENGTH: Key = same_as(
        m::BENDING_LENGTH,
        "manipulator.sections[].bending_length",
        Absent::Required,
        "lb_j, articulating length of section j",
    );
    /// la_j \[m\].
    pub const AXIAL_LENGTH: Key = same_as(
        m::AXIAL_LENGTH,
        "manipulator.sections[].axial_length",
        Absent::Required,
        "la_j, length of section j that compresses",
    );
    /// The section's own curvature limit [1/m].
    pub const MAX_CURVATURE: Key = same_as(
        super::controller::MAX_CURVATURE,
        "manipulator.sections[].max_curvature",
        Absent::PerDesign("controller.max_curvature"),
        "the section's own curvature limit",
    );
}

/// `[[manipulator.tendons]]`: one tendon and its drive.
pub mod tendon {
    use super::{Absent, Key, Kind, MAX_BUSES, MAX_SECTIONS, Value, drive, float, int, required, same_as};

    /// What a tendon's drive override is when left out.
    const DRIVE_VALUE: Absent = Absent::PerDesign("the [drive] value");

    /// The tendon's name.
    pub const NAME: Key = required(
        "manipulator.tendons[].name",
        "-",
        Kind::Text { max_bytes: None },
        "unique; shown in telemetry and on the dashboard",
    );
    /// Its position in the cross-section \[m\].
    pub const POSITION: Key = required(
        "manipulator.tendons[].position",
        "m",
        float(-1.0, 1.0),
        "planar offset d, or [x, y] (spatial): each coordinate, from the centroid",
    );
    /// Kt \[N\].
    pub const STIFFNESS: Key = required("manipulator.tendons[].stiffness", "N", float(1.0, 1e9), "Kt, the tendon's EA");
    /// lt \[m\].
    pub const LENGTH: Key = same_as(
        super::manipulator::BENDING_LENGTH,
        "manipulator.tendons[].length",
        Absent::Required,
        "lt, the tendon's length",
    );
    /// Its drive's CANopen node.
    pub const NODE_ID: Key =
        required("manipulator.tendons[].node_id", "-", int(1, 127), "CANopen node id of its drive, unique");
    /// The 1-based section where it ends.
    pub const SECTION: Key = Key {
        path: "manipulator.tendons[].section",
        unit: "-",
        kind: int(1, MAX_SECTIONS as i64),
        absent: Absent::PerDesign("the last section"),
        doc: "1-based section where it ends (at most the number of sections): it loads that one and every one before it",
    };
    /// The 0-based bus of its drive.
    pub const BUS: Key = Key {
        path: "manipulator.tendons[].bus",
        unit: "-",
        kind: int(0, MAX_BUSES as i64 - 1),
        absent: Absent::Default(Value::Int(0)),
        doc: "0-based index into can.interfaces of its drive's bus",
    };
    /// Override of `drive.gear_ratio`.
    pub const GEAR_RATIO: Key =
        same_as(drive::GEAR_RATIO, "manipulator.tendons[].gear_ratio", DRIVE_VALUE, "drive.gear_ratio for this tendon");
    /// Override of `drive.counts_per_rev`.
    pub const COUNTS_PER_REV: Key = same_as(
        drive::COUNTS_PER_REV,
        "manipulator.tendons[].counts_per_rev",
        DRIVE_VALUE,
        "drive.counts_per_rev for this tendon",
    );
    /// Override of `drive.pulley_radius`.
    pub const PULLEY_RADIUS: Key = same_as(
        drive::PULLEY_RADIUS,
        "manipulator.tendons[].pulley_radius",
        DRIVE_VALUE,
        "drive.pulley_radius for this tendon",
    );
    /// Override of `drive.direction`.
    pub const DIRECTION: Key =
        same_as(drive::DIRECTION, "manipulator.tendons[].direction", DRIVE_VALUE, "drive.direction for this tendon");
    /// Override of `drive.homing_offset`.
    pub const HOMING_OFFSET: Key = same_as(
        drive::HOMING_OFFSET,
        "manipulator.tendons[].homing_offset",
        DRIVE_VALUE,
        "drive.homing_offset for this tendon",
    );
    /// Override of `drive.vendor_id`.
    pub const VENDOR_ID: Key = same_as(
        drive::VENDOR_ID,
        "manipulator.tendons[].vendor_id",
        DRIVE_VALUE,
        "drive.vendor_id for this tendon's drive; restart to change",
    );
    /// Override of `drive.product_code`.
    pub const PRODUCT_CODE: Key = same_as(
        drive::PRODUCT_CODE,
        "manipulator.tendons[].product_code",
        DRIVE_VALUE,
        "drive.product_code for this tendon's drive; restart to change",
    );
    /// Override of `drive.homing`.
    pub const HOMING: Key =
        same_as(drive::HOMING, "manipulator.tendons[].homing", DRIVE_VALUE, "drive.homing for this tendon's drive");
    /// Override of `drive.homing_method`.
    pub const HOMING_METHOD: Key = same_as(
        drive::HOMING_METHOD,
        "manipulator.tendons[].homing_method",
        DRIVE_VALUE,
        "drive.homing_method for this tendon's drive; restart to change",
    );
    /// Override of `drive.eds`.
    pub const EDS: Key = same_as(
        drive::EDS,
        "manipulator.tendons[].eds",
        DRIVE_VALUE,
        "drive.eds for this tendon's drive (relative to the configuration file); restart to change",
    );
}

/// `[drive]`: every tendon's drive (a tendon may override the first five, the identity, the
/// homing and the EDS).
pub mod drive {
    use super::{Key, Kind, TARGET_LIMIT, Value, float, int, optional, per_design, required};

    /// Motor turns per pulley turn.
    pub const GEAR_RATIO: Key =
        required("drive.gear_ratio", "motor turns per pulley turn", float(1e-3, 1e5), "gear reduction");
    /// Encoder counts per motor revolution.
    pub const COUNTS_PER_REV: Key =
        required("drive.counts_per_rev", "counts/rev", float(1.0, 1e8), "encoder counts per motor revolution");
    /// Pulley radius \[m\].
    pub const PULLEY_RADIUS: Key = required("drive.pulley_radius", "m", float(1e-4, 1.0), "pulley radius");
    /// Sign of counts per metre pulled.
    pub const DIRECTION: Key = required("drive.direction", "-", Kind::Sign, "sign of counts per metre pulled");
    /// Counts added to every target.
    pub const HOMING_OFFSET: Key = optional(
        "drive.homing_offset",
        "counts",
        int(-(TARGET_LIMIT as i64), TARGET_LIMIT as i64),
        Value::Int(0),
        "added to every target: the drive position of the straight, slack pose",
    );
    /// Heartbeat period \[ms\].
    pub const HEARTBEAT_MS: Key = optional(
        "drive.heartbeat_ms",
        "ms",
        int(1, 60_000),
        Value::Int(100),
        "heartbeat period of every drive; silent for 3 periods is a fault",
    );
    /// Following error limit \[counts\].
    pub const FOLLOWING_ERROR_LIMIT: Key = optional(
        "drive.following_error_limit",
        "counts",
        int(1, TARGET_LIMIT as i64),
        Value::Int(20_000),
        "following error limit of every drive",
    );
    /// The simulated drive's speed limit [counts/s].
    pub const MAX_VELOCITY: Key = optional(
        "drive.max_velocity",
        "counts/s",
        float(1.0, 1e9),
        Value::Float(2.0e6),
        "the simulated drives' speed limit; restart to change",
    );
    /// The simulated drive's acceleration limit [counts/s^2].
    pub const MAX_ACCELERATION: Key = optional(
        "drive.max_acceleration",
        "counts/s^2",
        float(1.0, 1e12),
        Value::Float(2.0e8),
        "the simulated drives' acceleration limit; restart to change",
    );
    /// How long each bring-up SDO may wait for its answer \[ms\].
    pub const SDO_TIMEOUT_MS: Key = optional(
        "drive.sdo_timeout_ms",
        "ms",
        int(1, 10_000),
        Value::Int(100),
        "how long each bring-up SDO waits for the drive's answer; restart to change",
    );
    /// How long the boot-up after NMT reset communication may take \[ms\].
    pub const BOOT_TIMEOUT_MS: Key = optional(
        "drive.boot_timeout_ms",
        "ms",
        int(1, 60_000),
        Value::Int(2000),
        "how long a drive may take to send its boot-up after NMT reset communication; restart to change",
    );
    /// The vendor id 0x1018:1 every drive must report.
    pub const VENDOR_ID: Key = per_design(
        "drive.vendor_id",
        "-",
        int(0, u32::MAX as i64),
        "not checked",
        "the vendor id (0x1018:1) every drive must report, else it is refused; restart to change",
    );
    /// The product code 0x1018:2 every drive must report.
    pub const PRODUCT_CODE: Key = per_design(
        "drive.product_code",
        "-",
        int(0, u32::MAX as i64),
        "not checked",
        "the product code (0x1018:2) every drive must report, else it is refused; restart to change",
    );
    /// How the drives are homed at enable.
    pub const HOMING: Key = optional(
        "drive.homing",
        "-",
        Kind::Choice(&["none", "offset", "cia402"]),
        Value::Str("none"),
        "none: absolute counts; offset: the position at enable is the straight pose; cia402: the drive's homing mode 6; restart to change",
    );
    /// The CiA 402 homing method, 0x6098.
    pub const HOMING_METHOD: Key = optional(
        "drive.homing_method",
        "-",
        int(-128, 127),
        Value::Int(37),
        "the homing method (0x6098) with homing = \"cia402\"; 37: the current position; restart to change",
    );
    /// How long CiA 402 homing may take \[ms\].
    pub const HOMING_TIMEOUT_MS: Key = optional(
        "drive.homing_timeout_ms",
        "ms",
        int(1, 600_000),
        Value::Int(10_000),
        "how long homing = \"cia402\" may take before the drive is refused; restart to change",
    );
    /// The drives' EDS file.
    pub const EDS: Key = per_design(
        "drive.eds",
        "-",
        Kind::Text { max_bytes: Some(4096) },
        "no check",
        "the drives' EDS file (relative to the configuration file): every object the master uses is checked in it at start; restart to change",
    );
}

/// `[controller]`: the control loop, the feedback loop, task space.
pub mod controller {
    use super::{Key, Kind, Value, float, int, optional, required};

    /// Control rate \[Hz\].
    pub const RATE_HZ: Key = required(
        "controller.rate_hz",
        "Hz",
        int(1, 20_000),
        "control rate; the CAN bus load at it is at most 80 %; restart to change",
    );
    /// The tension resolver.
    pub const RESOLVER: Key = required(
        "controller.resolver",
        "-",
        Kind::Choice(&["minimax", "min-norm", "minimax-lp", "unique"]),
        "tension resolver (D-dagger); \"unique\" needs a square D",
    );
    /// eps when a command gives none.
    pub const AXIAL_STRAIN: Key = required(
        "controller.axial_strain",
        "-",
        Kind::Float { lo: 0.0, hi: 1.0, open: true, word: Some("auto") },
        "eps used when a command gives none; \"auto\" = eps_min(max_curvature), eq. (36)",
    );
    /// Largest commanded curvature [1/m].
    pub const MAX_CURVATURE: Key = required(
        "controller.max_curvature",
        "1/m",
        float(1e-3, 1e4),
        "largest curvature magnitude an operator may command",
    );
    /// Pretension floor \[N\].
    pub const MIN_TENSION: Key =
        required("controller.min_tension", "N", float(0.0, 1e4), "pretension floor of every tendon");
    /// Tension ceiling \[N\].
    pub const MAX_TENSION: Key = required(
        "controller.max_tension",
        "N",
        Kind::Float { lo: 1e-3, hi: 1e5, open: false, word: Some("none") },
        "tension ceiling of every tendon, above min_tension and what the straight pose needs; \"none\": no ceiling",
    );
    /// Command timeout \[ms\].
    pub const COMMAND_TIMEOUT_MS: Key =
        required("controller.command_timeout_ms", "ms", int(1, 600_000), "no command for this long: hold");
    /// Rate limit on tendon targets [m/s].
    pub const MAX_TENDON_SPEED: Key = optional(
        "controller.max_tendon_speed",
        "m/s",
        float(1e-6, 1.0),
        Value::Float(0.05),
        "rate limit on tendon targets: they never jump faster",
    );
    /// Spin margin before each deadline \[us\].
    pub const SPIN_MARGIN_US: Key = optional(
        "controller.spin_margin_us",
        "us",
        int(0, 999_999),
        Value::Int(200),
        "sleep to this long before each deadline, then spin (0: pure sleep); shorter than one period, 1e6 / rate_hz",
    );
    /// The outer loop on the shape sensor.
    pub const FEEDBACK: Key = optional(
        "controller.feedback",
        "-",
        Kind::Choice(&["off", "integral"]),
        Value::Str("off"),
        "the outer loop on the shape sensor: off, or an integral correction of q",
    );
    /// Integral gain [1/s].
    pub const FEEDBACK_GAIN: Key = optional(
        "controller.feedback_gain",
        "1/s",
        float(0.0, 1000.0),
        Value::Float(6.0),
        "integral gain: the correction grows by gain x error x dt",
    );
    /// Largest correction of each curvature component [1/m].
    pub const FEEDBACK_LIMIT_KAPPA: Key = optional(
        "controller.feedback_limit[0]",
        "1/m",
        float(0.0, 1e3),
        Value::Float(20.0),
        "largest correction of each curvature component",
    );
    /// Largest correction of eps [-].
    pub const FEEDBACK_LIMIT_EPS: Key =
        optional("controller.feedback_limit[1]", "-", float(0.0, 0.5), Value::Float(0.05), "largest correction of eps");
    /// Sensor timeout \[ms\].
    pub const SENSOR_TIMEOUT_MS: Key = optional(
        "controller.sensor_timeout_ms",
        "ms",
        int(1, 60_000),
        Value::Int(200),
        "no sensor sample for this long: the correction holds",
    );
    /// Largest rate of a sensed curvature [1/m per s].
    pub const SENSOR_MAX_RATE_KAPPA: Key = optional(
        "controller.sensor_max_rate[0]",
        "1/m per s",
        float(1e-3, 1e7),
        Value::Float(2000.0),
        "a sample whose curvature moves faster than this from the last accepted one is rejected and counted",
    );
    /// Largest rate of a sensed eps [1/s].
    pub const SENSOR_MAX_RATE_EPS: Key = optional(
        "controller.sensor_max_rate[1]",
        "1/s",
        float(1e-6, 1e3),
        Value::Float(2.0),
        "a sample whose eps moves faster than this from the last accepted one is rejected and counted",
    );
    /// Largest curvature error of a sample [1/m].
    pub const SENSOR_MAX_ERROR_KAPPA: Key = optional(
        "controller.sensor_max_error[0]",
        "1/m",
        float(1e-3, 1e4),
        Value::Float(15.0),
        "a sample farther than this in curvature from the model's prediction is rejected and counted",
    );
    /// Largest eps error of a sample [-].
    pub const SENSOR_MAX_ERROR_EPS: Key = optional(
        "controller.sensor_max_error[1]",
        "-",
        float(1e-6, 1.0),
        Value::Float(0.02),
        "a sample farther than this in eps from the model's prediction is rejected and counted",
    );
    /// Low-pass time constant on the sensed q \[ms\].
    pub const SENSOR_FILTER_MS: Key = optional(
        "controller.sensor_filter_ms",
        "ms",
        int(0, 10_000),
        Value::Int(50),
        "time constant of the low-pass filter on the sensed q that feedback integrates; 0: none",
    );
    /// Curvature dead band [1/m].
    pub const FEEDBACK_DEADBAND_KAPPA: Key = optional(
        "controller.feedback_deadband[0]",
        "1/m",
        FEEDBACK_LIMIT_KAPPA.kind,
        Value::Float(0.0),
        "curvature errors within it integrate nothing (only the excess beyond it does)",
    );
    /// eps dead band [-].
    pub const FEEDBACK_DEADBAND_EPS: Key = optional(
        "controller.feedback_deadband[1]",
        "-",
        FEEDBACK_LIMIT_EPS.kind,
        Value::Float(0.001),
        "eps errors within it integrate nothing (only the excess beyond it does)",
    );
    /// Scale of a master device's tip_delta [-].
    pub const MOTION_SCALE: Key = optional(
        "controller.motion_scale",
        "-",
        float(1e-3, 100.0),
        Value::Float(1.0),
        "a master device's tip_delta is scaled by it",
    );
    /// Largest scaled tip_delta \[m\].
    pub const MAX_TIP_STEP: Key = optional(
        "controller.max_tip_step",
        "m",
        float(1e-6, 0.1),
        Value::Float(0.005),
        "a larger scaled tip_delta (a master device's glitch) is clipped to it, counted and said",
    );
    /// The inverse kinematics' time in one control cycle \[us\].
    pub const IK_BUDGET_US: Key = optional(
        "controller.ik_budget_us",
        "us",
        int(10, 100_000),
        Value::Int(150),
        "the inverse kinematics' time in one control cycle: past it, the solve goes on at the next cycle while the best feasible configuration so far is driven",
    );
}

/// `[can]`: the buses (restart to change any of them).
pub mod can {
    use super::{Key, Kind, MAX_BUSES, Value, int, optional, per_design, required};

    /// Longest interface name \[bytes\] (the kernel's IFNAMSIZ less its terminating zero).
    pub const IFNAME_BYTES: usize = 15;

    /// The backend.
    pub const BACKEND: Key = required(
        "can.backend",
        "-",
        Kind::Choice(&["virtual", "socketcan"]),
        "the in-process virtual bus with simulated drives, or Linux SocketCAN",
    );
    /// The interface of the one bus.
    pub const INTERFACE: Key = per_design(
        "can.interface",
        "-",
        Kind::Text { max_bytes: Some(IFNAME_BYTES) },
        "can.interfaces instead",
        "SocketCAN interface of the one bus (never with can.interfaces)",
    );
    /// The interfaces of several buses.
    pub const INTERFACES: Key = per_design(
        "can.interfaces",
        "-",
        Kind::Texts { min: 1, max: Some(MAX_BUSES), max_bytes: Some(IFNAME_BYTES) },
        "can.interface instead",
        "one distinct SocketCAN interface per bus, bus 0 first; each bus gets its own SYNC",
    );
    /// Bit rate [bit/s].
    pub const BITRATE: Key = required("can.bitrate", "bit/s", int(10_000, 1_000_000), "bit rate of every bus");
    /// The master's own node id (its heartbeat is 0x700 + it).
    pub const MASTER_NODE_ID: Key = optional(
        "can.master_node_id",
        "-",
        int(1, 127),
        Value::Int(0x7F),
        "the master's node id: it sends its heartbeat on 0x700 + it every drive.heartbeat_ms, and the drives consume it; restart to change",
    );
}

/// `[server]`: the network server.
pub mod server {
    use super::{Key, Kind, Value, int, optional, required};

    /// The longest recordings directory \[bytes\] (Linux's PATH_MAX).
    pub const RECORDINGS_DIR_BYTES: usize = 4096;

    /// Address to bind.
    pub const BIND: Key = required(
        "server.bind",
        "-",
        Kind::Text { max_bytes: None },
        "address:port to listen on, like 127.0.0.1:8080; restart to change",
    );
    /// Origins allowed to open `/ws`.
    pub const ALLOWED_ORIGINS: Key = required(
        "server.allowed_origins",
        "-",
        Kind::Texts { min: 0, max: None, max_bytes: None },
        "origins allowed to open /ws, each http(s)://host:port",
    );
    /// Telemetry rate \[Hz\].
    pub const TELEMETRY_HZ: Key =
        required("server.telemetry_hz", "Hz", int(1, 1000), "telemetry to every client, at most controller.rate_hz");
    /// Most WebSocket clients at once.
    pub const MAX_CLIENTS: Key = optional(
        "server.max_clients",
        "clients",
        int(1, 10_000),
        Value::Int(128),
        "WebSocket clients at once; restart to change",
    );
    /// Where recordings are written.
    pub const RECORDINGS_DIR: Key = optional(
        "server.recordings_dir",
        "-",
        Kind::Text { max_bytes: Some(RECORDINGS_DIR_BYTES) },
        Value::Str("recordings"),
        "where POST /api/recording writes (relative to the working directory unless absolute), no control characters; restart to change",
    );
    /// Write an accepted PUT back into the file.
    pub const PERSIST_CONFIG: Key = optional(
        "server.persist_config",
        "-",
        Kind::Bool,
        Value::Bool(false),
        "write a change PUT /api/config accepts back into the --config file, comments kept",
    );
}

/// `[simulation]`: the simulated plant's non-idealities (virtual bus only; restart to change).
pub mod simulation;

/// `[ros2]`: the server as a ROS 2 node (off by default).
pub mod ros2;

/// Every key, in the order of the document.
pub const KEYS: &[Key] = &[
    manipulator::BENDING_STIFFNESS,
    manipulator::AXIAL_STIFFNESS,
    manipulator::BENDING_LENGTH,
    manipulator::AXIAL_LENGTH,
    manipulator::SECTIONS,
    section::NAME,
    section::BENDING_STIFFNESS,
    section::AXIAL_STIFFNESS,
    section::BENDING_LENGTH,
    section::AXIAL_LENGTH,
    section::MAX_CURVATURE,
    manipulator::TENDONS,
    tendon::NAME,
    tendon::POSITION,
    tendon::STIFFNESS,
    tendon::LENGTH,
    tendon::NODE_ID,
    tendon::SECTION,
    tendon::BUS,
    tendon::GEAR_RATIO,
    tendon::COUNTS_PER_REV,
    tendon::PULLEY_RADIUS,
    tendon::DIRECTION,
    tendon::HOMING_OFFSET,
    tendon::VENDOR_ID,
    tendon::PRODUCT_CODE,
    tendon::HOMING,
    tendon::HOMING_METHOD,
    tendon::EDS,
    drive::GEAR_RATIO,
    drive::COUNTS_PER_REV,
    drive::PULLEY_RADIUS,
    drive::DIRECTION,
    drive::HOMING_OFFSET,
    drive::HEARTBEAT_MS,
    drive::FOLLOWING_ERROR_LIMIT,
    drive::MAX_VELOCITY,
    drive::MAX_ACCELERATION,
    drive::SDO_TIMEOUT_MS,
    drive::BOOT_TIMEOUT_MS,
    drive::VENDOR_ID,
    drive::PRODUCT_CODE,
    drive::HOMING,
    drive::HOMING_METHOD,
    drive::HOMING_TIMEOUT_MS,
    drive::EDS,
    controller::RATE_HZ,
    controller::RESOLVER,
    controller::AXIAL_STRAIN,
    controller::MAX_CURVATURE,
    controller::MIN_TENSION,
    controller::MAX_TENSION,
    controller::COMMAND_TIMEOUT_MS,
    controller::MAX_TENDON_SPEED,
    controller::SPIN_MARGIN_US,
    controller::FEEDBACK,
    controller::FEEDBACK_GAIN,
    controller::FEEDBACK_LIMIT_KAPPA,
    controller::FEEDBACK_LIMIT_EPS,
    controller::SENSOR_TIMEOUT_MS,
    controller::SENSOR_MAX_RATE_KAPPA,
    controller::SENSOR_MAX_RATE_EPS,
    controller::SENSOR_MAX_ERROR_KAPPA,
    controller::SENSOR_MAX_ERROR_EPS,
    controller::SENSOR_FILTER_MS,
    controller::FEEDBACK_DEADBAND_KAPPA,
    controller::FEEDBACK_DEADBAND_EPS,
    controller::MOTION_SCALE,
    controller::MAX_TIP_STEP,
    controller::IK_BUDGET_US,
    can::BACKEND,
    can::INTERFACE,
    can::INTERFACES,
    can::BITRATE,
    can::MASTER_NODE_ID,
    server::BIND,
    server::ALLOWED_ORIGINS,
    server::TELEMETRY_HZ,
    server::MAX_CLIENTS,
    server::RECORDINGS_DIR,
    server::PERSIST_CONFIG,
    simulation::FRICTION,
    simulation::CAPSTAN_MU,
    simulation::SHAFT_BEND,
    simulation::STIFFNESS_ERROR,
    simulation::SENSOR_HZ,
    simulation::SENSOR_NOISE_KAPPA,
    simulation::SENSOR_NOISE_EPS,
    simulation::SEED,
    ros2::ENABLED,
    ros2::DOMAIN_ID,
    ros2::NAMESPACE,
    ros2::RATE_HZ,
    ros2::COMMANDS,
];

#[cfg(test)]
mod tests {
    use super::*;

    /// Each key once; every default in its key's range; list keys under a list.
    #[test]
    fn the_table_is_consistent() {
        for (i, k) in KEYS.iter().enumerate() {
            assert!(KEYS[..i].iter().all(|o| o.path != k.path), "{} twice", k.path);
            assert!(!k.doc.is_empty() && !k.unit.is_empty(), "{}", k.path);
            if let Some((list, _)) = k.path.split_once("[].") {
                let l = KEYS.iter().find(|l| l.path == list).unwrap_or_else(|| panic!("{}: no list {list}", k.path));
                assert!(matches!(l.kind, Kind::Tables { .. }), "{}", k.path);
            }
            let ok = match (k.kind, k.absent) {
                (_, Absent::Required | Absent::PerDesign(_)) => true,
                (Kind::Float { lo, hi, open, .. }, Absent::Default(Value::Float(v))) => {
                    lo <= v && (v < hi || (!open && v == hi))
                }
                (Kind::Int { lo, hi }, Absent::Default(Value::Int(v))) => (lo..=hi).contains(&v),
                (Kind::Natural, Absent::Default(Value::Int(v))) => v >= 0,
                (Kind::Choice(w), Absent::Default(Value::Str(v))) => w.contains(&v),
                (Kind::Bool, Absent::Default(Value::Bool(_))) => true,
                (Kind::Text { max_bytes }, Absent::Default(Value::Str(v))) => {
                    !v.is_empty() && max_bytes.is_none_or(|m| v.len() <= m)
                }
                _ => false,
            };
            assert!(ok, "{}: default {:?} is not one of its values {:?}", k.path, k.absent, k.kind);
        }
    }

    /// The words of the choices are the serde names of the configuration's enums.
    #[test]
    fn choices_are_the_enums_names() {
        use crate::config::{CanBackend, FeedbackMode, ResolverKind};
        use std::collections::BTreeSet;
        let names = |k: &Key| match k.kind {
            Kind::Choice(w) => w.iter().map(|w| w.to_string()).collect::<BTreeSet<_>>(),
            _ => panic!("{} is no choice", k.path),
        };
        let serde_name = |v: serde_json::Value| v.as_str().expect("a word").to_string();
        let resolvers = ResolverKind::ALL.iter().map(|r| serde_name(serde_json::json!(r))).collect();
        assert_eq!(names(&controller::RESOLVER), resolvers);
        let modes = [FeedbackMode::Off, FeedbackMode::Integral].map(|m| serde_name(serde_json::json!(m)));
        assert_eq!(names(&controller::FEEDBACK), modes.into());
        let backends = [CanBackend::Virtual, CanBackend::Socketcan].map(|b| serde_name(serde_json::json!(b)));
        assert_eq!(names(&can::BACKEND), backends.into());
    }

    use crate::config::Config;
    use crate::config::reference::key_of;
    use std::collections::BTreeMap;

    /// `config/default.toml` with the keys it shows commented out (`# homing_offset = 0`,
    /// `# [simulation]`, `# friction = 0.0`) read as written: the optional keys it leaves to
    /// their defaults, documented in place.
    fn default_toml_uncommented() -> String {
        let is_key_line = |l: &str| {
            let name: String = l.chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect();
            !name.is_empty() && l[name.len()..].starts_with(" = ")
        };
        let is_header = |l: &str| {
            let t = l.trim_end();
            t.starts_with('[')
                && t.ends_with(']')
                && t[1..t.len() - 1].chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        };
        crate::config::DEFAULT_TOML
            .lines()
            .map(|l| match l.strip_prefix("# ") {
                Some(rest) if is_key_line(rest) || is_header(rest) => rest,
                _ => l,
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Every leaf of `v` under `path`, with its key path: a list of tables is a leaf itself
    /// and each table in it (`manipulator.tendons[1].name`); a pair whose components are keys
    /// of the table gives each (`controller.feedback_limit[0]`); other lists are leaves.
    fn leaves(v: &toml::Value, path: &str, out: &mut Vec<(String, toml::Value)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    leaves(v, &if path.is_empty() { k.clone() } else { format!("{path}.{k}") }, out);
                }
            }
            toml::Value::Array(a) if !a.is_empty() && a.iter().all(toml::Value::is_table) => {
                out.push((path.to_string(), v.clone()));
                for (i, t) in a.iter().enumerate() {
                    leaves(t, &format!("{path}[{i}]"), out);
                }
            }
            toml::Value::Array(a) if KEYS.iter().any(|k| k.path == format!("{path}[0]")) => {
                for (i, c) in a.iter().enumerate() {
                    out.push((format!("{path}[{i}]"), c.clone()));
                }
            }
            _ => out.push((path.to_string(), v.clone())),
        }
    }

    /// Whether `key` takes the TOML value `v`.
    fn admits(key: &Key, v: &toml::Value) -> bool {
        use toml::Value as T;
        let number = |v: &T| v.as_float().or_else(|| v.as_integer().map(|i| i as f64));
        match (key.kind, v) {
            (Kind::Float { word: Some(w), .. }, T::String(s)) => s == w,
            // A position is a number (planar) or [x, y] (spatial): the range is each coordinate's.
            (Kind::Float { .. }, T::Array(a)) if key.path.ends_with(".position") => {
                a.len() == 2 && a.iter().all(|c| admits(key, c))
            }
            (Kind::Float { lo, hi, open, .. }, v) => {
                number(v).is_some_and(|x| lo <= x && (x < hi || (!open && x == hi)))
            }
            (Kind::Int { lo, hi }, T::Integer(i)) => (lo..=hi).contains(i),
            (Kind::Natural, T::Integer(i)) => *i >= 0,
            (Kind::Sign, T::Integer(i)) => *i == 1 || *i == -1,
            (Kind::Choice(words), T::String(s)) => words.contains(&s.as_str()),
            (Kind::Bool, T::Boolean(_)) => true,
            (Kind::Text { max_bytes }, T::String(s)) => !s.is_empty() && max_bytes.is_none_or(|m| s.len() <= m),
            (Kind::Texts { min, max, max_bytes }, T::Array(a)) => {
                a.len() >= min
                    && max.is_none_or(|m| a.len() <= m)
                    && a.iter()
                        .all(|s| s.as_str().is_some_and(|s| !s.is_empty() && max_bytes.is_none_or(|m| s.len() <= m)))
            }
            (Kind::Tables { min, max }, T::Array(a)) => (min..=max).contains(&a.len()),
            _ => false,
        }
    }

    /// `config/default.toml` agrees with the table: each of its keys (those it shows
    /// commented out included) is a key of the table and holds one of its values; each key
    /// with a fixed default, outside the lists of tables, is there with that default (the
    /// keys of a list's tables are per tendon or section: a shipped tendon leaves its
    /// optional ones out); and its commented-out keys are exactly the defaults, so reading
    /// them changes nothing.
    #[test]
    fn default_toml_agrees_with_the_table() {
        let text = default_toml_uncommented();
        let doc: toml::Table = toml::from_str(&text).expect("default.toml, its keys uncommented, is TOML");
        let doc = toml::Value::Table(doc);
        let mut found = Vec::new();
        leaves(&doc, "", &mut found);
        let by_path: BTreeMap<&str, &toml::Value> = found.iter().map(|(p, v)| (p.as_str(), v)).collect();
        for (path, v) in &found {
            let key = key_of(path).unwrap_or_else(|| panic!("config/default.toml: {path} is not in the table of keys"));
            assert!(admits(key, v), "config/default.toml: {path} = {v} is not one of {}", key.range_text());
        }
        for k in KEYS.iter().filter(|k| !k.path.contains("[]")) {
            let Absent::Default(d) = k.absent else { continue };
            let v = by_path.get(k.path).unwrap_or_else(|| {
                panic!("config/default.toml does not show {} (default {}), not even commented out", k.path, d.text())
            });
            let same = match (d, v) {
                (Value::Float(x), v) => v.as_float().or_else(|| v.as_integer().map(|i| i as f64)) == Some(x),
                (Value::Int(x), v) => v.as_integer() == Some(x),
                (Value::Str(x), v) => v.as_str() == Some(x),
                (Value::Bool(x), v) => v.as_bool() == Some(x),
            };
            assert!(same, "config/default.toml: {} = {v}, but its default is {}", k.path, d.text());
        }
        let commented = Config::from_toml_str(&text).expect("default.toml with its keys uncommented loads");
        assert_eq!(commented, Config::default_config(), "a commented-out key of default.toml is not its default");
    }

    /// A number as `config/default.toml`'s comments write a bound: `1e-3`, `2^30`, `8 pi`.
    fn comment_number(s: &str) -> Option<f64> {
        let s = s.trim();
        if let Some(rest) = s.strip_suffix(" pi") {
            return rest.parse::<f64>().ok().map(|x| x * std::f64::consts::PI);
        }
        let (sign, s) = s.strip_prefix('-').map_or((1.0, s), |r| (-1.0, r));
        let x = match s.split_once('^') {
            Some((b, e)) => b.parse::<f64>().ok()?.powi(e.parse().ok()?),
            None => s.parse().ok()?,
        };
        Some(sign * x)
    }

    /// The ranges a comment states, in order: `[lo, hi]` or `[lo, hi)` of two numbers, not
    /// within parentheses (`optional ([20, 0.05])` is a default, not a range).
    fn stated_ranges(comment: &str) -> Vec<(f64, f64, bool)> {
        let mut out = Vec::new();
        let b = comment.as_bytes();
        for (i, _) in comment.match_indices('[') {
            if i > 0 && b[i - 1] == b'(' {
                continue;
            }
            let Some(len) = comment[i + 1..].find([']', ')']) else { continue };
            let inside = &comment[i + 1..i + 1 + len];
            let open = b[i + 1 + len] == b')';
            if let Some((lo, hi)) = inside.split_once(", ")
                && let (Some(lo), Some(hi)) = (comment_number(lo), comment_number(hi))
            {
                out.push((lo, hi, open));
            }
        }
        out
    }

    /// The ranges `config/default.toml`'s comments state are the table's, component by
    /// component, and every number key it comments on states its own (one per component).
    #[test]
    fn default_toml_states_the_tables_ranges() {
        let text = default_toml_uncommented();
        let lines: Vec<&str> = text.lines().collect();
        let mut table = String::new();
        let mut checked = 0;
        for (n, line) in lines.iter().enumerate() {
            let code = line.split('#').next().unwrap_or("").trim();
            if code.starts_with('[') {
                table = code.trim_matches(|c| c == '[' || c == ']').to_string();
                if code.starts_with("[[") {
                    table.push_str("[]");
                }
                continue;
            }
            let Some((name, _)) = code.split_once(" = ") else { continue };
            let Some((_, first)) = line.split_once('#') else { continue };
            // The comment goes on in the indented comment lines below it.
            let mut comment = first.to_string();
            for next in &lines[n + 1..] {
                match next.trim_start().strip_prefix('#') {
                    Some(more) if next.starts_with(' ') => comment.push_str(more),
                    _ => break,
                }
            }
            let path = format!("{table}.{name}");
            let components: Vec<&Key> = match key_of(&path) {
                Some(k) => vec![k],
                None => KEYS
                    .iter()
                    .filter(|k| k.path.strip_suffix("[0]").or(k.path.strip_suffix("[1]")) == Some(path.as_str()))
                    .collect(),
            };
            assert!(!components.is_empty(), "line {}: {path} is not in the table", n + 1);
            let ranges: Vec<(f64, f64, bool)> = components
                .iter()
                .filter_map(|k| match k.kind {
                    Kind::Float { lo, hi, open, .. } => Some((lo, hi, open)),
                    Kind::Int { lo, hi } => Some((lo as f64, hi as f64, false)),
                    _ => None,
                })
                .collect();
            let stated = stated_ranges(&comment);
            // spin_margin_us's end is one control period, which depends on rate_hz.
            let expected = if path == super::controller::SPIN_MARGIN_US.path { 0 } else { ranges.len() };
            assert_eq!(stated.len(), expected, "line {}: {path} states {stated:?}, the table says {ranges:?}", n + 1);
            for (s, r) in stated.iter().zip(&ranges) {
                let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs());
                assert!(
                    close(s.0, r.0) && close(s.1, r.1) && s.2 == r.2,
                    "line {}: {path} states {s:?}, the table says {r:?}",
                    n + 1
                );
                checked += 1;
            }
        }
        assert!(checked > 40, "only {checked} ranges checked");
    }
}
