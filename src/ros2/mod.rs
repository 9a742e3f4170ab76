//! The server as a ROS 2 node (`[ros2]`, off by default): `tendon_teleop` in the
//! configured namespace, over DDS (RTPS, through the `ros2-client` crate: no ROS
//! installation), with CRTK's topic names.
//!
//! Published at `ros2.rate_hz` (each new control cycle's snapshot at most once):
//! `measured_js` and `setpoint_js` (q measured and being driven), `actuators/measured_js`
//! and `actuators/setpoint_js` (each tendon's displacement and tension), `measured_cp` and
//! `setpoint_cp` (the tip pose in `<namespace>_base`), `/tf` (the base to each section's
//! tip frame and the tip, measured) and `backbone` (a LINE_STRIP marker of the measured
//! backbone). `operating_state` when it changes, `/diagnostics` once a second.
//!
//! QoS: every topic is reliable with a writer that never waits (a reader's full window
//! drops the message, counted in `ros2_dropped_total`), so best-effort and reliable readers
//! (rviz2, tf2) both match; `operating_state` is also transient local (a late joiner gets
//! the current state). The command topics (`servo_jp`, `servo_cp`, `actuators/servo_jp`:
//! best effort readers; `state_command`: reliable) are read only with `ros2.commands`, and
//! each message goes to [`AppState::ros2_command`], which takes it only while ROS 2 holds
//! the lease (`crate::server::handover`).
//!
//! Threads: the node's own (publishing, commands) and `ros2-client`'s spinner (discovery,
//! `ros_discovery_info`), and RustDDS's. None is the control thread, which never waits on
//! DDS: the node reads the controller's telemetry snapshot ([`crate::server::ControlPort::snapshot`])
//! and passes commands through the operator's slot.

pub mod build;
pub mod commands;
pub mod msgs;

use crate::config::Config;
use crate::model::Manipulator;
use crate::server::AppState;
use build::{DiagnosticInputs, Names};
use msgs::{
    DiagnosticArray, JointState, Marker, OperatingState, PoseStamped, StringStamped, TfMessage, Time, TypeName,
};
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, Publisher, QosProfile};
use ros2_client::{Node as RosNode, Subscription};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The node's name.
pub const NODE_NAME: &str = "tendon_teleop";
/// The topics the node publishes (relative to its namespace unless absolute).
pub const PUBLISHED: [&str; 10] = [
    "measured_js",
    "setpoint_js",
    "actuators/measured_js",
    "actuators/setpoint_js",
    "measured_cp",
    "setpoint_cp",
    "operating_state",
    "/tf",
    "backbone",
    "/diagnostics",
];
/// The command topics it reads with `ros2.commands`.
pub const COMMAND_TOPICS: [&str; 4] = ["servo_jp", "servo_cp", "actuators/servo_jp", "state_command"];
/// Messages taken from one command topic per publishing period, at most (the slot keeps
/// the newest; the reader's history holds the rest until the next period).
const COMMANDS_PER_PERIOD: usize = 16;
/// How often `/diagnostics` is published.
const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(1);

/// Telemetry topics: reliable, never waiting, the newest few.
const TELEMETRY_QOS: QosProfile = QosProfile::publisher_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Fail })
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 4 });
/// State topics: as telemetry, and transient local (a late joiner gets the latest).
const STATE_QOS: QosProfile = QosProfile::publisher_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Fail })
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 1 });
/// Servo command readers: best effort (matches every writer), the newest few.
const SERVO_QOS: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: COMMANDS_PER_PERIOD });
/// `state_command`'s reader: reliable (a pause is not to be lost).
const STATE_COMMAND_QOS: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::Reliable { when_full: WhenFull::Fail })
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: COMMANDS_PER_PERIOD });

/// The running node: its thread stops and joins when this is dropped.
pub struct Node {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Drop for Node {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Why the node could not start.
#[derive(Debug, thiserror::Error)]
#[error("ROS 2: {0}")]
pub struct StartError(String);

fn topic_name(name: &str) -> Result<Name, StartError> {
    Name::parse(name).map_err(|e| StartError(format!("topic name {name:?}: {e:?}")))
}

/// The node's publishers and readers.
struct Endpoints {
    measured_js: Publisher<JointState>,
    setpoint_js: Publisher<JointState>,
    act_measured_js: Publisher<JointState>,
    act_setpoint_js: Publisher<JointState>,
    measured_cp: Publisher<PoseStamped>,
    setpoint_cp: Publisher<PoseStamped>,
    operating_state: Publisher<OperatingState>,
    tf: Publisher<TfMessage>,
    backbone: Publisher<Marker>,
    diagnostics: Publisher<DiagnosticArray>,
    commands: Option<Commands>,
}

/// The command topics' readers.
struct Commands {
    servo_jp: Subscription<JointState>,
    servo_cp: Subscription<PoseStamped>,
    act_servo_jp: Subscription<JointState>,
    state_command: Subscription<StringStamped>,
}

fn publisher<M: Serialize + TypeName>(
    node: &mut RosNode,
    name: &str,
    qos: QosProfile,
) -> Result<Publisher<M>, StartError> {
    let topic = node
        .create_topic(&topic_name(name)?, MessageTypeName::new(M::PACKAGE, M::NAME), &qos)
        .map_err(|e| StartError(format!("topic {name}: {e:?}")))?;
    node.create_publisher(&topic, Some(qos)).map_err(|e| StartError(format!("publisher {name}: {e:?}")))
}

fn reader<M: DeserializeOwned + TypeName + 'static>(
    node: &mut RosNode,
    name: &str,
    qos: QosProfile,
) -> Result<Subscription<M>, StartError> {
    let topic = node
        .create_topic(&topic_name(name)?, MessageTypeName::new(M::PACKAGE, M::NAME), &qos)
        .map_err(|e| StartError(format!("topic {name}: {e:?}")))?;
    node.create_subscription(&topic, Some(qos)).map_err(|e| StartError(format!("reader {name}: {e:?}")))
}

impl Endpoints {
    fn new(node: &mut RosNode, commands: bool) -> Result<Endpoints, StartError> {
        let [mjs, sjs, amjs, asjs, mcp, scp, os, tf, bb, diag] = PUBLISHED;
        Ok(Endpoints {
            measured_js: publisher(node, mjs, TELEMETRY_QOS)?,
            setpoint_js: publisher(node, sjs, TELEMETRY_QOS)?,
            act_measured_js: publisher(node, amjs, TELEMETRY_QOS)?,
            act_setpoint_js: publisher(node, asjs, TELEMETRY_QOS)?,
            measured_cp: publisher(node, mcp, TELEMETRY_QOS)?,
            setpoint_cp: publisher(node, scp, TELEMETRY_QOS)?,
            operating_state: publisher(node, os, STATE_QOS)?,
            tf: publisher(node, tf, TELEMETRY_QOS)?,
            backbone: publisher(node, bb, TELEMETRY_QOS)?,
            diagnostics: publisher(node, diag, TELEMETRY_QOS)?,
            commands: if commands {
                let [jp, cp, ajp, sc] = COMMAND_TOPICS;
                Some(Commands {
                    servo_jp: reader(node, jp, SERVO_QOS)?,
                    servo_cp: reader(node, cp, SERVO_QOS)?,
                    act_servo_jp: reader(node, ajp, SERVO_QOS)?,
                    state_command: reader(node, sc, STATE_COMMAND_QOS)?,
                })
            } else {
                None
            },
        })
    }
}

/// Start the node for the server `state` (its configuration's `[ros2]`): DDS is set up
/// here, so a failure is reported now; then the node runs on its own threads.
pub fn start(state: AppState) -> Result<Node, StartError> {
    let cfg = state.config();
    let r = &cfg.ros2;
    let ctx = Context::with_options(ContextOptions::new().domain_id(r.domain_id))
        .map_err(|e| StartError(format!("DDS domain {}: {e:?}", r.domain_id)))?;
    let name = NodeName::new(&r.namespace, NODE_NAME).map_err(|e| StartError(format!("node name: {e:?}")))?;
    let mut node = ctx
        .new_node(name, NodeOptions::new().enable_rosout(false).start_parameter_services(false))
        .map_err(|e| StartError(format!("node: {e:?}")))?;
    let endpoints = Endpoints::new(&mut node, r.commands)?;
    let spinner = node.spinner().map_err(|e| StartError(format!("spinner: {e:?}")))?;
    let spin = std::thread::Builder::new()
        .name("ros2-spin".into())
        .spawn(move || {
            if let Err(e) = futures_executor::block_on(spinner.spin()) {
                tracing::warn!("ROS 2 spinner ended: {e:?}");
            }
        })
        .map_err(|e| StartError(format!("thread: {e}")))?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let thread = std::thread::Builder::new()
        .name("ros2-node".into())
        .spawn(move || {
            run(&state, &endpoints, &flag);
            // The node goes first (it tells the spinner to end), then the context.
            drop(endpoints);
            drop(node);
            let _ = spin.join();
            drop(ctx);
        })
        .map_err(|e| StartError(format!("thread: {e}")))?;
    tracing::info!(namespace = %cfg.ros2.namespace, domain = cfg.ros2.domain_id, commands = cfg.ros2.commands, "ROS 2 node {NODE_NAME} up");
    Ok(Node { stop, thread: Some(thread) })
}

/// What the node knows of the design, rebuilt when the configuration changes.
struct Design {
    cfg: Arc<Config>,
    names: Names,
    man: Manipulator,
}

impl Design {
    fn of(cfg: Arc<Config>) -> Design {
        Design { names: Names::of(&cfg), man: Manipulator::from_config(&cfg), cfg }
    }
}

/// Send `m`, counting a full window as a drop (the writer never waits).
fn send<M: Serialize>(state: &AppState, p: &Publisher<M>, m: M) {
    if p.publish(m).is_err() {
        state.counters().ros2_dropped.fetch_add(1, Ordering::Relaxed);
    }
}

/// The node's loop until `stop`.
fn run(state: &AppState, e: &Endpoints, stop: &AtomicBool) {
    let mut design = Design::of(state.config());
    let mut last_seq = u64::MAX;
    let mut last_state: Option<OperatingState> = None;
    let mut next_diagnostics = Instant::now();
    let mut points = Vec::new();
    let mut deadline = Instant::now();
    while !stop.load(Ordering::Acquire) {
        let cfg = state.config();
        if !Arc::ptr_eq(&cfg, &design.cfg) {
            design = Design::of(cfg);
        }
        let rate = design.cfg.ros2.rate_hz.clamp(1, design.cfg.controller.rate_hz.max(1));
        if let Some(c) = &e.commands {
            take_commands(state, c, &design);
        }
        if let Some((t, epoch)) = state.control().snapshot() {
            let stamp = build::stamp(epoch, t.t);
            let os = build::operating_state(stamp, t.state, state.paused());
            let changed = last_state
                .as_ref()
                .is_none_or(|l| (&l.state, l.is_homed, l.is_busy) != (&os.state, os.is_homed, os.is_busy));
            if changed {
                last_state = Some(os.clone());
                send(state, &e.operating_state, os);
            }
            if t.seq != last_seq && t.q.m == design.man.m && t.measured.q.m == design.man.m {
                last_seq = t.seq;
                publish(state, e, &design, &t, stamp, &mut points);
            }
            if Instant::now() >= next_diagnostics {
                next_diagnostics = Instant::now() + DIAGNOSTICS_PERIOD;
                let c = state.counters();
                let ld = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
                let inputs = DiagnosticInputs {
                    metrics: &state.control().metrics(),
                    drives: &state.control().drives_json(),
                    lease: state.lease_holder().name(),
                    ros2: [ld(&c.ros2_commands), ld(&c.ros2_rejected), ld(&c.ros2_ignored), ld(&c.ros2_dropped)],
                };
                send(state, &e.diagnostics, build::diagnostics(Time::now(), &design.cfg, &t, &inputs));
            }
        }
        deadline += Duration::from_secs_f64(1.0 / f64::from(rate));
        let now = Instant::now();
        if deadline > now {
            std::thread::sleep(deadline - now);
        } else {
            deadline = now;
        }
    }
}

/// One snapshot's telemetry topics.
fn publish(
    state: &AppState,
    e: &Endpoints,
    d: &Design,
    t: &crate::control::Telemetry,
    stamp: Time,
    points: &mut Vec<[f64; 3]>,
) {
    let (names, man) = (&d.names, &d.man);
    let m = &t.measured;
    send(state, &e.measured_js, build::joint_state(stamp, &names.q, m.q.as_slice(), &[]));
    send(state, &e.setpoint_js, build::joint_state(stamp, &names.q, t.q.as_slice(), &[]));
    send(state, &e.act_measured_js, build::joint_state(stamp, &names.tendons, &m.displacements, &m.tensions));
    send(state, &e.act_setpoint_js, build::joint_state(stamp, &names.tendons, &t.displacements, &t.tensions));
    send(state, &e.measured_cp, build::pose(stamp, names, man, &m.q));
    send(state, &e.setpoint_cp, build::pose(stamp, names, man, &t.q));
    send(state, &e.tf, build::tf(stamp, names, man, &m.q));
    send(state, &e.backbone, build::marker(stamp, names, man, &m.q, points));
}

/// Everything waiting on the command topics (at most [`COMMANDS_PER_PERIOD`] a topic),
/// each to the server's lease and parser; a message that does not decode is counted.
fn take_commands(state: &AppState, c: &Commands, d: &Design) {
    let spatial = d.cfg.is_spatial();
    for _ in 0..COMMANDS_PER_PERIOD {
        match c.state_command.take() {
            Ok(Some((m, _))) => {
                let r = if m.string == "pause" {
                    state.ros2_pause()
                } else {
                    let shown: String = m.string.chars().take(32).collect();
                    state.ros2_command(Err(format!("state_command {shown:?}: only \"pause\" is taken")))
                };
                if let Err(why) = r {
                    tracing::debug!("ROS 2 state_command: {why}");
                }
            }
            Ok(None) => break,
            Err(_) => {
                let _ = state.ros2_command(Err("state_command: a message that does not decode".into()));
            }
        }
    }
    drain(state, &c.servo_jp, |m| commands::servo_jp(m, &d.names, spatial));
    drain(state, &c.servo_cp, |m| commands::servo_cp(m, &d.names));
    drain(state, &c.act_servo_jp, |m| commands::actuators_servo_jp(m, &d.names));
}

fn drain<M: DeserializeOwned + 'static>(
    state: &AppState,
    s: &Subscription<M>,
    to_command: impl Fn(&M) -> Result<serde_json::Map<String, serde_json::Value>, String>,
) {
    for _ in 0..COMMANDS_PER_PERIOD {
        let r = match s.take() {
            Ok(Some((m, _))) => state.ros2_command(to_command(&m)),
            Ok(None) => return,
            Err(_) => state.ros2_command(Err("a message that does not decode".into())),
        };
        if let Err(why) = r {
            tracing::debug!("ROS 2 command: {why}");
        }
    }
}
