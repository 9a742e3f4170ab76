//! `serve` (the default subcommand): the control thread on the bus, then (once it has run its
//! first cycle) the server; on Ctrl-C or SIGTERM hold, close the connections, disable the
//! drives. [`open_bus`] is the bus of `--can` that `serve` and `play` share.

use super::args::{CanArg, ServeArgs};
use super::error::CliError;
use super::io::{load, record_create, record_error};
use crate::can::{CanBus, LoggedBus, MultiBus, SocketCanBus};
use crate::config::Config;
use crate::control::{Controller, StartOptions};
use crate::model::Measured;
use crate::server::{self, AppState, LiveControl, Token};
use crate::sim::mock::{FaultSchedule, TimedFault};
use crate::sim::{VirtualRig, virtual_rig};
use crate::sync::SlotReader;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long `serve` waits for the control thread's first cycle before it opens the port.
const FIRST_CYCLE_WAIT: Duration = Duration::from_secs(5);

/// Wait until the control thread has run its first cycle, so that a client that finds the
/// port open finds a loop that cycles; after [`FIRST_CYCLE_WAIT`] say so and go on (the
/// console then shows `init` until it does).
fn first_cycle(ctl: &Controller) {
    let t0 = Instant::now();
    while ctl.loop_stats().cycles == 0 {
        if t0.elapsed() > FIRST_CYCLE_WAIT {
            tracing::warn!(
                "the control thread has not run its first cycle after {} s; serving anyway (state init)",
                FIRST_CYCLE_WAIT.as_secs()
            );
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Run the server of the configuration at `config` (or the compiled-in default) with the
/// flags of `serve` until Ctrl-C or SIGTERM.
pub fn serve(config: Option<&Path>, args: ServeArgs) -> Result<(), CliError> {
    let ServeArgs { bind, can, can_log, faults, record, overwrite } = args;
    let (bind, can_log, faults) = (bind.as_deref(), can_log.as_deref(), &faults[..]);
    let record = record.as_deref().map(|p| (p, record_create(overwrite)));
    let mut cfg = load(config)?;
    // The drives' EDS, when named: every object the bring-up uses is there.
    super::io::check_eds(&cfg, config)?;
    // Where POST /api/recording writes: there, and a directory, before anything starts.
    crate::record::prepare_dir(Path::new(&cfg.server.recordings_dir))
        .map_err(|e| CliError::Usage(format!("server.recordings_dir: {e}")))?;
    // Before anything starts: a weak token is the user's mistake, and said in one line.
    let token = Token::from_env_or_generate().map_err(CliError::Usage)?;
    let sensor_token = Token::sensor_from_env(&token).map_err(CliError::Usage)?;
    if let Some(b) = bind {
        let addr: std::net::SocketAddr =
            b.parse().map_err(|_| CliError::Usage(format!("--bind {b:?}: expected an address like 127.0.0.1:8080")))?;
        server::bind_to(&mut cfg, addr);
        cfg.validate().map_err(|e| CliError::Usage(format!("--bind: {e}")))?;
    }
    let mut options = server::ServerOptions {
        max_clients: cfg.server.max_clients as usize,
        sensor_token,
        // Absolute, so that the answers of PUT /api/config name the file whatever the
        // directory `serve` was started in.
        config_file: config.map(|p| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())),
        ..Default::default()
    };
    // Every WebSocket client is a connection: keep room for REST requests beside them.
    options.max_connections = options.max_connections.max(options.max_clients + options.max_clients / 4 + 64);
    options.max_connections_per_address = options.max_connections_per_address.max(options.max_clients + 16);
    // The file limit: raised to its hard limit, the caps lowered to fit (one line) or,
    // with no room at all, no start.
    match server::fit_file_limit(&mut options) {
        Ok(Some(line)) => tracing::warn!("{line}"),
        Ok(None) => {}
        Err(e) => return Err(CliError::Failed(e)),
    }
    // The bus in force is the configuration GET /api/config shows.
    let can = can.unwrap_or_else(|| CanArg::of_config(&cfg));
    can.apply(&mut cfg)?;
    faults_need_virtual(faults, &can)?;
    let mut bus = open_bus(&cfg, Some(can), can_log)?;
    // `--fault`: timed faults into the simulated drives, as `mock-drives` injects them on CAN.
    let schedule_stop = Arc::new(AtomicBool::new(false));
    let schedule = fault_schedule(&bus, faults, &schedule_stop)?;
    let plant = bus.rig.as_mut().and_then(|r| r.plant());
    // `--record`: recording before the first cycle, so the file holds the whole run.
    let (recorder, tap) = crate::record::Recorder::detached(&cfg);
    if let Some((p, create)) = record {
        recorder.start(p, create).map_err(record_error)?;
        tracing::info!("recording to {}", p.display());
    }
    let ctl = Controller::start(&cfg, bus.bus, StartOptions { measured: bus.measured.clone(), plant, tap: Some(tap) })
        .map_err(|e| CliError::failed("cannot start the controller", e))?;
    recorder.set_epoch(ctl.epoch_ns());
    first_cycle(&ctl);
    let port = Arc::new(LiveControl::with_recorder(ctl, &cfg, Some(recorder)));
    let state = AppState::with_options(cfg.clone(), port.clone(), token, options);
    // The ROS 2 node, when configured: DDS is set up before the console opens, so a
    // failure stops the start here.
    let ros2 = match cfg.ros2.enabled {
        true => {
            Some(crate::ros2::start(state.clone()).map_err(|e| CliError::failed("cannot start the ROS 2 node", e))?)
        }
        false => None,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| CliError::failed("cannot start the async runtime", e))?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(&cfg.server.bind)
            .await
            .map_err(|e| CliError::failed(format!("cannot bind {}", cfg.server.bind), e))?;
        let local = listener.local_addr()?;
        tracing::info!("tendon-teleop console at http://{local}");
        let shutdown = async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending::<()>().await } } => {}
            }
            tracing::info!("shutting down: holding, then disabling the drives");
        };
        server::serve(listener, state, shutdown).await.map_err(|e| CliError::failed("server failed", e))
    })?;
    drop(ros2);
    port.shutdown();
    schedule_stop.store(true, Ordering::Release);
    if let Some(t) = schedule {
        let _ = t.join();
    }
    drop(bus.rig);
    Ok(())
}

/// `--fault` of `serve` and `play`: refused in one line unless the bus is virtual.
pub fn faults_need_virtual(faults: &[TimedFault], can: &CanArg) -> Result<(), CliError> {
    if !faults.is_empty() && *can != CanArg::Virtual {
        return Err(CliError::Usage(
            "--fault needs the virtual bus (--can virtual); on SocketCAN, `mock-drives --fault` injects them".into(),
        ));
    }
    Ok(())
}

/// `--fault` of `serve` and `play`: the timed faults injected into the virtual rig's drives
/// on their own thread until `stop` is set (`None` without faults or rig); a node no drive
/// has is refused in one line.
pub fn fault_schedule(
    bus: &OpenBus,
    faults: &[TimedFault],
    stop: &Arc<AtomicBool>,
) -> Result<Option<std::thread::JoinHandle<()>>, CliError> {
    match &bus.rig {
        Some(rig) if !faults.is_empty() => {
            let schedule = FaultSchedule::new(faults, rig.sim.nodes()).map_err(|e| CliError::Usage(e.to_string()))?;
            Ok(Some(schedule.spawn(rig.sim.clone(), stop.clone())))
        }
        _ => Ok(None),
    }
}

/// The controller's bus: the virtual rig (simulated drives and catheter) or SocketCAN.
pub struct OpenBus {
    /// The controller's end of the bus (a [`MultiBus`] over several).
    pub bus: Box<dyn CanBus>,
    /// The simulated catheter's measurements (virtual rig only).
    pub measured: Option<SlotReader<Measured>>,
    /// The virtual rig; dropping it stops the simulated drives.
    pub rig: Option<VirtualRig>,
}

/// Open the buses of `can` (default: `can.backend` and its interfaces), logging frames in
/// candump `-L` format to `log` when given, each line naming its interface.
pub fn open_bus(cfg: &Config, can: Option<CanArg>, log: Option<&Path>) -> Result<OpenBus, CliError> {
    let can = can.unwrap_or_else(|| CanArg::of_config(cfg));
    let log_error =
        |p: &Path, e: std::io::Error| CliError::Usage(format!("cannot open the CAN log {}: {e}", p.display()));
    match can {
        CanArg::Virtual => {
            let (bus, rig) = virtual_rig(cfg, log).map_err(|e| log_error(log.unwrap_or(Path::new("")), e))?;
            Ok(OpenBus { bus, measured: Some(rig.measured.clone()), rig: Some(rig) })
        }
        CanArg::SocketCan(names) => {
            let mut cfg = cfg.clone();
            CanArg::SocketCan(names.clone()).apply(&mut cfg)?;
            let mut buses: Vec<Box<dyn CanBus>> = Vec::with_capacity(names.len());
            for iface in &names {
                let sock = SocketCanBus::open(iface)
                    .map_err(|e| CliError::failed(format!("cannot open SocketCAN interface {iface}"), e))?;
                buses.push(Box::new(sock));
            }
            let bus: Box<dyn CanBus> = if buses.len() == 1 {
                buses.pop().expect("one bus")
            } else {
                Box::new(MultiBus::new(buses, &cfg.node_buses()))
            };
            let bus: Box<dyn CanBus> = match log {
                Some(p) => {
                    let names: Vec<&str> = names.iter().map(String::as_str).collect();
                    Box::new(LoggedBus::create(bus, p, &names).map_err(|e| log_error(p, e))?)
                }
                None => bus,
            };
            Ok(OpenBus { bus, measured: None, rig: None })
        }
    }
}
