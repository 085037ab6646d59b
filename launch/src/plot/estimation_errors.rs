//! (b) Estimation errors (Figs. 5a, 7a).

use super::axes::{Axes, columns, decades, log_chart, plot_lines, two_panels};
use super::data::{Lines, RunData, max_of, min_positive_of, series};
use super::marks::{Dash, Swatch, entry, heading, layered_width, legend, note};
use super::text::{Fig, centred_note};
use super::{MARGIN, robot_color};
use formation_core::angle::wrap;
use plotters::prelude::*;

pub(super) fn estimation_errors<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = fig.titled(run, "estimation errors of the followers' observers")?;
    let (panels, legend_area) = columns(&body);
    if run.robots.len() < 2 {
        return centred_note(fig, &panels, "no followers in this run");
    }
    let (top, bottom) = two_panels(&panels);
    let t = run.t_range();
    let floor = 1e-12;
    let pos: Vec<(usize, Lines)> = run
        .followers()
        .map(|(i, r)| (i, series(&r.t, |k| (r.x[k] - r.x_hat[k]).hypot(r.y[k] - r.y_hat[k]).max(floor))))
        .collect();
    let head: Vec<(usize, Lines)> = run
        .followers()
        .map(|(i, r)| (i, series(&r.t, |k| wrap(r.theta[k] - r.theta_hat[k]).abs().max(floor))))
        .collect();
    for (panel, data, y_desc, x_desc) in
        [(&top, &pos, "‖p − p_est‖ (m)", None), (&bottom, &head, "|θ − θ_est| (rad)", Some("t (s)"))]
    {
        let y = decades(min_positive_of(data.iter().flat_map(|d| &d.1)), max_of(data.iter().flat_map(|d| &d.1)), floor);
        let chart = log_chart(fig, panel, t.clone(), y, &Axes::new(y_desc, x_desc, 24))?;
        for (i, lines) in data {
            plot_lines(&chart, lines, robot_color(*i), layered_width(run, *i), Dash::Solid)?;
        }
    }
    let mut entries = vec![heading("followers")];
    entries.extend(
        run.followers()
            .map(|(i, r)| entry(Swatch::Line(robot_color(i), layered_width(run, i), Dash::Solid), r.name.clone())),
    );
    entries.push(heading("what is shown"));
    entries.push(note("p_est, θ_est: the follower's own EKF estimate (eqs. 3-7)"));
    entries.push(note("top: position error ‖p\u{a0}−\u{a0}p_est‖"));
    entries.push(note("bottom: heading error |wrap(θ\u{a0}−\u{a0}θ_est)|"));
    entries.push(note("earlier followers are drawn wider, so lines that coincide stay visible"));
    entries.push(note(format!("log scale; values below {floor:.0e} are drawn at {floor:.0e}")));
    legend(fig, &legend_area, MARGIN as i32, &entries)
}
