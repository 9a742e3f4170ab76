//! The offline tools: `solve` and `forward` over JSON lines, `sweep` (the paper's Fig. 12
//! for a design, CSV and SVG) and `check-config`'s report.
//!
//! Each line is parsed by [`crate::wire`] with an error that names the problem; a bad line
//! gets an error line and never stops the batch.

use super::error::CliError;
use crate::config::{Config, Position, ResolverKind};
use crate::model::filter::{FilterLimits, InputFilter};
use crate::model::{Manipulator, Model, Q, Resolver};
use crate::wire::{ForwardOutput, LineError, SolveOutput, parse_displacements, solve_line};
use std::io::{BufRead, Write};
use std::path::Path;

/// `{"error": msg, "line": N}` and a newline.
pub(super) fn write_error(out: &mut impl Write, msg: &str, line: usize) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, &LineError { error: msg, line })?;
    out.write_all(b"\n")
}

/// Each line of `input` that is not blank, to `f` with its number (from 1) and its trailing
/// white space trimmed; a line that is not UTF-8 gets `"line is not UTF-8 text"` written
/// to `out` instead.
pub(super) fn lines<W: Write>(
    input: impl BufRead,
    out: &mut W,
    mut f: impl FnMut(&str, usize, &mut W) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let mut input = input;
    let mut buf = Vec::new();
    let mut n = 0;
    loop {
        buf.clear();
        if input.read_until(b'\n', &mut buf)? == 0 {
            return Ok(());
        }
        n += 1;
        match std::str::from_utf8(&buf) {
            Ok(s) if s.trim().is_empty() => continue,
            Ok(s) => f(s.trim_end(), n, out)?,
            Err(_) => write_error(out, "line is not UTF-8 text", n)?,
        }
    }
}

/// `solve`: one JSON command per input line -> one JSON result (or error) per line.
pub fn run_solve(model: &mut Model, input: impl BufRead, out: &mut impl Write) -> std::io::Result<()> {
    let kind = model.resolver.kind();
    lines(input, out, |line, n, out| match solve_line(model, line) {
        Ok(s) => {
            serde_json::to_writer(&mut *out, &SolveOutput::new(&s, kind))?;
            out.write_all(b"\n")
        }
        Err(e) => write_error(out, &e.to_string(), n),
    })
}

/// `forward`: one `{"displacements": [...]}` per line -> q, tensions and slack.
pub fn run_forward(man: &Manipulator, input: impl BufRead, out: &mut impl Write) -> std::io::Result<()> {
    lines(input, out, |line, n, out| match parse_displacements(line, man.n) {
        Ok(y) => {
            let f = man.forward(&y);
            let o = ForwardOutput { q: (&f.q).into(), tensions: &f.tensions, slack: f.slack() };
            serde_json::to_writer(&mut *out, &o)?;
            out.write_all(b"\n")
        }
        Err(e) => write_error(out, &e.to_string(), n),
    })
}

/// A human-readable report of a valid configuration: the design, its feasible region
/// (Fig. 10), eps_min slope (eq. 33) and the CAN bus load.
pub fn config_report(cfg: &Config) -> String {
    let c = &cfg.controller;
    // The report needs the filter and mechanics only; min-norm fits every valid design.
    let model = Model::from_config(cfg, Some(ResolverKind::MinNorm)).expect("min-norm fits every valid design");
    let man = &model.man;
    let mut s = String::new();
    let names: Vec<&str> = cfg.manipulator.tendons.iter().map(|t| t.name.as_str()).collect();
    s += &format!(
        "design: {}, {} tendons ({}), {}\n",
        if cfg.is_spatial() { "spatial" } else { "planar" },
        man.n,
        names.join(", "),
        cfg.manipulator
            .section_configs()
            .iter()
            .map(|s| format!("Kb = {} N m^2, Ka = {} N", s.bending_stiffness, s.axial_stiffness))
            .collect::<Vec<_>>()
            .join("; ")
    );
    // One section: its feasible region. Several: each section's (see `SectionView`).
    let sections = cfg.manipulator.section_configs();
    let parts = model.sections();
    for (j, part) in parts.iter().enumerate() {
        let (sec, filter) = (part.man, part.filter);
        let k = part.max_curvature.unwrap_or(c.max_curvature);
        let label = if man.k == 1 {
            String::new()
        } else {
            let name = sections[j].name.clone().unwrap_or_else(|| format!("section {}", j + 1));
            format!("section {} ({name}), its own tendons, the sections beyond it straight: ", j + 1)
        };
        s += &format!("{label}feasible region (Fig. 10, tau >= min_tension):\n");
        let dirs: Vec<(String, [f64; 2])> = if cfg.is_spatial() {
            (0..8)
                .map(|k| {
                    let a = k as f64 * 45.0;
                    (format!("direction {a:>5.1} deg"), [a.to_radians().cos(), a.to_radians().sin()])
                })
                .collect()
        } else {
            vec![("kappa > 0".into(), [1.0, 0.0]), ("kappa < 0".into(), [-1.0, 0.0])]
        };
        for (label, dir) in &dirs {
            match (filter.eps_range([dir[0] * k, dir[1] * k]), sec.d_max_towards(*dir)) {
                (Some((lo, hi)), Some(dmax)) => {
                    let hi = if hi.is_finite() { format!("{hi:.6}") } else { "unbounded".into() };
                    s += &format!(
                        "  {label}: producible; eps_min slope (eq. 33) = {:.6e} m (d_max = {:.4} mm); at |kappa| = {k} 1/m eps in [{lo:.6}, {hi}]\n",
                        sec.eps_min_slope(dmax),
                        dmax * 1e3
                    );
                }
                _ => s += &format!("  {label}: not producible (no tendon on its flexion side; clipped by eq. 35)\n"),
            }
        }
    }
    s += &format!(
        "default axial strain: {:.6} ({})\n",
        model.default_eps,
        match c.axial_strain {
            crate::config::AxialStrain::Auto => "auto: eps_min(max_curvature), eq. 36",
            crate::config::AxialStrain::Value(_) => "controller.axial_strain",
        }
    );
    for (i, t) in cfg.manipulator.tendons.iter().enumerate() {
        let d = match t.position {
            Position::Planar(d) => d.abs(),
            Position::Spatial(p) => p[0].hypot(p[1]),
        };
        if d > 0.0 {
            // In the section where the tendon ends (its Kb / Ka).
            let own = parts[if man.k == 1 { 0 } else { man.section[i] }].man;
            s += &format!(
                "neutral axis under {} alone (eq. 19): {:.6} mm; drive node {}: {:.1} counts/mm\n",
                names[i],
                own.neutral_axis(d) * 1e3,
                t.node_id,
                man.counts_per_m[i] / 1e3
            );
        }
    }
    let (loads, drives, names) = (cfg.bus_loads(), cfg.drives_per_bus(), cfg.can.names());
    for (j, load) in loads.iter().enumerate() {
        let on =
            if loads.len() > 1 { format!(" on bus {j} ({})", names.get(j).unwrap_or(&"?")) } else { String::new() };
        s += &format!(
            "CAN bus load{on}: {:.1} % (SYNC + {n} RPDO1 + {n} TPDO1 per cycle at {} Hz on {} bit/s; limit {:.0} %)\n",
            load * 100.0,
            c.rate_hz,
            cfg.can.bitrate,
            crate::can::timing::MAX_BUS_LOAD * 100.0,
            n = drives[j]
        );
    }
    s
}

/// One plot of a sweep: a resolver's tensions over curvature.
pub struct SweepSeries {
    /// File stem, e.g. `fig12a_min_norm`.
    pub stem: String,
    /// Plot title.
    pub title: String,
    /// Tendon names, one per column.
    pub names: Vec<String>,
    /// Tensions \[N\], `tensions[tendon][step]`; NaN where the resolver has no answer.
    pub tensions: Vec<Vec<f64>>,
}

/// The data of Fig. 12 for a design: kappa from 0 to `kappa_max` at strain `eps`, each
/// resolver's tensions (filter without tension ceiling, so min-norm shows its negative
/// tensions). Spatial designs sweep along `direction` (a unit curvature direction).
pub fn sweep_data(
    cfg: &Config,
    eps: f64,
    kappa_max: f64,
    steps: usize,
    direction: [f64; 2],
) -> (Vec<f64>, Vec<SweepSeries>) {
    sweep_section(cfg, eps, kappa_max, steps, direction, cfg.n_sections() - 1)
}

/// [`sweep_data`] of a design of several sections: section `swept` (0-based) bends, every
/// other one stays straight, every section at strain `eps` (raised by the filter where
/// needed); every tendon's tension is drawn, so the coupling shows: a distal bend loads
/// the proximal tendons too. With one section, `swept` is 0.
pub fn sweep_section(
    cfg: &Config,
    eps: f64,
    kappa_max: f64,
    steps: usize,
    direction: [f64; 2],
    swept: usize,
) -> (Vec<f64>, Vec<SweepSeries>) {
    let man = Manipulator::from_config(cfg);
    let lo = cfg.controller.min_tension;
    let limits = FilterLimits { max_curvature: None, min_tension: lo, max_tension: None };
    let steps = steps.max(2);
    let kappa: Vec<f64> = (0..steps).map(|i| kappa_max * i as f64 / (steps - 1) as f64).collect();
    let names: Vec<String> = cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
    let run = |man: &Manipulator, kind: ResolverKind| -> Option<Vec<Vec<f64>>> {
        if man.k > 1 {
            let axial = crate::config::AxialStrain::Value(eps);
            let mut model = Model::with_sections(man.clone(), limits, kind, axial, &[]).ok()?;
            let mut cols = vec![Vec::with_capacity(steps); man.n];
            for &k in &kappa {
                let q_des = model.q_of_sections((0..man.k).map(|j| {
                    let s = if j == swept { k } else { 0.0 };
                    ([s * direction[0], s * direction[1]], Some(eps))
                }));
                match model.solve(&q_des) {
                    Ok(res) => res.tensions.iter().zip(cols.iter_mut()).for_each(|(t, c)| c.push(*t)),
                    Err(_) => cols.iter_mut().for_each(|c| c.push(f64::NAN)),
                }
            }
            return Some(cols);
        }
        let mut r = Resolver::new(kind, man, lo).ok()?;
        let filter = InputFilter::new(man, limits);
        let mut cols = vec![Vec::with_capacity(steps); man.n];
        for &k in &kappa {
            let q_des = if man.m == 2 {
                Q::planar(k * direction[0], eps)
            } else {
                Q::spatial(k * direction[0], k * direction[1], eps)
            };
            let q = filter.apply(&q_des, |_| 0.0).q;
            match r.resolve(man, &q, lo) {
                Ok(res) => res.tensions.iter().zip(cols.iter_mut()).for_each(|(t, c)| c.push(*t)),
                Err(_) => cols.iter_mut().for_each(|c| c.push(f64::NAN)),
            }
        }
        Some(cols)
    };
    let mut out = Vec::new();
    let title_design = if man.k > 1 {
        format!("{} tendons, section {} of {} swept, eps = {:.3}", man.n, swept + 1, man.k, eps)
    } else {
        format!("{} tendons, eps = {:.3}", man.n, eps)
    };
    if let Some(t) = run(&man, ResolverKind::MinNorm) {
        out.push(SweepSeries {
            stem: "fig12a_min_norm".into(),
            title: format!("(a) minimum-norm tensions, {title_design}"),
            names: names.clone(),
            tensions: t,
        });
    }
    if let Some(t) = run(&man, ResolverKind::Minimax) {
        out.push(SweepSeries {
            stem: "fig12b_minimax".into(),
            title: format!("(b) minimax tensions, {title_design}"),
            names: names.clone(),
            tensions: t,
        });
    }
    // (c) the unique solution of the outermost antagonistic tendons (planar: the largest
    // and smallest d; spatial: the square design of three tendons when n = 3).
    let sub: Option<Vec<usize>> = if man.k > 1 {
        None
    } else if man.m == 2 {
        let (mut imin, mut imax) = (0, 0);
        for i in 0..man.n {
            if man.positions[i][0] < man.positions[imin][0] {
                imin = i;
            }
            if man.positions[i][0] > man.positions[imax][0] {
                imax = i;
            }
        }
        Some(vec![imax, imin])
    } else if man.n == 3 {
        Some(vec![0, 1, 2])
    } else {
        None
    };
    if let Some(idx) = sub {
        let mut c2 = cfg.clone();
        c2.manipulator.tendons = idx.iter().map(|&i| cfg.manipulator.tendons[i].clone()).collect();
        let man2 = Manipulator::from_config(&c2);
        if let Some(t) = run(&man2, ResolverKind::Unique) {
            out.push(SweepSeries {
                stem: "fig12c_unique".into(),
                title: format!("(c) unique solution, {} tendons alone, eps = {eps:.3}", idx.len()),
                names: idx.iter().map(|&i| names[i].clone()).collect(),
                tensions: t,
            });
        }
    }
    // (d) the largest tension of each resolver: what the redundancy buys.
    let mut maxes = Vec::new();
    let mut max_names = Vec::new();
    for s in &out {
        let col: Vec<f64> =
            (0..steps).map(|j| s.tensions.iter().map(|c| c[j]).fold(f64::NEG_INFINITY, f64::max)).collect();
        max_names.push(format!("max {}", s.stem.split('_').skip(1).collect::<Vec<_>>().join("-")));
        maxes.push(col);
    }
    out.push(SweepSeries {
        stem: "fig12d_max_tension".into(),
        title: format!("(d) largest tension of each resolver, {title_design}"),
        names: max_names,
        tensions: maxes,
    });
    (kappa, out)
}

/// CSV of one sweep series: `kappa,<name>,...` in SI units.
pub fn sweep_csv(kappa: &[f64], s: &SweepSeries) -> String {
    let mut out = String::from("kappa_per_m");
    for n in &s.names {
        out += &format!(",{n}_N");
    }
    out.push('\n');
    for (j, k) in kappa.iter().enumerate() {
        out += &format!("{k}");
        for c in &s.tensions {
            out += &format!(",{}", c[j]);
        }
        out.push('\n');
    }
    out
}

/// `sweep`: the CSV and SVG of each series of [`sweep_data`] into `out`, printing each path.
pub fn sweep(
    cfg: &Config,
    eps: Option<f64>,
    kappa_max: Option<f64>,
    steps: usize,
    direction_deg: f64,
    section: Option<usize>,
    out: &Path,
) -> Result<(), CliError> {
    let k = cfg.n_sections();
    let swept = section.unwrap_or(k);
    if !(1..=k).contains(&swept) {
        return Err(CliError::Usage(format!("--section {swept}: this design has sections 1..={k}")));
    }
    let model = Model::from_config(cfg, Some(ResolverKind::MinNorm)).map_err(|e| CliError::failed("model", e))?;
    let eps = eps.unwrap_or(model.default_eps);
    let kmax = kappa_max.unwrap_or(cfg.controller.max_curvature);
    if !(eps.is_finite() && kmax.is_finite() && kmax > 0.0) {
        return Err(CliError::Usage("--eps and --kappa-max must be finite, --kappa-max positive".into()));
    }
    let dir = [direction_deg.to_radians().cos(), direction_deg.to_radians().sin()];
    std::fs::create_dir_all(out).map_err(|e| CliError::failed(format!("cannot create {}", out.display()), e))?;
    let (kappa, series) = sweep_section(cfg, eps, kmax, steps, dir, swept - 1);
    for s in &series {
        write_sweep(out, &kappa, s)?;
    }
    Ok(())
}

fn write_sweep(dir: &Path, kappa: &[f64], s: &SweepSeries) -> Result<(), CliError> {
    let csv = dir.join(format!("{}.csv", s.stem));
    std::fs::write(&csv, sweep_csv(kappa, s))
        .map_err(|e| CliError::failed(format!("cannot write {}", csv.display()), e))?;
    let series: Vec<crate::lab::plot::Series> =
        s.names.iter().zip(&s.tensions).map(|(n, y)| crate::lab::plot::Series { name: n, y }).collect();
    let svg = dir.join(format!("{}.svg", s.stem));
    crate::lab::plot::line_plot_svg(&svg, &s.title, "curvature kappa [1/m]", "tension [N]", kappa, &series)
        .map_err(|e| CliError::Failed(format!("cannot plot {}: {e:?}", svg.display())))?;
    super::io::say(&format!("{}\n{}\n", csv.display(), svg.display()))?;
    Ok(())
}
