//! The `Copy` telemetry snapshot the real-time thread publishes every cycle, and its JSON
//! message ([`crate::wire::TelemetryJson`]). Building the snapshot allocates nothing; [`Telemetry::to_json`]
//! runs on the reader's side.

use super::safety::{FaultList, State};
use super::stats::LoopStats;
use crate::model::{ClipReason, Measured, N_MAX, Q, ResolveError, TendonVec};
use crate::wire::{CommandErrorJson, FaultJson, ForwardOutput, LoopJson, QJson, SensorJson, TelemetryJson};
use serde_json::Value;

/// One cycle's state of the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Telemetry {
    /// Time since the controller started \[s\].
    pub t: f64,
    /// Cycle number (1 for the first cycle).
    pub seq: u64,
    /// Controller state.
    pub state: State,
    /// Number of tendons n.
    pub n: usize,
    /// The latest command's q_des (zero before the first).
    pub q_des: Q,
    /// The filtered q being driven to (zero before the first command).
    pub q: Q,
    /// The filter changed the command.
    pub clipped: bool,
    /// Why it changed it.
    pub reasons: ClipReason,
    /// Resolved tensions of q \[N\].
    pub tensions: TendonVec,
    /// Rate-limited tendon displacement targets \[m\].
    pub displacements: TendonVec,
    /// Motor targets sent \[counts\].
    pub counts_cmd: [i32; N_MAX],
    /// Position actual reported by each drive \[counts\].
    pub counts_actual: [i32; N_MAX],
    /// The homing offset of each drive in force \[counts\].
    pub homing_offsets: [i32; N_MAX],
    /// Latest statusword of each drive.
    pub statuswords: [u16; N_MAX],
    /// Node id of each drive.
    pub nodes: [u8; N_MAX],
    /// The catheter as measured (simulated catheter, or forward kinematics of the drive positions).
    pub measured: Measured,
    /// Faults since the last successful enable.
    pub faults: FaultList,
    /// The latest command's operator sequence number (0 before the first).
    pub command_seq: u64,
    /// The latest command the model could not take (its operator seq and why), held
    /// without a fault; cleared by the next command that resolves.
    pub command_error: Option<(u64, ResolveError)>,
    /// Loop timing.
    pub loop_stats: LoopStats,
    /// The outer loop's mode.
    pub feedback: crate::config::FeedbackMode,
    /// Its correction of q.
    pub q_correction: Q,
    /// The shape sensor: state, last accepted sample and the counts of the gate.
    pub sensor_state: super::feedback::SensorState,
    /// The last accepted sample's q.
    pub sensor_q: Q,
    /// Samples accepted and rejected.
    pub sensor_counts: (u64, u64),
    /// Where the last accepted sample came from.
    pub sensor_source: super::feedback::SensorSource,
    /// Some component of the feedback correction sits at `controller.feedback_limit`.
    pub correction_at_limit: bool,
    /// The tip of `q` \[m\], base frame.
    pub tip: [f64; 3],
    /// The task-space target being followed \[m\] (None: not in task space).
    pub tip_target: Option<[f64; 3]>,
    /// The tip of the measured q \[m\].
    pub tip_measured: [f64; 3],
    /// The operator's clutch is out.
    pub clutch_out: bool,
    /// Tip deltas clipped to `controller.max_tip_step` so far.
    pub tip_clipped: u64,
    /// Filter calls the inverse kinematics made this cycle.
    pub ik_calls: u32,
    /// A solve of the inverse kinematics is under way (its budget stopped it; it goes on
    /// at the next cycle).
    pub ik_solving: bool,
}

impl Telemetry {
    /// The snapshot before the first cycle: state `init`, everything zero.
    pub fn initial(k: usize, sec_m: usize, n: usize, rate_hz: u32) -> Telemetry {
        Telemetry {
            t: 0.0,
            seq: 0,
            state: State::Init,
            n,
            q_des: Q::zeros_sections(k, sec_m),
            q: Q::zeros_sections(k, sec_m),
            clipped: false,
            reasons: ClipReason::default(),
            tensions: TendonVec::zeros(n),
            displacements: TendonVec::zeros(n),
            counts_cmd: [0; N_MAX],
            counts_actual: [0; N_MAX],
            homing_offsets: [0; N_MAX],
            statuswords: [0; N_MAX],
            nodes: [0; N_MAX],
            measured: Measured::rest(k, sec_m, n),
            faults: FaultList::default(),
            command_seq: 0,
            command_error: None,
            loop_stats: LoopStats { rate_hz, ..LoopStats::default() },
            feedback: crate::config::FeedbackMode::Off,
            q_correction: Q::zeros_sections(k, sec_m),
            sensor_state: super::feedback::SensorState::None,
            sensor_q: Q::zeros_sections(k, sec_m),
            sensor_counts: (0, 0),
            sensor_source: super::feedback::SensorSource::None,
            correction_at_limit: false,
            tip: [0.0; 3],
            tip_target: None,
            tip_measured: [0.0; 3],
            clutch_out: false,
            tip_clipped: 0,
            ik_calls: 0,
            ik_solving: false,
        }
    }

    /// The n motor targets \[counts\].
    pub fn counts_cmd(&self) -> &[i32] {
        &self.counts_cmd[..self.n]
    }

    /// The n drive positions \[counts\].
    pub fn counts_actual(&self) -> &[i32] {
        &self.counts_actual[..self.n]
    }

    /// True when a fault named `name` is listed.
    pub fn has_fault(&self, name: &str) -> bool {
        self.faults.iter().any(|f| f.name() == name)
    }

    /// The telemetry message (`wire::TelemetryJson`); `tendon_names` (tendon order) name
    /// each fault's tendon.
    pub fn to_json(&self, tendon_names: &[String]) -> Value {
        serde_json::to_value(self.message(tendon_names)).expect("telemetry serialises")
    }

    /// The telemetry message as its wire type, to serialise straight to bytes (the
    /// recorder's writer) or to a [`Value`] ([`Telemetry::to_json`]).
    pub fn message<'a>(&'a self, tendon_names: &'a [String]) -> TelemetryJson<'a, Vec<FaultJson<'a>>> {
        let n = self.n;
        let faults: Vec<FaultJson> = self
            .faults
            .iter()
            .map(|f| FaultJson {
                name: f.name(),
                node: f.node,
                tendon: self.node_index(f.node).and_then(|i| tendon_names.get(i)).map(String::as_str),
                code: f.code,
                seq: f.seq,
                message: f.message(),
                kind: f.bus_kind(),
            })
            .collect();
        TelemetryJson {
            kind: "telemetry",
            t: self.t,
            seq: self.seq,
            state: self.state.name(),
            q_des: QJson::from(&self.q_des),
            q: QJson::from(&self.q),
            clipped: self.clipped,
            tensions: &self.tensions[..],
            displacements: &self.displacements[..],
            counts_cmd: &self.counts_cmd[..n],
            counts_actual: &self.counts_actual[..n],
            homing_offsets: &self.homing_offsets[..n],
            measured: ForwardOutput {
                q: QJson::from(&self.measured.q),
                tensions: &self.measured.tensions[..],
                slack: self.measured.slack(),
            },
            faults,
            command_error: self.command_error.map(|(seq, e)| CommandErrorJson { seq, message: e.to_string() }),
            loop_: LoopJson {
                rate_hz: self.loop_stats.rate_hz,
                jitter_p99_us: self.loop_stats.jitter.p99,
                overruns: self.loop_stats.overruns,
            },
            feedback: self.feedback.name(),
            q_correction: (self.feedback != crate::config::FeedbackMode::Off).then(|| QJson::from(&self.q_correction)),
            sensor: SensorJson {
                state: self.sensor_state.name(),
                source: self.sensor_source.name(),
                q: (self.sensor_state != super::feedback::SensorState::None).then(|| QJson::from(&self.sensor_q)),
                accepted: self.sensor_counts.0,
                rejected: self.sensor_counts.1,
                at_limit: self.correction_at_limit,
                address: None,
            },
            clip: self.reasons.names().collect(),
            tip: self.tip,
            tip_target: self.tip_target,
            tip_measured: self.tip_measured,
            clutch: if self.clutch_out { "out" } else { "engaged" },
            tip_clipped: self.tip_clipped,
            ik_calls: self.ik_calls,
            ik_solving: self.ik_solving,
            lease: None,
            recording: None,
        }
    }

    fn node_index(&self, node: u8) -> Option<usize> {
        self.nodes[..self.n].iter().position(|&x| x == node)
    }
}
