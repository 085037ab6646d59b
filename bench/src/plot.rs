//! The scaling plot: cost against the number of followers, as a PNG (plotters, text in DejaVu
//! Sans from the `dejavu` crate).

use crate::measure::ScalingRow;
use anyhow::Context;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::Path;

/// The font family name the embedded face is registered under.
const FAMILY: &str = "formation-bench-sans";

fn register_font() -> anyhow::Result<()> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && plotters::style::register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    anyhow::ensure!(ok, "the embedded DejaVu Sans font did not load");
    Ok(())
}

/// One line of a panel.
struct Series<'a> {
    name: &'a str,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

/// Draws the cost of the real system against N into `path` (PNG): left, µs per lockstep tick
/// (real and floor) and the lockstep loop-closure p99; right, the realtime run's CPU % and RSS.
pub fn scaling(path: &Path, rows: &[ScalingRow]) -> anyhow::Result<()> {
    register_font()?;
    anyhow::ensure!(!rows.is_empty(), "no scaling rows to plot");
    // x is log2 N on a linear axis, labelled with N at the powers of two.
    let n = |r: &ScalingRow| (r.followers as f64).log2();
    let left = [
        Series {
            name: "µs per lockstep tick (real)",
            color: RGBColor(31, 119, 180),
            points: rows.iter().map(|r| (n(r), r.lockstep_us_per_tick)).collect(),
        },
        Series {
            name: "µs per lockstep tick (floor)",
            color: RGBColor(127, 127, 127),
            points: rows.iter().map(|r| (n(r), 1e6 / r.floor_ticks_per_s)).collect(),
        },
        Series {
            name: "µs per lockstep tick (uds baseline)",
            color: RGBColor(140, 86, 75),
            points: rows.iter().filter_map(|r| r.uds_ticks_per_s.map(|u| (n(r), 1e6 / u))).collect(),
        },
        Series {
            name: "loop closure p99 µs (lockstep)",
            color: RGBColor(214, 39, 40),
            points: rows.iter().filter_map(|r| r.loop_p99_us.map(|p| (n(r), p))).collect(),
        },
    ];
    let right = [
        Series {
            name: "CPU % of one core (realtime 100 Hz)",
            color: RGBColor(44, 160, 44),
            points: rows.iter().map(|r| (n(r), r.cpu_percent)).collect(),
        },
        Series {
            name: "RSS MB, all processes",
            color: RGBColor(148, 103, 189),
            points: rows.iter().map(|r| (n(r), r.rss_mb_total)).collect(),
        },
        Series {
            name: "realtime deadline misses (0 is drawn at 0.1)",
            color: RGBColor(255, 127, 14),
            points: rows.iter().map(|r| (n(r), r.realtime_misses as f64)).collect(),
        },
    ];
    let root = BitMapBackend::new(path, (1400, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let (a, b) = root.split_horizontally(700);
    panel(&a, "Lockstep cost against followers N", &left, SeriesLabelPosition::LowerRight)?;
    panel(&b, "Realtime cost against followers N", &right, SeriesLabelPosition::MiddleRight)?;
    root.present().with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    s: &[Series],
    legend: SeriesLabelPosition,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let xs = s.iter().flat_map(|s| s.points.iter().map(|p| p.0));
    let x_max = xs.fold(1.0f64, f64::max);
    let ys = s.iter().flat_map(|s| s.points.iter().map(|p| p.1)).filter(|y| y.is_finite());
    let y_max = ys.fold(1.0f64, f64::max) * 1.3;
    let font = |size: f64| FontDesc::new(FontFamily::Name(FAMILY), size, FontStyle::Normal);
    let mut chart = ChartBuilder::on(area)
        .caption(title, font(22.0))
        .margin(14)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(-0.2f64..x_max + 0.2, (0.1f64..y_max).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("followers N (log 2)")
        .y_desc("value (log)")
        .label_style(font(14.0))
        .axis_desc_style(font(16.0))
        .x_labels(2 * (x_max.ceil() as usize + 1))
        .x_label_formatter(&|v| {
            if (v - v.round()).abs() < 1e-6 && *v >= 0.0 { format!("{:.0}", v.round().exp2()) } else { String::new() }
        })
        .y_label_formatter(&|v| format!("{v}"))
        .draw()?;
    for series in s {
        // Zero (no miss) cannot sit on a log axis: drawn at the bottom, 0.1.
        let pts: Vec<(f64, f64)> = series.points.iter().map(|&(x, y)| (x, y.max(0.1))).collect();
        let color = series.color;
        chart
            .draw_series(std::iter::once(PathElement::new(pts.clone(), color.stroke_width(2))))?
            .label(series.name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(legend)
        .label_font(font(14.0))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}
