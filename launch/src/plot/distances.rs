//! (e) Distances: robot-obstacle and robot-robot.

use super::axes::{Axes, columns, fmt_tick, hline, nice_step, plot_lines, time_chart, two_panels, zero_to};
use super::data::{Lines, RunData, clip_above, max_of, series};
use super::marks::{DASHES, Dash, Swatch, entry, heading, legend, note};
use super::text::{Fig, centred_note};
use super::{CLEARANCE, INK, MARGIN, OBSTACLE, PAIRS, robot_color};
use plotters::coord::Shift;
use plotters::prelude::*;

/// A line of the distance figure: its legend text, colour, pattern and points.
type Labelled = (String, RGBColor, Dash, Lines);

/// One distance panel: the lines (cut above a few clearances), d_s and d_r + d_s, and a ring at
/// the closest approach. Returns whether the axis was cut.
fn distance_panel<DB: DrawingBackend>(
    fig: &Fig<'_, DB>,
    panel: &DrawingArea<DB, Shift>,
    run: &RunData,
    lines: &[Labelled],
    closest: Option<(f64, f64)>,
    axes: &Axes<'_>,
) -> anyhow::Result<Option<f64>>
where
    DB::ErrorType: 'static,
{
    let clearance = run.d_r + run.d_s;
    // Far distances squeeze what matters (near d_s): cut the axis at a few clearances.
    let cap = {
        let c = (6.0 * clearance).max(4.0);
        let step = nice_step(c / 5.0);
        (c / step).ceil() * step
    };
    let max = max_of(lines.iter().flat_map(|l| &l.3));
    let y = if max * 1.08 > cap { 0.0..cap } else { zero_to(max, 1.5 * clearance) };
    let mut chart = time_chart(fig, panel, run.t_range(), y, axes)?;
    let y_end = chart.y_range().end;
    hline(&chart, run.d_s, OBSTACLE, Dash::Solid)?;
    hline(&chart, clearance, CLEARANCE, Dash::Dashed)?;
    for (_, c, d, l) in lines {
        plot_lines(&chart, &clip_above(l, y_end), *c, 2, *d)?;
    }
    if let Some((tc, d)) = closest {
        chart.draw_series(std::iter::once(Circle::new((tc, d), 7, INK.stroke_width(2))))?;
    }
    Ok((max > y_end).then_some(y_end))
}

pub(super) fn distances<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = fig.titled(run, "distances to the obstacles and between the robots")?;
    let (panels, legend_area) = columns(&body);
    let (top, bottom) = two_panels(&panels);
    let mut entries = vec![heading("robots")];
    entries.extend(
        run.robots.iter().enumerate().map(|(i, r)| entry(Swatch::Line(robot_color(i), 2, Dash::Solid), r.name.clone())),
    );

    // Robot-obstacle: colour by robot, pattern by obstacle.
    let mut lines: Vec<Labelled> = Vec::new();
    let mut closest: Option<(f64, f64, usize, usize)> = None; // (d, t, robot, obstacle)
    for (i, r) in run.robots.iter().enumerate() {
        for (j, o) in run.obstacles.iter().enumerate() {
            let d = |k: usize| (r.x[k] - o[0]).hypot(r.y[k] - o[1]);
            for k in 0..r.t.len() {
                if closest.is_none_or(|c| d(k) < c.0) {
                    closest = Some((d(k), r.t[k], i, j));
                }
            }
            lines.push((String::new(), robot_color(i), DASHES[j % DASHES.len()], series(&r.t, d)));
        }
    }
    if run.obstacles.is_empty() {
        centred_note(fig, &top, "no obstacles in this scenario")?;
    } else {
        let axes = Axes::new("robot to obstacle (m)", None, 8);
        let cut = distance_panel(fig, &top, run, &lines, closest.map(|c| (c.1, c.0)), &axes)?;
        entries.push(heading("obstacles (upper panel)"));
        for (j, o) in run.obstacles.iter().enumerate() {
            entries.push(entry(
                Swatch::Line(INK, 2, DASHES[j % DASHES.len()]),
                format!("obstacle {j} at ({}, {})", fmt_tick(o[0]), fmt_tick(o[1])),
            ));
        }
        if let Some((d, tc, i, j)) = closest {
            entries.push(entry(Swatch::Ring(INK, Dash::Solid), "closest approach:"));
            entries.push(note(format!(
                "{} to obstacle {j}: {d:.3} m at t\u{a0}=\u{a0}{tc:.2}\u{a0}s",
                run.robots[i].name
            )));
            if d < run.d_s {
                entries.push(entry(Swatch::Warning, format!("inside d_s, by {:.3} m", run.d_s - d)));
            } else if d < run.d_r + run.d_s {
                entries.push(entry(Swatch::Warning, format!("inside d_r + d_s, by {:.3} m", run.d_r + run.d_s - d)));
            }
        }
        if let Some(c) = cut {
            entries.push(note(format!("axis cut at {} m", fmt_tick(c))));
        }
    }

    // Robot-robot: every pair of up to five robots, else the closest pair at each tick.
    let n = run.robots.len();
    let dist = |a: usize, b: usize, k: usize| {
        let (p, q) = (&run.robots[a], &run.robots[b]);
        (p.x[k] - q.x[k]).hypot(p.y[k] - q.y[k])
    };
    let mut closest: Option<(f64, f64, usize, usize)> = None;
    let t0 = &run.robots[0].t;
    for a in 0..n {
        for b in a + 1..n {
            for (k, tk) in t0.iter().enumerate() {
                if closest.is_none_or(|c| dist(a, b, k) < c.0) {
                    closest = Some((dist(a, b, k), *tk, a, b));
                }
            }
        }
    }
    let mut pairs: Vec<Labelled> = Vec::new();
    if n <= 5 {
        for a in 0..n {
            for b in a + 1..n {
                // Pairs have colours of their own (not the robots'), patterned once those run out.
                let c = pairs.len();
                let (color, dash) = (PAIRS[c % PAIRS.len()], DASHES[(c / PAIRS.len()) % DASHES.len()]);
                let name = format!("{} – {}", run.robots[a].name, run.robots[b].name);
                pairs.push((name, color, dash, series(t0, |k| dist(a, b, k))));
            }
        }
    } else {
        let min = |k: usize| {
            (0..n)
                .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
                .map(|(a, b)| dist(a, b, k))
                .fold(f64::INFINITY, f64::min)
        };
        pairs.push(("the closest pair at each t".to_string(), INK, Dash::Solid, series(t0, min)));
    }
    if pairs.is_empty() {
        centred_note(fig, &bottom, "one robot only")?;
    } else {
        let axes = Axes::new("robot to robot (m)", Some("t (s)"), 8);
        let cut = distance_panel(fig, &bottom, run, &pairs, closest.map(|c| (c.1, c.0)), &axes)?;
        entries.push(heading("robot pairs (lower panel)"));
        for (name, c, d, _) in &pairs {
            entries.push(entry(Swatch::Line(*c, 2, *d), name.clone()));
        }
        if let Some((d, tc, a, b)) = closest {
            entries.push(entry(Swatch::Ring(INK, Dash::Solid), "closest approach:"));
            entries.push(note(format!(
                "{} – {}: {d:.3} m at t\u{a0}=\u{a0}{tc:.2}\u{a0}s",
                run.robots[a].name, run.robots[b].name
            )));
            if d < run.d_s {
                entries.push(entry(Swatch::Warning, format!("inside d_s, by {:.3} m", run.d_s - d)));
            }
        }
        if let Some(c) = cut {
            entries.push(note(format!("axis cut at {} m", fmt_tick(c))));
        }
    }
    entries.push(heading("thresholds"));
    entries.push(entry(Swatch::Line(OBSTACLE, 1, Dash::Solid), format!("d_s = {} m", fmt_tick(run.d_s))));
    entries.push(entry(
        Swatch::Line(CLEARANCE, 1, Dash::Dashed),
        format!("d_r + d_s = {} m", fmt_tick(run.d_r + run.d_s)),
    ));
    legend(fig, &legend_area, MARGIN as i32, &entries)
}
