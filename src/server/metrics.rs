//! The server's counters, `/metrics` in the Prometheus text exposition format, the rate
//! limit on log lines about clients, and the log filter that keeps tokens out of the log.

use super::control_port::LoopMetrics;
use std::fmt::Write;
use std::sync::Mutex;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Counters the server keeps itself (the loop's come from [`super::ControlPort::metrics`]).
#[derive(Debug, Default)]
pub struct Counters {
    /// WebSocket clients connected now.
    pub ws_clients: AtomicI64,
    /// Operator commands passed to the controller.
    pub ws_commands: AtomicU64,
    /// WebSocket messages refused (bad_request, not_operator, rate_limited, too large).
    pub ws_rejected: AtomicU64,
    /// Shape sensor samples passed to the controller (its gate may still reject them).
    pub ws_sensor_samples: AtomicU64,
    /// Messages from sensor sessions refused as malformed (`bad_request`: bad JSON, a bad sample).
    pub ws_sensor_rejected: AtomicU64,
    /// Messages of sensor sessions dropped over their rate limits (samples, mostly).
    pub ws_sensor_dropped: AtomicU64,
    /// Operator `tip_delta`s clipped to `controller.max_tip_step` (a master device's glitch).
    pub ws_tip_deltas_clipped: AtomicU64,
    /// `stop`s honoured from a connection without the lease, on the operator token.
    pub ws_token_stops: AtomicU64,
    /// ROS 2 commands passed to the controller (while ROS 2 held the lease).
    pub ros2_commands: AtomicU64,
    /// ROS 2 commands refused: malformed or out of bounds, or after a token stop not yet
    /// acknowledged (nothing moved).
    pub ros2_rejected: AtomicU64,
    /// ROS 2 commands that arrived while ROS 2 did not hold the lease (ignored).
    pub ros2_ignored: AtomicU64,
    /// ROS 2 messages not sent because a reliable reader's window was full (the publisher
    /// never waits).
    pub ros2_dropped: AtomicU64,
    /// HTTP requests served (the WebSocket upgrades included).
    pub http_requests: AtomicU64,
    /// Failed operator authentications (wrong token, WebSocket or Bearer).
    pub auth_failures: AtomicU64,
    /// Authentications refused unchecked because the client's address was backed off.
    pub auth_backed_off: AtomicU64,
    /// Requests refused for their headers (foreign Host, repeated Origin).
    pub http_refused: AtomicU64,
    /// WebSocket observers closed to make room for a new client.
    pub ws_shed: AtomicU64,
    /// WebSocket clients refused with 503 (every slot held by an authenticated client).
    pub ws_refused: AtomicU64,
    /// Connections closed because they would not take data, or flooded pings.
    pub ws_dropped: AtomicU64,
    /// TCP connections closed to make room for a new one (connection caps).
    pub conns_shed: AtomicU64,
    /// TCP connections refused at accept (caps reached, nothing to close).
    pub conns_refused: AtomicU64,
}

fn line(out: &mut String, name: &str, kind: &str, help: &str, value: impl std::fmt::Display) {
    let _ = writeln!(out, "# HELP tendon_teleop_{name} {help}");
    let _ = writeln!(out, "# TYPE tendon_teleop_{name} {kind}");
    let _ = writeln!(out, "tendon_teleop_{name} {value}");
}

/// Render the counters and the loop's metrics as Prometheus text (version 0.0.4).
pub fn render(c: &Counters, m: &LoopMetrics) -> String {
    let mut s = String::with_capacity(2048);
    let _ = writeln!(s, "# HELP tendon_teleop_loop_jitter_us Control loop wake-up jitter [us].");
    let _ = writeln!(s, "# TYPE tendon_teleop_loop_jitter_us gauge");
    let _ = writeln!(s, "tendon_teleop_loop_jitter_us{{quantile=\"0.5\"}} {}", m.jitter_p50_us);
    let _ = writeln!(s, "tendon_teleop_loop_jitter_us{{quantile=\"0.99\"}} {}", m.jitter_p99_us);
    line(&mut s, "loop_jitter_max_us", "gauge", "Largest control loop wake-up jitter [us].", m.jitter_max_us);
    line(&mut s, "loop_rate_hz", "gauge", "Control loop rate [Hz].", m.rate_hz);
    line(&mut s, "loop_overruns_total", "counter", "Control cycles that missed their deadline.", m.overruns);
    line(&mut s, "loop_cycles_total", "counter", "Control cycles run.", m.cycles);
    line(&mut s, "can_frames_sent_total", "counter", "CAN frames sent.", m.frames_sent);
    line(&mut s, "can_frames_received_total", "counter", "CAN frames received.", m.frames_received);
    line(&mut s, "faults_total", "counter", "Faults raised.", m.faults);
    if let Some(r) = &m.recording {
        line(&mut s, "recording", "gauge", "1 while recording to MCAP, else 0.", u8::from(r.on));
        line(&mut s, "recording_bytes", "gauge", "Bytes written by the current (or last) recording.", r.bytes);
        line(&mut s, "recording_messages", "gauge", "Messages written by the current (or last) recording.", r.messages);
        line(
            &mut s,
            "recording_dropped",
            "gauge",
            "Records the controller could not hand to the current (or last) recording.",
            r.dropped,
        );
    }
    let ld = |a: &AtomicU64| a.load(Ordering::Relaxed);
    line(&mut s, "ws_clients", "gauge", "WebSocket clients connected.", c.ws_clients.load(Ordering::Relaxed));
    line(&mut s, "ws_commands_total", "counter", "Operator commands passed to the controller.", ld(&c.ws_commands));
    line(&mut s, "ws_rejected_total", "counter", "WebSocket messages refused.", ld(&c.ws_rejected));
    let samples = ld(&c.ws_sensor_samples);
    line(&mut s, "ws_sensor_samples_total", "counter", "Shape sensor samples passed to the controller.", samples);
    let bad = ld(&c.ws_sensor_rejected);
    line(&mut s, "ws_sensor_rejected_total", "counter", "Malformed messages from sensor sessions refused.", bad);
    let over = ld(&c.ws_sensor_dropped);
    line(&mut s, "ws_sensor_dropped_total", "counter", "Sensor session messages dropped over the rate limits.", over);
    let clipped = ld(&c.ws_tip_deltas_clipped);
    line(&mut s, "ws_tip_deltas_clipped_total", "counter", "Operator tip deltas clipped to max_tip_step.", clipped);
    line(
        &mut s,
        "ws_token_stops_total",
        "counter",
        "Stops honoured on the token from non-operators.",
        ld(&c.ws_token_stops),
    );
    let ros = ld(&c.ros2_commands);
    line(&mut s, "ros2_commands_total", "counter", "ROS 2 commands passed to the controller.", ros);
    let ros = ld(&c.ros2_rejected);
    line(&mut s, "ros2_rejected_total", "counter", "ROS 2 commands refused (nothing moved).", ros);
    let ros = ld(&c.ros2_ignored);
    line(&mut s, "ros2_ignored_total", "counter", "ROS 2 commands ignored: the lease was not ROS 2's.", ros);
    let ros = ld(&c.ros2_dropped);
    line(&mut s, "ros2_dropped_total", "counter", "ROS 2 messages dropped on a full reader window.", ros);
    line(&mut s, "http_requests_total", "counter", "HTTP requests served.", ld(&c.http_requests));
    line(&mut s, "auth_failures_total", "counter", "Failed operator authentications.", ld(&c.auth_failures));
    let backed = ld(&c.auth_backed_off);
    line(&mut s, "auth_backed_off_total", "counter", "Authentications refused unchecked (back-off).", backed);
    line(
        &mut s,
        "http_refused_total",
        "counter",
        "Requests refused for their Host or Origin headers.",
        ld(&c.http_refused),
    );
    line(&mut s, "ws_shed_total", "counter", "WebSocket observers closed to make room.", ld(&c.ws_shed));
    line(&mut s, "ws_refused_total", "counter", "WebSocket clients refused with 503.", ld(&c.ws_refused));
    let dropped = ld(&c.ws_dropped);
    line(&mut s, "ws_dropped_total", "counter", "WebSockets closed for not reading or flooding pings.", dropped);
    line(&mut s, "connections_shed_total", "counter", "Connections closed to make room.", ld(&c.conns_shed));
    line(&mut s, "connections_refused_total", "counter", "Connections refused at accept.", ld(&c.conns_refused));
    s
}

/// At most one log line per period for one kind of client event (a hostile client must
/// not be able to fill the log): [`LogRate::hit`] says whether to log now, and how many
/// events went unlogged since the last line.
#[derive(Debug)]
pub struct LogRate {
    period: Duration,
    state: Mutex<(Option<Instant>, u64)>,
}

impl LogRate {
    /// One line per `period` at most.
    pub const fn new(period: Duration) -> LogRate {
        LogRate { period, state: Mutex::new((None, 0)) }
    }

    /// An event: `Some(unlogged events before this one)` when it is to be logged.
    pub fn hit(&self) -> Option<u64> {
        let mut g = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let now = Instant::now();
        match g.0 {
            Some(last) if now.duration_since(last) < self.period => {
                g.1 += 1;
                None
            }
            _ => {
                let n = g.1;
                *g = (Some(now), 0);
                Some(n)
            }
        }
    }
}

/// `" (N more not logged)"`, or nothing when N is 0: the tail of a rate-limited line.
pub fn more(n: u64) -> String {
    if n == 0 { String::new() } else { format!(" ({n} more since the last such line)") }
}

/// The rate-limited kinds of log line about clients, each at most once per 10 s.
#[derive(Debug)]
pub struct Logs {
    /// A wrong token.
    pub auth_failed: LogRate,
    /// An authentication refused unchecked: its address in back-off after wrong tokens.
    pub backed_off: LogRate,
    /// A request refused at its headers, or a WebSocket from a foreign origin.
    pub refused: LogRate,
    /// A WebSocket client shed or refused at max_clients.
    pub ws_full: LogRate,
    /// A WebSocket client closed by the server (not reading, flooding pings).
    pub ws_dropped: LogRate,
    /// The oldest idle connection closed at the connection limit, to admit a new one.
    pub conn_shed: LogRate,
    /// A connection refused: every connection is a WebSocket.
    pub conn_refused: LogRate,
    /// An accept() that failed (e.g. out of file descriptors).
    pub accept_error: LogRate,
}

impl Default for Logs {
    fn default() -> Self {
        let r = || LogRate::new(Duration::from_secs(10));
        Logs {
            auth_failed: r(),
            backed_off: r(),
            refused: r(),
            ws_full: r(),
            ws_dropped: r(),
            conn_shed: r(),
            conn_refused: r(),
            accept_error: r(),
        }
    }
}

/// The log filter for `RUST_LOG` (default `info`, the DDS stack at `warn`) with the WebSocket library's frame and
/// message traces cut off at any level: they print every frame's payload, tokens included.
pub fn log_filter() -> impl tracing_subscriber::layer::Filter<tracing_subscriber::Registry> + Send + Sync + 'static {
    use tracing_subscriber::filter::{EnvFilter, FilterExt, LevelFilter, Targets};
    // The DDS stack's info lines (every topic made, every socket closed) and its warning
    // that ROS_DISTRO is unset (it need not be) are not the operator's business.
    let env = EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        EnvFilter::new(
            "info,rustdds=warn,rustdds::network::udp_sender=error,ros2_client=warn,ros2_client::distributions=error",
        )
    });
    let quiet = Targets::new()
        .with_default(LevelFilter::TRACE)
        .with_target("tungstenite", LevelFilter::DEBUG)
        .with_target("tokio_tungstenite", LevelFilter::DEBUG);
    env.and(quiet)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_rate_logs_the_first_then_counts() {
        let r = LogRate::new(Duration::from_millis(200));
        assert_eq!(r.hit(), Some(0));
        assert_eq!(r.hit(), None);
        assert_eq!(r.hit(), None);
        std::thread::sleep(Duration::from_millis(250));
        assert_eq!(r.hit(), Some(2));
        assert_eq!(more(0), "");
        assert_eq!(more(3), " (3 more since the last such line)");
    }
}
