//! Charts: builders, meshes, tick labels, ranges and the lines drawn on them.

use super::marks::{Dash, dashed_px};
use super::text::{Fig, Text};
use super::{FAINT, FAMILY, GRID, INK, LEGEND_W, MARGIN, RIGHT, X_AREA, Y_AREA};
use plotters::coord::Shift;
use plotters::coord::ranged1d::BoldPoints;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use std::ops::Range;

// ---------------------------------------------------------------------------------------------
// Ranges and ticks

/// A linear range from 0 to a little above `max` (at least `floor`).
pub(super) fn zero_to(max: f64, floor: f64) -> Range<f64> {
    let top = if max.is_finite() { max.max(floor) } else { floor };
    0.0..top * 1.08
}

/// A log range of whole decades covering `lo..hi` (`lo` no smaller than `floor`), with a
/// decade of room below `lo` so values at the floor are not on the axis.
pub(super) fn decades(lo: f64, hi: f64, floor: f64) -> Range<f64> {
    let hi = if hi.is_finite() && hi > 0.0 { hi } else { 1.0 };
    let lo = if lo.is_finite() && lo > 0.0 { lo.max(floor) } else { floor }.min(hi / 10.0);
    10f64.powf((lo.log10() + 1e-9).floor() - 1.0)..10f64.powf((hi.log10() - 1e-9).ceil())
}

/// The smallest "nice" interval (1, 2 or 5 × 10^k) of at least `x`.
pub(super) fn nice_step(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * p).find(|s| *s >= x * (1.0 - 1e-9)).unwrap_or(10.0 * p)
}

/// A tick value with no trailing zeros.
pub(super) fn fmt_tick(v: f64) -> String {
    let s = format!("{v:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_string() } else { s.to_string() }
}

/// A log-axis tick: decades only ("1e-6", "0.01", "1", "10"), others unlabelled.
fn fmt_decade(v: f64) -> String {
    let e = v.log10().round() as i32;
    if (v - 10f64.powi(e)).abs() > 1e-6 * v.abs() {
        return String::new();
    }
    match e {
        -2..=0 => fmt_tick(10f64.powi(e)),
        1..=3 => format!("{}", 10i64.pow(e as u32)),
        _ => format!("1e{e}"),
    }
}

// ---------------------------------------------------------------------------------------------
// Charts

pub(super) type Chart<'a, DB, Y> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>;

/// Axis descriptions and tick counts of a chart.
pub(super) struct Axes<'s> {
    pub(super) x_desc: Option<&'s str>,
    pub(super) y_desc: &'s str,
    pub(super) x_ticks: usize,
    pub(super) y_ticks: usize,
    /// Room above the plotting area (px) for labels.
    pub(super) top: u32,
}

impl<'s> Axes<'s> {
    pub(super) fn new(y_desc: &'s str, x_desc: Option<&'s str>, y_ticks: usize) -> Self {
        Self { x_desc, y_desc, x_ticks: 12, y_ticks, top: 0 }
    }
}

pub(super) fn chart_builder<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, top: u32) -> ChartBuilder<'_, '_, DB> {
    let mut b = ChartBuilder::on(area);
    b.margin(MARGIN).margin_top(MARGIN + top).margin_right(RIGHT).x_label_area_size(X_AREA).y_label_area_size(Y_AREA);
    b
}

/// The grid, axes and tick marks, with plotters' own labels invisible: [`tick_labels`] draws them.
macro_rules! mesh {
    ($chart:expr, $axes:expr) => {
        $chart
            .configure_mesh()
            .bold_line_style(GRID)
            .light_line_style(FAINT)
            .max_light_lines(4)
            .axis_style(INK)
            .label_style(TextStyle::from((FAMILY, 14.0).into_font()).color(&TRANSPARENT))
            .x_labels($axes.x_ticks)
            .y_labels($axes.y_ticks)
            .draw()
    };
}
pub(super) use mesh;

/// Tick labels and axis descriptions of `chart`, built on `panel`.
pub(super) fn tick_labels<DB, Y>(
    fig: &Fig<'_, DB>,
    panel: &DrawingArea<DB, Shift>,
    chart: &Chart<'_, DB, Y>,
    axes: &Axes<'_>,
    fmt_y: &dyn Fn(f64) -> String,
) -> anyhow::Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64>,
{
    let (bx, by) = panel.get_base_pixel();
    let (xs, ys) = chart.plotting_area().get_pixel_range();
    let (x0, y0) = (chart.x_range().start, chart.y_range().start);
    let style = Text::new(15.0);
    for x in chart.as_coord_spec().x_spec().key_points(BoldPoints(axes.x_ticks)) {
        let px = chart.backend_coord(&(x, y0)).0 - bx;
        fig.text(panel, &fmt_tick(x), (px, ys.end - by + 8), style.at(HPos::Center, VPos::Top))?;
    }
    let mut widest: f32 = 0.0;
    for y in chart.as_coord_spec().y_spec().key_points(BoldPoints(axes.y_ticks)) {
        let s = fmt_y(y);
        if !s.is_empty() {
            let py = chart.backend_coord(&(x0, y)).1 - by;
            fig.text(panel, &s, (xs.start - bx - 8, py), style.at(HPos::Right, VPos::Center))?;
            widest = widest.max(fig.measure(&s, &style).0);
        }
    }
    let desc = Text::new(16.0);
    if let Some(d) = axes.x_desc {
        fig.text(panel, d, ((xs.start + xs.end) / 2 - bx, ys.end - by + 30), desc.at(HPos::Center, VPos::Top))?;
    }
    let x_desc = (xs.start - bx - 16 - widest.ceil() as i32 - fig.measure("Ag", &desc).1.ceil() as i32).max(2);
    fig.text(panel, axes.y_desc, (x_desc, (ys.start + ys.end) / 2 - by), desc.at(HPos::Center, VPos::Top).up())?;
    Ok(())
}

/// A linear chart over time on `panel`, axes drawn.
pub(super) fn time_chart<'a, DB: DrawingBackend>(
    fig: &Fig<'_, DB>,
    panel: &'a DrawingArea<DB, Shift>,
    t: Range<f64>,
    y: Range<f64>,
    axes: &Axes<'_>,
) -> anyhow::Result<Chart<'a, DB, RangedCoordf64>>
where
    DB::ErrorType: 'static,
{
    let mut chart = chart_builder(panel, axes.top).build_cartesian_2d(t, y)?;
    mesh!(chart, axes)?;
    tick_labels(fig, panel, &chart, axes, &fmt_tick)?;
    Ok(chart)
}

/// A log-y chart over time on `panel`, axes drawn.
pub(super) fn log_chart<'a, DB: DrawingBackend>(
    fig: &Fig<'_, DB>,
    panel: &'a DrawingArea<DB, Shift>,
    t: Range<f64>,
    y: Range<f64>,
    axes: &Axes<'_>,
) -> anyhow::Result<Chart<'a, DB, LogCoord<f64>>>
where
    DB::ErrorType: 'static,
{
    let mut chart = chart_builder(panel, axes.top).build_cartesian_2d(t, y.log_scale())?;
    mesh!(chart, axes)?;
    tick_labels(fig, panel, &chart, axes, &fmt_decade)?;
    Ok(chart)
}

/// `chart`'s plotting area in pixels of its own, and the offset from backend pixels to those.
pub(super) fn pixels<DB: DrawingBackend, Y: Ranged<ValueType = f64>>(
    chart: &Chart<'_, DB, Y>,
) -> (DrawingArea<DB, Shift>, (i32, i32)) {
    let area = chart.plotting_area().strip_coord_spec();
    let base = area.get_base_pixel();
    (area, base)
}

/// Draws `lines` (data coordinates) on `chart`.
pub(super) fn plot_lines<DB, Y>(
    chart: &Chart<'_, DB, Y>,
    lines: &[Vec<(f64, f64)>],
    c: RGBColor,
    w: u32,
    d: Dash,
) -> anyhow::Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64>,
{
    let (area, (bx, by)) = pixels(chart);
    for line in lines {
        // Consecutive points on the same pixel add nothing: drop them (dense data draws fast).
        let mut px: Vec<(i32, i32)> = Vec::with_capacity(line.len());
        for p in line {
            let (x, y) = chart.backend_coord(p);
            let q = (x - bx, y - by);
            if px.last() != Some(&q) {
                px.push(q);
            }
        }
        if px.len() == 1 {
            px.push(px[0]);
        }
        dashed_px(&area, &px, c, w, d)?;
    }
    Ok(())
}

/// A horizontal reference line across `chart`.
pub(super) fn hline<DB, Y>(chart: &Chart<'_, DB, Y>, y: f64, c: RGBColor, d: Dash) -> anyhow::Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64>,
{
    let t = chart.x_range();
    plot_lines(chart, &[vec![(t.start, y), (t.end, y)]], c, 1, d)
}

/// The chart column and the legend column of a figure body.
pub(super) fn columns<DB: DrawingBackend>(
    body: &DrawingArea<DB, Shift>,
) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
    let w = body.dim_in_pixel().0;
    body.split_horizontally(w.saturating_sub(LEGEND_W))
}

/// Two panels, one above the other.
pub(super) fn two_panels<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
    let h = area.dim_in_pixel().1;
    area.split_vertically(h / 2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps_are_1_2_5() {
        assert_eq!(nice_step(0.7), 1.0);
        assert_eq!(nice_step(5.0), 5.0);
        assert_eq!(nice_step(5.1), 10.0);
        assert_eq!(nice_step(0.013), 0.02);
    }

    #[test]
    fn decades_cover_the_data() {
        assert_eq!(decades(0.003, 0.9, 1e-9), 1e-4..1.0);
        assert_eq!(decades(0.0, 0.0, 1e-9), 1e-10..1.0);
        assert_eq!(decades(1e-12, 1.0, 1e-12), 1e-13..1.0);
        assert_eq!(fmt_decade(1e-3), "1e-3");
        assert_eq!(fmt_decade(0.01), "0.01");
        assert_eq!(fmt_decade(3e-3), "");
    }
}
