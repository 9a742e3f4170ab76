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
    Bench {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Fewer samples (a smoke run).
        #[arg(long)]
        quick: bool,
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
        None => {
            bail!("the server lands with issue 4; run `tendon-teleop --help` for the offline tools")
        }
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
        Some(Cmd::Bench { config, quick }) => {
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
