//! Several CAN buses: `config/two-section.toml`'s eight drives on three virtual buses
//! (can0: nodes 1-3, can1: nodes 4-6, can2: nodes 7-8) behind one [`MultiBus`] on the
//! controller's side and one on the simulated drives' side, with a listening node of its
//! own on each bus, as `candump` would be.
//!
//! The real control core and the simulated drives and catheter are stepped in simulated
//! time (1 ms per cycle, the design's 1 kHz), so every assertion is about frames, never
//! about wall-clock time. Also here: the configuration's bus keys and their errors, and the
//! candump log of several buses.

use std::collections::BTreeMap;
use tendon_teleop::can::cia402;
use tendon_teleop::can::{BusError, CanBus, CanFrame, CandumpLine, LoggedBus, MultiBus, VirtualBus, VirtualNode};
use tendon_teleop::control::{Command, ControlCore, FaultKind, Request, State};
use tendon_teleop::sim::{Catheter, SimRig};
use tendon_teleop::wire::SectionCommand;
use tendon_teleop::{Config, Model};

fn two_section() -> Config {
    Config::load(std::path::Path::new("config/two-section.toml")).unwrap()
}

/// The bus of each node id in the fixture.
fn bus_of_node(cfg: &Config) -> BTreeMap<u8, usize> {
    cfg.node_buses().into_iter().collect()
}

fn multi(nodes: Vec<VirtualNode>, cfg: &Config) -> MultiBus {
    MultiBus::new(nodes.into_iter().map(|n| Box::new(n) as Box<dyn CanBus>).collect(), &cfg.node_buses())
}

/// The node a frame speaks for or to, if any (NMT: its second byte; SYNC and TIME: none).
fn node_of(f: &CanFrame) -> Option<u8> {
    match f.id {
        0x000 => Some(f.data[1]).filter(|&n| n != 0),
        // The master's heartbeat, which every bus carries (checked on its own below).
        0x080 | 0x100 | 0x77F => None,
        id => Some((id & 0x7F) as u8),
    }
}

/// The control core, the drives, and a listener per bus, in simulated time.
struct Bench {
    cfg: Config,
    core: ControlCore,
    link: std::sync::Arc<tendon_teleop::control::Link>,
    rig: SimRig<MultiBus>,
    listeners: Vec<VirtualNode>,
    controls: Vec<tendon_teleop::can::NodeControl>,
    k: u64,
}

impl Bench {
    fn new() -> Bench {
        let cfg = two_section();
        assert_eq!(cfg.can.n_buses(), 3);
        let buses: Vec<VirtualBus> = (0..3).map(|_| VirtualBus::new()).collect();
        let listeners: Vec<VirtualNode> = buses.iter().map(VirtualBus::node).collect();
        let ctl_nodes: Vec<VirtualNode> = buses.iter().map(VirtualBus::node).collect();
        let controls = ctl_nodes.iter().map(|n| n.control()).collect();
        let controller = multi(ctl_nodes, &cfg);
        let mut rig = SimRig::new(&cfg, multi(buses.iter().map(VirtualBus::node).collect(), &cfg));
        let (catheter, measured) = Catheter::new(&cfg);
        rig.set_catheter(catheter.into_hook());
        rig.step(0.0, 0.0);
        let (core, link) = ControlCore::new(&cfg, Box::new(controller), Some(measured)).unwrap();
        Bench { cfg, core, link, rig, listeners, controls, k: 0 }
    }

    /// One control cycle and one rig step; what each listener heard, bus 0 first.
    fn cycle(&mut self) -> Vec<Vec<CanFrame>> {
        self.k += 1;
        let t_ns = self.k * 1_000_000;
        self.core.cycle(t_ns);
        self.rig.step(t_ns as f64 * 1e-9 + 0.4e-3, 1e-3);
        self.listeners.iter_mut().map(|l| std::iter::from_fn(|| l.try_recv().unwrap()).collect()).collect()
    }

    fn state(&self) -> State {
        self.core.telemetry().state
    }

    /// Cycle until `state` (at most `limit` cycles), returning every cycle's frames.
    fn until(&mut self, state: State, limit: usize) -> Vec<Vec<Vec<CanFrame>>> {
        let mut seen = Vec::new();
        while self.state() != state {
            assert!(seen.len() < limit, "not {state:?} after {limit} cycles: {:?}", self.core.telemetry().faults);
            seen.push(self.cycle());
        }
        seen
    }
}

/// Every frame on a bus that names a node names one of that bus's nodes: no drive hears
/// or answers on a foreign bus.
fn assert_on_own_bus(cfg: &Config, cycles: &[Vec<Vec<CanFrame>>]) {
    let bus_of = bus_of_node(cfg);
    for (c, buses) in cycles.iter().enumerate() {
        for (b, frames) in buses.iter().enumerate() {
            for f in frames {
                if let Some(n) = node_of(f) {
                    assert_eq!(bus_of.get(&n), Some(&b), "cycle {c}: frame {f:?} of node {n} on bus {b}");
                }
            }
        }
    }
}

#[test]
fn each_drive_is_started_enabled_and_driven_on_its_own_bus() {
    let mut b = Bench::new();
    let start = b.until(State::Holding, 3000);
    assert_on_own_bus(&b.cfg, &start);
    // Each node's NMT start and its SDO (mode 8) went out on its bus and was answered there.
    for (&node, &bus) in &bus_of_node(&b.cfg) {
        let on = |pred: &dyn Fn(&CanFrame) -> bool| start.iter().any(|c| c[bus].iter().any(pred));
        assert!(on(&|f| f.id == 0 && f.data[..2] == [0x01, node]), "no NMT start of node {node} on bus {bus}");
        assert!(on(&|f| f.id == 0x600 + u16::from(node)), "no SDO to node {node} on bus {bus}");
        assert!(on(&|f| f.id == 0x580 + u16::from(node)), "no SDO answer of node {node} on bus {bus}");
        // Its bring-up by SDO (NMT reset communication, its boot-up) on its bus too.
        assert!(on(&|f| f.id == 0 && f.data[..2] == [0x82, node]), "no NMT reset of node {node} on bus {bus}");
        assert!(on(&|f| f.id == 0x700 + u16::from(node) && f.data[0] == 0), "no boot-up of node {node} on bus {bus}");
    }
    // The master's heartbeat (0x77F), which every drive consumes, is on every bus.
    for bus in 0..b.cfg.can.n_buses() {
        assert!(start.iter().any(|c| c[bus].iter().any(|f| f.id == 0x77F)), "no master heartbeat on bus {bus}");
    }
    // Both sections commanded; the drives settle on the model's counts.
    let sections = [SectionCommand { kappa: [15.0, 0.0], eps: None }, SectionCommand { kappa: [0.0, 30.0], eps: None }];
    let mut model = Model::from_config(&b.cfg, None).unwrap();
    let want = model.solve(&Command::of_sections(&sections, 1).q_des(&model)).unwrap();
    let want_counts: Vec<i32> = (0..8).map(|i| want.counts[i]).collect();
    let mut running = Vec::new();
    for k in 0..3000u64 {
        // As an operator's console does, well inside `command_timeout_ms`.
        if k % 20 == 0 {
            b.link.command(Command::of_sections(&sections, k + 1));
        }
        running.push(b.cycle());
        let t = b.core.telemetry();
        if t.state == State::Running && t.counts_actual[..8] == want_counts[..] {
            break;
        }
    }
    let t = b.core.telemetry();
    assert_eq!(t.state, State::Running);
    assert_eq!(t.counts_cmd[..8], want_counts[..]);
    assert_eq!(t.counts_actual[..8], want_counts[..], "the drives did not reach the targets");
    assert!(want_counts.iter().all(|&c| c != 0), "every tendon is pulled: {want_counts:?}");
    assert_on_own_bus(&b.cfg, &running);
    // Every cycle, each bus carries exactly one SYNC, then one RPDO1 per drive of that bus,
    // and each of those drives answers with one TPDO1.
    let bus_of = bus_of_node(&b.cfg);
    for (c, buses) in running.iter().enumerate() {
        for (bus, frames) in buses.iter().enumerate() {
            let syncs = frames.iter().filter(|f| f.id == 0x080).count();
            assert_eq!(syncs, 1, "cycle {c}: {syncs} SYNCs on bus {bus}");
            assert_eq!(frames.iter().position(|f| f.id == 0x080), Some(0), "cycle {c}, bus {bus}: SYNC first");
            for (&node, _) in bus_of.iter().filter(|&(_, &nb)| nb == bus) {
                let n = |id: u16| frames.iter().filter(|f| f.id == id + u16::from(node)).count();
                assert_eq!((n(0x200), n(0x180)), (1, 1), "cycle {c}: node {node}'s RPDO1 / TPDO1 on bus {bus}");
            }
        }
    }
}

#[test]
fn a_silent_drive_on_the_third_bus_and_a_bus_error_on_the_second_are_faults() {
    let mut b = Bench::new();
    b.until(State::Holding, 3000);
    // Bus 2 carries nodes 7 and 8: node 8 stops answering (a cable pulled on can2).
    let handle = b.rig.handle();
    handle.inject(8, tendon_teleop::sim::Fault::Silent);
    let frames = b.until(State::Fault, 2000);
    let faults = b.core.telemetry().faults;
    assert!(faults.iter().any(|f| f.node == 8), "{faults:?}");
    // Every drive held, on every bus: the quick-stop controlword went to all eight.
    let last = frames.last().unwrap();
    for (bus, fs) in last.iter().enumerate() {
        for f in fs.iter().filter(|f| (0x201..0x280).contains(&f.id)) {
            assert_eq!(f.data[0] & 0x04, 0, "bus {bus}: {f:?} still enables operation");
        }
    }
    handle.clear(8);
    // A reset brings it back; then the controller's end of bus 1 fails to send.
    for _ in 0..50 {
        b.cycle();
    }
    b.link.request(Request::Reset);
    b.until(State::Holding, 3000);
    b.controls[1].fail_send(Some(BusError::BusOff));
    b.until(State::Fault, 10);
    let faults = b.core.telemetry().faults;
    assert!(faults.iter().any(|f| f.kind == FaultKind::BusError), "{faults:?}");
    b.controls[1].fail_send(None);
}

#[test]
fn the_candump_log_names_the_interface_of_every_frame() {
    let cfg = two_section();
    let buses: Vec<VirtualBus> = (0..3).map(|_| VirtualBus::new()).collect();
    let mut drives: Vec<VirtualNode> = buses.iter().map(VirtualBus::node).collect();
    let ctl = multi(buses.iter().map(VirtualBus::node).collect(), &cfg);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("can.log");
    let mut logged = LoggedBus::create(ctl, &path, &cfg.can.names()).unwrap();
    logged.send(&cia402::sync()).unwrap();
    logged.send(&cia402::rpdo1(5, 0x0F, -7)).unwrap();
    drives[2].send(&CanFrame::fixed(0x188, [0x37, 0x12, 0, 0, 0, 0])).unwrap();
    assert_eq!(logged.try_recv().unwrap().map(|f| f.id), Some(0x188));
    logged.flush();
    drop(logged);
    let text = std::fs::read_to_string(&path).unwrap();
    let lines: Vec<(String, u16)> = text
        .lines()
        .map(|l| {
            let c = CandumpLine::parse(l).unwrap();
            (c.iface.to_string(), c.frame.id)
        })
        .collect();
    let want: Vec<(String, u16)> =
        [("can0", 0x080), ("can1", 0x080), ("can2", 0x080), ("can1", 0x205), ("can2", 0x188)]
            .into_iter()
            .map(|(i, id)| (i.to_string(), id))
            .collect();
    assert_eq!(lines, want, "{text}");
    // The drive on can1 heard the RPDO1, the one on can0 did not.
    let ids = |n: &mut VirtualNode| std::iter::from_fn(|| n.try_recv().unwrap()).map(|f| f.id).collect::<Vec<_>>();
    assert_eq!(ids(&mut drives[0]), [0x080]);
    assert_eq!(ids(&mut drives[1]), [0x080, 0x205]);
}

fn issues_of(toml: &str) -> Vec<(String, String)> {
    match Config::from_toml_str(toml) {
        Ok(_) => vec![],
        Err(e) => e.issues().into_iter().map(|i| (i.path, i.message)).collect(),
    }
}

#[test]
fn bus_keys_are_checked_by_key_path() {
    let base = std::fs::read_to_string("config/two-section.toml").unwrap();
    // Both forms of the interface list.
    let both = base.replace("[can]\n", "[can]\ninterface = \"can0\"\n");
    let got = issues_of(&both);
    assert!(got.iter().any(|(p, m)| p == "can.interfaces" && m.contains("not both")), "{got:?}");
    // Neither.
    let neither = base.replace("interfaces = [\"can0\", \"can1\", \"can2\"]", "");
    let got = issues_of(&neither);
    assert!(got.iter().any(|(p, m)| p == "can.interface" && m.contains("can.interfaces")), "{got:?}");
    // A bus index without an interface.
    let past = base.replace("interfaces = [\"can0\", \"can1\", \"can2\"]", "interfaces = [\"can0\", \"can1\"]");
    let got = issues_of(&past);
    let paths: Vec<&str> = got.iter().map(|(p, _)| p.as_str()).collect();
    assert_eq!(paths, ["manipulator.tendons[6].bus", "manipulator.tendons[7].bus"], "{got:?}");
    assert!(got[0].1.contains("bus 2 has no interface") && got[0].1.contains("0 to 1"), "{got:?}");
    // A repeated interface.
    let twice = base.replace("\"can2\"]", "\"can0\"]");
    let got = issues_of(&twice);
    assert!(got.iter().any(|(p, m)| p == "can.interfaces[2]" && m.contains("twice")), "{got:?}");
    // Four drives on one bus at 1 kHz: 95 %, refused with the bus named.
    let four = base.replacen("bus = 1 ", "bus = 0 ", 1);
    let got = issues_of(&four);
    assert_eq!(got.len(), 1, "{got:?}");
    assert_eq!(got[0].0, "controller.rate_hz");
    assert!(got[0].1.contains("94.8 % on bus 0 (can0)") && got[0].1.contains("4 RPDO1"), "{got:?}");
    // A one-bus design with a bus index is refused too, and says where to list more.
    let one =
        std::fs::read_to_string("config/catheter.toml").unwrap().replacen("node_id = 2", "node_id = 2\nbus = 1", 1);
    let got = issues_of(&one);
    assert!(got.iter().any(|(p, m)| p == "manipulator.tendons[1].bus" && m.contains("can.interfaces")), "{got:?}");
    // And the shipped design itself is fine, on three buses.
    let cfg = two_section();
    assert_eq!(cfg.can.names(), ["can0", "can1", "can2"]);
    assert_eq!(cfg.drives_per_bus(), [3, 3, 2]);
    assert!(cfg.bus_loads().iter().all(|&l| l <= 0.8), "{:?}", cfg.bus_loads());
}

#[test]
fn the_json_form_of_several_buses_round_trips_and_a_bus_change_needs_a_restart() {
    let cfg = two_section();
    let json = serde_json::to_string(&cfg).unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(v["can"]["interfaces"], serde_json::json!(["can0", "can1", "can2"]));
    assert!(v["can"].get("interface").is_none());
    assert_eq!(v["manipulator"]["tendons"][7]["bus"], 2);
    assert_eq!(Config::from_json_str(&json).unwrap(), cfg);
    // The one-bus document is unchanged: `interface`, no `bus` keys.
    let one = serde_json::to_value(Config::default_config()).unwrap();
    assert_eq!(one["can"]["interface"], "vcan0");
    assert!(one["can"].get("interfaces").is_none() && one["manipulator"]["tendons"][0].get("bus").is_none());
    let mut moved = cfg.clone();
    moved.manipulator.tendons[7].bus = Some(1);
    moved.manipulator.tendons[3].bus = Some(2);
    assert!(moved.validate().is_ok());
    assert_eq!(moved.restart_only_changes(&cfg), ["manipulator.tendons[].bus"]);
    let mut renamed = cfg.clone();
    renamed.can.interfaces = Some(vec!["can0".into(), "can1".into(), "can9".into()]);
    assert_eq!(renamed.restart_only_changes(&cfg), ["can.interfaces"]);
}
