//! Legends, line patterns and marks drawn in pixels (swatches, dashes, triangles, crosses).

use super::data::{Lines, RunData};
use super::text::{Fig, Text};
use super::{GREY, OBSTACLE, robot_color};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, VPos};

/// Line patterns, cycled per obstacle (distances) or per event kind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Dash {
    Solid,
    Dashed,
    Dotted,
    Long,
}

pub(super) const DASHES: [Dash; 4] = [Dash::Solid, Dash::Dashed, Dash::Dotted, Dash::Long];

impl Dash {
    /// (dash, gap) in px, or None for solid.
    fn pattern(self) -> Option<(f64, f64)> {
        match self {
            Dash::Solid => None,
            Dash::Dashed => Some((8.0, 5.0)),
            Dash::Dotted => Some((2.0, 4.0)),
            Dash::Long => Some((16.0, 6.0)),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Legends

/// A legend swatch.
#[derive(Debug, Clone, Copy)]
pub(super) enum Swatch {
    Line(RGBColor, u32, Dash),
    Triangle(RGBColor),
    Disc(RGBColor),
    Ring(RGBColor, Dash),
    Cross(RGBColor),
    /// Red text: something a reader must not miss.
    Warning,
    Heading,
    Note,
    /// A note whose continuation lines are indented.
    Item,
}

pub(super) struct Entry {
    swatch: Swatch,
    text: String,
}

pub(super) fn entry(swatch: Swatch, text: impl Into<String>) -> Entry {
    Entry { swatch, text: text.into() }
}

pub(super) fn heading(text: impl Into<String>) -> Entry {
    entry(Swatch::Heading, text)
}

pub(super) fn note(text: impl Into<String>) -> Entry {
    entry(Swatch::Note, text)
}

/// Draws `entries` top-down in the legend column `area`, from `top` px.
pub(super) fn legend<DB: DrawingBackend>(
    fig: &Fig<'_, DB>,
    area: &DrawingArea<DB, Shift>,
    top: i32,
    entries: &[Entry],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let left = 12;
    let mut y = top;
    let (width, height) = area.dim_in_pixel();
    let max_w = width as f32 - left as f32 - 8.0;
    let mid = Text::new(15.0).at(HPos::Left, VPos::Center);
    let small = Text::new(14.0).color(GREY).at(HPos::Left, VPos::Center);
    for (n, e) in entries.iter().enumerate() {
        if y + 48 > height as i32 && n + 1 < entries.len() {
            fig.text(area, "… (the rest is in summary.json)", (left, y + 9), small)?;
            break;
        }
        let (sx0, sx1) = (left, left + 34);
        let sxm = (sx0 + sx1) / 2;
        let cy = y + 11;
        match e.swatch {
            Swatch::Line(c, w, d) => dashed_px(area, &[(sx0, cy), (sx1, cy)], c, w, d)?,
            Swatch::Triangle(c) => {
                let pts = triangle_px((sxm, cy), 0.0, 17.0);
                area.draw(&Polygon::new(pts.clone(), c.filled()))?;
                area.draw(&PathElement::new(close(pts), WHITE.stroke_width(1)))?;
            }
            Swatch::Disc(c) => {
                area.draw(&Circle::new((sxm, cy), 8, c.mix(0.15).filled()))?;
                area.draw(&Circle::new((sxm, cy), 8, c.stroke_width(1)))?;
            }
            Swatch::Ring(c, d) => {
                let pts: Vec<(i32, i32)> = (0..=48)
                    .map(|k| {
                        let a = f64::from(k) / 48.0 * std::f64::consts::TAU;
                        (sxm + (9.0 * a.cos()).round() as i32, cy + (9.0 * a.sin()).round() as i32)
                    })
                    .collect();
                dashed_px(area, &pts, c, 1, d)?;
            }
            Swatch::Cross(c) => cross(area, (sxm, cy), 5, c)?,
            Swatch::Warning => {
                fig.text(
                    area,
                    &format!("⚠ {}", e.text),
                    (left, cy),
                    Text::new(15.0).bold().color(OBSTACLE).at(HPos::Left, VPos::Center),
                )?;
                y += 24;
                continue;
            }
            Swatch::Heading => {
                y += 6;
                fig.text(area, &e.text, (left, y + 11), Text::new(15.0).bold().at(HPos::Left, VPos::Center))?;
                y += 24;
                continue;
            }
            Swatch::Note | Swatch::Item => {
                // Continuation lines of an item are indented by position (an SVG viewer may
                // collapse leading spaces).
                let indent = if matches!(e.swatch, Swatch::Item) { 24 } else { 0 };
                for (k, line) in
                    wrap_text(&e.text, |s| fig.measure(s, &small).0 <= max_w - indent as f32).into_iter().enumerate()
                {
                    let x = if k == 0 { left } else { left + indent };
                    fig.text(area, &line, (x, y + 9), small)?;
                    y += 19;
                }
                continue;
            }
        }
        fig.text(area, &e.text, (sx1 + 10, cy), mid)?;
        y += 24;
    }
    Ok(())
}

/// Splits `text` into lines that `fit`, at spaces or after a `+` that joins two words
/// (`raise_phi1+lower_phi2`); a no-break space (U+00A0) keeps its neighbours together.
fn wrap_text(text: &str, fits: impl Fn(&str) -> bool) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    let mut word = String::new();
    let flush = |line: &mut String, word: &mut String, lines: &mut Vec<String>| {
        let joined = format!("{line}{}", word.trim_end());
        if !line.trim().is_empty() && !fits(&joined) {
            lines.push(std::mem::take(line).trim_end().to_string());
            *word = word.trim_start().to_string();
        }
        line.push_str(word);
        word.clear();
    };
    let mut prev = ' ';
    for c in text.chars() {
        word.push(c);
        if c == ' ' || (c == '+' && !prev.is_whitespace()) {
            flush(&mut line, &mut word, &mut lines);
        }
        prev = c;
    }
    flush(&mut line, &mut word, &mut lines);
    if !line.trim().is_empty() {
        lines.push(line.trim_end().to_string());
    }
    lines
}

// ---------------------------------------------------------------------------------------------
// Pixel-space drawing

pub(super) fn close(mut pts: Vec<(i32, i32)>) -> Vec<(i32, i32)> {
    if let Some(&p) = pts.first() {
        pts.push(p);
    }
    pts
}

/// A triangle of `len` px pointing along `theta` (math angle, y up), centred at `c`.
pub(super) fn triangle_px(c: (i32, i32), theta: f64, len: f64) -> Vec<(i32, i32)> {
    let (s, co) = theta.sin_cos();
    let (dx, dy) = (co, -s); // pixel y points down
    let (px, py) = (-dy, dx);
    let at = |a: f64, b: f64| {
        ((f64::from(c.0) + a * dx + b * px).round() as i32, (f64::from(c.1) + a * dy + b * py).round() as i32)
    };
    vec![at(0.6 * len, 0.0), at(-0.4 * len, 0.36 * len), at(-0.4 * len, -0.36 * len)]
}

pub(super) fn cross<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    (x, y): (i32, i32),
    r: i32,
    c: RGBColor,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    area.draw(&PathElement::new(vec![(x - r, y - r), (x + r, y + r)], c.stroke_width(2)))?;
    area.draw(&PathElement::new(vec![(x - r, y + r), (x + r, y - r)], c.stroke_width(2)))?;
    Ok(())
}

/// A polyline in pixels with a dash pattern.
pub(super) fn dashed_px<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    pts: &[(i32, i32)],
    c: RGBColor,
    w: u32,
    d: Dash,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let style = c.stroke_width(w);
    let Some((on, off)) = d.pattern() else {
        area.draw(&PathElement::new(pts.to_vec(), style))?;
        return Ok(());
    };
    for seg in dash_segments(pts.iter().map(|&(x, y)| (f64::from(x), f64::from(y))), on, off) {
        area.draw(&PathElement::new(round_px(&seg), style))?;
    }
    Ok(())
}

fn round_px(pts: &[(f64, f64)]) -> Vec<(i32, i32)> {
    pts.iter().map(|&(x, y)| (x.round() as i32, y.round() as i32)).collect()
}

/// Cuts a polyline (in pixels) into the "on" pieces of an on/off dash pattern; the pattern's
/// phase carries over from one segment of the polyline to the next.
fn dash_segments(pts: impl Iterator<Item = (f64, f64)>, on: f64, off: f64) -> Lines {
    let period = on + off;
    let mut out: Lines = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut phase = 0.0; // distance into the current on+off period
    let mut prev: Option<(f64, f64)> = None;
    for p in pts {
        let Some(mut a) = prev else {
            cur.push(p);
            prev = Some(p);
            continue;
        };
        let mut left = (p.0 - a.0).hypot(p.1 - a.1);
        while left > 1e-9 {
            let in_on = phase < on;
            let room = if in_on { on - phase } else { period - phase };
            let step = room.min(left);
            let f = step / left;
            let b = (a.0 + (p.0 - a.0) * f, a.1 + (p.1 - a.1) * f);
            if in_on {
                if cur.is_empty() {
                    cur.push(a);
                }
                cur.push(b);
            }
            phase += step;
            left -= step;
            a = b;
            if in_on && phase >= on - 1e-9 {
                if cur.len() > 1 {
                    out.push(std::mem::take(&mut cur));
                }
                cur.clear();
            }
            if phase >= period - 1e-9 {
                phase = 0.0;
            }
        }
        prev = Some(p);
    }
    if cur.len() > 1 {
        out.push(cur);
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Followers

/// Line width of follower `i` where followers' lines often coincide: earlier ones wider.
pub(super) fn layered_width(run: &RunData, i: usize) -> u32 {
    let n = run.robots.len();
    (2 + 2 * (n - 1 - i) as u32).min(8)
}

pub(super) fn follower_entries(run: &RunData, with_settle: bool) -> Vec<Entry> {
    run.followers()
        .map(|(i, r)| {
            let mut text = r.name.clone();
            if with_settle {
                match run.settle.get(&r.name).copied().flatten() {
                    Some(t) => text += &format!(": settled from {t:.2} s"),
                    None => text += ": not settled",
                }
            }
            entry(Swatch::Line(robot_color(i), 2, Dash::Solid), text)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dashes_cover_the_on_parts_only() {
        let segs = dash_segments([(0.0, 0.0), (10.0, 0.0), (26.0, 0.0)].into_iter(), 8.0, 5.0);
        let spans: Vec<(f64, f64)> = segs.iter().map(|s| (s[0].0, s[s.len() - 1].0)).collect();
        assert_eq!(spans, vec![(0.0, 8.0), (13.0, 21.0)]);
    }

    #[test]
    fn wrapping_breaks_at_spaces_and_after_joining_plus() {
        let fits = |s: &str| s.chars().count() <= 28;
        let lines = wrap_text("→ raise_phi1+lower_phi2+remark2_increase_l2", fits);
        assert_eq!(lines, vec!["→ raise_phi1+lower_phi2+", "remark2_increase_l2"]);
        let lines = wrap_text("the slot p_d = p_l\u{a0}+\u{a0}l·(cos,\u{a0}sin)(θ_l\u{a0}+\u{a0}φ)", fits);
        assert_eq!(lines, vec!["the slot p_d =", "p_l\u{a0}+\u{a0}l·(cos,\u{a0}sin)(θ_l\u{a0}+\u{a0}φ)"]);
    }
}
