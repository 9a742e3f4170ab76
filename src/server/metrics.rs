//! The server's counters and `/metrics` in the Prometheus text exposition format.

use super::port::LoopMetrics;
use std::fmt::Write;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};

/// Counters the server keeps itself (the loop's come from [`super::ControlPort::metrics`]).
#[derive(Debug, Default)]
pub struct Counters {
    /// WebSocket clients connected now.
    pub ws_clients: AtomicI64,
    /// Operator commands passed to the controller.
    pub ws_commands: AtomicU64,
    /// WebSocket messages refused (bad_request, not_operator, rate_limited, too large).
    pub ws_rejected: AtomicU64,
    /// `stop`s honoured from a connection without the lease, on the operator token.
    pub ws_token_stops: AtomicU64,
    /// HTTP requests served (the WebSocket upgrades included).
    pub http_requests: AtomicU64,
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
    let ld = |a: &AtomicU64| a.load(Ordering::Relaxed);
    line(&mut s, "ws_clients", "gauge", "WebSocket clients connected.", c.ws_clients.load(Ordering::Relaxed));
    line(&mut s, "ws_commands_total", "counter", "Operator commands passed to the controller.", ld(&c.ws_commands));
    line(&mut s, "ws_rejected_total", "counter", "WebSocket messages refused.", ld(&c.ws_rejected));
    line(
        &mut s,
        "ws_token_stops_total",
        "counter",
        "Stops honoured on the token from non-operators.",
        ld(&c.ws_token_stops),
    );
    line(&mut s, "http_requests_total", "counter", "HTTP requests served.", ld(&c.http_requests));
    s
}
