//! [`run`]: one subcommand's flags turned into the library calls that do its work.

use super::args::{BenchCmd, CanArg, Cli, Cmd, ServeArgs};
use super::error::CliError;
use super::io::{check_eds, load, read, record_create, record_error, say};
use super::{bench, identify, ik, offline, play, serve};
use crate::config::{Config, ResolverKind};
use crate::lab::track;
use crate::model::{Manipulator, Model};
use std::io::{BufWriter, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Run one subcommand (`serve` when none is given).
pub fn run(cli: Cli) -> Result<(), CliError> {
    let config = cli.config;
    match cli.cmd {
        None => serve::serve(config.as_deref(), ServeArgs::default()),
        Some(Cmd::Serve(args)) => serve::serve(config.as_deref(), args),
        Some(Cmd::Solve { resolver }) => {
            let cfg = load(config.as_deref())?;
            let mut model = Model::from_config(&cfg, resolver.map(ResolverKind::from))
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
                    let eds = check_eds(&cfg, Some(&file))?.map(|l| format!("{l}\n")).unwrap_or_default();
                    say(&format!("{}: valid\n{}{eds}", file.display(), offline::config_report(&cfg)))?;
                    Ok(())
                }
                Err(e) => Err(CliError::Config { path: file, issues: e.issues() }),
            }
        }
        Some(Cmd::ConfigKeys { json }) => {
            if json {
                let keys = serde_json::to_string(&crate::wire::ConfigKeys::table()).expect("the table serialises");
                say(&format!("{keys}\n"))
            } else {
                say(&crate::config::reference::markdown())
            }
        }
        Some(Cmd::Bench { what: Some(BenchCmd::Loop { seconds, record, overwrite, ros2 }), .. }) => {
            let cfg = load(config.as_deref())?;
            if !(seconds.is_finite() && seconds > 0.0) {
                return Err(CliError::Usage("--seconds must be a positive number".into()));
            }
            let record = record.as_deref().map(|p| (p, record_create(overwrite)));
            let report = bench::bench_loop(&cfg, seconds, record, ros2)?;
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
        Some(Cmd::Play { can, can_log, seconds, record, overwrite, faults, script }) => {
            let cfg = load(config.as_deref())?;
            check_eds(&cfg, config.as_deref())?;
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
            let can = can.unwrap_or_else(|| CanArg::of_config(&cfg));
            serve::faults_need_virtual(&faults, &can)?;
            let mut bus = serve::open_bus(&cfg, Some(can), can_log.as_deref())?;
            let schedule_stop = Arc::new(AtomicBool::new(false));
            let schedule = serve::fault_schedule(&bus, &faults, &schedule_stop)?;
            let plant = bus.rig.as_mut().and_then(|r| r.plant());
            let stdout = std::io::stdout();
            let played = play::play(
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
            });
            schedule_stop.store(true, Ordering::Release);
            if let Some(t) = schedule {
                let _ = t.join();
            }
            drop(bus.rig);
            played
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
            let kind = resolver.map(ResolverKind::from);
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
        Some(Cmd::Identify { data, out }) => identify::identify(config.as_deref(), data.as_deref(), out.as_deref()),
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
