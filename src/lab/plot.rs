//! SVG line plots in the style of the paper's Fig. 12 (tendon tensions over curvature).
//!
//! Pure output: [`line_plot_svg`] takes plain slices and writes one SVG file with plotters'
//! SVG backend. Text is emitted as SVG `<text>` elements (plotters' built-in font
//! estimator, no `ttf` feature and no font files), so the viewer renders it with its own
//! sans-serif font. Each series gets its own colour and marker (dots, circles, crosses,
//! squares, triangles, cycling), the legend goes into the emptiest corner (or above the data when none is free), the y range
//! always holds 0 and every value with a margin, and a line marks y = 0 when any value is
//! negative (the fictitious pushing tendons of the minimum-norm solution, Fig. 12(a)).
//!
//! [`scatter_fit_svg`] draws the scatter plots of Fig. 6(c) and 6(d) in the same style:
//! groups of points (diamonds, then crosses) each with its fitted line.

use std::ops::Range;
use std::path::Path;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::element::{Drawable, PointCollection};
use plotters::prelude::*;

/// A position in backend pixels (x right, y down) [px].
type BackendCoord = (i32, i32);

/// Width and height of the image [px].
const SIZE: (u32, u32) = (800, 500);
/// Most markers drawn per series, so lines stay readable with many samples.
const MAX_MARKERS: usize = 21;
/// Font family of every text element.
const FONT: &str = "sans-serif";

/// One line on a plot.
pub struct Series<'a> {
    /// Legend text.
    pub name: &'a str,
    /// Values, one per entry of the shared x axis.
    pub y: &'a [f64],
}

/// Why a plot was not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The data cannot be plotted (empty, mismatched lengths or non-finite values).
    #[error("cannot plot: {0}")]
    Input(&'static str),
    /// plotters or the file system failed while drawing or writing the SVG.
    #[error("writing the plot failed: {0}")]
    Draw(String),
}

/// Marker shapes, assigned to series in this order like the paper's figures.
#[derive(Clone, Copy)]
enum Marker {
    Dot,
    Circle,
    Cross,
    Square,
    Triangle,
}

const MARKERS: [Marker; 5] = [Marker::Dot, Marker::Circle, Marker::Cross, Marker::Square, Marker::Triangle];

/// Line colours: dark, well separated hues, readable on white.
const COLORS: [RGBColor; 8] = [
    RGBColor(0, 90, 181),   // blue
    RGBColor(200, 30, 30),  // red
    RGBColor(0, 130, 60),   // green
    RGBColor(120, 60, 160), // purple
    RGBColor(230, 120, 0),  // orange
    RGBColor(0, 150, 160),  // teal
    RGBColor(150, 90, 40),  // brown
    RGBColor(60, 60, 60),   // grey
];

/// Result of drawing into a plotters area; converted to [`PlotError`] in one place.
type DrawResult<E> = Result<(), DrawingAreaErrorKind<E>>;

/// Write an SVG line plot of several series over a shared x axis.
pub fn line_plot_svg(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: &[f64],
    series: &[Series<'_>],
) -> Result<(), PlotError> {
    if x.len() < 2 || series.is_empty() {
        return Err(PlotError::Input("need at least two x values and one series"));
    }
    if series.iter().any(|s| s.y.len() != x.len()) {
        return Err(PlotError::Input("every series needs one y per x"));
    }
    let all_finite = x.iter().chain(series.iter().flat_map(|s| s.y)).all(|v| v.is_finite());
    if !all_finite {
        return Err(PlotError::Input("values must be finite"));
    }
    let root = SVGBackend::new(path, SIZE).into_drawing_area();
    draw(&root, title, x_label, y_label, x, series)
        .and_then(|()| root.present())
        .map_err(|e| PlotError::Draw(e.to_string()))
}

fn draw<'r, DB: DrawingBackend + 'r>(
    root: &'r DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    x: &[f64],
    series: &[Series<'_>],
) -> DrawResult<DB::ErrorType> {
    root.fill(&WHITE)?;

    let (x0, x1) = bounds(x.iter().copied());
    let x_pad = 0.02 * (x1 - x0).max(f64::MIN_POSITIVE);
    let (y_lo, y_hi) = bounds(series.iter().flat_map(|s| s.y.iter().copied()).chain([0.0]));
    let y_pad = 0.08 * if y_hi > y_lo { y_hi - y_lo } else { 1.0 };
    let (x_range, y_range) = (x0 - x_pad..x1 + x_pad, y_lo - y_pad..y_hi + y_pad);
    let (corner, y_top) = place_legend(x, series, &x_range, &y_range);
    let y_range = y_range.start..y_top;
    let mut chart = frame(root, title, (x_label, y_label), (x_range, y_range), (x1 - x0, y_hi - y_lo), y_lo < 0.0)?;

    let step = x.len().div_ceil(MAX_MARKERS).max(1);
    for (k, s) in series.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let stroke = color.stroke_width(2);
        let line = (x, s, color, step);
        // One arm per marker: plotters draws only concrete element types here.
        match MARKERS[k % MARKERS.len()] {
            Marker::Dot => one_series(&mut chart, line, move |c| Circle::new(c, 4, color.filled()))?,
            Marker::Circle => one_series(&mut chart, line, move |c| Circle::new(c, 5, stroke))?,
            Marker::Cross => one_series(&mut chart, line, move |c| Cross::new(c, 5, stroke))?,
            // A closed path, since plotters' SVG <rect> ignores the stroke width.
            Marker::Square => one_series(&mut chart, line, move |(cx, cy)| {
                let (l, r, t, b) = (cx - 4, cx + 4, cy - 4, cy + 4);
                PathElement::new(vec![(l, t), (r, t), (r, b), (l, b), (l, t)], stroke)
            })?,
            Marker::Triangle => one_series(&mut chart, line, move |c| TriangleMarker::new(c, 6, stroke))?,
        }
    }

    legend(&mut chart, corner)
}

/// The chart type every series is drawn on.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws series `s` over `x` as a line in `color` with a marker from `marker` (a pixel
/// offset -> element) on every `step`-th sample, and registers its legend entry.
fn one_series<'a, DB, E, M>(
    chart: &mut Chart<'a, DB>,
    (x, s, color, step): (&[f64], &Series<'_>, RGBColor, usize),
    marker: M,
) -> DrawResult<DB::ErrorType>
where
    DB: DrawingBackend + 'a,
    E: Drawable<DB> + 'a,
    for<'b> &'b E: PointCollection<'b, BackendCoord>,
    M: Fn(BackendCoord) -> E + Copy + 'a,
{
    let points = || x.iter().copied().zip(s.y.iter().copied());
    chart.draw_series(LineSeries::new(points(), color.stroke_width(2)))?.label(s.name).legend(move |(lx, ly)| {
        // Explicit `Add` type: inference would otherwise pick `E` from the where clause.
        let stub = PathElement::new(vec![(-14, 0), (14, 0)], color.stroke_width(2));
        std::ops::Add::<PathElement<BackendCoord>>::add(EmptyElement::at((lx + 14, ly)), stub) + marker((0, 0))
    });
    // Markers on every `step`-th sample, always including the last one.
    let marked = points()
        .enumerate()
        .filter(|(i, _)| i % step == 0 || *i + 1 == x.len())
        .map(|(_, p)| EmptyElement::at(p) + marker((0, 0)));
    chart.draw_series(marked)?;
    Ok(())
}

/// The legend box both plots draw, in `corner`.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut Chart<'a, DB>,
    corner: SeriesLabelPosition,
) -> DrawResult<DB::ErrorType> {
    chart
        .configure_series_labels()
        .position(corner)
        .margin(12)
        .legend_area_size(36)
        .label_font((FONT, 18))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(150, 150, 150))
        .draw()
}

/// The chart both plots draw on: caption, axes with their labels and ticks (spaced for
/// `spans`, the data's x and y extents), a light grid, and the zero line when `zero_line`.
fn frame<'a, 'r, DB: DrawingBackend + 'r>(
    root: &'a DrawingArea<DB, Shift>,
    title: &str,
    (x_label, y_label): (&str, &str),
    (x_range, y_range): (Range<f64>, Range<f64>),
    (x_span, y_span): (f64, f64),
    zero_line: bool,
) -> Result<Chart<'a, DB>, DrawingAreaErrorKind<DB::ErrorType>> {
    let mut chart = ChartBuilder::on(root)
        .caption(title, (FONT, 28))
        .margin(16)
        .x_label_area_size(52)
        .y_label_area_size(70)
        .build_cartesian_2d(x_range.clone(), y_range)?;

    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .axis_desc_style((FONT, 22))
        .label_style((FONT, 18))
        .light_line_style(TRANSPARENT)
        .bold_line_style(RGBColor(225, 225, 225))
        .axis_style(BLACK.stroke_width(1))
        .x_labels(11)
        .y_labels(9)
        .x_label_formatter(&|v| tick(*v, x_span))
        .y_label_formatter(&|v| tick(*v, y_span))
        .draw()?;

    if zero_line {
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(x_range.start, 0.0), (x_range.end, 0.0)],
            BLACK.stroke_width(1),
        )))?;
    }
    Ok(chart)
}

/// A tick label for `v` on an axis spanning `span`: as many decimals as ticks about a
/// tenth of the span apart need, without trailing zeros (`20`, `2.5`, `0.004`).
fn tick(v: f64, span: f64) -> String {
    let step = if span > 0.0 { span / 10.0 } else { v.abs().max(1.0) };
    let decimals = (1.0 - step.log10().floor()).clamp(0.0, 12.0) as usize;
    let mut text = format!("{v:.decimals$}");
    if text.contains('.') {
        text.truncate(text.trim_end_matches('0').trim_end_matches('.').len());
    }
    if text == "-0" { "0".to_owned() } else { text }
}

/// Smallest and largest of `values` (all finite, at least one).
fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
}

/// Where the legend goes: the corner covering the fewest data points (ties to the upper
/// left) and the top of the y range, raised to make room above the data when every corner
/// is taken.
fn place_legend(x: &[f64], series: &[Series<'_>], xr: &Range<f64>, yr: &Range<f64>) -> (SeriesLabelPosition, f64) {
    let chars = series.iter().map(|s| s.name.chars().count()).max().unwrap_or(0);
    let points = || series.iter().flat_map(|s| x.iter().copied().zip(s.y.iter().copied()));
    place_legend_over(points, series.len(), chars, xr, yr)
}

/// [`place_legend`] for any data: `points` yields every point the legend should avoid,
/// `entries` legend entries of at most `chars` characters.
fn place_legend_over<I: Iterator<Item = (f64, f64)>>(
    points: impl Fn() -> I,
    entries: usize,
    chars: usize,
    xr: &Range<f64>,
    yr: &Range<f64>,
) -> (SeriesLabelPosition, f64) {
    // The legend box as a fraction of the plotting area (about 700 x 375 px): a 60 px
    // sample line plus about 9 px per character, 23 px per entry plus padding.
    let w = ((60.0 + 9.0 * chars as f64) / 700.0).min(0.9);
    let h = ((16.0 + 23.0 * entries as f64) / 375.0).min(0.6);
    let count = |right: bool, upper: bool| {
        points()
            .filter(|&(px, py)| {
                let fx = (px - xr.start) / (xr.end - xr.start);
                let fy = (py - yr.start) / (yr.end - yr.start);
                let in_x = if right { fx >= 1.0 - w } else { fx <= w };
                let in_y = if upper { fy >= 1.0 - h } else { fy <= h };
                in_x && in_y
            })
            .count()
    };
    let candidates = [
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let (pos, covered) = candidates
        .into_iter()
        .map(|(pos, right, upper)| (pos, count(right, upper)))
        .min_by_key(|&(_, n)| n)
        .unwrap_or((SeriesLabelPosition::UpperLeft, 0));
    if covered == 0 {
        (pos, yr.end)
    } else {
        // Stretch the range so all data sits below the legend's band.
        let top = yr.start + (yr.end - yr.start) / (1.0 - h);
        (SeriesLabelPosition::UpperLeft, top)
    }
}

// ---------------------------------------------------------------------------------------
// Scatter plots with fitted lines, in the style of the paper's Fig. 6(c) and 6(d).

/// One group of data points and its fitted line, for [`scatter_fit_svg`].
pub struct Scatter<'a> {
    /// Legend text, e.g. `flexion: Ka = 2350 N`.
    pub name: &'a str,
    /// The points' x values.
    pub x: &'a [f64],
    /// The points' y values, one per x.
    pub y: &'a [f64],
    /// The fitted line as (slope, intercept): y = slope x + intercept.
    pub line: (f64, f64),
}

/// Most points drawn per group of [`scatter_fit_svg`]: more are thinned to an even stride
/// through them, so a million points still make a small SVG (the lines are given, not fitted here).
pub const MAX_SCATTER_POINTS: usize = 5000;

/// The points of `g` that are drawn: every one up to [`MAX_SCATTER_POINTS`], else an even stride.
fn drawn(g: &Scatter<'_>) -> impl Iterator<Item = (f64, f64)> + Clone {
    let step = g.x.len().div_ceil(MAX_SCATTER_POINTS).max(1);
    g.x.iter().copied().zip(g.y.iter().copied()).step_by(step)
}

/// Write an SVG scatter plot of groups of points, each with its fitted line drawn across
/// the plot, like the paper's Fig. 6: the first group as diamonds, the second as crosses
/// (then alternating), each group in its own colour, one legend entry per group (its
/// marker on its line). Both axes hold 0, so the lines' intercepts show; the legend goes
/// into the corner with the fewest points and line samples, or above them. Text is SVG
/// `<text>` as in [`line_plot_svg`].
pub fn scatter_fit_svg(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    groups: &[Scatter<'_>],
) -> Result<(), PlotError> {
    if groups.is_empty() || groups.iter().any(|g| g.x.is_empty()) {
        return Err(PlotError::Input("need at least one group, each with at least one point"));
    }
    if groups.iter().any(|g| g.x.len() != g.y.len()) {
        return Err(PlotError::Input("every group needs one y per x"));
    }
    let (x0, x1) = bounds(groups.iter().flat_map(|g| g.x.iter().copied()).chain([0.0]));
    let ends = groups.iter().flat_map(|g| [g.line.0 * x0 + g.line.1, g.line.0 * x1 + g.line.1]);
    let values = groups.iter().flat_map(|g| g.x.iter().chain(g.y).copied()).chain(ends);
    if !(x0.is_finite() && x1.is_finite() && values.into_iter().all(f64::is_finite)) {
        return Err(PlotError::Input("values and lines must be finite"));
    }
    let root = SVGBackend::new(path, SIZE).into_drawing_area();
    draw_scatter(&root, title, x_label, y_label, (x0, x1), groups)
        .and_then(|()| root.present())
        .map_err(|e| PlotError::Draw(e.to_string()))
}

fn draw_scatter<'r, DB: DrawingBackend + 'r>(
    root: &'r DrawingArea<DB, Shift>,
    title: &str,
    x_label: &str,
    y_label: &str,
    (x0, x1): (f64, f64),
    groups: &[Scatter<'_>],
) -> DrawResult<DB::ErrorType> {
    root.fill(&WHITE)?;

    let at = |g: &Scatter<'_>, x: f64| g.line.0 * x + g.line.1;
    let (y_lo, y_hi) =
        bounds(groups.iter().flat_map(|g| g.y.iter().copied().chain([at(g, x0), at(g, x1)])).chain([0.0]));
    let x_pad = 0.02 * if x1 > x0 { x1 - x0 } else { 1.0 };
    let y_pad = 0.08 * if y_hi > y_lo { y_hi - y_lo } else { 1.0 };
    let (x_range, y_range) = (x0 - x_pad..x1 + x_pad, y_lo - y_pad..y_hi + y_pad);
    // The legend avoids the drawn points and 21 samples along each line.
    let avoid = || {
        groups.iter().flat_map(move |g| {
            let samples = (0..=20).map(move |i| {
                let x = x0 + (x1 - x0) * i as f64 / 20.0;
                (x, g.line.0 * x + g.line.1)
            });
            drawn(g).chain(samples)
        })
    };
    let chars = groups.iter().map(|g| g.name.chars().count()).max().unwrap_or(0);
    let (corner, y_top) = place_legend_over(avoid, groups.len(), chars, &x_range, &y_range);
    let y_range = y_range.start..y_top;
    let mut chart = frame(root, title, (x_label, y_label), (x_range, y_range), (x1 - x0, y_hi - y_lo), y_lo < 0.0)?;

    for (k, g) in groups.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let stroke = color.stroke_width(2);
        if k % 2 == 0 {
            // A hollow diamond: a closed path, as line_plot_svg's squares.
            scatter_group(&mut chart, g, (x0, x1), color, move |(cx, cy)| {
                PathElement::new(vec![(cx, cy - 6), (cx + 6, cy), (cx, cy + 6), (cx - 6, cy), (cx, cy - 6)], stroke)
            })?;
        } else {
            scatter_group(&mut chart, g, (x0, x1), color, move |c| Cross::new(c, 5, stroke))?;
        }
    }

    legend(&mut chart, corner)
}

/// Draws group `g`: its line from `x0` to `x1` in `color`, its points with `marker` (a
/// pixel offset -> element), and its legend entry (the marker on a line stub).
fn scatter_group<'a, DB, E, M>(
    chart: &mut Chart<'a, DB>,
    g: &Scatter<'_>,
    (x0, x1): (f64, f64),
    color: RGBColor,
    marker: M,
) -> DrawResult<DB::ErrorType>
where
    DB: DrawingBackend + 'a,
    E: Drawable<DB> + 'a,
    for<'b> &'b E: PointCollection<'b, BackendCoord>,
    M: Fn(BackendCoord) -> E + Copy + 'a,
{
    let (slope, intercept) = g.line;
    let ends = vec![(x0, slope * x0 + intercept), (x1, slope * x1 + intercept)];
    chart.draw_series(std::iter::once(PathElement::new(ends, color.stroke_width(2))))?.label(g.name).legend(
        move |(lx, ly)| {
            // Explicit `Add` type: inference would otherwise pick `E` from the where clause.
            let stub = PathElement::new(vec![(-14, 0), (14, 0)], color.stroke_width(2));
            std::ops::Add::<PathElement<BackendCoord>>::add(EmptyElement::at((lx + 14, ly)), stub) + marker((0, 0))
        },
    );
    chart.draw_series(drawn(g).map(|p| EmptyElement::at(p) + marker((0, 0))))?;
    Ok(())
}
