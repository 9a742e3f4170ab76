//! The paper's stiffness identification (Section II-C, Fig. 6): the fit.
//!
//! A single tendon is pulled to a set of deflections, once approaching each set point in
//! flexion and once in extension; each data point is that tendon's tension `T`, its moment
//! arm `d`, the curvature `kappa` and the axial strain `eps` reached. Per direction, the
//! ordinary least-squares line (with intercept) of the axial force `F = T` over `eps` has
//! the slope `Ka` \[N\] (eq. 17), and that of the moment `M = T d` over `kappa` has the slope
//! `Kb` [N m^2] (eq. 14). The two directions differ by the hysteresis (friction,
//! viscoelasticity), which the mean of their slopes subtracts out: that mean is the paper's
//! estimate ([`Identified::ka`], [`Identified::kb`]; the geometric means are given beside
//! it). The data must be physical: a tendon only pulls (`tension` >= 0), its `moment_arm`
//! is its distance from the neutral axis (> 0) and `kappa` the curvature toward it, so `M`
//! and `kappa` share a sign, and every fitted stiffness is positive; data that is not is
//! refused, naming the rows (a sign flipped in a column, not a stiffness of -2250 N).
//!
//! The pure parts are a library API: [`read_csv`] (or [`parse_csv`] on text), [`fit`]
//! (with [`lines`], the four fitted [`Line`]s, and [`least_squares`]), and
//! [`write_outputs`] (the points as CSV, [`csv_text`], and the SVG figures Fig. 6(c) and
//! 6(d)). The points of a run on the simulated plant come from
//! [`identify_on_plant`](super::protocol::identify_on_plant).

use super::LabError;
use std::io::Read;
use std::path::Path;

/// Largest `--data` file read \[bytes\] (64 MiB).
pub const MAX_BYTES: u64 = 64 << 20;
/// Most data rows read from a file (the header and blank lines not counted).
pub const MAX_ROWS: usize = 1_000_000;
/// Fewest points a direction needs for its lines.
pub const MIN_POINTS: usize = 3;
/// Most row numbers a message lists before it says how many more.
const ROWS_LISTED: usize = 10;
/// The CSV columns, in the order [`csv_text`] writes them (a file may give them in any order).
pub const COLUMNS: [&str; 5] = ["direction", "tension", "moment_arm", "kappa", "eps"];

/// How a set point was approached: by flexing or by extending the manipulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// Approached in flexion (`flex`; the paper's diamonds).
    Flex,
    /// Approached in extension (`extend`; the paper's crosses).
    Extend,
}

impl Direction {
    /// The CSV spelling: `flex` or `extend`.
    pub fn name(self) -> &'static str {
        match self {
            Direction::Flex => "flex",
            Direction::Extend => "extend",
        }
    }

    /// The noun used in messages and legends: `flexion` or `extension`.
    pub fn noun(self) -> &'static str {
        match self {
            Direction::Flex => "flexion",
            Direction::Extend => "extension",
        }
    }

    /// The direction a CSV field names (`flex` or `extend`), if any.
    pub fn from_name(s: &str) -> Option<Direction> {
        match s {
            "flex" => Some(Direction::Flex),
            "extend" => Some(Direction::Extend),
            _ => None,
        }
    }
}

/// One single-tendon measurement, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    /// How the set point was approached.
    pub direction: Direction,
    /// The tendon's tension T \[N\] (the axial force F on the beam).
    pub tension: f64,
    /// The tendon's moment arm d \[m\].
    pub moment_arm: f64,
    /// The curvature reached [1/m].
    pub kappa: f64,
    /// The axial strain reached [-].
    pub eps: f64,
}

impl Point {
    /// The bending moment M = T d [N m].
    pub fn moment(&self) -> f64 {
        self.tension * self.moment_arm
    }
}

/// The identified stiffnesses: what `identify` prints, as one JSON object with these keys.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Identified {
    /// Axial stiffness Ka \[N\]: the arithmetic mean of `ka_flex` and `ka_extend` (the paper's estimate).
    pub ka: f64,
    /// Bending stiffness Kb [N m^2]: the arithmetic mean of `kb_flex` and `kb_extend`.
    pub kb: f64,
    /// Slope of the flexion points' least-squares line of F = tension over eps \[N\].
    pub ka_flex: f64,
    /// Slope of the extension points' least-squares line of F = tension over eps \[N\].
    pub ka_extend: f64,
    /// Slope of the flexion points' least-squares line of M = tension x moment_arm over kappa [N m^2].
    pub kb_flex: f64,
    /// Slope of the extension points' least-squares line of M over kappa [N m^2].
    pub kb_extend: f64,
    /// sqrt(ka_flex x ka_extend) \[N\] (negative when both slopes are; NaN, JSON `null`, when
    /// their signs differ).
    pub ka_geometric: f64,
    /// sqrt(kb_flex x kb_extend) [N m^2] (signs as for `ka_geometric`).
    pub kb_geometric: f64,
    /// The hysteresis \[N\]: the vertical gap F_flex(e) - F_extend(e) between the flexion and
    /// the extension lines of F over eps, evaluated at e = the mean eps of all points.
    pub hysteresis_n: f64,
    /// Number of data points used (both directions).
    pub points: usize,
}

/// A fitted straight line y = slope x + intercept.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    /// dy/dx.
    pub slope: f64,
    /// y at x = 0.
    pub intercept: f64,
}

impl Line {
    /// The line's y at `x`.
    pub fn at(&self, x: f64) -> f64 {
        self.slope * x + self.intercept
    }
}

/// The four per-direction lines of [`fit`]: axial (F \[N\] over eps) and bending (M [N m]
/// over kappa [1/m]), each for flexion and extension.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lines {
    /// F over eps, flexion points (slope Ka_flex \[N\]).
    pub axial_flex: Line,
    /// F over eps, extension points (slope Ka_extend \[N\]).
    pub axial_extend: Line,
    /// M over kappa, flexion points (slope Kb_flex [N m^2]).
    pub bending_flex: Line,
    /// M over kappa, extension points (slope Kb_extend [N m^2]).
    pub bending_extend: Line,
}

/// Mean of `v`, with one correction pass (the mean of the residuals) against rounding.
fn mean(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    m + v.iter().map(|x| x - m).sum::<f64>() / n
}

/// The ordinary least-squares line (with intercept) of `y` over `x`, computed on centred
/// data: slope = Sxy / Sxx with Sxy = sum (x - mean x)(y - mean y) and Sxx = sum (x - mean
/// x)^2, intercept = mean y - slope mean x. `None` when there are fewer than two points,
/// the lengths differ, every x is the same (the slope is undefined) or the result is not
/// finite (values so large that the sums overflow).
pub fn least_squares(x: &[f64], y: &[f64]) -> Option<Line> {
    if x.len() < 2 || x.len() != y.len() {
        return None;
    }
    let (lo, hi) = x.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| (l.min(v), h.max(v)));
    if !(lo < hi) {
        return None;
    }
    let (mx, my) = (mean(x), mean(y));
    let (mut sxx, mut sxy) = (0.0, 0.0);
    for (&xi, &yi) in x.iter().zip(y) {
        let dx = xi - mx;
        sxx += dx * dx;
        sxy += dx * (yi - my);
    }
    let slope = sxy / sxx;
    let line = Line { slope, intercept: my - slope * mx };
    (line.slope.is_finite() && line.intercept.is_finite()).then_some(line)
}

/// One direction's points, as the columns the lines need.
struct Columns {
    eps: Vec<f64>,
    tension: Vec<f64>,
    kappa: Vec<f64>,
    moment: Vec<f64>,
}

impl Columns {
    fn of(points: &[Point], d: Direction) -> Columns {
        let mine = || points.iter().filter(move |p| p.direction == d);
        Columns {
            eps: mine().map(|p| p.eps).collect(),
            tension: mine().map(|p| p.tension).collect(),
            kappa: mine().map(|p| p.kappa).collect(),
            moment: mine().map(Point::moment).collect(),
        }
    }
}

/// The line of `y` over `x` for direction `d`'s points, or the user's error naming which
/// direction, which variable and why.
fn direction_line(d: Direction, x_name: &str, what: &str, x: &[f64], y: &[f64]) -> Result<Line, LabError> {
    let n = x.len();
    if n < MIN_POINTS {
        return Err(LabError::Input(format!(
            "only {n} {} point{} (direction = {}): each direction needs at least {MIN_POINTS} for its lines",
            d.noun(),
            if n == 1 { "" } else { "s" },
            d.name()
        )));
    }
    if x.iter().all(|&v| v == x[0]) {
        return Err(LabError::Input(format!(
            "all {n} {} points have {x_name} = {}: the slope {what} is undefined (the {x_name} values must differ)",
            d.noun(),
            x[0]
        )));
    }
    least_squares(x, y).ok_or_else(|| {
        LabError::Input(format!(
            "the {} points' {what} fit over {x_name} overflowed: the values are too large to fit",
            d.noun()
        ))
    })
}

/// The four per-direction least-squares lines of `points` (see [`Lines`]). The user's
/// error ([`LabError::Input`]) when a direction has no points or fewer than [`MIN_POINTS`],
/// or all its eps (or kappa) are equal so a slope is undefined.
pub fn lines(points: &[Point]) -> Result<Lines, LabError> {
    if points.is_empty() {
        return Err(LabError::Input("no data points: the fit needs flexion and extension points".into()));
    }
    let flex = Columns::of(points, Direction::Flex);
    let extend = Columns::of(points, Direction::Extend);
    for (d, c, other) in [(Direction::Flex, &flex, &extend), (Direction::Extend, &extend, &flex)] {
        if c.eps.is_empty() {
            return Err(LabError::Input(format!(
                "no {} points (direction = {}), only {} {}: the fit needs both directions, flex and extend",
                d.noun(),
                d.name(),
                other.eps.len(),
                if d == Direction::Flex { "extension" } else { "flexion" },
            )));
        }
    }
    let f = Direction::Flex;
    let e = Direction::Extend;
    Ok(Lines {
        axial_flex: direction_line(f, "eps", "Ka", &flex.eps, &flex.tension)?,
        axial_extend: direction_line(e, "eps", "Ka", &extend.eps, &extend.tension)?,
        bending_flex: direction_line(f, "kappa", "Kb", &flex.kappa, &flex.moment)?,
        bending_extend: direction_line(e, "kappa", "Kb", &extend.kappa, &extend.moment)?,
    })
}

/// Rows for a message: `row 5`, `rows 5 and 7`, `rows 5, 7 and 9`, or the first
/// [`ROWS_LISTED`] and how many more.
fn rows_text(rows: &[usize]) -> String {
    let shown: Vec<String> = rows.iter().take(ROWS_LISTED).map(usize::to_string).collect();
    match rows.len() {
        0 => String::new(),
        1 => format!("row {}", shown[0]),
        n if n <= ROWS_LISTED => format!("rows {} and {}", shown[..n - 1].join(", "), shown[n - 1]),
        n => format!("rows {} and {} more", shown.join(", "), n - ROWS_LISTED),
    }
}

/// Refuse a slope that no stiffness has: each of the four must be positive. The message
/// names the direction's rows (`direction = flex`) and what to check.
fn physical_slopes(l: &Lines) -> Result<(), LabError> {
    let (f, e) = (Direction::Flex, Direction::Extend);
    for (d, name, slope, unit, x) in [
        (f, "Ka", l.axial_flex.slope, "N", "eps"),
        (e, "Ka", l.axial_extend.slope, "N", "eps"),
        (f, "Kb", l.bending_flex.slope, "N m^2", "kappa"),
        (e, "Kb", l.bending_extend.slope, "N m^2", "kappa"),
    ] {
        if !(slope > 0.0) {
            return Err(LabError::Input(format!(
                "the {} points (the rows with direction = {}) fit {name} = {} {unit}: a stiffness is positive \
                 (the fitted line must rise with {x}); check the columns' signs and units",
                d.noun(),
                d.name(),
                significant(slope)
            )));
        }
    }
    Ok(())
}

/// sqrt(a b), keeping the common sign of `a` and `b`; NaN when their signs differ.
fn geometric(a: f64, b: f64) -> f64 {
    if a >= 0.0 && b >= 0.0 {
        a.sqrt() * b.sqrt()
    } else if a <= 0.0 && b <= 0.0 {
        -((-a).sqrt() * (-b).sqrt())
    } else {
        f64::NAN
    }
}

/// The stiffness identification of `points`: the per-direction slopes of [`lines`], their
/// arithmetic means (the paper's Ka and Kb), their geometric means, and the hysteresis
/// F_flex(e) - F_extend(e) at e = the mean eps of all points. Errors as [`lines`], and the
/// user's error when a slope is not positive (no stiffness is zero or negative).
pub fn fit(points: &[Point]) -> Result<Identified, LabError> {
    let l = lines(points)?;
    physical_slopes(&l)?;
    let eps: Vec<f64> = points.iter().map(|p| p.eps).collect();
    let e = mean(&eps);
    let (ka_flex, ka_extend) = (l.axial_flex.slope, l.axial_extend.slope);
    let (kb_flex, kb_extend) = (l.bending_flex.slope, l.bending_extend.slope);
    Ok(Identified {
        ka: 0.5 * (ka_flex + ka_extend),
        kb: 0.5 * (kb_flex + kb_extend),
        ka_flex,
        ka_extend,
        kb_flex,
        kb_extend,
        ka_geometric: geometric(ka_flex, ka_extend),
        kb_geometric: geometric(kb_flex, kb_extend),
        hysteresis_n: l.axial_flex.at(e) - l.axial_extend.at(e),
        points: points.len(),
    })
}

/// A field for a message: Rust-quoted (control characters escaped), at most 40 characters.
fn quoted(field: &str) -> String {
    if field.chars().count() <= 40 {
        format!("{field:?}")
    } else {
        let head: String = field.chars().take(40).collect();
        format!("{head:?}... ({} characters)", field.chars().count())
    }
}

/// The points of CSV `text`; `source` (the file's name) starts every error message.
///
/// The first non-blank line is the header: comma-separated column names, which must
/// include each of [`COLUMNS`] exactly once, in any order (other columns are ignored).
/// Fields are not quoted; surrounding spaces and a trailing `\r` are ignored, and so are
/// blank lines. `direction` is `flex` or `extend`, every other column a finite number in
/// SI units, `tension` at least 0 and `moment_arm` above 0 (rows that are not are refused
/// together, by number). Rows are numbered as lines of the file, the header being row 1 when
/// it is the first line. More than [`MAX_ROWS`] data rows is refused. Every error is the
/// user's ([`LabError::Input`]) and names the row and column.
pub fn parse_csv(text: &str, source: &str) -> Result<Vec<Point>, LabError> {
    let usage = |m: String| LabError::Input(format!("{source}: {m}"));
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut rows = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty());
    let Some((header_row, header)) = rows.next() else {
        return Err(usage(format!("empty file: expected a header row naming the columns {}", COLUMNS.join(", "))));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut index = [0usize; 5];
    for (k, want) in COLUMNS.iter().enumerate() {
        let found: Vec<usize> = (0..names.len()).filter(|&i| names[i] == *want).collect();
        match found[..] {
            [i] => index[k] = i,
            [] => {
                return Err(usage(format!(
                    "missing column \"{want}\" in the header (row {header_row}, {}): expected the columns {}",
                    quoted(header),
                    COLUMNS.join(", ")
                )));
            }
            _ => return Err(usage(format!("column \"{want}\" appears twice in the header (row {header_row})"))),
        }
    }
    let mut points = Vec::new();
    let (mut pushing, mut armless) = (Vec::new(), Vec::new());
    for (row, line) in rows {
        if points.len() == MAX_ROWS {
            return Err(usage(format!("more than {MAX_ROWS} data rows (row {row}): split the data")));
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != names.len() {
            return Err(usage(format!(
                "row {row}: {} field{} where the header has {} columns",
                fields.len(),
                if fields.len() == 1 { "" } else { "s" },
                names.len()
            )));
        }
        let number = |k: usize| -> Result<f64, LabError> {
            let field = fields[index[k]];
            let column = COLUMNS[k];
            match field.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                Ok(_) => {
                    Err(usage(format!("row {row}, column \"{column}\": {} is not a finite number", quoted(field))))
                }
                Err(_) => Err(usage(format!("row {row}, column \"{column}\": {} is not a number", quoted(field)))),
            }
        };
        let field = fields[index[0]];
        let direction = Direction::from_name(field).ok_or_else(|| {
            usage(format!("row {row}, column \"direction\": {} is not flex or extend", quoted(field)))
        })?;
        let p = Point { direction, tension: number(1)?, moment_arm: number(2)?, kappa: number(3)?, eps: number(4)? };
        if p.tension < 0.0 {
            pushing.push(row);
        }
        if !(p.moment_arm > 0.0) {
            armless.push(row);
        }
        points.push(p);
    }
    let mut wrong = Vec::new();
    if !pushing.is_empty() {
        wrong.push(format!("{}: a negative tension (a tendon only pulls: tension >= 0 N)", rows_text(&pushing)));
    }
    if !armless.is_empty() {
        wrong.push(format!(
            "{}: a moment_arm that is not positive (the tendon's distance from the neutral axis, > 0 m)",
            rows_text(&armless)
        ));
    }
    if !wrong.is_empty() {
        return Err(usage(wrong.join("; ")));
    }
    Ok(points)
}

/// The points of the CSV file at `path` (see [`parse_csv`] for the format). A missing or
/// unreadable file, one larger than [`MAX_BYTES`], one that is not UTF-8 text and every
/// error of [`parse_csv`] is the user's ([`LabError::Input`]), one line naming the file.
pub fn read_csv(path: &Path) -> Result<Vec<Point>, LabError> {
    let name = path.display();
    let cannot = |e: std::io::Error| LabError::Input(format!("cannot read {name}: {e}"));
    let file = std::fs::File::open(path).map_err(cannot)?;
    let mut bytes = Vec::new();
    file.take(MAX_BYTES + 1).read_to_end(&mut bytes).map_err(cannot)?;
    if bytes.len() as u64 > MAX_BYTES {
        return Err(LabError::Input(format!(
            "{name}: larger than {} MiB, the most identify reads: split the data",
            MAX_BYTES >> 20
        )));
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        LabError::Input(format!("{name}: not UTF-8 text (byte {} is not): expected CSV", e.utf8_error().valid_up_to()))
    })?;
    parse_csv(&text, &name.to_string())
}

/// `points` as CSV: the header [`COLUMNS`], then one row per point, numbers in Rust's
/// shortest form that reads back to the same `f64`.
pub fn csv_text(points: &[Point]) -> String {
    let mut out = COLUMNS.join(",") + "\n";
    for p in points {
        out += &format!("{},{},{},{},{}\n", p.direction.name(), p.tension, p.moment_arm, p.kappa, p.eps);
    }
    out
}

/// `v` rounded to four significant digits (none after the point from 1000 up), without
/// trailing zeros: `2350`, `458`, `4.58`, `0.04581`.
fn significant(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (3.0 - v.abs().log10().floor()).clamp(0.0, 15.0) as usize;
    let mut text = format!("{v:.decimals$}");
    if text.contains('.') {
        text.truncate(text.trim_end_matches('0').trim_end_matches('.').len());
    }
    text
}

/// Write into `dir` (created if missing): `identify.csv` (the points, [`csv_text`]),
/// `fig6c.svg` (axial: F \[N\] over eps, flexion points as diamonds and extension points as
/// crosses, each direction's line of slope `fit.ka_flex` / `fit.ka_extend` through its
/// points' centroid, which is the least-squares line when `fit` is [`fit`]`(points)`, the
/// legend giving each slope in N) and `fig6d.svg` (bending: M [N mm] over kappa [1/m], the
/// same style, the legend giving Kb in N mm^2 as the paper does). A direction without
/// points is the user's error; a file that cannot be written is [`LabError::Failed`].
pub fn write_outputs(dir: &Path, points: &[Point], fit: &Identified) -> Result<(), LabError> {
    std::fs::create_dir_all(dir).map_err(|e| LabError::failed(format!("cannot create {}", dir.display()), e))?;
    let csv = dir.join("identify.csv");
    std::fs::write(&csv, csv_text(points))
        .map_err(|e| LabError::failed(format!("cannot write {}", csv.display()), e))?;

    let flex = Columns::of(points, Direction::Flex);
    let extend = Columns::of(points, Direction::Extend);
    if flex.eps.is_empty() || extend.eps.is_empty() {
        return Err(LabError::Input("cannot draw Fig. 6 without both flexion and extension points".into()));
    }
    // Each line through its points' centroid with the fitted slope: the least-squares line.
    let through = |x: &[f64], y: &[f64], slope: f64| (slope, mean(y) - slope * mean(x));
    // The bending figure in N mm: M x 1e3 over kappa [1/m]; Kb in N mm^2 is Kb [N m^2] x 1e6.
    let milli = |v: &[f64]| v.iter().map(|m| m * 1e3).collect::<Vec<f64>>();
    let (m_flex, m_extend) = (milli(&flex.moment), milli(&extend.moment));

    use super::plot::{Scatter, scatter_fit_svg};
    let plot = |file: &str, title: String, x_label: &str, y_label: &str, groups: &[Scatter<'_>]| {
        let svg = dir.join(file);
        scatter_fit_svg(&svg, &title, x_label, y_label, groups)
            .map_err(|e| LabError::Failed(format!("cannot plot {}: {e}", svg.display())))
    };
    let (ka_f, ka_e) = (
        format!("flexion: Ka = {} N", significant(fit.ka_flex)),
        format!("extension: Ka = {} N", significant(fit.ka_extend)),
    );
    plot(
        "fig6c.svg",
        format!("Axial: F = Ka eps, mean Ka = {} N", significant(fit.ka)),
        "axial strain eps [-]",
        "axial force F = T [N]",
        &[
            Scatter {
                name: &ka_f,
                x: &flex.eps,
                y: &flex.tension,
                line: through(&flex.eps, &flex.tension, fit.ka_flex),
            },
            Scatter {
                name: &ka_e,
                x: &extend.eps,
                y: &extend.tension,
                line: through(&extend.eps, &extend.tension, fit.ka_extend),
            },
        ],
    )?;
    let (kb_f, kb_e) = (
        format!("flexion: Kb = {} N mm²", significant(fit.kb_flex * 1e6)),
        format!("extension: Kb = {} N mm²", significant(fit.kb_extend * 1e6)),
    );
    plot(
        "fig6d.svg",
        format!("Bending: M = Kb kappa, mean Kb = {} N mm²", significant(fit.kb * 1e6)),
        "curvature kappa [1/m]",
        "moment M = T d [N mm]",
        &[
            Scatter { name: &kb_f, x: &flex.kappa, y: &m_flex, line: through(&flex.kappa, &m_flex, fit.kb_flex * 1e3) },
            Scatter {
                name: &kb_e,
                x: &extend.kappa,
                y: &m_extend,
                line: through(&extend.kappa, &m_extend, fit.kb_extend * 1e3),
            },
        ],
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(direction: Direction, tension: f64, moment_arm: f64, kappa: f64, eps: f64) -> Point {
        Point { direction, tension, moment_arm, kappa, eps }
    }

    fn usage(r: Result<Identified, LabError>) -> String {
        match r {
            Err(LabError::Input(m)) => m,
            r => panic!("expected a usage error, got {r:?}"),
        }
    }

    #[test]
    fn hand_computed_lines() {
        // x = 0, 1, 2 and y = 1, 3, 2: means 1 and 2, Sxy = (-1)(-1) + 0 + (1)(0) = 1, Sxx = 2,
        // slope 1/2, intercept 2 - 1/2 = 3/2.
        let l = least_squares(&[0.0, 1.0, 2.0], &[1.0, 3.0, 2.0]).unwrap();
        assert_eq!(l, Line { slope: 0.5, intercept: 1.5 });
        assert_eq!(least_squares(&[1.0, 1.0, 1.0], &[1.0, 2.0, 3.0]), None);
        assert_eq!(least_squares(&[1.0], &[1.0]), None);
        assert_eq!(least_squares(&[1e300, -1e300, 0.0], &[1e300, 1e300, 0.0]), None, "overflow is not a line");

        // Flexion: eps 0.01, 0.02, 0.03 with F = 10, 30, 20 (the line above scaled: means
        // 0.02 and 20, Sxy = 0.1, Sxx = 2e-4, slope 500, intercept 20 - 500 x 0.02 = 10);
        // extension: eps 0.01, 0.02, 0.04 with F = 5, 10, 20 (exactly F = 500 eps).
        // Moment arm 1e-3 m; kappa 10, 20, 30 for flexion (M = 0.01, 0.03, 0.02: slope 5e-4
        // N m^2) and 1, 2, 4 for extension (M = 0.005, 0.01, 0.02: slope 5e-3).
        let f = Direction::Flex;
        let e = Direction::Extend;
        let pts = [
            point(f, 10.0, 1e-3, 10.0, 0.01),
            point(f, 30.0, 1e-3, 20.0, 0.02),
            point(f, 20.0, 1e-3, 30.0, 0.03),
            point(e, 5.0, 1e-3, 1.0, 0.01),
            point(e, 10.0, 1e-3, 2.0, 0.02),
            point(e, 20.0, 1e-3, 4.0, 0.04),
        ];
        let id = fit(&pts).unwrap();
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
        assert!(close(id.ka_flex, 500.0) && close(id.ka_extend, 500.0), "{id:?}");
        assert!(close(id.kb_flex, 5e-4) && close(id.kb_extend, 5e-3), "{id:?}");
        assert!(close(id.ka, 500.0) && close(id.kb, 2.75e-3), "{id:?}");
        assert!(close(id.ka_geometric, 500.0) && close(id.kb_geometric, 5e-4f64.sqrt() * 5e-3f64.sqrt()));
        // Flexion line 500 e + 10, extension 500 e + 0: the gap is 10 N at any eps.
        assert!(close(id.hysteresis_n, 10.0), "{id:?}");
        assert_eq!(id.points, 6);
        let l = lines(&pts).unwrap();
        assert!(close(l.axial_flex.intercept, 10.0) && l.axial_extend.intercept.abs() < 1e-12, "{l:?}");
        assert!(close(l.bending_flex.intercept, 0.01) && l.bending_extend.intercept.abs() < 1e-15, "{l:?}");
    }

    #[test]
    fn exact_lines_are_recovered() {
        // Flex F = 2500 eps + 0.3, extend F = 2080 eps - 0.4; flex M = 4.9e-4 kappa + 1e-4,
        // extend M = 4.3e-4 kappa - 2e-4; no noise, offsets far from zero, many points.
        let mut pts = Vec::new();
        for i in 0..200 {
            let s = i as f64 / 199.0;
            for (d, ka, ba, kb, bb) in
                [(Direction::Flex, 2500.0, 0.3, 4.9e-4, 1e-4), (Direction::Extend, 2080.0, -0.4, 4.3e-4, -2e-4)]
            {
                let eps = 0.004 + 0.05 * s;
                let kappa = 5.0 + 55.0 * (1.0 - s) * (1.0 - s);
                let tension = ka * eps + ba;
                let moment_arm = (kb * kappa + bb) / tension;
                pts.push(point(d, tension, moment_arm, kappa, eps));
            }
        }
        let id = fit(&pts).unwrap();
        let rel = |a: f64, b: f64| ((a - b) / b).abs();
        assert!(rel(id.ka_flex, 2500.0) < 1e-12, "{}", id.ka_flex);
        assert!(rel(id.ka_extend, 2080.0) < 1e-12, "{}", id.ka_extend);
        assert!(rel(id.kb_flex, 4.9e-4) < 1e-12, "{}", id.kb_flex);
        assert!(rel(id.kb_extend, 4.3e-4) < 1e-12, "{}", id.kb_extend);
        assert!(rel(id.ka, 2290.0) < 1e-12 && rel(id.kb, 4.6e-4) < 1e-12);
        let e = pts.iter().map(|p| p.eps).sum::<f64>() / pts.len() as f64;
        assert!(rel(id.hysteresis_n, 420.0 * e + 0.7) < 1e-12, "{}", id.hysteresis_n);
        let l = lines(&pts).unwrap();
        assert!((l.axial_flex.intercept - 0.3).abs() < 1e-10 && (l.axial_extend.intercept + 0.4).abs() < 1e-10);
        assert!((l.bending_flex.intercept - 1e-4).abs() < 1e-14 && (l.bending_extend.intercept + 2e-4).abs() < 1e-14);
    }

    #[test]
    fn a_fit_that_cannot_be_made_is_the_users_error() {
        let f = Direction::Flex;
        let e = Direction::Extend;
        let three =
            |d, k: f64| (0..3).map(move |i| point(d, 10.0 + i as f64, 1e-3, k + i as f64, 0.01 * (1 + i) as f64));
        let mut only_flex: Vec<Point> = three(f, 10.0).collect();
        assert!(usage(fit(&only_flex)).contains("no extension points"));
        assert!(usage(fit(&[])).contains("no data points"));
        only_flex.extend(three(e, 10.0).take(2));
        assert!(usage(fit(&only_flex)).contains("only 2 extension points"));
        let mut same_eps: Vec<Point> = three(f, 10.0).chain(three(e, 10.0)).collect();
        for p in &mut same_eps[..3] {
            p.eps = 0.02;
        }
        let m = usage(fit(&same_eps));
        assert!(m.contains("flexion") && m.contains("eps = 0.02") && m.contains("Ka"), "{m}");
        let mut same_kappa: Vec<Point> = three(f, 10.0).chain(three(e, 10.0)).collect();
        for p in &mut same_kappa[3..] {
            p.kappa = 7.0;
        }
        let m = usage(fit(&same_kappa));
        assert!(m.contains("extension") && m.contains("kappa = 7") && m.contains("Kb"), "{m}");
    }

    #[test]
    fn opposite_slopes_have_no_geometric_mean() {
        assert_eq!(geometric(4.0, 9.0), 6.0);
        assert_eq!(geometric(-4.0, -9.0), -6.0);
        assert!(geometric(-4.0, 9.0).is_nan());
    }

    #[test]
    fn csv_round_trips_and_names_rows() {
        let pts = vec![
            point(Direction::Flex, 12.5, 1.2e-3, 33.3, 0.1 + 0.2),
            point(Direction::Extend, 1e-300, 5e-324, 1.0 / 3.0, -0.0),
        ];
        assert_eq!(parse_csv(&csv_text(&pts), "x").unwrap(), pts);
        let text = "\u{feff}eps, kappa ,note,moment_arm,tension,direction\r\n\r\n0.01,20,a,0.001,12,flex\r\n";
        assert_eq!(parse_csv(text, "x").unwrap(), vec![point(Direction::Flex, 12.0, 0.001, 20.0, 0.01)]);
        let err = |t: &str| match parse_csv(t, "f.csv") {
            Err(LabError::Input(m)) => m,
            r => panic!("{r:?}"),
        };
        let h = "direction,tension,moment_arm,kappa,eps\n";
        assert!(err(&format!("{h}flex,1,1,1,1\nflex,x,1,1,1\n")).starts_with("f.csv: row 3, column \"tension\""));
        assert!(err(&format!("{h}flex,1,1,1,NaN\n")).contains("row 2, column \"eps\": \"NaN\" is not a finite number"));
        assert!(err(&format!("{h}flex,1,1,1,1e999\n")).contains("not a finite number"));
        assert!(
            err(&format!("{h}Flex,1,1,1,1\n")).contains("row 2, column \"direction\": \"Flex\" is not flex or extend")
        );
        assert!(err(&format!("{h}flex,1,1,1\n")).contains("row 2: 4 fields where the header has 5 columns"));
        assert!(err("direction,tension,kappa,eps\n").contains("missing column \"moment_arm\""));
        assert!(err("direction,tension,moment_arm,kappa,eps,eps\n").contains("\"eps\" appears twice"));
        assert!(err("\n \n").contains("empty file"));
        let long = "y".repeat(1000);
        let m = err(&format!("{h}flex,{long},1,1,1\n"));
        assert!(m.len() < 200 && m.contains("(1000 characters)"), "{m}");
    }

    /// Data no catheter gives is refused, naming the rows: a negative tension (a tendon only
    /// pulls), a moment arm that is not positive, a slope that makes a stiffness negative
    /// (these rows gave Ka = -2250 N, exit 0).
    #[test]
    fn non_physical_data_is_refused_naming_the_rows() {
        let err = |t: &str| match parse_csv(t, "f.csv") {
            Err(LabError::Input(m)) => m,
            r => panic!("{r:?}"),
        };
        let h = "direction,tension,moment_arm,kappa,eps\n";
        let m = err(&format!("{h}flex,-10,0.001,10,0.004\nflex,20,0.001,20,0.008\nflex,-30,0.001,30,0.012\n"));
        assert_eq!(m, "f.csv: rows 2 and 4: a negative tension (a tendon only pulls: tension >= 0 N)");
        let m = err(&format!("{h}flex,10,0,10,0.004\nflex,-1,-0.001,20,0.008\n"));
        assert!(m.starts_with("f.csv: row 3: a negative tension"), "{m}");
        assert!(m.contains("; rows 2 and 3: a moment_arm that is not positive"), "{m}");
        let many: String = (0..25).map(|i| format!("flex,-1,0.001,{i},0.01\n")).collect();
        let m = err(&format!("{h}{many}"));
        assert!(m.contains("rows 2, 3, 4, 5, 6, 7, 8, 9, 10, 11 and 15 more:"), "{m}");
        assert!(m.lines().count() == 1 && m.len() < 200, "{m}");
        // Zero tension (a slack tendon) is a measurement.
        assert!(parse_csv(&format!("{h}flex,0,0.001,1,0.01\n"), "f.csv").is_ok());

        // Tension falling as eps rises: Ka < 0 for flexion, named with its rows.
        let f = Direction::Flex;
        let e = Direction::Extend;
        let mut pts: Vec<Point> =
            (0..3).map(|i| point(f, 30.0 - 9.0 * i as f64, 1e-3, 10.0 + i as f64, 0.004 * (1 + i) as f64)).collect();
        pts.extend(
            (0..3).map(|i| point(e, 10.0 + 9.0 * i as f64, 1e-3, 10.0 + 9.0 * i as f64, 0.004 * (1 + i) as f64)),
        );
        let m = usage(fit(&pts));
        assert!(m.contains("flexion points (the rows with direction = flex) fit Ka = -2250 N"), "{m}");
        assert!(m.contains("a stiffness is positive"), "{m}");
        // Moments falling with kappa: Kb < 0 for extension.
        for p in &mut pts[..3] {
            p.tension = 10.0 + 9.0 * (p.eps / 0.004 - 1.0);
        }
        for p in &mut pts[3..] {
            p.kappa = 40.0 - p.kappa;
        }
        let m = usage(fit(&pts));
        assert!(m.contains("extension points (the rows with direction = extend) fit Kb = -"), "{m}");
    }

    #[test]
    fn significant_digits_for_legends() {
        assert_eq!(significant(2349.6), "2350");
        assert_eq!(significant(458.04), "458");
        assert_eq!(significant(4.5801), "4.58");
        assert_eq!(significant(0.045816), "0.04582");
        assert_eq!(significant(2500.0), "2500");
        assert_eq!(significant(-2080.2), "-2080");
    }
}
