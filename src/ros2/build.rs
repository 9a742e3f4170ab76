//! The node's messages from a telemetry snapshot and the configuration: pure functions,
//! run on the node's thread (they allocate; never on the control thread).

use super::msgs::{
    ColorRgba, DiagnosticArray, DiagnosticStatus, Header, JointState, KeyValue, Marker, OperatingState, Point, Pose,
    PoseStamped, Quaternion, TfMessage, Time, Transform, TransformStamped, Vector3,
};
use crate::config::Config;
use crate::control::{State, Telemetry};
use crate::model::tip::{Mat3, Vec3};
use crate::model::{Manipulator, Q, backbone, section_frames};

/// Points drawn along each section of the backbone marker.
pub const BACKBONE_POINTS_PER_SECTION: usize = 20;
/// The backbone marker's line width \[m\].
const BACKBONE_WIDTH: f64 = 0.002;

/// The names a design's messages use: q's joints, the tendons, the frames.
#[derive(Debug, Clone, PartialEq)]
pub struct Names {
    /// q's components in order: `<section>/kappa_x`, `<section>/kappa_y`, `<section>/eps`
    /// (planar `<section>/kappa`, `<section>/eps`).
    pub q: Vec<String>,
    /// The tendons' names in order.
    pub tendons: Vec<String>,
    /// The base frame, `<namespace>_base` (`catheter_base`).
    pub base: String,
    /// Each section's tip frame, `<namespace>/<section>`.
    pub sections: Vec<String>,
    /// The tip's frame, `<namespace>/tip`.
    pub tip: String,
}

impl Names {
    /// The names of `cfg`'s design under its `ros2.namespace`: a section is named by its
    /// `name`, or `s1`, `s2`, ... base first.
    pub fn of(cfg: &Config) -> Names {
        let ns = cfg.ros2.namespace.trim_start_matches('/');
        let k = cfg.n_sections();
        let section = |j: usize| {
            cfg.manipulator.sections.get(j).and_then(|s| s.name.clone()).unwrap_or_else(|| format!("s{}", j + 1))
        };
        let parts: &[&str] = if cfg.is_spatial() { &["kappa_x", "kappa_y", "eps"] } else { &["kappa", "eps"] };
        Names {
            q: (0..k).flat_map(|j| parts.iter().map(move |p| format!("{}/{p}", section(j)))).collect(),
            tendons: cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect(),
            base: format!("{ns}_base"),
            sections: (0..k).map(|j| format!("{ns}/{}", section(j))).collect(),
            tip: format!("{ns}/tip"),
        }
    }
}

/// The stamp of a snapshot: the controller's epoch plus its cycle time `t` \[s\].
pub fn stamp(epoch_ns: u64, t: f64) -> Time {
    let ns = epoch_ns.saturating_add((t.max(0.0) * 1e9) as u64);
    Time { sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32, nanosec: (ns % 1_000_000_000) as u32 }
}

/// A JointState of `position` (and `effort`, when not empty) named `names`.
pub fn joint_state(stamp: Time, names: &[String], position: &[f64], effort: &[f64]) -> JointState {
    JointState {
        header: Header { stamp, frame_id: String::new() },
        name: names.to_vec(),
        position: position.to_vec(),
        velocity: Vec::new(),
        effort: effort.to_vec(),
    }
}

/// The unit quaternion of rotation `r` (row-major; columns the frame's axes).
pub fn quaternion(r: &Mat3) -> Quaternion {
    let (m00, m11, m22) = (r[0][0], r[1][1], r[2][2]);
    let trace = m00 + m11 + m22;
    let (x, y, z, w) = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        ((r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s, s / 4.0)
    } else if m00 > m11 && m00 > m22 {
        let s = (1.0 + m00 - m11 - m22).sqrt() * 2.0;
        (s / 4.0, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s, (r[2][1] - r[1][2]) / s)
    } else if m11 > m22 {
        let s = (1.0 + m11 - m00 - m22).sqrt() * 2.0;
        ((r[0][1] + r[1][0]) / s, s / 4.0, (r[1][2] + r[2][1]) / s, (r[0][2] - r[2][0]) / s)
    } else {
        let s = (1.0 + m22 - m00 - m11).sqrt() * 2.0;
        ((r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, s / 4.0, (r[1][0] - r[0][1]) / s)
    };
    let n = (x * x + y * y + z * z + w * w).sqrt();
    if n > 0.0 && n.is_finite() { Quaternion { x: x / n, y: y / n, z: z / n, w: w / n } } else { Quaternion::default() }
}

fn point(p: Vec3) -> Point {
    Point { x: p[0], y: p[1], z: p[2] }
}

/// The tip pose at q in the base frame (`measured_cp`, `setpoint_cp`).
pub fn pose(stamp: Time, names: &Names, man: &Manipulator, q: &Q) -> PoseStamped {
    let frames = section_frames(man, q);
    let (p, r) = frames[man.k - 1];
    PoseStamped {
        header: Header { stamp, frame_id: names.base.clone() },
        pose: Pose { position: point(p), orientation: quaternion(&r) },
    }
}

/// `/tf`: the base to each section's tip frame, and to the tip, at q.
pub fn tf(stamp: Time, names: &Names, man: &Manipulator, q: &Q) -> TfMessage {
    let frames = section_frames(man, q);
    let one = |child: &str, (p, r): (Vec3, Mat3)| TransformStamped {
        header: Header { stamp, frame_id: names.base.clone() },
        child_frame_id: child.to_string(),
        transform: Transform { translation: Vector3 { x: p[0], y: p[1], z: p[2] }, rotation: quaternion(&r) },
    };
    let mut transforms: Vec<TransformStamped> =
        names.sections.iter().zip(frames.iter()).take(man.k).map(|(n, f)| one(n, *f)).collect();
    transforms.push(one(&names.tip, frames[man.k - 1]));
    TfMessage { transforms }
}

/// `backbone`: the backbone at q as one LINE_STRIP in the base frame (id 0, replaced by
/// each message).
pub fn marker(stamp: Time, names: &Names, man: &Manipulator, q: &Q, points: &mut Vec<Vec3>) -> Marker {
    backbone(man, q, BACKBONE_POINTS_PER_SECTION, points);
    Marker {
        header: Header { stamp, frame_id: names.base.clone() },
        ns: "backbone".into(),
        id: 0,
        kind: Marker::LINE_STRIP,
        action: Marker::ADD,
        pose: Pose::default(),
        scale: Vector3 { x: BACKBONE_WIDTH, y: 0.0, z: 0.0 },
        color: ColorRgba { r: 0.18, g: 0.49, b: 0.82, a: 1.0 },
        points: points.iter().map(|p| point(*p)).collect(),
        ..Marker::default()
    }
}

/// CRTK's operating state of the controller: `init`/`enabling`/`stopped` -> DISABLED,
/// `holding`/`running` -> ENABLED (busy while running), held by a stop no command has
/// followed (`paused`) -> PAUSED, `fault` -> FAULT. Homed once the drives are enabled.
pub fn operating_state(stamp: Time, state: State, paused: bool) -> OperatingState {
    let word = match state {
        State::Fault => "FAULT",
        State::Holding | State::Running if paused => "PAUSED",
        State::Holding | State::Running => "ENABLED",
        State::Init | State::Enabling | State::Stopped => "DISABLED",
    };
    OperatingState {
        header: Header { stamp, frame_id: String::new() },
        state: word.into(),
        is_homed: matches!(state, State::Holding | State::Running | State::Fault),
        is_busy: state == State::Running && !paused,
    }
}

/// What `/diagnostics` reports besides the snapshot.
pub struct DiagnosticInputs<'a> {
    /// The loop's metrics.
    pub metrics: &'a crate::server::LoopMetrics,
    /// `GET /api/drives`'s body.
    pub drives: &'a serde_json::Value,
    /// Who holds the lease.
    pub lease: Option<&'static str>,
    /// ROS 2 commands passed, refused and ignored; messages dropped.
    pub ros2: [u64; 4],
}

fn kv(key: &str, value: impl ToString) -> KeyValue {
    KeyValue { key: key.into(), value: value.to_string() }
}

/// `/diagnostics`: the loop, each drive, each bus, the recording.
pub fn diagnostics(stamp: Time, cfg: &Config, t: &Telemetry, d: &DiagnosticInputs) -> DiagnosticArray {
    use DiagnosticStatus as S;
    let m = d.metrics;
    let mut status = Vec::new();
    let loop_level = if t.state == State::Fault {
        S::ERROR
    } else if m.overruns > 0 {
        S::WARN
    } else {
        S::OK
    };
    status.push(S {
        level: loop_level,
        name: "tendon_teleop: loop".into(),
        message: format!("{} at {} Hz, {} overruns", t.state.name(), m.rate_hz, m.overruns),
        hardware_id: String::new(),
        values: vec![
            kv("state", t.state.name()),
            kv("rate_hz", m.rate_hz),
            kv("cycles", m.cycles),
            kv("overruns", m.overruns),
            kv("jitter_p50_us", m.jitter_p50_us),
            kv("jitter_p99_us", m.jitter_p99_us),
            kv("jitter_max_us", m.jitter_max_us),
            kv("faults", m.faults),
            kv("lease", d.lease.unwrap_or("none")),
            kv("ros2_commands", d.ros2[0]),
            kv("ros2_rejected", d.ros2[1]),
            kv("ros2_ignored", d.ros2[2]),
            kv("ros2_dropped", d.ros2[3]),
        ],
    });
    let drives = d.drives.get("drives").and_then(|v| v.as_array()).cloned().unwrap_or_default();
    for (i, tendon) in cfg.manipulator.tendons.iter().enumerate() {
        let node = tendon.node_id;
        let faults: Vec<String> =
            t.faults.iter().filter(|f| f.node == node && node != 0).map(|f| f.name().to_string()).collect();
        let drive = drives.get(i);
        let field = |k: &str| drive.and_then(|d| d.get(k)).and_then(|v| v.as_str()).unwrap_or("unknown").to_string();
        let bring_up = field("bring_up");
        let level = if !faults.is_empty() || bring_up == "failed" {
            S::ERROR
        } else if bring_up == "done" {
            S::OK
        } else {
            S::WARN
        };
        let message = match drive.and_then(|d| d.get("error")).and_then(|v| v.as_str()) {
            Some(e) => e.to_string(),
            None if !faults.is_empty() => faults.join(", "),
            None => format!("bring-up {bring_up}, NMT {}", field("nmt_state")),
        };
        status.push(S {
            level,
            name: format!("tendon_teleop: drive {}", tendon.name),
            message,
            hardware_id: format!("node {node}"),
            values: vec![
                kv("node", node),
                kv("nmt_state", field("nmt_state")),
                kv("bring_up", bring_up),
                kv("statusword", format!("0x{:04X}", t.statuswords[i])),
                kv("counts_cmd", t.counts_cmd[i]),
                kv("counts_actual", t.counts_actual[i]),
                kv("tension_n", t.tensions.get(i).copied().unwrap_or(0.0)),
            ],
        });
    }
    // A bus error does not name its bus: each bus shows every one (and says so).
    let errors: Vec<&'static str> =
        t.faults.iter().filter(|f| f.name() == "bus_error").filter_map(|f| f.bus_kind()).collect();
    let backend = match cfg.can.backend {
        crate::config::CanBackend::Virtual => "virtual",
        crate::config::CanBackend::Socketcan => "socketcan",
    };
    for (b, name) in cfg.can.names().iter().enumerate() {
        let nodes: Vec<String> = (0..cfg.n_tendons())
            .filter(|&i| cfg.bus_of(i) == b)
            .map(|i| cfg.manipulator.tendons[i].node_id.to_string())
            .collect();
        status.push(S {
            level: if errors.is_empty() { S::OK } else { S::ERROR },
            name: format!("tendon_teleop: bus {name}"),
            message: if errors.is_empty() {
                "ok".into()
            } else {
                format!("bus error on the CAN buses (not said which): {}", errors.join(", "))
            },
            hardware_id: (*name).to_string(),
            values: vec![
                kv("backend", backend),
                kv("nodes", nodes.join(" ")),
                kv("frames_sent_all_buses", m.frames_sent),
                kv("frames_received_all_buses", m.frames_received),
            ],
        });
    }
    let (level, message, values) = match &m.recording {
        Some(r) if r.on => (
            if r.dropped > 0 { S::WARN } else { S::OK },
            "recording".to_string(),
            vec![kv("bytes", r.bytes), kv("messages", r.messages), kv("dropped", r.dropped)],
        ),
        Some(r) => (S::OK, "off".to_string(), vec![kv("bytes", r.bytes), kv("messages", r.messages)]),
        None => (S::OK, "off".to_string(), Vec::new()),
    };
    status.push(S { level, name: "tendon_teleop: recording".into(), message, hardware_id: String::new(), values });
    DiagnosticArray { header: Header { stamp, frame_id: String::new() }, status }
}
