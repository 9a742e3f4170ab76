//! The flags of every subcommand ([`Cli`]), and the values they parse into ([`CanArg`],
//! [`ResolverArg`]).

use super::error::CliError;
use crate::config::{Config, ResolverKind};
use std::path::PathBuf;
use std::str::FromStr;

use clap::{Args, Parser, Subcommand, ValueEnum};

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
    pub(super) config: Option<PathBuf>,
    #[command(subcommand)]
    pub(super) cmd: Option<Cmd>,
}

/// A resolver's name on the command line (`--resolver`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ResolverArg {
    /// Exact minimax with tau >= 0 (the default design's).
    Minimax,
    /// The minimum-norm solution (tensions may be negative: the paper's Fig. 12(a)).
    MinNorm,
    /// Minimax as a clarabel linear program (the cross-check).
    MinimaxLp,
    /// The unique solution of a design with as many tendons as rows.
    Unique,
}

impl From<ResolverArg> for ResolverKind {
    fn from(r: ResolverArg) -> ResolverKind {
        match r {
            ResolverArg::Minimax => ResolverKind::Minimax,
            ResolverArg::MinNorm => ResolverKind::MinNorm,
            ResolverArg::MinimaxLp => ResolverKind::MinimaxLp,
            ResolverArg::Unique => ResolverKind::Unique,
        }
    }
}

/// The flags of `serve` (the default subcommand: all absent).
#[derive(Args, Debug, Default)]
pub struct ServeArgs {
    /// Address to bind (default: server.bind, loopback).
    #[arg(long)]
    pub bind: Option<String>,
    /// virtual | socketcan:IFACE[,IFACE...], one per bus (default: can.backend of the configuration).
    #[arg(long)]
    pub can: Option<CanArg>,
    /// Write every frame sent and received in candump -L format.
    #[arg(long)]
    pub can_log: Option<PathBuf>,
    /// Virtual bus only: inject a fault into a simulated drive at a time after start,
    /// NODE:KIND@SECONDS, KIND silent, emcy, following, reboot, nmt_preop, busoff or
    /// sdo_abort:0xINDEX (e.g. 2:emcy@5, 2:sdo_abort:0x60C2@0). Repeatable.
    #[arg(long = "fault", value_name = "NODE:KIND@SECONDS")]
    pub faults: Vec<crate::sim::mock::TimedFault>,
    /// Record every cycle, frame, command and event to this MCAP file (Foxglove) from
    /// the start; stopped and closed on shutdown. An existing FILE is refused unless
    /// --overwrite is given.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// With --record: replace FILE if it exists (without it, an existing FILE is refused).
    #[arg(long, requires = "record")]
    pub overwrite: bool,
}

#[derive(Subcommand)]
pub(super) enum Cmd {
    /// The teleoperation server (the default): dashboard, WebSocket, REST, control thread.
    #[command(after_help = "Example:\n  tendon-teleop serve --config config/fig12d.toml --bind 127.0.0.1:9000")]
    Serve(ServeArgs),
    /// Resolve JSON command lines from stdin: {"kappa": 80.0, "eps": 0.05}.
    #[command(
        after_help = "Example:\n  echo '{\"kappa\": 80.0, \"eps\": 0.05}' | tendon-teleop solve --resolver minimax"
    )]
    Solve {
        /// The resolver (default: controller.resolver).
        #[arg(long, value_enum)]
        resolver: Option<ResolverArg>,
    },
    /// Forward kinematics with slack of JSON lines from stdin: {"displacements": [...]}.
    #[command(after_help = "Example:\n  echo '{\"displacements\": [0.0, 0.002, 0.004]}' | tendon-teleop forward")]
    Forward,
    /// Inverse kinematics of JSON lines from stdin: {"tip": [x, y, z]} [m] (base frame, z
    /// along the straight manipulator). Each gets the line `solve` prints for the feasible
    /// configuration whose tip is nearest, with "tip" and "tip_error" [m]; out of reach:
    /// "tip_unreachable" in "clip". Each line starts from the previous line's configuration
    /// (the first from straight).
    #[command(
        after_help = "Example:\n  echo '{\"tip\": [0.01, 0.0, 0.05]}' | tendon-teleop ik --config config/two-section.toml"
    )]
    Ik,
    /// The paper's Fig. 12 for this design: CSV and SVG plots of each resolver's tensions.
    #[command(after_help = "Example:\n  tendon-teleop sweep --config config/fig11.toml --out /tmp/fig12")]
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
    #[command(after_help = "Example:\n  tendon-teleop check-config config/catheter.toml")]
    CheckConfig { file: Option<PathBuf> },
    /// Print the configuration reference: every key with its unit, values and default, as
    /// Markdown (docs/src/config-keys.md), or as the JSON of GET /api/config/keys.
    #[command(after_help = "Example:\n  tendon-teleop config-keys > docs/src/config-keys.md")]
    ConfigKeys {
        /// The JSON of GET /api/config/keys instead of Markdown.
        #[arg(long)]
        json: bool,
    },
    /// Time the resolvers and the control step in process; one JSON object.
    /// `bench loop`: the real-time loop on the virtual bus.
    #[command(after_help = "Example:\n  tendon-teleop bench loop --seconds 10")]
    Bench {
        #[command(subcommand)]
        what: Option<BenchCmd>,
        /// Fewer samples (a smoke run).
        #[arg(long)]
        quick: bool,
    },
    /// Play a script of timed commands ({"t": 0.5, "kappa": 40.0, "eps": 0.1} lines) through
    /// the real controller and bus, printing telemetry lines at telemetry_hz.
    #[command(after_help = "Example:\n  tendon-teleop play --record run.mcap script.jsonl")]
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
        /// Virtual bus only: inject a fault into a simulated drive at a time after start,
        /// as serve --fault: NODE:KIND@SECONDS, KIND silent, emcy, following, reboot,
        /// nmt_preop, busoff or sdo_abort:0xINDEX (e.g. 2:reboot@1). Repeatable.
        #[arg(long = "fault", value_name = "NODE:KIND@SECONDS")]
        faults: Vec<crate::sim::mock::TimedFault>,
        script: PathBuf,
    },
    /// The paper's tracking experiment (Fig. 13): play a script of poses through the
    /// controller to the simulated plant (simulated time); per pose the commanded, true and
    /// sensed q at the end of its hold, and the RMS error, as JSON.
    #[command(
        after_help = "Example:\n  tendon-teleop track --config config/catheter-bench.toml config/track-six-poses.jsonl --out /tmp/track"
    )]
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
    #[command(after_help = "Example:\n  tendon-teleop replay run.mcap --resolver min-norm")]
    Replay {
        /// The recording (MCAP).
        file: PathBuf,
        /// A what-if: another resolver.
        #[arg(long, value_enum)]
        resolver: Option<ResolverArg>,
        /// Write the replayed run as a recording.
        #[arg(long, value_name = "FILE.mcap")]
        out: Option<PathBuf>,
    },
    /// A recording as one CSV per channel (telemetry, command, can, config, event).
    #[command(after_help = "Example:\n  tendon-teleop export run.mcap --out /tmp/run-csv")]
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
    #[command(after_help = "Example:\n  tendon-teleop identify --config config/catheter-bench.toml --out /tmp/fig6")]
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
    #[command(after_help = "Example:\n  tendon-teleop mock-drives --can socketcan:vcan0 --fault 2:silent@1.5")]
    MockDrives {
        /// socketcan:IFACE[,IFACE...], one per bus, e.g. socketcan:vcan0.
        #[arg(long)]
        can: CanArg,
        /// Inject a fault at a time after start: NODE:KIND@SECONDS, KIND silent, emcy,
        /// following, reboot, nmt_preop, busoff or sdo_abort:0xINDEX (e.g. 2:silent@1.5).
        /// Repeatable.
        #[arg(long = "fault", value_name = "NODE:KIND@SECONDS")]
        faults: Vec<crate::sim::mock::TimedFault>,
    },
}

#[derive(Subcommand)]
pub(super) enum BenchCmd {
    /// The controller on the virtual bus: rate, cycles, overruns, jitter and compute percentiles.
    #[command(after_help = "Example:\n  tendon-teleop bench loop --seconds 10 --record loop.mcap")]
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
        /// Run the ROS 2 node beside the loop (the configuration's [ros2], on) and report
        /// what it cost. DDS discovers by multicast on the machine's network.
        #[arg(long)]
        ros2: bool,
    },
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::mock::FaultKind;

    #[test]
    fn play_takes_fault_as_serve_does() {
        let args = ["tendon-teleop", "play", "--fault", "2:sdo_abort:0x60C2@0", "--fault", "1:reboot@1.5", "s.jsonl"];
        let Some(Cmd::Play { faults, .. }) = Cli::try_parse_from(args).unwrap().cmd else { panic!("not play") };
        let kinds: Vec<_> = faults.iter().map(|f| (f.node, f.kind, f.at_s)).collect();
        assert_eq!(kinds, [(2, FaultKind::SdoAbort(0x60C2), 0.0), (1, FaultKind::Reboot, 1.5)]);
        assert!(Cli::try_parse_from(["tendon-teleop", "play", "--fault", "2:melt@1", "s.jsonl"]).is_err());
        let Some(Cmd::Serve(s)) = Cli::try_parse_from(["tendon-teleop", "serve", "--fault", "3:busoff@2"]).unwrap().cmd
        else {
            panic!("not serve")
        };
        assert_eq!(s.faults[0].kind, FaultKind::BusOff);
    }
}
