//! The command line: every subcommand's flags ([`Cli`]) and what it runs
//! ([`run`]). `main.rs` only parses, calls [`run`] and turns a [`CliError`] into one line on
//! stderr and an exit code: 2 for the user's mistakes (a missing file, an invalid
//! configuration, a bad flag value), 1 when the work itself failed.
//!
//! The rooms: [`offline`] (`solve`, `forward`, `check-config`, `sweep`), [`plot`] (the SVG
//! plots of `sweep`), [`bench`] (`bench` and `bench loop`), [`play`] (`play`), [`serve`]
//! (`serve` and the bus it opens), [`identify`] (`identify`, the stiffness identification
//! of Fig. 6, with [`protocol`], its run on the simulated plant), [`ik`] (`ik`, tip targets
//! through the inverse kinematics), and `mock-drives`, which runs [`crate::sim::mock`].

pub mod bench;
pub mod identify;
pub mod ik;
pub mod offline;
pub mod play;
pub mod plot;
pub mod protocol;
pub mod serve;
pub mod simrun;
pub mod track;

use crate::config::{Config, ConfigIssue, ResolverKind};
use crate::model::{Manipulator, Model};
use clap::{Parser, Subcommand};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// Why a subcommand stopped.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// The user's mistake: a bad flag value, a missing or unreadable input file (exit 2).
    #[error("{0}")]
    Usage(String),
    /// An invalid configuration file: its path and every issue, by key path (exit 2).
    #[error("{}: invalid configuration:\n  {}", path.display(), issues.iter().map(|i| i.to_string()).collect::<Vec<_>>().join("\n  "))]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong in it.
        issues: Vec<ConfigIssue>,
    },
    /// The work failed: the bus, the controller, the server, writing output (exit 1).
    #[error("{0}")]
    Failed(String),
    /// A comparison found differences (`replay`): said on stderr, exit 1.
    #[error("{0}")]
    Differs(String),
    /// Standard output was closed by its reader (`| head`): not an error (exit 0, silent).
    #[error("standard output closed")]
    OutputClosed,
}

impl CliError {
    /// The process exit code: 2 for the user's mistakes, 1 for failures.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Usage(_) | CliError::Config { .. } => 2,
            CliError::Failed(_) | CliError::Differs(_) => 1,
            CliError::OutputClosed => 0,
        }
    }

    /// A failure with context: `"{what}: {error}"`.
    pub fn failed(what: impl std::fmt::Display, e: impl std::fmt::Display) -> CliError {
        CliError::Failed(format!("{what}: {e}"))
    }
}

impl From<std::io::Error> for CliError {
    fn from(e: std::io::Error) -> Self {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            return CliError::OutputClosed;
        }
        CliError::Failed(format!("I/O error: {e}"))
    }
}

/// `--can`: the virtual rig or SocketCAN interfaces.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CanArg {
    /// `virtual`: the simulated drives and catheter on in-process buses.
    Virtual,
    /// `socketcan:IFACE[,IFACE...]`: one interface per bus, bus 0 first.
    SocketCan(Vec<String>),
}

impl CanArg {
    /// The bus `can.backend` and `can.interface` (or `can.interfaces`) name.
    pub fn of_config(cfg: &Config) -> CanArg {
        match cfg.can.backend {
            crate::config::CanBackend::Virtual => CanArg::Virtual,
            crate::config::CanBackend::Socketcan => {
                CanArg::SocketCan(cfg.can.names().into_iter().map(str::to_string).collect())
            }
        }
    }

    /// Put this bus into `cfg` (backend, interface names), so the configuration in force
    /// says what runs; a list whose length is not the design's number of buses is the
    /// user's mistake.
    pub fn apply(&self, cfg: &mut Config) -> Result<(), CliError> {
        match self {
            CanArg::Virtual => cfg.can.backend = crate::config::CanBackend::Virtual,
            CanArg::SocketCan(names) => {
                let k = cfg.can.n_buses();
                if names.len() != k {
                    return Err(CliError::Usage(format!(
                        "--can socketcan:{}: this design has {k} bus{} (can.interfaces), so give {k} interface{}, \
                         bus 0 first, comma-separated",
                        names.join(","),
                        if k == 1 { "" } else { "es" },
                        if k == 1 { "" } else { "s" },
                    )));
                }
                cfg.can.backend = crate::config::CanBackend::Socketcan;
                if k == 1 && cfg.can.interfaces.is_none() {
                    cfg.can.interface = Some(names[0].clone());
                } else {
                    cfg.can.interfaces = Some(names.clone());
                }
                cfg.validate().map_err(|e| CliError::Usage(format!("--can: {e}")))?;
            }
        }
        Ok(())
    }
}

impl FromStr for CanArg {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("expected virtual or socketcan:IFACE[,IFACE...] (one interface per bus), got {s:?}");
        match s {
            "virtual" => Ok(CanArg::Virtual),
            _ => match s.strip_prefix("socketcan:") {
                Some(list) => {
                    let names: Vec<String> = list.split(',').map(str::to_string).collect();
                    if names.iter().any(String::is_empty) || names.len() > crate::can::MAX_BUSES {
                        return Err(bad());
                    }
                    Ok(CanArg::SocketCan(names))
                }
                None => Err(bad()),
            },
        }
    }
}

/// The command line.
#[derive(Parser)]
#[command(
    name = "tendon-teleop",
    version,
    about = "Teleoperation server for tendon-driven continuum manipulators (Camarillo et al. 2008)"
)]
pub struct Cli {
    /// Configuration file (TOML); default: the compiled-in config/default.toml. Every
    /// subcommand takes it, before or after its name.
    #[arg(long, global = true)]
    config: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// The teleoperation server (the default): dashboard, WebSocket, REST, control thread.
    Serve {
        /// Address to bind (default: server.bind, loopback).
        #[arg(long)]
        bind: Option<String>,
        /// virtual | socketcan:IFACE[,IFACE...], one per bus (default: can.backend of the configuration).
        #[arg(long)]
        can: Option<CanArg>,
        /// Write every frame sent and received in candump -L format.
        #[arg(long)]
        can_log: Option<PathBuf>,
        /// Virtual bus only: inject a fault into a simulated drive at a time after start,
        /// NODE:KIND@SECONDS, KIND silent, emcy or following (e.g. 2:emcy@5). Repeatable.
        #[arg(long = "fault", value_name = "NODE:KIND@SECONDS")]
        faults: Vec<crate::sim::mock::TimedFault>,
        /// Record every cycle, frame, command and event to this MCAP file (Foxglove) from
        /// the start; stopped and closed on shutdown. An existing FILE is refused unless
        /// --overwrite is given.
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// With --record: replace FILE if it exists (without it, an existing FILE is refused).
        #[arg(long, requires = "record")]
        overwrite: bool,
    },
    /// Resolve JSON command lines from stdin: {"kappa": 80.0, "eps": 0.05}.
    Solve {
        /// minimax | min-norm | minimax-lp | unique (default: controller.resolver).
        #[arg(long)]
        resolver: Option<String>,
    },
    /// Forward kinematics with slack of JSON lines from stdin: {"displacements": [...]}.
    Forward,
    /// Inverse kinematics of JSON lines from stdin: {"tip": [x, y, z]} [m] (base frame, z
    /// along the straight manipulator). Each gets the line `solve` prints for the feasible
    /// configuration whose tip is nearest, with "tip" and "tip_error" [m]; out of reach:
    /// "tip_unreachable" in "clip". Each line starts from the previous line's configuration
    /// (the first from straight).
    Ik,
    /// The paper's Fig. 12 for this design: CSV and SVG plots of each resolver's tensions.
    Sweep {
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
        /// Several sections: the section that bends (1-based; default the last, the tip).
        #[arg(long)]
        section: Option<usize>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Validate a configuration (FILE, or --config FILE, or the compiled-in default); print
    /// its feasible region, eps_min slope and bus load.
    CheckConfig { file: Option<PathBuf> },
    /// Time the resolvers and the control step in process; one JSON object.
    /// `bench loop`: the real-time loop on the virtual bus.
    Bench {
        #[command(subcommand)]
        what: Option<BenchCmd>,
        /// Fewer samples (a smoke run).
        #[arg(long)]
        quick: bool,
    },
    /// Play a script of timed commands ({"t": 0.5, "kappa": 40.0, "eps": 0.1} lines) through
    /// the real controller and bus, printing telemetry lines at telemetry_hz.
    Play {
        /// virtual | socketcan:IFACE[,IFACE...], one per bus (default: can.backend of the configuration).
        #[arg(long)]
        can: Option<CanArg>,
        /// Write every frame sent and received in candump -L format.
        #[arg(long)]
        can_log: Option<PathBuf>,
        /// Stop after this many seconds (default: last t + 1 s).
        #[arg(long)]
        seconds: Option<f64>,
        /// Record the run to this MCAP file (as serve --record; an existing FILE is refused
        /// unless --overwrite is given).
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// With --record: replace FILE if it exists.
        #[arg(long, requires = "record")]
        overwrite: bool,
        script: PathBuf,
    },
    /// The paper's tracking experiment (Fig. 13): play a script of poses through the
    /// controller to the simulated plant (simulated time); per pose the commanded, true and
    /// sensed q at the end of its hold, and the RMS error, as JSON.
    Track {
        /// A play script: {"t": 0.0, "kappa": ..., "eps": ...} a line, each pose held until the next.
        script: PathBuf,
        /// Write track.csv and Fig. 13-style SVG plots here.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Re-run a recording's commands at their recorded cycles through the controller on the
    /// virtual rig; compare every cycle's q, tensions and counts_cmd; one JSON summary
    /// (exit 0 when nothing differs, 1 when something does).
    Replay {
        /// The recording (MCAP).
        file: PathBuf,
        /// A what-if: another resolver (minimax | min-norm | minimax-lp | unique).
        #[arg(long)]
        resolver: Option<String>,
        /// Write the replayed run as a recording.
        #[arg(long, value_name = "FILE.mcap")]
        out: Option<PathBuf>,
    },
    /// A recording as one CSV per channel (telemetry, command, can, config, event).
    Export {
        /// The recording (MCAP).
        file: PathBuf,
        /// Directory for the CSV files (created if missing).
        #[arg(long)]
        out: PathBuf,
    },
    /// The paper's stiffness identification (Section II-C, Fig. 6): Ka and Kb from
    /// single-tendon data; one JSON object on stdout.
    ///
    /// Per direction (flexion, extension), the least-squares line with intercept of
    /// F = tension over eps (slope ka_flex, ka_extend [N]) and of M = tension x moment_arm
    /// over kappa (slope kb_flex, kb_extend [N m^2]). ka and kb are the arithmetic means of
    /// the two directions' slopes (the paper's estimate), ka_geometric and kb_geometric
    /// their geometric means (null when the signs differ). hysteresis_n [N] is the vertical
    /// gap F_flex(e) - F_extend(e) between the flexion and the extension F-lines at e = the
    /// mean eps of all points; points is the number of data points used. Without --data,
    /// the points come from the identification protocol run on the simulated plant.
    Identify {
        /// CSV with a header row naming the columns direction (flex | extend), tension [N],
        /// moment_arm [m], kappa [1/m] and eps [-], in any order; at most 64 MiB and
        /// 1,000,000 rows; each direction needs at least 3 points with differing eps and kappa.
        /// Physical data only: tension >= 0, moment_arm > 0 (the tendon's distance from the
        /// neutral axis), and every fitted slope positive.
        #[arg(long, value_name = "FILE.csv")]
        data: Option<PathBuf>,
        /// Also write identify.csv (the points), fig6c.svg (F [N] over eps) and fig6d.svg
        /// (M [N mm] over kappa [1/m]): flexion diamonds, extension crosses, the fitted lines
        /// and their slopes in the legend. Created if missing.
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
    },
    /// The simulated drives and catheter as their own process on a real CAN interface,
    /// until SIGINT/SIGTERM. SIGUSR1 toggles every drive silent, SIGUSR2 raises an EMCY on
    /// the first drive.
    MockDrives {
        /// socketcan:IFACE[,IFACE...], one per bus, e.g. socketcan:vcan0.
        #[arg(long)]
        can: CanArg,
        /// Inject a fault at a time after start: NODE:KIND@SECONDS, KIND silent, emcy or
        /// following (e.g. 2:silent@1.5). Repeatable.
        #[arg(long = "fault", value_name = "NODE:KIND@SECONDS")]
        faults: Vec<crate::sim::mock::TimedFault>,
    },
}

#[derive(Subcommand)]
enum BenchCmd {
    /// The controller on the virtual bus: rate, cycles, overruns, jitter and compute percentiles.
    Loop {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Record the run to this MCAP file and report what it cost (an existing FILE is
        /// refused unless --overwrite is given).
        #[arg(long, value_name = "FILE.mcap")]
        record: Option<PathBuf>,
        /// With --record: replace FILE if it exists.
        #[arg(long, requires = "record")]
        overwrite: bool,
    },
}

/// The configuration of `--config`, or the compiled-in default.
pub fn load(path: Option<&Path>) -> Result<Config, CliError> {
    match path {
        None => Ok(Config::default_config()),
        Some(p) => Config::load(p).map_err(|e| match e {
            crate::config::ConfigError::Io(m) => CliError::Usage(m),
            e => CliError::Config { path: p.to_path_buf(), issues: e.issues() },
        }),
    }
}

/// Write `text` to stdout; a reader that went away (`| head`) is [`CliError::OutputClosed`].
pub(crate) fn say(text: &str) -> Result<(), CliError> {
    let mut out = std::io::stdout().lock();
    out.write_all(text.as_bytes()).and_then(|()| out.flush()).map_err(CliError::from)
}

/// How `--record FILE` opens FILE: created new, or replaced with `--overwrite`.
pub(crate) fn record_create(overwrite: bool) -> crate::record::Create {
    if overwrite { crate::record::Create::Overwrite } else { crate::record::Create::New }
}

/// A `--record` that cannot start, as one line for the user (exit 2).
pub(crate) fn record_error(e: crate::record::RecordError) -> CliError {
    match e {
        crate::record::RecordError::Exists(p) => {
            CliError::Usage(format!("--record: {p} already exists: name a new file, or give --overwrite to replace it"))
        }
        e => CliError::Usage(format!("--record: {e}")),
    }
}

fn read(path: &Path) -> Result<String, CliError> {
    std::fs::read_to_string(path).map_err(|e| CliError::Usage(format!("cannot read {}: {e}", path.display())))
}

/// Run one subcommand (`serve` when none is given).
pub fn run(cli: Cli) -> Result<(), CliError> {
    let config = cli.config;
    match cli.cmd {
        None => serve::serve(config.as_deref(), None, None, None, &[], None),
        Some(Cmd::Serve { bind, can, can_log, faults, record, overwrite }) => {
            let record = record.as_deref().map(|p| (p, record_create(overwrite)));
            serve::serve(config.as_deref(), bind.as_deref(), can, can_log.as_deref(), &faults, record)
        }
        Some(Cmd::Solve { resolver }) => {
            let cfg = load(config.as_deref())?;
            let kind = match resolver.as_deref() {
                None => None,
                Some(s) => Some(ResolverKind::from_name(s).ok_or_else(|| {
                    CliError::Usage(format!("unknown resolver {s:?}: expected minimax, min-norm, minimax-lp or unique"))
                })?),
            };
            let mut model = Model::from_config(&cfg, kind)
                .map_err(|e| CliError::Usage(format!("{e} (this design has {} tendons)", cfg.n_tendons())))?;
            let stdout = std::io::stdout();
            let mut out = BufWriter::with_capacity(1 << 16, stdout.lock());
            offline::run_solve(&mut model, std::io::stdin().lock(), &mut out)?;
            out.flush()?;
            Ok(())
        }
        Some(Cmd::Ik) => {
            let cfg = load(config.as_deref())?;
            let mut model = Model::from_config(&cfg, None)
                .map_err(|e| CliError::Usage(format!("{e} (this design has {} tendons)", cfg.n_tendons())))?;
            let stdout = std::io::stdout();
            let mut out = BufWriter::with_capacity(1 << 16, stdout.lock());
            ik::run_ik(&mut model, std::io::stdin().lock(), &mut out)?;
            out.flush()?;
            Ok(())
        }
        Some(Cmd::Forward) => {
            let cfg = load(config.as_deref())?;
            let man = Manipulator::from_config(&cfg);
            let stdout = std::io::stdout();
            let mut out = BufWriter::with_capacity(1 << 16, stdout.lock());
            offline::run_forward(&man, std::io::stdin().lock(), &mut out)?;
            out.flush()?;
            Ok(())
        }
        Some(Cmd::Sweep { eps, kappa_max, steps, direction, section, out }) => {
            let cfg = load(config.as_deref())?;
            offline::sweep(&cfg, eps, kappa_max, steps, direction, section, &out)
        }
        Some(Cmd::CheckConfig { file }) => {
            let Some(file) = file.or(config) else {
                say(&format!("compiled-in default: valid\n{}", offline::config_report(&Config::default_config())))?;
                return Ok(());
            };
            let text = read(&file)?;
            match Config::from_toml_str(&text) {
                Ok(cfg) => {
                    say(&format!("{}: valid\n{}", file.display(), offline::config_report(&cfg)))?;
                    Ok(())
                }
                Err(e) => Err(CliError::Config { path: file, issues: e.issues() }),
            }
        }
        Some(Cmd::Bench { what: Some(BenchCmd::Loop { seconds, record, overwrite }), .. }) => {
            let cfg = load(config.as_deref())?;
            if !(seconds.is_finite() && seconds > 0.0) {
                return Err(CliError::Usage("--seconds must be a positive number".into()));
            }
            let record = record.as_deref().map(|p| (p, record_create(overwrite)));
            let report = bench::bench_loop(&cfg, seconds, record)?;
            say(&(serde_json::to_string_pretty(&report).expect("a report serialises") + "\n"))?;
            Ok(())
        }
        Some(Cmd::Bench { what: None, quick }) => {
            let mut designs = bench::builtin_designs();
            if let Some(p) = &config {
                designs.insert(0, bench::BenchDesign { name: p.display().to_string(), config: load(Some(p))? });
            }
            let v = bench::run(&designs, quick);
            say(&(serde_json::to_string_pretty(&v).expect("a report serialises") + "\n"))?;
            Ok(())
        }
        Some(Cmd::Play { can, can_log, seconds, record, overwrite, script }) => {
            let cfg = load(config.as_deref())?;
            let text = read(&script)?;
            let lines = crate::wire::parse_script(&text, cfg.is_spatial(), cfg.n_sections(), cfg.n_tendons())
                .map_err(|e| CliError::Usage(format!("{}: {e}", script.display())))?;
            if let Some(s) = seconds {
                if !(0.0..=crate::wire::MAX_SCRIPT_T).contains(&s) {
                    return Err(CliError::Usage(format!(
                        "--seconds must be a number in [0, {}] (a day), got {s}",
                        crate::wire::MAX_SCRIPT_T
                    )));
                }
            }
            let mut bus = serve::open_bus(&cfg, can, can_log.as_deref())?;
            let plant = bus.rig.as_mut().and_then(|r| r.plant());
            let stdout = std::io::stdout();
            play::play(
                &cfg,
                bus.bus,
                bus.measured,
                &lines,
                play::PlayOptions { plant, seconds, record: record.as_deref().map(|p| (p, record_create(overwrite))) },
                cfg.server.telemetry_hz,
                BufWriter::new(stdout.lock()),
            )
            .map_err(|e| match e {
                play::PlayError::Record(e) => record_error(e),
                e => CliError::failed("play", e),
            })?;
            drop(bus.rig);
            Ok(())
        }
        Some(Cmd::Track { script, out }) => {
            let cfg = load(config.as_deref())?;
            let text = read(&script)?;
            let lines = crate::wire::parse_script(&text, cfg.is_spatial(), cfg.n_sections(), cfg.n_tendons())
                .map_err(|e| CliError::Usage(format!("{}: {e}", script.display())))?;
            let poses = track::track(&cfg, &lines)?;
            if let Some(dir) = &out {
                let title = format!("tracking, feedback {}", cfg.controller.feedback.name());
                track::write_outputs(dir, &poses, &title)?;
            }
            say(&(serde_json::to_string(&track::report(&poses)).expect("a report serialises") + "\n"))
        }
        Some(Cmd::Replay { file, resolver, out }) => {
            use crate::record::replay::{self, ReplayError};
            let kind = match resolver.as_deref() {
                None => None,
                Some(r) => Some(ResolverKind::from_name(r).ok_or_else(|| {
                    CliError::Usage(format!("unknown resolver {r:?}: minimax, min-norm, minimax-lp or unique"))
                })?),
            };
            let cfg = match &config {
                Some(p) => Some(load(Some(p))?),
                None => None,
            };
            let usage = |e: ReplayError| match e {
                ReplayError::Config(m) => CliError::Usage(m),
                ReplayError::Implausible(m) => CliError::Usage(format!("{}: {m}", file.display())),
                e => CliError::Usage(e.to_string()),
            };
            let rec = replay::read(&file).map_err(usage)?;
            let s = replay::replay(&rec, cfg, kind, out.as_deref()).map_err(usage)?;
            say(&(serde_json::to_string(&s).expect("a summary serialises") + "\n"))?;
            if s.mismatches > 0 {
                return Err(CliError::Differs(format!(
                    "{} of {} compared cycles differ from the recording",
                    s.mismatches, s.compared
                )));
            }
            Ok(())
        }
        Some(Cmd::Export { file, out }) => {
            let e = crate::record::export::export(&file, &out).map_err(|e| CliError::Usage(e.to_string()))?;
            say(&(serde_json::to_string(&e).expect("a summary serialises") + "\n"))?;
            Ok(())
        }
        Some(Cmd::Identify { data, out }) => identify::run(config.as_deref(), data.as_deref(), out.as_deref()),
        Some(Cmd::MockDrives { can, faults }) => {
            let mut cfg = load(config.as_deref())?;
            if can == CanArg::Virtual {
                return Err(CliError::Usage(
                    "--can must be socketcan:IFACE (the mock drives need a real CAN interface), got \"virtual\"".into(),
                ));
            }
            can.apply(&mut cfg)?;
            let names: Vec<String> = cfg.can.names().into_iter().map(str::to_string).collect();
            crate::sim::mock::run(&cfg, &names, &faults).map_err(|e| CliError::failed("mock-drives", e))
        }
    }
}
