//! What the fuzz targets of `fuzz/` found, each kept as a test of the main crate: the input
//! (or the smallest one built by hand that does the same) and the behaviour now.

use crate::common::{counts_during, run_binary};
use tendon_teleop::config::Config;
use tendon_teleop::model::{IkOptions, Model, Q, ik};
use tendon_teleop::record::reader::MAX_CHUNK as MAX_RECORD;
use tendon_teleop::record::replay::{ReplayError, read_bytes};

/// An MCAP file's opening: the magic, then a header record (empty profile and library).
fn mcap_head() -> Vec<u8> {
    let mut b = vec![0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n'];
    b.push(0x01);
    b.extend_from_slice(&8u64.to_le_bytes());
    b.extend_from_slice(&[0; 8]);
    b
}

/// A chunk record whose zstd data (one raw block) holds the start of a Message record
/// claiming `len` bytes: the opcode and the length, nothing after.
fn chunk_with_a_record_of(len: u64) -> Vec<u8> {
    let mut content = vec![0x05];
    content.extend_from_slice(&len.to_le_bytes());
    // A zstd frame: magic, descriptor 0 (window descriptor follows), a 1 KiB window, then
    // the last block, raw, of the content's size.
    let mut frame = vec![0x28, 0xB5, 0x2F, 0xFD, 0x00, 0x00];
    frame.extend_from_slice(&(1 | (content.len() as u32) << 3).to_le_bytes()[..3]);
    frame.extend_from_slice(&content);
    let mut body = Vec::new();
    body.extend_from_slice(&0u64.to_le_bytes()); // message start time
    body.extend_from_slice(&0u64.to_le_bytes()); // message end time
    body.extend_from_slice(&(content.len() as u64).to_le_bytes()); // uncompressed size
    body.extend_from_slice(&0u32.to_le_bytes()); // uncompressed CRC: none
    body.extend_from_slice(&4u32.to_le_bytes());
    body.extend_from_slice(b"zstd");
    body.extend_from_slice(&(frame.len() as u64).to_le_bytes());
    body.extend_from_slice(&frame);
    let mut b = vec![0x06];
    b.extend_from_slice(&(body.len() as u64).to_le_bytes());
    b.extend_from_slice(&body);
    b
}

/// fuzz target `replay`, crash-7552247d (51 KB; this is the same in 96 bytes): a record
/// inside a zstd chunk claiming 0x6f20682261207278 bytes made the mcap reader allocate that
/// much before reading it, and the process aborted ("memory allocation failed": no error
/// line, no exit code 2). Now every chunk and record is bounded (`record::reader::MAX_CHUNK`, and a record by its chunk): `replay`
/// and `export` say what is wrong in one line.
#[test]
fn replay_a_record_claiming_exabytes_is_an_error_not_an_abort() {
    let mut bytes = mcap_head();
    bytes.extend(chunk_with_a_record_of(0x6f20_6822_6120_7278));
    match read_bytes(&bytes) {
        Err(ReplayError::Foreign(_, why)) => {
            assert!(why.contains("a record longer than its chunk"), "{why}");
        }
        other => panic!("expected the record's length refused, got {other:?}"),
    }
    // A length within the bound is no error by itself: the chunk then ends early.
    let mut within = mcap_head();
    within.extend(chunk_with_a_record_of(MAX_RECORD));
    assert!(read_bytes(&within).is_err(), "a chunk cut short has no messages");
    // The binary: one line, exit code 2, for replay and export alike.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("damaged.mcap");
    std::fs::write(&file, &bytes).unwrap();
    let f = file.to_str().unwrap();
    let out = dir.path().join("csv");
    for args in [vec!["replay", f], vec!["export", f, "--out", out.to_str().unwrap()]] {
        let (code, _, err) = run_binary(&args, b"");
        assert_eq!(code, 2, "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains("damaged.mcap") && err.contains("a record longer than its chunk"), "{args:?}: {err}");
    }
}

/// fuzz target `ik`, crash-222e19c8: a finite target 2.2e173 m away gave `error: inf`, the
/// distance's sum of squares having overflowed (the solver itself stayed within its cap).
/// Now the distance is finite for every finite target, and the solve as bounded as ever.
#[test]
fn ik_a_target_at_1e173_m_has_a_finite_distance() {
    let mut model = Model::from_config(&Config::default_config(), None).unwrap();
    let target = [0.0, -1.537_328_177_604_341_9e173, -1.537_328_181_705_375e173];
    let r = ik(&mut model, target, &Q::planar(0.0, 0.0));
    let want = (target[1].abs() / 1e173).hypot(target[2].abs() / 1e173) * 1e173;
    assert!(r.error.is_finite() && (r.error - want).abs() <= 1e-12 * want, "{r:?}");
    assert!(!r.reached && r.iterations <= IkOptions::default().max_iter, "{r:?}");
    assert!(r.q.as_slice().iter().chain(&r.tip).all(|v| v.is_finite()), "{r:?}");
}

/// fuzz target `replay`, oom-b9f5271c: a header record whose profile string claims
/// 3 589 870 793 bytes made mcap's record parser reserve that much before reading it (an
/// out-of-memory at libFuzzer's 2 GiB limit). Now only channels, messages and chunks are
/// parsed, by hand within their record: the bytes asked of the allocator stay far below
/// the claim.
#[test]
fn replay_a_string_claiming_gigabytes_is_not_reserved() {
    let mut header = vec![0x89, b'M', b'C', b'A', b'P', b'0', b'\r', b'\n', 0x01];
    header.extend_from_slice(&8u64.to_le_bytes());
    header.extend_from_slice(&3_589_870_793u32.to_le_bytes()); // profile: its length ...
    header.extend_from_slice(&[0; 4]); // ... and 4 bytes of it
    // The same claim in a channel's topic, after a good header.
    let mut channel = mcap_head();
    channel.push(0x04);
    channel.extend_from_slice(&12u64.to_le_bytes());
    channel.extend_from_slice(&[1, 0, 0, 0]); // id 1, schema 0
    channel.extend_from_slice(&3_589_870_793u32.to_le_bytes());
    channel.extend_from_slice(&[b'/'; 4]);
    for bytes in [header, channel] {
        let mut result = None;
        let asked = counts_during(|| result = Some(read_bytes(&bytes)));
        assert!(result.unwrap().is_err(), "no messages");
        assert!(asked.bytes < 1 << 20, "{} bytes asked for", asked.bytes);
    }
}
