//! (d) Shape: φ_i and l_i with the IOAA events.

use super::axes::{Axes, Chart, columns, plot_lines, time_chart, two_panels};
use super::data::{Event, RunData, Track, series};
use super::marks::{Dash, Swatch, entry, follower_entries, heading, legend, note};
use super::text::{Fig, Text, centred_note};
use super::{DETECTED, MARGIN, PASSED, RIGHT, Y_AREA, robot_color};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

/// IOAA events close together in time, labelled once.
struct EventGroup<'a> {
    t: f64,
    events: Vec<&'a Event>,
}

/// Groups events less than `gap` apart.
fn group_events(events: &[Event], gap: f64) -> Vec<EventGroup<'_>> {
    let mut groups: Vec<EventGroup<'_>> = Vec::new();
    for e in events {
        match groups.last_mut() {
            Some(g) if g.events.last().is_some_and(|l| e.t - l.t <= gap) => g.events.push(e),
            _ => groups.push(EventGroup { t: e.t, events: vec![e] }),
        }
    }
    groups
}

/// The decisions of a group in order, repeated ones once.
fn group_label(g: &EventGroup<'_>) -> String {
    let mut decisions: Vec<&str> = Vec::new();
    for e in &g.events {
        if decisions.last() != Some(&e.decision.as_str()) {
            decisions.push(&e.decision);
        }
    }
    decisions.join(" → ")
}

fn event_style(e: &Event) -> (RGBColor, Dash) {
    if e.kind == "passed" { (PASSED, Dash::Dashed) } else { (DETECTED, Dash::Solid) }
}

fn event_lines<DB: DrawingBackend>(chart: &Chart<'_, DB, RangedCoordf64>, events: &[Event]) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let y = chart.y_range();
    for e in events {
        let (c, d) = event_style(e);
        plot_lines(chart, &[vec![(e.t, y.start), (e.t, y.end)]], c, 2, d)?;
    }
    Ok(())
}

/// Rows of event labels above the φ panel.
const EVENT_ROWS: u32 = 4;
/// Height of one row of event labels (px).
const EVENT_ROW_H: u32 = 20;

pub(super) fn shape<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let body = fig.titled(run, "formation shape (φ_i, l_i) and IOAA events")?;
    let (panels, legend_area) = columns(&body);
    if run.robots.len() < 2 {
        return centred_note(fig, &panels, "no followers in this run");
    }
    let (top, bottom) = two_panels(&panels);
    let t = run.t_range();
    let range_of = |f: &dyn Fn(&Track) -> &[f64], min_pad: f64| {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for (_, r) in run.followers() {
            for v in f(r).iter().filter(|v| v.is_finite()) {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
        if !lo.is_finite() {
            return 0.0..1.0;
        }
        let pad = ((hi - lo) * 0.1).max(min_pad);
        lo - pad..hi + pad
    };
    let events: Vec<Event> = run.events.iter().filter(|e| e.t >= t.start && e.t <= t.end).cloned().collect();

    // The φ panel leaves rows above its plotting area for the event labels; the plotting area
    // spans the panel less the axis area and margins, whatever its height.
    let groups = group_events(&events, 0.004 * (t.end - t.start));
    let w = top.dim_in_pixel().0 as i32;
    let (x_left, x_right) = ((Y_AREA + MARGIN) as i32, w - RIGHT as i32);
    let to_x = |s: f64| x_left + ((s - t.start) / (t.end - t.start) * f64::from(x_right - x_left)).round() as i32;
    let labels = layout_event_labels(fig, &groups, to_x, w);
    let rows = labels.iter().map(|l| l.row + 1).max().unwrap_or(0) as u32;
    let axes = Axes { top: rows * EVENT_ROW_H + if rows > 0 { 6 } else { 0 }, ..Axes::new("φ_i (rad)", None, 8) };
    let chart = time_chart(fig, &top, t.clone(), range_of(&|r| &r.phi, 0.3), &axes)?;
    event_lines(&chart, &events)?;
    for (i, r) in run.followers() {
        plot_lines(&chart, &series(&r.t, |k| r.phi[k]), robot_color(i), 2, Dash::Solid)?;
    }
    let plot_top = chart.plotting_area().get_pixel_range().1.start - top.get_base_pixel().1;
    let style = Text::new(14.0).at(HPos::Left, VPos::Center);
    for l in &labels {
        // Where plotters put the line (the layout's estimate may be a pixel off).
        let x = chart.backend_coord(&(groups[l.group].t, chart.y_range().end)).0 - top.get_base_pixel().0;
        let row_y = MARGIN as i32 + 2 + l.row * EVENT_ROW_H as i32 + EVENT_ROW_H as i32 / 2;
        top.draw(&PathElement::new(vec![(x, row_y - 8), (x, plot_top)], l.color.stroke_width(1)))?;
        fig.text(&top, &l.text, (l.x0 + x - l.x, row_y), style.color(l.color))?;
    }

    let chart = time_chart(fig, &bottom, t, range_of(&|r| &r.l, 0.3), &Axes::new("l_i (m)", Some("t (s)"), 8))?;
    event_lines(&chart, &events)?;
    for (i, r) in run.followers() {
        plot_lines(&chart, &series(&r.t, |k| r.l[k]), robot_color(i), 2, Dash::Solid)?;
    }

    let mut entries = vec![heading("followers")];
    entries.extend(follower_entries(run, false));
    entries.push(heading("IOAA events"));
    entries.push(entry(Swatch::Line(DETECTED, 2, Dash::Solid), "obstacle detected"));
    entries.push(entry(Swatch::Line(PASSED, 2, Dash::Dashed), "obstacle passed"));
    if events.is_empty() {
        entries.push(note("(no IOAA event in this run)"));
    } else {
        entries.push(note("labelled with the decision in force after the event:"));
    }
    for (n, g) in groups.iter().enumerate() {
        for e in &g.events {
            let text = format!("{}: {:.2} s, obstacle {} {} → {}", n + 1, e.t, e.obstacle, e.kind, e.decision);
            entries.push(entry(Swatch::Item, text));
        }
    }
    legend(fig, &legend_area, MARGIN as i32, &entries)
}

/// An event label placed in a row above the φ panel.
struct EventLabel {
    /// Index of the group in the list given to [`layout_event_labels`].
    group: usize,
    text: String,
    color: RGBColor,
    /// The event line's x (px of the panel).
    x: i32,
    /// Where the text starts.
    x0: i32,
    row: i32,
}

/// Places "n: decisions" for each event group (its line at `to_x(t)`) in the first of
/// [`EVENT_ROWS`] rows where it overlaps no other label and crosses no stem (a stem runs from its
/// label's row down to the chart), right of the line if it fits in `width` else left of it;
/// failing that just "n", failing that nothing (the legend lists every event by number).
fn layout_event_labels<DB: DrawingBackend>(
    fig: &Fig<'_, DB>,
    groups: &[EventGroup<'_>],
    to_x: impl Fn(f64) -> i32,
    width: i32,
) -> Vec<EventLabel>
where
    DB::ErrorType: 'static,
{
    let style = Text::new(14.0);
    let mut out: Vec<EventLabel> = Vec::new();
    let gap = 8;
    for (n, g) in groups.iter().enumerate() {
        let x = to_x(g.t);
        let color = if g.events.iter().all(|e| e.kind == "passed") { PASSED } else { DETECTED };
        let long = format!("{}: {}", n + 1, group_label(g));
        let short = format!("{}", n + 1);
        'find: for text in [long, short] {
            let w = fig.measure(&text, &style).0.ceil() as i32;
            let x0 = if x + 4 + w <= width - 4 { x + 4 } else { x - 4 - w };
            let (a, b) = (x0.min(x) - gap, (x0 + w).max(x) + gap);
            for row in 0..EVENT_ROWS as i32 {
                let free = out.iter().all(|l| {
                    let (la, lb) = (l.x0.min(l.x), l.x0 + fig.measure(&l.text, &style).0.ceil() as i32);
                    let overlaps = l.row == row && a < lb.max(l.x) && la < b;
                    let crosses_its_stem = l.row < row && a < l.x && l.x < b;
                    let our_stem_crosses = l.row > row && la - gap < x && x < lb + gap;
                    !(overlaps || crosses_its_stem || our_stem_crosses)
                });
                if free {
                    out.push(EventLabel { group: n, text, color, x, x0, row });
                    break 'find;
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearby_events_share_a_label() {
        let e = |t: f64, d: &str| Event { t, obstacle: 0, kind: "detected".into(), decision: d.into() };
        let events = [e(8.30, "raise_phi1"), e(8.33, "single_column"), e(16.0, "nominal"), e(16.0, "nominal")];
        let groups = group_events(&events, 0.1);
        assert_eq!(groups.len(), 2);
        assert_eq!(group_label(&groups[0]), "raise_phi1 → single_column");
        assert_eq!(group_label(&groups[1]), "nominal");
    }
}
