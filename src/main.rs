//! `tendon-teleop`: parse the command line, load the configuration, run one subcommand.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use tendon_teleop::config::{Config, ResolverKind};
use tendon_teleop::model::{Manipulator, Model};
use tendon_teleop::tools;

#[derive(Parser)]
#[command(
    name = "tendon-teleop",
    version,
    about = "Teleoperation server for tendon-driven continuum manipulators (Camarillo et al. 2008)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// The teleoperation server (the default): dashboard, WebSocket, REST, control thread.
    Serve {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Address to bind (default: server.bind, loopback).
        #[arg(long)]
        bind: Option<String>,
        /// virtual | socketcan:IFACE (default: can.backend of the configuration).
        #[arg(long)]
        can: Option<String>,
        /// Write every frame sent and received in candump -L format.
        #[arg(long)]
        can_log: Option<PathBuf>,
    },
    /// Resolve JSON command lines from stdin: {"kappa": 80.0, "eps": 0.05}.
    Solve {
        #[arg(long)]
        config: Option<PathBuf>,
        /// minimax | min-norm | minimax-lp | unique (default: controller.resolver).
        #[arg(long)]
        resolver: Option<String>,
    },
    /// Forward kinematics with slack of JSON lines from stdin: {"displacements": [...]}.
    Forward {
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The paper's Fig. 12 for this design: CSV and SVG plots of each resolver's tensions.
    Sweep {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Axial strain held during the sweep (default: the configured axial strain).
        #[arg(long)]
        eps: Option<f64>,
        /// Largest curvature [1/m] (default: controller.max_curvature).
        #[arg(long)]
        kappa_max: Option<f64>,
        /// Number of curvature steps.
        #[arg(long, default_value_t = 101)]
        steps: usize,
        /// Spatial designs: curvature direction [deg] from the x axis.
        #[arg(long, default_value_t = 0.0)]
        direction: f64,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Validate a configuration; print its feasible region, eps_min slope and bus load.
    CheckConfig { file: PathBuf },
    /// Time the resolvers and the control step in process; one JSON object.
    /// `bench loop`: the real-time loop on the virtual bus.
    Bench {
        #[command(subcommand)]
        what: Option<BenchCmd>,
        #[arg(long)]
        config: Option<PathBuf>,
        /// Fewer samples (a smoke run).
        #[arg(long)]
        quick: bool,
    },
    /// Play a script of timed commands ({"t": 0.5, "kappa": 40.0, "eps": 0.1} lines) through
    /// the real controller and bus, printing telemetry lines at telemetry_hz.
    Play {
        #[arg(long)]
        config: Option<PathBuf>,
        /// virtual | socketcan:IFACE (default: can.backend of the configuration).
        #[arg(long)]
        can: Option<String>,
        /// Write every frame sent and received in candump -L format.
        #[arg(long)]
        can_log: Option<PathBuf>,
        /// Stop after this many seconds (default: last t + 1 s).
        #[arg(long)]
        seconds: Option<f64>,
        script: PathBuf,
    },
    /// The simulated drives and catheter as their own process on a real CAN interface,
    /// until SIGINT/SIGTERM. SIGUSR1 toggles every drive silent, SIGUSR2 raises an EMCY on
    /// the first drive.
    MockDrives {
        #[arg(long)]
        config: Option<PathBuf>,
        /// socketcan:IFACE, e.g. socketcan:vcan0.
        #[arg(long)]
        can: String,
        /// Inject a fault at a time after start: NODE:KIND@SECONDS, KIND silent, emcy or
        /// following (e.g. 2:silent@1.5). Repeatable.
        #[arg(long = "fault", value_name = "NODE:KIND@SECONDS")]
        faults: Vec<tendon_teleop::can::mock::TimedFault>,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// The controller on the virtual bus: rate, cycles, overruns, jitter and compute percentiles.
    Loop {
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
    },
}

fn load(path: &Option<PathBuf>) -> Result<Config> {
    match path {
        None => Ok(Config::default_config()),
        Some(p) => Config::load(p).map_err(|e| {
            let lines: Vec<String> = e.issues().iter().map(|i| i.to_string()).collect();
            anyhow::anyhow!("{}: invalid configuration:\n  {}", p.display(), lines.join("\n  "))
        }),
    }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        None => serve(None, None, None, None)?,
        Some(Cmd::Serve { config, bind, can, can_log }) => serve(config, bind, can, can_log)?,
        Some(Cmd::Solve { config, resolver }) => {
            let cfg = load(&config)?;
            let kind = match resolver.as_deref() {
                None => None,
                Some(s) => Some(ResolverKind::from_name(s).with_context(|| {
                    format!("unknown resolver {s:?}: expected minimax, min-norm, minimax-lp or unique")
                })?),
            };
            let mut model = Model::from_config(&cfg, kind).context("resolver does not fit this design")?;
            let stdout = std::io::stdout();
            let mut out = BufWriter::with_capacity(1 << 16, stdout.lock());
            tools::run_solve(&mut model, std::io::stdin().lock(), &mut out)?;
            out.flush()?;
        }
        Some(Cmd::Forward { config }) => {
            let cfg = load(&config)?;
            let man = Manipulator::from_config(&cfg);
            let stdout = std::io::stdout();
            let mut out = BufWriter::with_capacity(1 << 16, stdout.lock());
            tools::run_forward(&man, std::io::stdin().lock(), &mut out)?;
            out.flush()?;
        }
        Some(Cmd::Sweep { config, eps, kappa_max, steps, direction, out }) => {
            let cfg = load(&config)?;
            let model = Model::from_config(&cfg, Some(ResolverKind::MinNorm))?;
            let eps = eps.unwrap_or(model.default_eps);
            let kmax = kappa_max.unwrap_or(cfg.controller.max_curvature);
            if !(eps.is_finite() && kmax.is_finite() && kmax > 0.0) {
                bail!("--eps and --kappa-max must be finite, --kappa-max positive");
            }
            let dir = [direction.to_radians().cos(), direction.to_radians().sin()];
            std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
            let (kappa, series) = tools::sweep_data(&cfg, eps, kmax, steps, dir);
            for s in &series {
                write_sweep(&out, &kappa, s)?;
            }
        }
        Some(Cmd::CheckConfig { file }) => {
            let text = std::fs::read_to_string(&file).with_context(|| format!("cannot read {}", file.display()))?;
            match Config::from_toml_str(&text) {
                Ok(cfg) => print!("{}: valid\n{}", file.display(), tools::config_report(&cfg)),
                Err(e) => {
                    eprintln!("{}: invalid configuration", file.display());
                    for i in e.issues() {
                        eprintln!("  {i}");
                    }
                    std::process::exit(2);
                }
            }
        }
        Some(Cmd::Bench { what: Some(BenchCmd::Loop { config, seconds }), .. }) => {
            let cfg = load(&config)?;
            if !(seconds.is_finite() && seconds > 0.0) {
                bail!("--seconds must be a positive number");
            }
            let v = tendon_teleop::control::bench_loop(&cfg, seconds);
            println!("{}", serde_json::to_string_pretty(&v)?);
            if v.get("error").is_some() {
                std::process::exit(1);
            }
        }
        Some(Cmd::Play { config, can, can_log, seconds, script }) => {
            let cfg = load(&config)?;
            let text = std::fs::read_to_string(&script).with_context(|| format!("cannot read {}", script.display()))?;
            let lines = tendon_teleop::control::parse_script(&text, cfg.is_spatial())
                .map_err(|e| anyhow::anyhow!("{}: {e}", script.display()))?;
            if let Some(s) = seconds {
                if !(s.is_finite() && s >= 0.0) {
                    bail!("--seconds must be a number >= 0");
                }
            }
            let bus = open_bus(&cfg, can.as_deref(), can_log.as_deref())?;
            let stdout = std::io::stdout();
            tendon_teleop::control::play(
                &cfg,
                bus.bus,
                bus.measured,
                &lines,
                seconds,
                cfg.server.telemetry_hz,
                BufWriter::new(stdout.lock()),
            )?;
            drop(bus.bench);
        }
        Some(Cmd::MockDrives { config, can, faults }) => {
            let cfg = load(&config)?;
            let iface = match can.strip_prefix("socketcan:") {
                Some(i) if !i.is_empty() => i,
                _ => bail!("--can must be socketcan:IFACE (the mock drives need a real CAN interface), got {can:?}"),
            };
            tendon_teleop::can::mock::run(&cfg, iface, &faults)?;
        }
        Some(Cmd::Bench { what: None, config, quick }) => {
            let mut designs = tendon_teleop::bench::builtin_designs();
            if let Some(p) = &config {
                designs.insert(
                    0,
                    tendon_teleop::bench::BenchDesign { name: p.display().to_string(), config: load(&config)? },
                );
            }
            let v = tendon_teleop::bench::run(&designs, quick);
            println!("{}", serde_json::to_string_pretty(&v)?);
        }
    }
    Ok(())
}

/// `serve`: start the control thread on the bus, then the server; on Ctrl-C or SIGTERM
/// hold, close the connections, disable the drives.
fn serve(config: Option<PathBuf>, bind: Option<String>, can: Option<String>, can_log: Option<PathBuf>) -> Result<()> {
    use std::sync::Arc;
    use tendon_teleop::server::{self, AppState, ControllerPort, Token};
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let mut cfg = load(&config)?;
    if let Some(b) = bind {
        // The dashboard served on the new address must be allowed to open /ws.
        let addr: std::net::SocketAddr =
            b.parse().with_context(|| format!("--bind {b:?}: expected an address like 127.0.0.1:8080"))?;
        let mut own = vec![format!("http://{addr}")];
        if addr.ip().is_loopback() {
            own.push(format!("http://localhost:{}", addr.port()));
        }
        for o in own {
            if !cfg.server.allowed_origins.contains(&o) {
                cfg.server.allowed_origins.push(o);
            }
        }
        cfg.server.bind = b;
        cfg.validate().map_err(|e| anyhow::anyhow!("--bind: {e}"))?;
    }
    let bus = open_bus(&cfg, can.as_deref(), can_log.as_deref())?;
    let ctl = tendon_teleop::control::Controller::start_with(&cfg, bus.bus, bus.measured.clone())
        .context("cannot start the controller")?;
    let port = Arc::new(ControllerPort::new(ctl, &cfg));
    let token = Token::from_env_or_generate();
    let options = server::ServerOptions { max_clients: cfg.server.max_clients as usize, ..Default::default() };
    let state = AppState::with_options(cfg.clone(), port.clone(), token, options);
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind(&cfg.server.bind)
            .await
            .with_context(|| format!("cannot bind {}", cfg.server.bind))?;
        tracing::info!("tendon-teleop console at http://{}", listener.local_addr()?);
        let shutdown = async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending::<()>().await } } => {}
            }
            tracing::info!("shutting down: holding, then disabling the drives");
        };
        server::serve(listener, state, shutdown).await.context("server failed")
    })?;
    port.shutdown();
    drop(bus.bench);
    Ok(())
}

/// The controller's bus: the virtual bench (simulated drives and catheter) or SocketCAN.
struct OpenBus {
    bus: Box<dyn tendon_teleop::can::CanBus>,
    measured: Option<tendon_teleop::can::catheter::MeasuredReader>,
    bench: Option<tendon_teleop::control::SimBenchHandle>,
}

fn open_bus(cfg: &Config, can: Option<&str>, log: Option<&Path>) -> Result<OpenBus> {
    use tendon_teleop::can::{CanBus, LoggedBus, SocketCanBus};
    use tendon_teleop::config::CanBackend;
    let choice = match can {
        None => match cfg.can.backend {
            CanBackend::Virtual => None,
            CanBackend::Socketcan => Some(cfg.can.interface.clone()),
        },
        Some("virtual") => None,
        Some(s) => match s.strip_prefix("socketcan:") {
            Some(iface) if !iface.is_empty() => Some(iface.to_string()),
            _ => bail!("--can must be virtual or socketcan:IFACE, got {s:?}"),
        },
    };
    match choice {
        None => {
            let (bus, bench) = tendon_teleop::control::virtual_bench(cfg, log).with_context(|| {
                format!("cannot open the CAN log {}", log.map(|p| p.display().to_string()).unwrap_or_default())
            })?;
            Ok(OpenBus { bus, measured: Some(bench.measured.clone()), bench: Some(bench) })
        }
        Some(iface) => {
            let sock = SocketCanBus::open(&iface)
                .map_err(|e| anyhow::anyhow!("cannot open SocketCAN interface {iface}: {e}"))?;
            let bus: Box<dyn CanBus> = match log {
                Some(p) => Box::new(
                    LoggedBus::create(sock, p, &iface)
                        .with_context(|| format!("cannot open the CAN log {}", p.display()))?,
                ),
                None => Box::new(sock),
            };
            Ok(OpenBus { bus, measured: None, bench: None })
        }
    }
}

fn write_sweep(dir: &Path, kappa: &[f64], s: &tools::SweepSeries) -> Result<()> {
    let csv = dir.join(format!("{}.csv", s.stem));
    std::fs::write(&csv, tools::sweep_csv(kappa, s)).with_context(|| format!("cannot write {}", csv.display()))?;
    let series: Vec<tendon_teleop::plot::Series> =
        s.names.iter().zip(&s.tensions).map(|(n, y)| tendon_teleop::plot::Series { name: n, y }).collect();
    let svg = dir.join(format!("{}.svg", s.stem));
    tendon_teleop::plot::line_plot_svg(&svg, &s.title, "curvature kappa [1/m]", "tension [N]", kappa, &series)
        .map_err(|e| anyhow::anyhow!("cannot plot {}: {e:?}", svg.display()))?;
    println!("{}\n{}", csv.display(), svg.display());
    Ok(())
}
