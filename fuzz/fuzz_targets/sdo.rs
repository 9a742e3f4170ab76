//! What a drive answers to the master's SDO client and its bring-up: arbitrary frames from
//! 0x580 + node (and any other id, which must be ignored) into `sdo::Transfer` (uploads and
//! downloads, expedited and segmented) and into `control::bringup::DriveBringUp`. Neither
//! may panic, and both stay bounded: a transfer never holds more than `MAX_SDO_BYTES`, a
//! bring-up sends a bounded number of frames for the frames it receives and always ends
//! (done or refused) by its timeouts.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tendon_teleop::can::CanFrame;
use tendon_teleop::can::sdo::{MAX_SDO_BYTES, Step, Transfer};
use tendon_teleop::config::Config;
use tendon_teleop::control::bringup::{DriveBringUp, Outcome, Plan};

/// The default design's plan, made once (parsing the configuration every run would be
/// most of the time spent).
static PLAN: std::sync::LazyLock<Plan> = std::sync::LazyLock::new(|| Plan::of(&Config::default_config()));

/// Each frame: 2 bytes of id (LE), 1 of length, 8 of payload.
fn frames(data: &[u8]) -> impl Iterator<Item = CanFrame> + '_ {
    data.chunks_exact(11).map(|c| {
        let id = u16::from_le_bytes([c[0], c[1]]) & 0x7FF;
        CanFrame::new(id, &c[3..3 + usize::from(c[2] % 9)]).expect("an 11-bit id and at most 8 bytes")
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&sel, rest)) = data.split_first() else { return };
    // The client alone: an upload or a download of up to 256 bytes, the answers from `rest`.
    let payload: Vec<u8> = (0..usize::from(sel) + 1).map(|i| i as u8).collect();
    let (mut t, _) = if sel & 1 == 0 {
        Transfer::upload(1, 0x1008, 0)
    } else {
        Transfer::download(1, 0x2000, 0, &payload).expect("1 to 256 bytes")
    };
    let mut sent = 0usize;
    for f in frames(rest) {
        match t.on_frame(&f) {
            Step::Send(_) => sent += 1,
            Step::Done | Step::Failed(..) => break,
            Step::Ignored => {}
        }
        assert!(t.data().as_slice().len() <= MAX_SDO_BYTES);
    }
    assert!(sent <= rest.len() / 11);
    // The bring-up: every answer from `rest`, 10 ms apart, then time runs out.
    let plan = *PLAN;
    let mut b = DriveBringUp::new(1);
    let mut out = 0usize;
    b.start(&plan, 0, &mut |_| out += 1);
    let mut now = 0u64;
    let mut received = 0usize;
    for f in frames(rest) {
        now += 10_000_000;
        received += 1;
        b.on_frame(&f, &plan, now, &mut |_| out += 1);
        b.poll(&plan, now, &mut |_| out += 1);
    }
    // At most two frames a step (the request, an abort) and one a received frame.
    assert!(out <= 2 + 2 * received, "{out} frames sent for {received} received");
    now += 60_000_000_000;
    b.poll(&plan, now, &mut |_| out += 1);
    assert!(matches!(b.outcome(), Outcome::Done | Outcome::Failed(_)), "{:?}", b.outcome());
});
