//! (c) Deviations (Figs. 5b, 7b), linear and log.

use super::axes::{Axes, columns, decades, fmt_tick, hline, log_chart, plot_lines, time_chart, zero_to};
use super::data::{Lines, RunData, max_of, min_positive_of, series};
use super::marks::{Dash, Swatch, entry, follower_entries, heading, legend, note};
use super::text::{Fig, centred_note};
use super::{FORMATION, MARGIN, robot_color};
use formation_core::record::SETTLE_THRESHOLD;
use plotters::prelude::*;

pub(super) fn deviations<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData, log: bool) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let what =
        if log { "formation deviations of the followers (log scale)" } else { "formation deviations of the followers" };
    let body = fig.titled(run, what)?;
    let (panel, legend_area) = columns(&body);
    if run.robots.len() < 2 {
        return centred_note(fig, &panel, "no followers in this run");
    }
    let t = run.t_range();
    let floor = 1e-9;
    let data: Vec<(usize, Lines)> = run
        .followers()
        .map(|(i, r)| {
            let d = |k: usize| (r.x[k] - r.x_d[k]).hypot(r.y[k] - r.y_d[k]);
            (i, series(&r.t, |k| if log { d(k).max(floor) } else { d(k) }))
        })
        .collect();
    let lines = || data.iter().flat_map(|d| &d.1);
    let axes = Axes::new("‖p − p_d‖ (m)", Some("t (s)"), if log { 24 } else { 10 });
    if log {
        let y = decades(min_positive_of(lines()), max_of(lines()).max(SETTLE_THRESHOLD), floor);
        let chart = log_chart(fig, &panel, t, y, &axes)?;
        hline(&chart, SETTLE_THRESHOLD, FORMATION, Dash::Dashed)?;
        for (i, l) in &data {
            plot_lines(&chart, l, robot_color(*i), 2, Dash::Solid)?;
        }
    } else {
        let chart = time_chart(fig, &panel, t, zero_to(max_of(lines()), 0.1), &axes)?;
        hline(&chart, SETTLE_THRESHOLD, FORMATION, Dash::Dashed)?;
        for (i, l) in &data {
            plot_lines(&chart, l, robot_color(*i), 2, Dash::Solid)?;
        }
    }
    let mut entries = vec![heading("followers")];
    entries.extend(follower_entries(run, true));
    entries.push(entry(
        Swatch::Line(FORMATION, 1, Dash::Dashed),
        format!("settled: below {} m", fmt_tick(SETTLE_THRESHOLD)),
    ));
    entries.push(heading("what is shown"));
    entries.push(note(
        "distance of each follower from its slot p_d\u{a0}=\u{a0}p_l\u{a0}+\u{a0}l·(cos,\u{a0}sin)(θ_l\u{a0}+\u{a0}φ)",
    ));
    if log {
        entries.push(note(format!("values below {floor:.0e} m are drawn at {floor:.0e} m")));
    }
    legend(fig, &legend_area, MARGIN as i32, &entries)
}
