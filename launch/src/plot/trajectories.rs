//! (a) Trajectories (Figs. 4, 6, 8).

use super::axes::{Axes, chart_builder, columns, fmt_tick, mesh, nice_step, pixels, plot_lines, tick_labels};
use super::data::{RunData, points};
use super::marks::{Dash, Entry, Swatch, close, cross, entry, heading, legend, note, triangle_px};
use super::text::{Fig, Text};
use super::{
    CLEARANCE, FAINT, FAMILY, FORMATION, GRID, INK, LEGEND_W, MARGIN, OBSTACLE, PALETTE, RIGHT, TITLE_H,
    TRAJECTORIES_LONG_SIDE, TRAJECTORIES_MIN_SIDE, X_AREA, Y_AREA, robot_color,
};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};
use std::ops::Range;

/// Data extent of the trajectory figure: every true position and each obstacle's clearance
/// circle, padded.
fn extent(run: &RunData) -> (Range<f64>, Range<f64>) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    let mut add = |x: f64, y: f64| {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    };
    for r in &run.robots {
        for (x, y) in r.x.iter().zip(&r.y) {
            add(*x, *y);
        }
    }
    let rad = run.d_r + run.d_s;
    for o in &run.obstacles {
        add(o[0] - rad, o[1] - rad);
        add(o[0] + rad, o[1] + rad);
    }
    if !x0.is_finite() {
        return (-1.0..1.0, -1.0..1.0);
    }
    let pad = 0.05 * (x1 - x0).max(y1 - y0).max(1.0);
    (x0 - pad..x1 + pad, y0 - pad..y1 + pad)
}

/// The trajectory figure: `TRAJECTORIES_LONG_SIDE` on its long side, shaped to the data so
/// that the equal axis scale leaves little empty space.
pub(super) fn trajectories_size(run: &RunData) -> (u32, u32) {
    let (xr, yr) = extent(run);
    let aspect = (yr.end - yr.start) / (xr.end - xr.start); // data height / width
    let long = TRAJECTORIES_LONG_SIDE;
    let extra_w = LEGEND_W + Y_AREA + MARGIN + RIGHT;
    let extra_h = TITLE_H + X_AREA + 2 * MARGIN;
    let clamp = |v: f64| (v.round() as u32).clamp(TRAJECTORIES_MIN_SIDE, long);
    let h_landscape = aspect * f64::from(long - extra_w) + f64::from(extra_h);
    if h_landscape <= f64::from(long) {
        (long, clamp(h_landscape))
    } else {
        (clamp(f64::from(long - extra_h) / aspect + f64::from(extra_w)), long)
    }
}

pub(super) fn trajectories<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = fig.titled(run, "trajectories in the x-y plane")?;
    let (panel, legend_area) = columns(&body);
    // Equal axis scale: measure the plotting area, then widen the narrower data range to fill it.
    let (xr, yr) = extent(run);
    let (pw, ph) = chart_builder(&panel, 0).build_cartesian_2d(0.0..1.0, 0.0..1.0)?.plotting_area().dim_in_pixel();
    let (pw, ph) = (f64::from(pw.max(1)), f64::from(ph.max(1)));
    let m_per_px = ((xr.end - xr.start) / pw).max((yr.end - yr.start) / ph);
    let (cx, cy) = ((xr.start + xr.end) / 2.0, (yr.start + yr.end) / 2.0);
    let (hw, hh) = (m_per_px * pw / 2.0, m_per_px * ph / 2.0);
    let mut chart = chart_builder(&panel, 0).build_cartesian_2d(cx - hw..cx + hw, cy - hh..cy + hh)?;
    // The same tick spacing on both axes: about one tick per 90 px.
    let step = nice_step(m_per_px * 90.0);
    let axes = Axes {
        x_desc: Some("x (m)"),
        y_desc: "y (m)",
        x_ticks: (2.0 * hw / step).floor() as usize + 1,
        y_ticks: (2.0 * hh / step).floor() as usize + 1,
        top: 0,
    };
    mesh!(chart, axes)?;
    tick_labels(fig, &panel, &chart, &axes, &fmt_tick)?;

    let leader = &run.robots[0];
    let t = run.t_range();
    let every = nice_step((t.end - t.start) / 6.0);
    let instants: Vec<f64> =
        (0..).map(|k| t.start + f64::from(k) * every).take_while(|s| *s <= t.end + 1e-9).take(1000).collect();

    // Obstacles: the d_s disc, and the d_r + d_s ring robot centres must stay outside.
    let circle = |o: [f64; 2], r: f64| -> Vec<(f64, f64)> {
        (0..=120)
            .map(|k| {
                let a = f64::from(k) / 120.0 * std::f64::consts::TAU;
                (o[0] + r * a.cos(), o[1] + r * a.sin())
            })
            .collect()
    };
    for o in &run.obstacles {
        chart.draw_series(std::iter::once(Polygon::new(circle(*o, run.d_s), OBSTACLE.mix(0.12).filled())))?;
        plot_lines(&chart, &[circle(*o, run.d_s)], OBSTACLE, 1, Dash::Solid)?;
        plot_lines(&chart, &[circle(*o, run.d_r + run.d_s)], CLEARANCE, 1, Dash::Dashed)?;
    }

    // The formation polygon (leader, f1, f2, …, leader) at each instant.
    for &s in &instants {
        let mut poly: Vec<(f64, f64)> = run
            .robots
            .iter()
            .map(|r| {
                let k = r.index_at(s);
                (r.x[k], r.y[k])
            })
            .collect();
        if poly.len() > 2 {
            poly.push(poly[0]);
        }
        plot_lines(&chart, &[poly], FORMATION, 1, Dash::Dashed)?;
    }

    // The paths, the leader's last so it is on top.
    for (i, r) in run.robots.iter().enumerate().rev() {
        plot_lines(&chart, &points(r.t.len(), |k| (r.x[k], r.y[k])), robot_color(i), 2, Dash::Solid)?;
    }

    let (area, (bx, by)) = pixels(&chart);
    let to_px = |x: f64, y: f64| {
        let (px, py) = chart.backend_coord(&(x, y));
        (px - bx, py - by)
    };
    // Obstacle centres, named as in summary.json, the name outside the clearance ring.
    // Below right of the ring, or, with another obstacle near, on the side away from it.
    let ring = ((run.d_r + run.d_s) / m_per_px).round() as i32 + 4;
    let centres: Vec<(i32, i32)> = run.obstacles.iter().map(|o| to_px(o[0], o[1])).collect();
    for (j, &(x, y)) in centres.iter().enumerate() {
        cross(&area, (x, y), 5, OBSTACLE)?;
        let near = centres
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != j)
            .map(|(_, &(u, v))| (u - x, v - y))
            .filter(|(dx, dy)| dx.abs().max(dy.abs()) < 2 * ring + 120)
            .min_by_key(|(dx, dy)| dx * dx + dy * dy);
        let style = Text::new(14.0).color(OBSTACLE);
        let diag = (f64::from(ring) * 0.72) as i32;
        let (at, style) = match near {
            Some((dx, dy)) if dx.abs() >= dy.abs() && dx > 0 => ((x - ring, y), style.at(HPos::Right, VPos::Center)),
            Some((dx, dy)) if dx.abs() >= dy.abs() => ((x + ring, y), style.at(HPos::Left, VPos::Center)),
            Some((_, dy)) if dy > 0 => ((x, y - ring), style.at(HPos::Center, VPos::Bottom)),
            Some(_) => ((x, y + ring), style.at(HPos::Center, VPos::Top)),
            None => ((x + diag, y + diag), style),
        };
        fig.label(&area, &format!("obstacle {j}"), at, style)?;
    }
    // Poses, and the time beside the leader.
    for &s in &instants {
        for (i, r) in run.robots.iter().enumerate() {
            let k = r.index_at(s);
            let pts = triangle_px(to_px(r.x[k], r.y[k]), r.theta[k], 17.0);
            area.draw(&Polygon::new(pts.clone(), robot_color(i).filled()))?;
            area.draw(&PathElement::new(close(pts), WHITE.stroke_width(1)))?;
        }
        let k = leader.index_at(s);
        let (x, y) = to_px(leader.x[k], leader.y[k]);
        fig.label(&area, &format!("{} s", fmt_tick(s)), (x + 10, y - 9), Text::new(14.0).at(HPos::Left, VPos::Bottom))?;
    }

    let mut entries: Vec<Entry> = vec![heading("robots (true paths)")];
    entries.extend(
        run.robots.iter().enumerate().map(|(i, r)| entry(Swatch::Line(robot_color(i), 2, Dash::Solid), r.name.clone())),
    );
    entries.push(heading(format!("every {} s", fmt_tick(every))));
    entries.push(entry(Swatch::Triangle(PALETTE[0]), "pose, pointing along θ"));
    entries.push(entry(Swatch::Line(FORMATION, 1, Dash::Dashed), "formation polygon"));
    entries.push(note("the time is written beside the leader"));
    if !run.obstacles.is_empty() {
        entries.push(heading("obstacles"));
        entries.push(entry(Swatch::Cross(OBSTACLE), "obstacle (a point)"));
        entries.push(entry(Swatch::Disc(OBSTACLE), format!("d_s = {} m around it", fmt_tick(run.d_s))));
        entries.push(entry(
            Swatch::Ring(CLEARANCE, Dash::Dashed),
            format!("d_r + d_s = {} m", fmt_tick(run.d_r + run.d_s)),
        ));
        entries.push(note("robot centres should stay outside the d_r\u{a0}+\u{a0}d_s ring"));
    }
    entries.push(heading("axes"));
    entries.push(note("equal scale in x and y"));
    legend(fig, &legend_area, MARGIN as i32, &entries)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::data::Track;
    use std::collections::BTreeMap;

    #[test]
    fn the_trajectory_figure_keeps_its_long_side() {
        for (w, h) in [(10.0, 1.0), (1.0, 10.0), (1.0, 1.0), (20.0, 17.0)] {
            let run = RunData {
                name: "t".into(),
                description: String::new(),
                safety_mode: None,
                d_s: 0.6,
                d_r: 0.2,
                obstacles: vec![],
                robots: vec![Track {
                    name: "leader".into(),
                    t: vec![0.0, 1.0],
                    x: vec![0.0, w],
                    y: vec![0.0, h],
                    ..Track::default()
                }],
                events: vec![],
                settle: BTreeMap::new(),
            };
            let (a, b) = trajectories_size(&run);
            assert_eq!(a.max(b), TRAJECTORIES_LONG_SIDE, "{w}x{h}");
            assert!(a.min(b) >= TRAJECTORIES_MIN_SIDE, "{w}x{h}");
        }
    }
}
