//! The recording's messages as JSON bytes, written straight into the writer's reused buffer:
//! `serde::Serialize` structs of borrowed fields through [`serde_json::to_writer`] (the
//! numbers formatted by serde_json, as before), no [`serde_json::Value`] in between, and the
//! `/can` frames by hand (integers and upper-case hex only).
//!
//! Each function appends one message to `out`; the caller clears it. The field names and
//! the content are those of the builders through `Value` they replaced (kept as
//! `reference` in the tests, which check the two agree); the keys come in the structs'
//! order rather than sorted, which no JSON reader sees.

use crate::can::Direction;
use crate::config::Config;
use crate::control::Telemetry;
use crate::control::tap::{CommandRecord, EventKind, EventRecord, FrameRecord};
use crate::wire::{Command, Goal};
use serde::{Serialize, Serializer};

/// `v` in decimal.
fn push_u64(out: &mut Vec<u8>, mut v: u64) {
    let mut b = [0u8; 20];
    let mut i = b.len();
    loop {
        i -= 1;
        b[i] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    out.extend_from_slice(&b[i..]);
}

/// `/telemetry`: the telemetry message (`tendon_names` name the faults' tendons) plus
/// `cycle` (its `seq`) and `t_ns` (the loop clock \[ns\]).
pub fn telemetry(out: &mut Vec<u8>, t: &Telemetry, tendon_names: &[String], t_ns: u64) -> serde_json::Result<()> {
    out.extend_from_slice(b"{\"cycle\":");
    push_u64(out, t.seq);
    out.extend_from_slice(b",\"t_ns\":");
    push_u64(out, t_ns);
    let at = out.len();
    serde_json::to_writer(&mut *out, &t.message(tendon_names))?;
    // The message's own `{` becomes the comma after t_ns (it always has fields: "type" first).
    debug_assert_eq!(&out[at..at + 2], b"{\"");
    out[at] = b',';
    Ok(())
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

/// `/can`: `{"cycle", "bus", "id", "data" (upper-case hex), "dir"}`.
pub fn frame(out: &mut Vec<u8>, r: &FrameRecord) {
    let f = &r.frame;
    out.extend_from_slice(b"{\"cycle\":");
    push_u64(out, r.cycle);
    out.extend_from_slice(b",\"bus\":");
    push_u64(out, u64::from(r.bus));
    out.extend_from_slice(b",\"id\":");
    push_u64(out, u64::from(f.id));
    out.extend_from_slice(b",\"data\":\"");
    for &b in f.payload() {
        out.push(HEX[usize::from(b >> 4)]);
        out.push(HEX[usize::from(b & 0xf)]);
    }
    out.extend_from_slice(match r.dir {
        Direction::Tx => b"\",\"dir\":\"tx\"}",
        Direction::Rx => b"\",\"dir\":\"rx\"}",
    });
}

/// A section's `kappa`: a number (planar) or `[kx, ky]` (spatial).
#[derive(Serialize)]
#[serde(untagged)]
enum Kappa {
    Planar(f64),
    Spatial([f64; 2]),
}

/// `{"kappa", "eps"}`, `eps` left out when the command gives none.
#[derive(Serialize)]
struct SectionQ {
    kappa: Kappa,
    #[serde(skip_serializing_if = "Option::is_none")]
    eps: Option<f64>,
}

fn section_q(c: &Command, j: usize, spatial: bool) -> SectionQ {
    let s = c.section(j);
    let kappa = if spatial { Kappa::Spatial(s.kappa) } else { Kappa::Planar(s.kappa[0]) };
    SectionQ { kappa, eps: s.eps }
}

/// The sections of a curvature command of several, base first.
struct SectionsQ<'a> {
    c: &'a Command,
    n: usize,
    spatial: bool,
}

impl Serialize for SectionsQ<'_> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq((0..self.n).map(|j| section_q(self.c, j, self.spatial)))
    }
}

/// The goals that are an object of one key.
#[derive(Serialize)]
#[serde(rename_all = "snake_case")]
enum Keyed<'a> {
    Displacements(&'a [f64]),
    Tip(&'a [f64; 3]),
    TipDelta(&'a [f64; 3]),
    Sections(SectionsQ<'a>),
}

/// A command's `q`.
#[derive(Serialize)]
#[serde(untagged)]
enum CommandQ<'a> {
    Keyed(Keyed<'a>),
    One(SectionQ),
}

#[derive(Serialize)]
struct CommandMsg<'a> {
    cycle: u64,
    seq: u64,
    q: CommandQ<'a>,
}

/// `/command`: `{"cycle", "seq", "q"}`, q in the shape the operator's command has
/// (`kappa` a number on a planar design, `[kx, ky]` on a spatial one).
pub fn command(out: &mut Vec<u8>, r: &CommandRecord, spatial: bool) -> serde_json::Result<()> {
    let c = &r.command;
    let q = match &c.goal {
        Goal::Tendons(y) => CommandQ::Keyed(Keyed::Displacements(&y[..])),
        Goal::Tip(p) => CommandQ::Keyed(Keyed::Tip(p)),
        Goal::TipDelta(d) => CommandQ::Keyed(Keyed::TipDelta(d)),
        Goal::Sections(s) if s.as_slice().len() <= 1 => CommandQ::One(section_q(c, 0, spatial)),
        Goal::Sections(s) => CommandQ::Keyed(Keyed::Sections(SectionsQ { c, n: s.as_slice().len(), spatial })),
    };
    serde_json::to_writer(out, &CommandMsg { cycle: r.cycle, seq: c.seq, q })
}

/// The messages of `/event`.
#[derive(Serialize)]
#[serde(untagged)]
enum EventMsg<'a> {
    State {
        cycle: u64,
        kind: &'static str,
        from: Option<&'static str>,
        to: &'static str,
    },
    Fault {
        cycle: u64,
        kind: &'static str,
        name: &'static str,
        node: u8,
        code: u32,
        message: String,
    },
    Request {
        cycle: u64,
        kind: &'static str,
        request: &'static str,
        before_command: bool,
    },
    Bare {
        cycle: u64,
        kind: &'static str,
    },
    Drive {
        cycle: u64,
        kind: &'static str,
        node: u8,
        #[serde(flatten)]
        identity: crate::wire::DriveIdentity,
        position: i32,
        homing_offset: i32,
    },
    Started {
        cycle: u64,
        kind: &'static str,
        path: &'a str,
    },
    Stopped {
        cycle: u64,
        kind: &'static str,
        messages: u64,
    },
    Failed {
        cycle: u64,
        kind: &'static str,
        reason: &'a str,
    },
}

/// `/event` of a record of the controller's.
pub fn event(out: &mut Vec<u8>, r: &EventRecord) -> serde_json::Result<()> {
    let cycle = r.cycle;
    let m = match r.kind {
        EventKind::State { from, to } => {
            EventMsg::State { cycle, kind: "state", from: Some(from.name()), to: to.name() }
        }
        EventKind::Fault(f) => {
            EventMsg::Fault { cycle, kind: "fault", name: f.name(), node: f.node, code: f.code, message: f.message() }
        }
        EventKind::Request(q, before_command) => {
            EventMsg::Request { cycle, kind: "request", request: q.name(), before_command }
        }
        EventKind::ConfigApplied => EventMsg::Bare { cycle, kind: "config_applied" },
        EventKind::DriveUp { node, identity: id, position, homing_offset } => {
            EventMsg::Drive { cycle, kind: "drive", node, identity: id.wire(), position, homing_offset }
        }
    };
    serde_json::to_writer(out, &m)
}

/// `/event` `state` with `from` null: the state the recording starts in.
pub fn initial_state(out: &mut Vec<u8>, cycle: u64, to: &'static str) -> serde_json::Result<()> {
    serde_json::to_writer(out, &EventMsg::State { cycle, kind: "state", from: None, to })
}

/// `/event` `recording_started` (at cycle 0).
pub fn recording_started(out: &mut Vec<u8>, path: &str) -> serde_json::Result<()> {
    serde_json::to_writer(out, &EventMsg::Started { cycle: 0, kind: "recording_started", path })
}

/// `/event` `recording_stopped`: `messages`, this one included.
pub fn recording_stopped(out: &mut Vec<u8>, cycle: u64, messages: u64) -> serde_json::Result<()> {
    serde_json::to_writer(out, &EventMsg::Stopped { cycle, kind: "recording_stopped", messages })
}

/// `/event` `recording_failed` and why.
pub fn recording_failed(out: &mut Vec<u8>, cycle: u64, reason: &str) -> serde_json::Result<()> {
    serde_json::to_writer(out, &EventMsg::Failed { cycle, kind: "recording_failed", reason })
}

/// `/event` of a note of the server's: its fields (a JSON object; anything else is taken as
/// `{}`) with `cycle` and `kind` set.
pub fn note_event(
    out: &mut Vec<u8>,
    cycle: u64,
    kind: &'static str,
    mut fields: serde_json::Value,
) -> serde_json::Result<()> {
    let Some(obj) = fields.as_object_mut() else {
        return serde_json::to_writer(out, &EventMsg::Bare { cycle, kind });
    };
    obj.insert("cycle".into(), cycle.into());
    obj.insert("kind".into(), kind.into());
    serde_json::to_writer(out, &fields)
}

#[derive(Serialize)]
struct ConfigMsg<'a> {
    cycle: u64,
    config: &'a Config,
}

/// `/config`: `{"cycle", "config"}`, the whole configuration.
pub fn config(out: &mut Vec<u8>, cycle: u64, config: &Config) -> serde_json::Result<()> {
    serde_json::to_writer(out, &ConfigMsg { cycle, config })
}

#[cfg(test)]
/// The writer's builders before this module, through `Value` (verbatim but for their
/// signatures): the reference the bytes above must parse to.
pub(super) mod reference {
    use super::*;
    use serde_json::{Value, json};
    use std::fmt::Write as _;

    pub fn telemetry(t: &Telemetry, names: &[String], now_ns: u64) -> Value {
        let mut v = t.to_json(names);
        v["cycle"] = json!(t.seq);
        v["t_ns"] = json!(now_ns);
        v
    }

    pub fn frame(r: &FrameRecord) -> String {
        let f = &r.frame;
        let mut buf = String::new();
        let dir = match r.dir {
            Direction::Tx => "tx",
            Direction::Rx => "rx",
        };
        let _ = write!(buf, r#"{{"cycle":{},"bus":{},"id":{},"data":""#, r.cycle, r.bus, f.id);
        for b in f.payload() {
            let _ = write!(buf, "{b:02X}");
        }
        let _ = write!(buf, r#"","dir":"{dir}"}}"#);
        buf
    }

    pub fn command(r: &CommandRecord, spatial: bool) -> Value {
        let c = &r.command;
        let section = |j: usize| {
            let s = c.section(j);
            let kappa = if spatial { json!([s.kappa[0], s.kappa[1]]) } else { json!(s.kappa[0]) };
            match s.eps {
                Some(e) => json!({"kappa": kappa, "eps": e}),
                None => json!({"kappa": kappa}),
            }
        };
        let q = match &c.goal {
            Goal::Tendons(y) => json!({"displacements": &y[..]}),
            Goal::Tip(p) => json!({"tip": p}),
            Goal::TipDelta(d) => json!({"tip_delta": d}),
            Goal::Sections(s) if s.as_slice().len() <= 1 => section(0),
            Goal::Sections(s) => json!({"sections": (0..s.as_slice().len()).map(section).collect::<Vec<_>>()}),
        };
        json!({"cycle": r.cycle, "seq": c.seq, "q": q})
    }

    pub fn event(r: &EventRecord) -> Value {
        let v = match r.kind {
            EventKind::State { from, to } => json!({"kind": "state", "from": from.name(), "to": to.name()}),
            EventKind::Fault(f) => {
                json!({"kind": "fault", "name": f.name(), "node": f.node, "code": f.code, "message": f.message()})
            }
            EventKind::Request(r, before_command) => json!({
                "kind": "request",
                "request": r.name(),
                "before_command": before_command,
            }),
            EventKind::ConfigApplied => json!({"kind": "config_applied"}),
            EventKind::DriveUp { node, identity: id, position, homing_offset } => json!({
                "kind": "drive",
                "node": node,
                "device_type": id.device_type,
                "vendor_id": id.vendor_id,
                "product_code": id.product_code,
                "revision": id.revision,
                "serial": id.serial,
                "name": id.name(),
                "position": position,
                "homing_offset": homing_offset,
            }),
        };
        let mut v = v;
        v["cycle"] = json!(r.cycle);
        v
    }

    pub fn note_event(cycle: u64, kind: &str, mut fields: Value) -> Value {
        if !fields.is_object() {
            fields = json!({});
        }
        fields["cycle"] = json!(cycle);
        fields["kind"] = json!(kind);
        fields
    }
}

#[cfg(test)]
mod tests {
    use super::reference;
    use super::*;
    use crate::can::CanFrame;
    use crate::config::FeedbackMode;
    use crate::control::feedback::{SensorSource, SensorState};
    use crate::control::request::Request;
    use crate::control::safety::{Detail, FaultKind, FaultRecord, State};
    use crate::model::{N_MAX, ResolveError, S_MAX, TendonVec};
    use crate::wire::SectionCommand;
    use serde_json::{Value, json};

    fn parse(b: &[u8]) -> Value {
        serde_json::from_slice(b).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(b)))
    }

    /// Odd values: zero, negative zero, negative, tiny, huge, integral, and not finite.
    const ODD: [f64; 10] =
        [0.0, -0.0, -1.5, 1e-300, -1.7e308, 3.0, 0.1 + 0.2, f64::NAN, f64::INFINITY, f64::NEG_INFINITY];

    /// A telemetry snapshot of k sections (spatial or planar) and n tendons, its numbers
    /// drawn from `x`.
    fn telemetry_of(k: usize, spatial: bool, n: usize, x: &mut impl FnMut() -> f64) -> Telemetry {
        let sec_m = if spatial { 3 } else { 2 };
        let mut t = Telemetry::initial(k, sec_m, n, 1000);
        t.t = x();
        t.seq = 1234;
        for q in [&mut t.q_des, &mut t.q, &mut t.measured.q, &mut t.q_correction, &mut t.sensor_q] {
            for i in 0..q.m {
                q.v[i] = x();
            }
        }
        let ys: Vec<f64> = (0..n).map(|_| x()).collect();
        t.tensions = TendonVec::from_slice(&ys);
        t.displacements = TendonVec::from_slice(&ys.iter().map(|y| -y).collect::<Vec<_>>());
        t.measured.tensions = TendonVec::from_slice(&ys);
        for i in 0..n {
            t.counts_cmd[i] = i32::MIN + i as i32;
            t.counts_actual[i] = i32::MAX - i as i32;
            t.homing_offsets[i] = -(i as i32);
            t.nodes[i] = i as u8 + 1;
        }
        t.tip = [x(), x(), x()];
        t.tip_measured = [x(), x(), x()];
        t
    }

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("t\"{i}\u{e9}")).collect()
    }

    #[test]
    fn telemetry_parses_to_what_the_value_builder_gave() {
        let mut i = 0;
        let mut x = || {
            i += 1;
            ODD[i % ODD.len()] * (1 + i / ODD.len()) as f64
        };
        let mut out = Vec::new();
        for spatial in [true, false] {
            for k in 1..=S_MAX {
                for n in [1, 3, N_MAX] {
                    let mut t = telemetry_of(k, spatial, n, &mut x);
                    let names = names(n);
                    for variant in 0..4 {
                        match variant {
                            1 => {
                                t.state = State::Fault;
                                t.faults.push(FaultRecord {
                                    kind: FaultKind::HeartbeatLost,
                                    node: 2,
                                    code: u32::MAX,
                                    seq: u64::MAX,
                                    detail: Detail::None,
                                });
                                t.faults.push(FaultRecord {
                                    kind: FaultKind::Emcy,
                                    node: 99,
                                    code: 0x8130,
                                    seq: 7,
                                    detail: Detail::None,
                                });
                                t.command_error = Some((u64::MAX, ResolveError::NotFinite));
                                t.clipped = true;
                            }
                            2 => {
                                t.feedback = FeedbackMode::Integral;
                                t.sensor_state = SensorState::Live;
                                t.sensor_source = SensorSource::None;
                                t.sensor_counts = (u64::MAX, 3);
                                t.correction_at_limit = true;
                                t.tip_target = Some([x(), x(), x()]);
                                t.clutch_out = true;
                                t.tip_clipped = 9;
                            }
                            3 => {
                                t.seq = u64::MAX;
                                t.t = -0.0;
                            }
                            _ => {}
                        }
                        for now_ns in [0, 1, u64::MAX] {
                            out.clear();
                            telemetry(&mut out, &t, &names, now_ns).unwrap();
                            let got = parse(&out);
                            assert_eq!(got, reference::telemetry(&t, &names, now_ns), "k {k} n {n} variant {variant}");
                            assert!(out.starts_with(b"{\"cycle\":"), "{}", String::from_utf8_lossy(&out));
                            // No key twice (a Value would keep the last): the message has
                            // neither of the two put before it.
                            let msg = t.to_json(&names);
                            assert!(msg.get("cycle").is_none() && msg.get("t_ns").is_none());
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn frames_are_the_same_bytes() {
        let mut out = Vec::new();
        for len in 0..=8 {
            let data: Vec<u8> = (0..len).map(|i| [0x00, 0xff, 0x0a, 0xa0, 0x7f, 0x80, 0x01, 0x10][i]).collect();
            for id in [0, 0x80, 0x7ff] {
                for (cycle, bus, dir) in
                    [(0, 0, Direction::Tx), (u64::MAX, u8::MAX, Direction::Rx), (10, 1, Direction::Tx)]
                {
                    let r = FrameRecord { cycle, bus, dir, frame: CanFrame::new(id, &data).unwrap() };
                    out.clear();
                    frame(&mut out, &r);
                    assert_eq!(String::from_utf8(out.clone()).unwrap(), reference::frame(&r));
                }
            }
        }
        let mut d = Vec::new();
        for v in [0, 9, 10, 99, 100, 12345, u64::MAX - 1, u64::MAX] {
            d.clear();
            push_u64(&mut d, v);
            assert_eq!(d, v.to_string().as_bytes());
        }
    }

    #[test]
    fn commands_parse_to_what_the_value_builder_gave() {
        let mut out = Vec::new();
        let mut cmds = Vec::new();
        for &a in &ODD {
            for eps in [None, Some(a), Some(0.01)] {
                cmds.push(Command::new([a, -a], eps, 3));
                for k in 2..=S_MAX {
                    let s: Vec<SectionCommand> = (0..k)
                        .map(|j| SectionCommand { kappa: [a, j as f64], eps: if j == 1 { None } else { eps } })
                        .collect();
                    cmds.push(Command::of_sections(&s, u64::MAX));
                }
            }
            cmds.push(Command::displacements(&[a; N_MAX], 0));
            cmds.push(Command::displacements(&[a, 0.0, -1.0], 1));
            cmds.push(Command::tip([a, 1.0, -0.0], 2));
            cmds.push(Command::tip_delta([0.0, a, 1e-9], 4));
        }
        for c in cmds {
            for spatial in [true, false] {
                for cycle in [0, 77, u64::MAX] {
                    let r = CommandRecord { cycle, command: c };
                    out.clear();
                    command(&mut out, &r, spatial).unwrap();
                    assert_eq!(parse(&out), reference::command(&r, spatial), "{c:?}");
                }
            }
        }
    }

    #[test]
    fn events_parse_to_what_the_value_builder_gave() {
        use crate::control::bringup::Identity;
        let fault =
            FaultRecord { kind: FaultKind::DriveFault, node: 3, code: 0x1234_5678, seq: 9, detail: Detail::None };
        let mut id = Identity::default();
        (id.device_type, id.vendor_id, id.product_code, id.revision, id.serial) = (0x2_0192, u32::MAX, 0, 7, 1);
        let kinds = [
            EventKind::State { from: State::Init, to: State::Enabling },
            EventKind::State { from: State::Running, to: State::Fault },
            EventKind::Fault(fault),
            EventKind::Request(Request::Stop, true),
            EventKind::Request(Request::Reset, false),
            EventKind::ConfigApplied,
            EventKind::DriveUp { node: 127, identity: id, position: i32::MIN, homing_offset: i32::MAX },
        ];
        let mut out = Vec::new();
        for kind in kinds {
            for cycle in [0, 5, u64::MAX] {
                let r = EventRecord { cycle, kind };
                out.clear();
                event(&mut out, &r).unwrap();
                assert_eq!(parse(&out), reference::event(&r), "{kind:?}");
            }
        }
        type Encode<'a> = &'a dyn Fn(&mut Vec<u8>) -> serde_json::Result<()>;
        let cases: [(Encode, Value); 5] = [
            (&|b| initial_state(b, 4, "holding"), json!({"cycle": 4, "kind": "state", "from": null, "to": "holding"})),
            (
                &|b| recording_started(b, "/tmp/a \"b\".mcap"),
                json!({"cycle": 0, "kind": "recording_started", "path": "/tmp/a \"b\".mcap"}),
            ),
            (&|b| recording_stopped(b, 8, 9), json!({"cycle": 8, "kind": "recording_stopped", "messages": 9})),
            (
                &|b| recording_failed(b, 8, "No space left on device (os error 28)"),
                json!({"cycle": 8, "kind": "recording_failed", "reason": "No space left on device (os error 28)"}),
            ),
            (&|b| config(b, 3, &Config::default_config()), json!({"cycle": 3, "config": Config::default_config()})),
        ];
        for (f, want) in cases {
            out.clear();
            f(&mut out).unwrap();
            assert_eq!(parse(&out), want);
        }
        for fields in [json!({"holder": "a", "cycle": "x", "kind": 1}), json!({}), json!(null), json!([1]), json!("s")]
        {
            out.clear();
            note_event(&mut out, 6, "lease", fields.clone()).unwrap();
            assert_eq!(parse(&out), reference::note_event(6, "lease", fields));
        }
    }

    #[test]
    fn every_shipped_configuration_records_the_same() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config");
        let mut out = Vec::new();
        for e in std::fs::read_dir(dir).unwrap().flatten() {
            let p = e.path();
            if p.extension().is_none_or(|x| x != "toml") {
                continue;
            }
            let Ok(cfg) = Config::load(&p) else { continue };
            out.clear();
            config(&mut out, 0, &cfg).unwrap();
            assert_eq!(parse(&out), json!({"cycle": 0, "config": cfg}), "{}", p.display());
        }
    }
}
