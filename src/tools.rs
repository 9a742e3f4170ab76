//! The offline tools of SPEC section 5: `solve` and `forward` over JSON lines, `sweep`
//! (the paper's Fig. 12 for a design, CSV and SVG) and `check-config`.
//!
//! Each line is parsed and checked here with an error that names the problem; a bad line
//! never stops the batch. The same parsing serves `POST /api/solve`.

use crate::config::{Config, Position, ResolverKind};
use crate::model::filter::{FilterLimits, InputFilter};
use crate::model::{Manipulator, Model, Q, Resolver, Solution};
use serde::Serialize;
use serde_json::Value;
use std::io::{BufRead, Write};

/// A command as parsed from JSON: curvature [1/m] and optional strain [-].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// Curvature: planar uses `[kappa, 0]`.
    pub kappa: [f64; 2],
    /// Axial strain, `None` = the configured default.
    pub eps: Option<f64>,
}

fn finite(v: &Value, what: &str, unit: &str) -> Result<f64, String> {
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        Some(_) => Err(format!("{what} must be a finite number [{unit}]")),
        None => Err(format!("{what} must be a number [{unit}], got {}", kind_of(v))),
    }
}

fn kind_of(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Array(_) => "an array",
        Value::Object(_) => "an object",
    }
}

/// Parse the curvature and strain fields of a command object; `allowed` lists the other
/// keys the caller accepts (e.g. `type`, `seq`, `t`).
pub fn parse_command(obj: &serde_json::Map<String, Value>, spatial: bool, allowed: &[&str]) -> Result<Command, String> {
    for k in obj.keys() {
        if k != "kappa" && k != "eps" && !allowed.contains(&k.as_str()) {
            return Err(format!("unknown field {k:?}"));
        }
    }
    let kv = obj.get("kappa").ok_or_else(|| "missing field \"kappa\"".to_string())?;
    let kappa = if spatial {
        match kv.as_array() {
            Some(a) if a.len() == 2 => [finite(&a[0], "kappa[0]", "1/m")?, finite(&a[1], "kappa[1]", "1/m")?],
            Some(a) => {
                return Err(format!(
                    "kappa must be [kappa_x, kappa_y] for this spatial design, got {} values",
                    a.len()
                ));
            }
            None => {
                return Err(format!(
                    "kappa must be an array [kappa_x, kappa_y] [1/m] for this spatial design, got {}",
                    kind_of(kv)
                ));
            }
        }
    } else {
        if kv.is_array() {
            return Err("kappa must be a number [1/m]: this design is planar".to_string());
        }
        [finite(kv, "kappa", "1/m")?, 0.0]
    };
    let eps = match obj.get("eps") {
        None | Some(Value::Null) => None,
        Some(v) => Some(finite(v, "eps", "-")?),
    };
    Ok(Command { kappa, eps })
}

fn parse_object(line: &str) -> Result<serde_json::Map<String, Value>, String> {
    match serde_json::from_str::<Value>(line) {
        Ok(Value::Object(o)) => Ok(o),
        Ok(v) => Err(format!("expected a JSON object, got {}", kind_of(&v))),
        Err(e) => Err(format!("not JSON: {e}")),
    }
}

/// q as JSON: planar `{"kappa": k, "eps": e}`, spatial `{"kappa": [kx, ky], "eps": e}`.
#[derive(Serialize)]
pub struct QJson {
    kappa: Value,
    eps: f64,
}

impl From<&Q> for QJson {
    fn from(q: &Q) -> Self {
        let kappa = if q.m == 2 { Value::from(q.v[0]) } else { Value::from(vec![q.v[0], q.v[1]]) };
        QJson { kappa, eps: q.eps() }
    }
}

/// The output of `solve` (and `POST /api/solve`) for one command.
#[derive(Serialize)]
pub struct SolveOutput<'a> {
    q_des: QJson,
    q: QJson,
    clipped: bool,
    clip: Vec<&'static str>,
    tensions: &'a [f64],
    max_tension: f64,
    displacements: &'a [f64],
    counts: &'a [i32],
    resolver: &'static str,
}

impl<'a> SolveOutput<'a> {
    /// The JSON shape of a solution.
    pub fn new(s: &'a Solution, resolver: ResolverKind) -> Self {
        SolveOutput {
            q_des: (&s.q_des).into(),
            q: (&s.q).into(),
            clipped: s.reasons.any(),
            clip: s.reasons.names().collect(),
            tensions: &s.tensions,
            max_tension: s.max_tension,
            displacements: &s.displacements,
            counts: s.counts(),
            resolver: resolver.name(),
        }
    }
}

/// Solve one JSON command line.
pub fn solve_line(model: &mut Model, line: &str) -> Result<Solution, String> {
    let obj = parse_object(line)?;
    let cmd = parse_command(&obj, model.m() == 3, &[])?;
    let q_des = model.q_des(cmd.kappa, cmd.eps);
    model.solve(&q_des).map_err(|e| e.to_string())
}

#[derive(Serialize)]
struct LineError<'a> {
    error: &'a str,
    line: usize,
}

fn write_error(out: &mut impl Write, msg: &str, line: usize) -> std::io::Result<()> {
    serde_json::to_writer(&mut *out, &LineError { error: msg, line })?;
    out.write_all(b"\n")
}

fn lines(input: impl BufRead, mut f: impl FnMut(&str, usize) -> std::io::Result<()>) -> std::io::Result<()> {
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
            Ok(s) => f(s.trim_end(), n)?,
            Err(_) => f("\u{0}not UTF-8", n)?,
        }
    }
}

/// `solve`: one JSON command per input line -> one JSON result (or error) per line.
pub fn run_solve(model: &mut Model, input: impl BufRead, out: &mut impl Write) -> std::io::Result<()> {
    let kind = model.resolver.kind();
    lines(input, |line, n| {
        if line.starts_with('\u{0}') {
            return write_error(out, "line is not UTF-8 text", n);
        }
        match solve_line(model, line) {
            Ok(s) => {
                serde_json::to_writer(&mut *out, &SolveOutput::new(&s, kind))?;
                out.write_all(b"\n")
            }
            Err(e) => write_error(out, &e, n),
        }
    })
}

#[derive(Serialize)]
struct ForwardOutput<'a> {
    q: QJson,
    tensions: &'a [f64],
    slack: &'a [bool],
}

/// Parse `{"displacements": [...]}` for a design of `n` tendons.
pub fn parse_displacements(line: &str, n: usize) -> Result<Vec<f64>, String> {
    let obj = parse_object(line)?;
    for k in obj.keys() {
        if k != "displacements" {
            return Err(format!("unknown field {k:?}"));
        }
    }
    let v = obj.get("displacements").ok_or_else(|| "missing field \"displacements\"".to_string())?;
    let a =
        v.as_array().ok_or_else(|| format!("displacements must be an array of {n} numbers [m], got {}", kind_of(v)))?;
    if a.len() != n {
        return Err(format!("displacements must have one value per tendon: {n}, got {}", a.len()));
    }
    a.iter().enumerate().map(|(i, x)| finite(x, &format!("displacements[{i}]"), "m")).collect()
}

/// `forward`: one `{"displacements": [...]}` per line -> q, tensions and slack.
pub fn run_forward(man: &Manipulator, input: impl BufRead, out: &mut impl Write) -> std::io::Result<()> {
    lines(input, |line, n| {
        if line.starts_with('\u{0}') {
            return write_error(out, "line is not UTF-8 text", n);
        }
        match parse_displacements(line, man.n) {
            Ok(y) => {
                let f = man.forward(&y);
                let o = ForwardOutput { q: (&f.q).into(), tensions: &f.tensions, slack: f.slack() };
                serde_json::to_writer(&mut *out, &o)?;
                out.write_all(b"\n")
            }
            Err(e) => write_error(out, &e, n),
        }
    })
}

/// A human-readable report of a valid configuration: the design, its feasible region
/// (Fig. 10), eps_min slope (eq. 33) and the CAN bus load.
pub fn config_report(cfg: &Config) -> String {
    let c = &cfg.controller;
    // The report needs the filter and mechanics only; min-norm fits every valid design.
    let model = Model::from_config(cfg, Some(ResolverKind::MinNorm)).expect("min-norm fits every valid design");
    let (man, filter) = (&model.man, &model.filter);
    let mut s = String::new();
    let names: Vec<&str> = cfg.manipulator.tendons.iter().map(|t| t.name.as_str()).collect();
    s += &format!(
        "design: {}, {} tendons ({}), Kb = {} N m^2, Ka = {} N\n",
        if cfg.is_spatial() { "spatial" } else { "planar" },
        man.n,
        names.join(", "),
        cfg.manipulator.bending_stiffness,
        cfg.manipulator.axial_stiffness
    );
    s += "feasible region (Fig. 10, tau >= min_tension):\n";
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
        let k = c.max_curvature;
        match (filter.eps_range([dir[0] * k, dir[1] * k]), man.d_max_towards(*dir)) {
            (Some((lo, hi)), Some(dmax)) => {
                let hi = if hi.is_finite() { format!("{hi:.6}") } else { "unbounded".into() };
                s += &format!(
                    "  {label}: producible; eps_min slope (eq. 33) = {:.6e} m (d_max = {:.4} mm); at |kappa| = {k} 1/m eps in [{lo:.6}, {hi}]\n",
                    man.eps_min_slope(dmax),
                    dmax * 1e3
                );
            }
            _ => s += &format!("  {label}: not producible (no tendon on its flexion side; clipped by eq. 35)\n"),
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
            s += &format!(
                "neutral axis under {} alone (eq. 19): {:.6} mm; drive node {}: {:.1} counts/mm\n",
                names[i],
                man.neutral_axis(d) * 1e3,
                t.node_id,
                man.counts_per_m[i] / 1e3
            );
        }
    }
    s += &format!(
        "CAN bus load: {:.1} % (SYNC + {n} RPDO1 + {n} TPDO1 per cycle at {} Hz on {} bit/s; limit {:.0} %)\n",
        cfg.bus_load() * 100.0,
        c.rate_hz,
        cfg.can.bitrate,
        crate::can::timing::MAX_BUS_LOAD * 100.0,
        n = man.n
    );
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
    /// Tensions [N], `tensions[tendon][step]`; NaN where the resolver has no answer.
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
    let man = Manipulator::from_config(cfg);
    let lo = cfg.controller.min_tension;
    let limits = FilterLimits { max_curvature: None, min_tension: lo, max_tension: None };
    let steps = steps.max(2);
    let kappa: Vec<f64> = (0..steps).map(|i| kappa_max * i as f64 / (steps - 1) as f64).collect();
    let names: Vec<String> = cfg.manipulator.tendons.iter().map(|t| t.name.clone()).collect();
    let run = |man: &Manipulator, kind: ResolverKind| -> Option<Vec<Vec<f64>>> {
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
    let title_design = format!("{} tendons, eps = {:.3}", man.n, eps);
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
    let sub: Option<Vec<usize>> = if man.m == 2 {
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
