//! `replay` and `export` on hostile recordings, each built here byte by byte or with the
//! `mcap` writer: a compression bomb (a chunk declaring, or inflating to, 100 MiB) is
//! refused at 64 MiB before it is decompressed (a stored record over 64 MiB unread, one
//! longer than the file taken for a file cut short); cycle numbers no controller reaches
//! (going back, a leap, 2^63) are refused before a cycle runs; 30 000 events with distinct
//! keys export to CSV linear in their number (512 columns, then one `extra`).

use crate::common::run_binary;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use tendon_teleop::config::Config;
use tendon_teleop::record::export::{self, MAX_COLUMNS};

/// A refusal: exit 2 and one line on stderr holding every `want`, nothing on stdout.
fn refused(args: &[&str], want: &[&str]) {
    let (code, out, err) = run_binary(args, b"");
    assert_eq!(code, 2, "{args:?}: {out} {err}");
    assert!(out.is_empty(), "{args:?}: {out}");
    assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
    assert!(!err.contains("panicked") && !err.contains("backtrace"), "{err}");
    for w in want {
        assert!(err.contains(w), "{args:?}: {err:?} should say {w:?}");
    }
}

// ---------------------------------------------------------------------------------------
// MCAP by hand (the spec's records, little-endian), for files our writer would never make.

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

fn string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

fn record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

/// The magic, a header and channel 1 on `/telemetry` (JSON, no schema).
fn start() -> Vec<u8> {
    let mut f = MAGIC.to_vec();
    let mut header = Vec::new();
    string(&mut header, "");
    string(&mut header, "hostile");
    record(&mut f, 0x01, &header);
    let mut channel = Vec::new();
    channel.extend_from_slice(&1u16.to_le_bytes());
    channel.extend_from_slice(&0u16.to_le_bytes());
    string(&mut channel, "/telemetry");
    string(&mut channel, "json");
    channel.extend_from_slice(&0u32.to_le_bytes());
    record(&mut f, 0x04, &channel);
    f
}

/// Data end, footer (no summary), magic.
fn finish(mut f: Vec<u8>) -> Vec<u8> {
    record(&mut f, 0x0F, &0u32.to_le_bytes());
    let mut footer = vec![0u8; 16];
    footer.extend_from_slice(&0u32.to_le_bytes());
    record(&mut f, 0x02, &footer);
    f.extend_from_slice(MAGIC);
    f
}

/// One message record on channel 1 whose data is `zeros` zero bytes, zstd-compressed as it
/// is written (the test never holds it uncompressed): (compressed, uncompressed length).
fn zstd_message_of_zeros(zeros: u64) -> (Vec<u8>, u64) {
    let mut head = Vec::new();
    head.extend_from_slice(&1u16.to_le_bytes()); // channel
    head.extend_from_slice(&0u32.to_le_bytes()); // sequence
    head.extend_from_slice(&0u64.to_le_bytes()); // log time
    head.extend_from_slice(&0u64.to_le_bytes()); // publish time
    let body_len = head.len() as u64 + zeros;
    let mut z = zstd::stream::write::Encoder::new(Vec::new(), 3).unwrap();
    z.write_all(&[0x05]).unwrap();
    z.write_all(&body_len.to_le_bytes()).unwrap();
    z.write_all(&head).unwrap();
    let block = vec![0u8; 1 << 20];
    let mut left = zeros;
    while left > 0 {
        let n = left.min(block.len() as u64) as usize;
        z.write_all(&block[..n]).unwrap();
        left -= n as u64;
    }
    (z.finish().unwrap(), 9 + body_len)
}

/// A chunk record of zstd `data` that says it holds `declared` bytes.
fn chunk(f: &mut Vec<u8>, data: &[u8], declared: u64) {
    let mut body = Vec::new();
    body.extend_from_slice(&0u64.to_le_bytes()); // message start time
    body.extend_from_slice(&0u64.to_le_bytes()); // message end time
    body.extend_from_slice(&declared.to_le_bytes());
    body.extend_from_slice(&0u32.to_le_bytes()); // no CRC
    string(&mut body, "zstd");
    body.extend_from_slice(&(data.len() as u64).to_le_bytes());
    body.extend_from_slice(data);
    record(f, 0x06, &body);
}

/// A 100 MiB message in a few kB of zstd: refused by `replay` and `export` at 64 MiB, one
/// line, exit 2: from the chunk's header when it declares its size, at the declared size
/// when it lies about it, and a stored record over 64 MiB likewise. (These used to be read:
/// replay decompressed the whole chunk, export wrote it out.)
#[test]
fn a_compression_bomb_is_refused_at_64_mib_before_it_is_decompressed() {
    let dir = tempfile::tempdir().unwrap();
    let (zipped, size) = zstd_message_of_zeros(100 << 20);
    assert!(zipped.len() < 100_000 && size > 100 << 20, "{} bytes compressed", zipped.len());
    let write = |name: &str, f: Vec<u8>| {
        let p = dir.path().join(name);
        std::fs::write(&p, f).unwrap();
        p.to_str().unwrap().to_string()
    };
    // Honest: the header declares the 100 MiB.
    let mut f = start();
    chunk(&mut f, &zipped, size);
    let honest = write("honest.mcap", finish(f));
    // Lying: it declares 1 MiB and inflates to 100 MiB.
    let mut f = start();
    chunk(&mut f, &zipped, 1 << 20);
    let lying = write("lying.mcap", finish(f));
    // A stored record of 65 MiB (zeros, the file sparse): refused unread.
    let mut f = start();
    f.push(0x05);
    f.extend_from_slice(&(65u64 << 20).to_le_bytes());
    let huge = write("huge.mcap", f);
    let file = std::fs::OpenOptions::new().write(true).open(&huge).unwrap();
    file.set_len(file.metadata().unwrap().len() + (65 << 20)).unwrap();
    drop(file);
    // A record whose length runs past the end of the file (a chunk still being written when
    // the recorder was killed says u64::MAX) is a file cut short, not a refusal.
    let mut f = start();
    f.push(0x06);
    f.extend_from_slice(&u64::MAX.to_le_bytes());
    f.extend_from_slice(&[0u8; 64]);
    let cut = write("cut.mcap", f);
    let out = dir.path().join("csv");
    let out = out.to_str().unwrap();
    for (file, want) in [
        (&honest, vec!["a chunk declares 104857631 bytes uncompressed", "over the 64 MiB", "before decompressing"]),
        (&lying, vec!["a chunk inflates past the 1048576 bytes it declares"]),
        (&huge, vec!["a record of 68157440 bytes, over the 64 MiB"]),
    ] {
        let mut want = want.clone();
        want.push(file);
        refused(&["replay", file], &want);
        refused(&["export", file, "--out", out], &want);
    }
    assert!(!Path::new(out).exists(), "export wrote nothing");
    refused(&["replay", &cut], &["not an MCAP file with messages", "past the end of the file"]);
    // The same file with the chunk at 64 MiB less a byte of zeros is read (and is foreign).
    let (zipped, size) = zstd_message_of_zeros((64 << 20) - 40);
    assert!(size <= 64 << 20);
    let mut f = start();
    chunk(&mut f, &zipped, size);
    let fits = write("fits.mcap", finish(f));
    refused(&["replay", &fits], &["the recording has no /config"]);
}

// ---------------------------------------------------------------------------------------
// Recordings through the mcap writer.

/// A recording of `messages` (topic, JSON) with a `/config` first, as our writer lays it
/// out (zstd chunks of 1 MiB). Its configuration is the default one as a recording made
/// before `server.recordings_dir` existed holds it: without that key (it still loads).
fn recording(path: &Path, messages: impl IntoIterator<Item = (&'static str, Value)>) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let opts = mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).chunk_size(Some(1 << 20));
    let mut w = mcap::Writer::with_options(file, opts).unwrap();
    let mut channels = BTreeMap::new();
    let mut seq = 0;
    let mut config = json!({"cycle": 0, "config": Config::default_config()});
    config["config"]["server"].as_object_mut().unwrap().remove("recordings_dir").unwrap();
    for (topic, v) in std::iter::once(("/config", config)).chain(messages) {
        let id = *channels.entry(topic).or_insert_with(|| w.add_channel(0, topic, "json", &BTreeMap::new()).unwrap());
        seq += 1;
        let h = mcap::records::MessageHeader { channel_id: id, sequence: seq, log_time: seq as u64, publish_time: 0 };
        w.write_to_known_channel(&h, &serde_json::to_vec(&v).unwrap()).unwrap();
    }
    w.finish().unwrap();
}

fn telemetry(cycle: u64) -> (&'static str, Value) {
    let v = json!({"cycle": cycle, "t_ns": cycle.wrapping_mul(1_000_000), "q": {"kappa": 0.0, "eps": 0.1},
        "tensions": [0.0, 0.0, 0.0], "counts_cmd": [0, 0, 0]});
    ("/telemetry", v)
}

/// Cycle numbers no controller at 1 kHz reaches are refused before a cycle is replayed,
/// naming the cycle: going back (or repeating), a leap of over a minute of cycles between
/// two recorded ones (199 cycles, then 10^7: replay used to run all 10^7 and report "200
/// cycles"), a last cycle over a day of cycles from the start (2^63: replay never ended).
#[test]
fn cycles_no_controller_reaches_are_refused_naming_the_cycle() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<u64>, Vec<&str>)> = vec![
        ("back", vec![1, 2, 3, 5, 4, 6], vec!["/telemetry cycle 4 follows cycle 5", "only increase"]),
        ("again", vec![1, 2, 2, 3], vec!["/telemetry cycle 2 follows cycle 2"]),
        (
            "leap",
            (1..200).chain([10_000_000]).collect(),
            vec![
                "/telemetry cycle 10000000 follows cycle 199",
                "a gap of 9999801 cycles",
                "60 s (60000 cycles at 1000 Hz)",
            ],
        ),
        (
            "far",
            vec![1 << 63],
            vec!["/telemetry cycle 9223372036854775808 is over a day of control cycles (86400000 at 1000 Hz)"],
        ),
        ("late-start", vec![86_400_001, 86_400_002], vec!["cycle 86400002 is over a day"]),
    ];
    for (name, cycles, want) in cases {
        let p = dir.path().join(format!("{name}.mcap"));
        recording(&p, cycles.into_iter().map(telemetry));
        let f = p.to_str().unwrap();
        let mut want = want.clone();
        want.push(f);
        refused(&["replay", f], &want);
    }
    // A recording started late in a run (a REST start 100 s in) is a recording: read and
    // replayed from the controller's start (its made-up values differ: not a refusal).
    let p = dir.path().join("late.mcap");
    recording(&p, (100_000..100_050).map(telemetry));
    let (code, out, err) = run_binary(&["replay", p.to_str().unwrap()], b"");
    assert_ne!(code, 2, "{out} {err}");
    let v: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!((v["cycles"].as_u64(), v["compared"].as_u64()), (Some(50), Some(50)), "{v}");
}

/// 30 000 `/event` messages, each with a key of its own: `event.csv` has the first
/// [`MAX_COLUMNS`] keys as columns and one `extra` (JSON of the rest of each row), and its
/// size is linear in the events: three times the events, three times the bytes (it was
/// quadratic: 859 MB of CSV from 497 kB).
#[test]
fn distinct_keys_export_linearly_into_capped_columns_and_extra() {
    let dir = tempfile::tempdir().unwrap();
    let export_events = |n: u64| -> (u64, u64, String) {
        let p = dir.path().join(format!("events-{n}.mcap"));
        let events = (0..n).map(|i| ("/event", json!({"cycle": i, "kind": "request", format!("key_{i}"): i})));
        let json_bytes: u64 = (0..n)
            .map(|i| json!({"cycle": i, "kind": "request", format!("key_{i}"): i}).to_string().len() as u64)
            .sum();
        recording(&p, events);
        let out = dir.path().join(format!("csv-{n}"));
        let e = export::export(&p, &out).unwrap();
        assert_eq!(e.files["event.csv"], n);
        let csv = std::fs::read_to_string(out.join("event.csv")).unwrap();
        (csv.len() as u64, json_bytes, csv)
    };
    let (small, _, _) = export_events(10_000);
    let (big, json_bytes, csv) = export_events(30_000);
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), MAX_COLUMNS + 1, "the capped columns and extra");
    assert_eq!(header[0], "log_time_ns");
    for col in ["cycle", "kind", "key_0", "key_508"] {
        assert!(header.contains(&col), "{col}");
    }
    assert_eq!(header.last(), Some(&"extra"));
    // Row 30 000 (cycle 29 999): its own key in extra, as JSON.
    let last = lines.last().unwrap();
    assert!(last.ends_with(r#","{""key_29999"":29999}""#), "{last}");
    // Linear: each row at most one cell per column plus its own values twice over; three
    // times the events, three times the bytes (quadratic would be nine).
    let rows = 30_000u64;
    assert!(big <= rows * (MAX_COLUMNS as u64 + 1) + 3 * json_bytes, "{big} bytes for {rows} rows");
    let ratio = big as f64 / small as f64;
    assert!((2.9..3.2).contains(&ratio), "30 000 events give {big} bytes, 10 000 give {small}: x{ratio:.2}");
}
