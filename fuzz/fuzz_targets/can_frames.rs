//! What arrives from a CAN bus: arbitrary frames (id, length, payload, remote bit) through
//! `cia402::decode`, the master's safety machine (`Safety::on_message`) and a simulated
//! drive (`DriveSim::on_frame`, the mock-drives process's side); the statusword and
//! controlword decoders; and the text as candump `-L` lines (`CandumpLine::parse`).
#![no_main]

use libfuzzer_sys::fuzz_target;
use tendon_teleop::can::cia402::{self, DriveState};
use tendon_teleop::can::{CanFrame, CandumpLine};
use tendon_teleop::control::safety::{Limits, Safety};
use tendon_teleop::sim::{DriveLimits, DriveSim};

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        for line in text.lines() {
            if let Ok(l) = CandumpLine::parse(line) {
                let _ = cia402::decode(&l.frame);
            }
        }
    }
    let limits = Limits {
        heartbeat_ms: 100,
        following_error_limit: 20_000,
        command_timeout_ns: 250_000_000,
        period_ns: 1_000_000,
    };
    let mut safety = Safety::new(&[1, 2, 3], limits, 0);
    let drive_limits =
        DriveLimits { heartbeat_s: 0.1, following_error_limit: 20_000, max_velocity: 2e6, max_acceleration: 2e8 };
    let mut drive = DriveSim::new(1, drive_limits);
    let mut sent = 0usize;
    // Each frame: 2 bytes of id (the top bit the remote flag), 1 of length, 8 of payload.
    for (i, c) in data.chunks_exact(11).enumerate() {
        let raw = u16::from_le_bytes([c[0], c[1]]);
        let (id, rtr, len) = (raw & 0x7FF, raw & 0x8000 != 0, usize::from(c[2] % 9));
        let frame = if rtr { CanFrame::remote(id, len as u8) } else { CanFrame::new(id, &c[3..3 + len]) };
        let frame = frame.expect("an 11-bit id and at most 8 bytes make a frame");
        let now_ns = i as u64 * 1_000_000;
        if let Ok(m) = cia402::decode(&frame) {
            safety.on_message(&m, now_ns, i as u64);
        }
        drive.on_frame(&frame, now_ns as f64 * 1e-9, &mut |_| sent += 1);
        drive.tick(now_ns as f64 * 1e-9, 1e-3, &mut |_| sent += 1);
        let word = u16::from_le_bytes([c[3], c[4]]);
        if let Some(s) = DriveState::from_statusword(word) {
            let _ = s.statusword_bits();
        }
        let _ = cia402::statusword_fault(word);
        safety.check(&[0; 3], now_ns, i as u64);
        let _ = safety.advance(now_ns, i as u64, |_| sent += 1);
    }
    // A CAN bus answers a frame with a bounded number of frames.
    assert!(sent <= 64 * (data.len() / 11 + 1), "{sent} frames sent for {} received", data.len() / 11);
});
