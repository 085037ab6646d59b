//! `formation plot`: the figures of a run directory (cf. the paper's Figs. 4-8).
//!
//! Reads `trajectory.csv`, `summary.json` and `scenario.toml` of a run directory and draws one
//! file per figure ([`FIGURES`]): the x-y trajectories with poses, formation and obstacles, the
//! estimation errors, the formation deviations (linear and log), the shape (φ_i, l_i) with the
//! IOAA events, and the robot-obstacle and robot-robot distances.
//!
//! Drawing uses plotters' pure-Rust bitmap and SVG backends; no system font or graphics library
//! is involved. Text is DejaVu Sans from the `dejavu` crate: in PNGs this module rasterises it
//! itself with `ab_glyph` (plotters' own `ab_glyph` text path drops sub-pixel glyph positions,
//! which leaves uneven gaps at small sizes, and ignores the bold face); in SVGs it is `<text>`
//! with the family `sans-serif`, the font registered with plotters for its layout estimates.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use anyhow::{Context, anyhow, bail};
use formation_core::angle::wrap;
use formation_core::record::{CSV_HEADER, SETTLE_THRESHOLD};
use formation_core::scenario::Scenario;
use plotters::coord::Shift;
use plotters::coord::ranged1d::BoldPoints;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// Image format of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Portable Network Graphics (bitmap).
    Png,
    /// Scalable Vector Graphics.
    Svg,
}

impl Format {
    /// The file extension.
    pub fn extension(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }
}

/// The figures, as file stems, in the order they are drawn.
pub const FIGURES: [&str; 6] =
    ["trajectories", "estimation_errors", "deviations", "deviations_log", "shape", "distances"];

/// Width of every figure but `trajectories` (px).
pub const WIDTH: u32 = 1200;
/// Long side of `trajectories` (px); its short side follows the data (equal axis scale).
pub const TRAJECTORIES_LONG_SIDE: u32 = 1200;
/// Shortest short side of `trajectories` (px).
pub const TRAJECTORIES_MIN_SIDE: u32 = 760;

/// Pixel size of the figures whose size does not depend on the data.
pub fn fixed_size(figure: &str) -> Option<(u32, u32)> {
    match figure {
        "deviations" | "deviations_log" => Some((WIDTH, 700)),
        "estimation_errors" | "shape" | "distances" => Some((WIDTH, 900)),
        _ => None,
    }
}

/// Height of the title band (px).
const TITLE_H: u32 = 64;
/// Width of the legend column on the right (px).
const LEGEND_W: u32 = 280;
/// Left axis area (tick labels and description) (px).
const Y_AREA: u32 = 76;
/// Bottom axis area (px).
const X_AREA: u32 = 52;
/// Chart margin (px).
const MARGIN: u32 = 12;
/// Extra right margin of a chart (px), so the last x tick label fits.
const RIGHT: u32 = 24;
/// At most this many points per drawn line.
const MAX_POINTS: usize = 3000;
/// The font family the embedded font is registered as.
const FAMILY: &str = "sans-serif";

const INK: RGBColor = RGBColor(30, 30, 30);
const GREY: RGBColor = RGBColor(95, 95, 95);
const GRID: RGBColor = RGBColor(215, 215, 215);
const FAINT: RGBColor = RGBColor(240, 240, 240);
const OBSTACLE: RGBColor = RGBColor(200, 30, 30);
const CLEARANCE: RGBColor = RGBColor(140, 20, 20);
const DETECTED: RGBColor = RGBColor(170, 20, 60);
const PASSED: RGBColor = RGBColor(20, 120, 60);
const FORMATION: RGBColor = RGBColor(120, 120, 120);

/// Follower colours: a colour-blind-friendly cycle without red (red is for obstacles); the
/// leader is black.
const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
    RGBColor(188, 189, 34),
];

/// Colours of robot pairs (distances), apart from the robots' own.
const PAIRS: [RGBColor; 5] = [
    RGBColor(120, 60, 160),
    RGBColor(0, 150, 150),
    RGBColor(170, 110, 40),
    RGBColor(90, 90, 90),
    RGBColor(200, 80, 150),
];

fn robot_color(i: usize) -> RGBColor {
    if i == 0 { RGBColor(0, 0, 0) } else { PALETTE[(i - 1) % PALETTE.len()] }
}

/// Line patterns, cycled per obstacle (distances) or per event kind.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Dash {
    Solid,
    Dashed,
    Dotted,
    Long,
}

const DASHES: [Dash; 4] = [Dash::Solid, Dash::Dashed, Dash::Dotted, Dash::Long];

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
// The run

/// One robot's columns of trajectory.csv.
#[derive(Debug, Default, Clone)]
struct Track {
    name: String,
    t: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    theta: Vec<f64>,
    x_hat: Vec<f64>,
    y_hat: Vec<f64>,
    theta_hat: Vec<f64>,
    x_d: Vec<f64>,
    y_d: Vec<f64>,
    l: Vec<f64>,
    phi: Vec<f64>,
}

impl Track {
    /// The index of the tick nearest `t` (rows are evenly spaced in time).
    fn index_at(&self, t: f64) -> usize {
        let dt = if self.t.len() > 1 { self.t[1] - self.t[0] } else { 0.0 };
        self.t.partition_point(|&s| s <= t + 0.5 * dt).saturating_sub(1)
    }
}

/// An IOAA event of summary.json.
#[derive(Debug, Clone, Deserialize)]
struct Event {
    t: f64,
    obstacle: u16,
    kind: String,
    decision: String,
}

/// The parts of summary.json the figures use.
#[derive(Debug, Deserialize)]
struct SummaryIn {
    scenario: String,
    #[serde(default)]
    safety_mode: Option<String>,
    clearance_required: f64,
    #[serde(default)]
    robots: BTreeMap<String, RobotIn>,
    #[serde(default)]
    ioaa_events: Vec<Event>,
}

#[derive(Debug, Deserialize)]
struct RobotIn {
    #[serde(default)]
    settle_time: Option<f64>,
}

/// Everything the figures are drawn from.
#[derive(Debug)]
pub struct RunData {
    name: String,
    description: String,
    safety_mode: Option<String>,
    d_s: f64,
    d_r: f64,
    obstacles: Vec<[f64; 2]>,
    robots: Vec<Track>,
    events: Vec<Event>,
    settle: BTreeMap<String, Option<f64>>,
}

impl RunData {
    /// Reads `dir/trajectory.csv`, `dir/summary.json` and `dir/scenario.toml`.
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        if !dir.is_dir() {
            bail!("{}: no such run directory", dir.display());
        }
        let scenario_path = dir.join("scenario.toml");
        let text = std::fs::read_to_string(&scenario_path)
            .with_context(|| format!("cannot read {}", scenario_path.display()))?;
        let scenario = Scenario::from_toml(&text, &scenario_path.display().to_string(), &[])?;
        let summary_path = dir.join("summary.json");
        let text = std::fs::read_to_string(&summary_path)
            .with_context(|| format!("cannot read {}", summary_path.display()))?;
        let summary: SummaryIn =
            serde_json::from_str(&text).with_context(|| format!("{}: not a run summary", summary_path.display()))?;
        let robots = read_csv(&dir.join("trajectory.csv"))?;
        let clearance = scenario.ioaa.d_r + scenario.ioaa.d_s;
        if (clearance - summary.clearance_required).abs() > 1e-9 {
            bail!(
                "{}: clearance_required = {} but {} has d_r + d_s = {clearance}: files of different runs?",
                summary_path.display(),
                summary.clearance_required,
                scenario_path.display()
            );
        }
        Ok(Self {
            name: summary.scenario,
            description: scenario.description.clone(),
            safety_mode: summary.safety_mode,
            d_s: scenario.ioaa.d_s,
            d_r: scenario.ioaa.d_r,
            obstacles: scenario.obstacles.iter().map(|o| o.position).collect(),
            robots,
            events: summary.ioaa_events,
            settle: summary.robots.into_iter().map(|(k, v)| (k, v.settle_time)).collect(),
        })
    }

    fn t_range(&self) -> Range<f64> {
        let t = &self.robots[0].t;
        let (a, b) = (t.first().copied().unwrap_or(0.0), t.last().copied().unwrap_or(1.0));
        if b > a { a..b } else { a..a + 1.0 }
    }

    fn followers(&self) -> impl Iterator<Item = (usize, &Track)> {
        self.robots.iter().enumerate().skip(1)
    }
}

fn read_csv(path: &Path) -> anyhow::Result<Vec<Track>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or_default();
    if header != CSV_HEADER {
        bail!("{}: line 1 is `{header}`, expected the header `{CSV_HEADER}`", path.display());
    }
    let columns: Vec<&str> = CSV_HEADER.split(',').collect();
    let mut robots: Vec<Track> = Vec::new();
    let mut v = [0.0; 14];
    for (i, line) in lines.enumerate() {
        if line.is_empty() {
            continue;
        }
        let n = i + 2;
        let mut name = "";
        let mut count = 0;
        for (c, f) in line.split(',').enumerate() {
            count = c + 1;
            if c >= columns.len() {
                continue;
            }
            if c == 1 {
                name = f;
            } else {
                v[c] = f
                    .parse()
                    .map_err(|_| anyhow!("{}: line {n}: {} = `{f}`: not a number", path.display(), columns[c]))?;
            }
        }
        if count != columns.len() {
            bail!("{}: line {n}: {count} fields, expected {}", path.display(), columns.len());
        }
        let k = match robots.iter().position(|r| r.name == name) {
            Some(k) => k,
            None => {
                robots.push(Track { name: name.to_string(), ..Track::default() });
                robots.len() - 1
            }
        };
        let r = &mut robots[k];
        r.t.push(v[0]);
        r.x.push(v[2]);
        r.y.push(v[3]);
        r.theta.push(v[4]);
        r.x_hat.push(v[5]);
        r.y_hat.push(v[6]);
        r.theta_hat.push(v[7]);
        r.x_d.push(v[8]);
        r.y_d.push(v[9]);
        r.l.push(v[12]);
        r.phi.push(v[13]);
    }
    let Some(first) = robots.first() else { bail!("{}: no rows", path.display()) };
    if first.name != "leader" {
        bail!("{}: the first robot is `{}`, expected `leader`", path.display(), first.name);
    }
    if let Some(r) = robots.iter().find(|r| r.t.len() != first.t.len()) {
        bail!("{}: {} has {} rows but leader has {}", path.display(), r.name, r.t.len(), first.t.len());
    }
    Ok(robots)
}

// ---------------------------------------------------------------------------------------------
// Output

/// Draws every figure of `run` into `out` (created if missing) and returns the files written
/// with their pixel sizes.
pub fn draw(run: &RunData, out: &Path, format: Format) -> anyhow::Result<Vec<(PathBuf, (u32, u32))>> {
    let fonts = fonts()?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
    let mut written = Vec::new();
    for name in FIGURES {
        let path = out.join(format!("{name}.{}", format.extension()));
        let size = fixed_size(name).unwrap_or_else(|| trajectories_size(run));
        match format {
            Format::Png => {
                let root = BitMapBackend::new(&path, size).into_drawing_area();
                figure(&Fig { root: &root, fonts, vector: false }, name, run)
                    .and_then(|()| Ok(root.present()?))
                    .with_context(|| format!("drawing {}", path.display()))?;
            }
            Format::Svg => {
                let root = SVGBackend::new(&path, size).into_drawing_area();
                figure(&Fig { root: &root, fonts, vector: true }, name, run)
                    .and_then(|()| Ok(root.present()?))
                    .with_context(|| format!("drawing {}", path.display()))?;
            }
        }
        written.push((path, size));
    }
    Ok(written)
}

fn figure<DB: DrawingBackend>(fig: &Fig<'_, DB>, name: &str, run: &RunData) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    fig.root.fill(&WHITE)?;
    match name {
        "trajectories" => trajectories(fig, run),
        "estimation_errors" => estimation_errors(fig, run),
        "deviations" => deviations(fig, run, false),
        "deviations_log" => deviations(fig, run, true),
        "shape" => shape(fig, run),
        "distances" => distances(fig, run),
        other => bail!("no figure `{other}`"),
    }
}

// ---------------------------------------------------------------------------------------------
// Text

/// The embedded faces.
struct Fonts {
    regular: FontRef<'static>,
    bold: FontRef<'static>,
}

/// Loads the embedded faces and registers them with plotters (for its SVG text layout), once.
fn fonts() -> anyhow::Result<&'static Fonts> {
    static FONTS: std::sync::OnceLock<Option<Fonts>> = std::sync::OnceLock::new();
    FONTS
        .get_or_init(|| {
            let regular = FontRef::try_from_slice(dejavu::sans::regular()).ok()?;
            let bold = FontRef::try_from_slice(dejavu::sans::bold()).ok()?;
            plotters::style::register_font(FAMILY, FontStyle::Normal, dejavu::sans::regular()).ok()?;
            plotters::style::register_font(FAMILY, FontStyle::Bold, dejavu::sans::bold()).ok()?;
            Some(Fonts { regular, bold })
        })
        .as_ref()
        .ok_or_else(|| anyhow!("the embedded DejaVu Sans font did not load"))
}

/// How a piece of text looks and where it hangs from its anchor point.
#[derive(Clone, Copy)]
struct Text {
    /// Pixel height (ascent to descent).
    size: f32,
    bold: bool,
    color: RGBColor,
    h: HPos,
    v: VPos,
    /// Rotated a quarter turn to read upwards (anchors then refer to the unrotated text).
    up: bool,
}

impl Text {
    fn new(size: f32) -> Self {
        Self { size, bold: false, color: INK, h: HPos::Left, v: VPos::Top, up: false }
    }
    fn bold(self) -> Self {
        Self { bold: true, ..self }
    }
    fn color(self, color: RGBColor) -> Self {
        Self { color, ..self }
    }
    fn at(self, h: HPos, v: VPos) -> Self {
        Self { h, v, ..self }
    }
    fn up(self) -> Self {
        Self { up: true, ..self }
    }
}

/// A figure being drawn: its root area, the fonts, and whether text is vector (`<text>`).
struct Fig<'a, DB: DrawingBackend> {
    root: &'a DrawingArea<DB, Shift>,
    fonts: &'static Fonts,
    vector: bool,
}

impl<DB: DrawingBackend> Fig<'_, DB>
where
    DB::ErrorType: 'static,
{
    fn face(&self, t: &Text) -> &FontRef<'static> {
        if t.bold { &self.fonts.bold } else { &self.fonts.regular }
    }

    /// Width and height of `s` in px (unrotated).
    fn measure(&self, s: &str, t: &Text) -> (f32, f32) {
        let f = self.face(t).as_scaled(PxScale::from(t.size));
        let mut w = 0.0;
        let mut prev = None;
        for c in s.chars() {
            let id = f.glyph_id(c);
            if let Some(p) = prev {
                w += f.kern(p, id);
            }
            w += f.h_advance(id);
            prev = Some(id);
        }
        (w, f.ascent() - f.descent())
    }

    /// Draws `s` on `area` with its anchor at `at` (pixels of `area`).
    fn text(&self, area: &DrawingArea<DB, Shift>, s: &str, at: (i32, i32), t: Text) -> anyhow::Result<()> {
        if self.vector {
            let style = if t.bold { FontStyle::Bold } else { FontStyle::Normal };
            let color = t.color;
            let mut ts = TextStyle::from(FontDesc::new(FontFamily::Name(FAMILY), f64::from(t.size), style))
                .color(&color)
                .pos(Pos::new(t.h, t.v));
            if t.up {
                ts = ts.transform(FontTransform::Rotate270);
            }
            area.draw_text(s, &ts, at)?;
            return Ok(());
        }
        let face = self.face(&t);
        let f = face.as_scaled(PxScale::from(t.size));
        let (w, _) = self.measure(s, &t);
        let u0 = match t.h {
            HPos::Left => 0.0,
            HPos::Center => -w / 2.0,
            HPos::Right => -w,
        };
        let baseline = match t.v {
            VPos::Top => f.ascent(),
            VPos::Center => (f.ascent() + f.descent()) / 2.0,
            VPos::Bottom => f.descent(),
        };
        let mut u = u0;
        let mut prev = None;
        let mut result = Ok(());
        for c in s.chars() {
            let id = f.glyph_id(c);
            if let Some(p) = prev {
                u += f.kern(p, id);
            }
            prev = Some(id);
            let glyph = id.with_scale_and_position(PxScale::from(t.size), point(u, baseline));
            if let Some(outline) = face.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, cov| {
                    let (pu, pv) = (b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32);
                    let p = if t.up { (at.0 + pv, at.1 - pu) } else { (at.0 + pu, at.1 + pv) };
                    if result.is_ok() && cov > 0.0 {
                        result = area.draw_pixel(p, &t.color.mix(f64::from(cov.min(1.0))));
                    }
                });
            }
            u += f.h_advance(id);
        }
        result?;
        Ok(())
    }

    /// Text on a white box, readable over lines.
    fn label(&self, area: &DrawingArea<DB, Shift>, s: &str, at: (i32, i32), t: Text) -> anyhow::Result<()> {
        let (w, h) = self.measure(s, &t);
        let (w, h) = (w.ceil() as i32, h.ceil() as i32);
        let u0 = match t.h {
            HPos::Left => 0,
            HPos::Center => -w / 2,
            HPos::Right => -w,
        };
        let v0 = match t.v {
            VPos::Top => 0,
            VPos::Center => -h / 2,
            VPos::Bottom => -h,
        };
        let (a, b) = ((u0 - 2, v0 - 1), (u0 + w + 2, v0 + h + 1));
        let rect = if t.up {
            [(at.0 + a.1, at.1 - b.0), (at.0 + b.1, at.1 - a.0)]
        } else {
            [(at.0 + a.0, at.1 + a.1), (at.0 + b.0, at.1 + b.1)]
        };
        area.draw(&Rectangle::new(rect, WHITE.mix(0.85).filled()))?;
        self.text(area, s, at, t)
    }

    /// Draws the title band and returns the rest of the figure.
    fn titled(&self, run: &RunData, what: &str) -> anyhow::Result<DrawingArea<DB, Shift>> {
        let (band, rest) = self.root.split_vertically(TITLE_H);
        let w = band.dim_in_pixel().0 as i32;
        self.text(
            &band,
            &format!("{}: {what}", run.name),
            (w / 2, 10),
            Text::new(24.0).bold().at(HPos::Center, VPos::Top),
        )?;
        let mut sub = run.description.clone();
        if let Some(m) = &run.safety_mode {
            sub += &format!("   (safety mode: {m})");
        }
        self.text(&band, &sub, (w / 2, 40), Text::new(15.0).color(GREY).at(HPos::Center, VPos::Top))?;
        Ok(rest)
    }
}

// ---------------------------------------------------------------------------------------------
// Legends

/// A legend swatch.
#[derive(Debug, Clone, Copy)]
enum Swatch {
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

struct Entry {
    swatch: Swatch,
    text: String,
}

fn entry(swatch: Swatch, text: impl Into<String>) -> Entry {
    Entry { swatch, text: text.into() }
}

fn heading(text: impl Into<String>) -> Entry {
    entry(Swatch::Heading, text)
}

fn note(text: impl Into<String>) -> Entry {
    entry(Swatch::Note, text)
}

/// Draws `entries` top-down in the legend column `area`, from `top` px.
fn legend<DB: DrawingBackend>(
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

fn close(mut pts: Vec<(i32, i32)>) -> Vec<(i32, i32)> {
    if let Some(&p) = pts.first() {
        pts.push(p);
    }
    pts
}

/// A triangle of `len` px pointing along `theta` (math angle, y up), centred at `c`.
fn triangle_px(c: (i32, i32), theta: f64, len: f64) -> Vec<(i32, i32)> {
    let (s, co) = theta.sin_cos();
    let (dx, dy) = (co, -s); // pixel y points down
    let (px, py) = (-dy, dx);
    let at = |a: f64, b: f64| {
        ((f64::from(c.0) + a * dx + b * px).round() as i32, (f64::from(c.1) + a * dy + b * py).round() as i32)
    };
    vec![at(0.6 * len, 0.0), at(-0.4 * len, 0.36 * len), at(-0.4 * len, -0.36 * len)]
}

fn cross<DB: DrawingBackend>(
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
fn dashed_px<DB: DrawingBackend>(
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
// Data helpers

/// Polylines of data points, broken where data is missing.
type Lines = Vec<Vec<(f64, f64)>>;

/// Lines of the points `f(k)` for every `stride`-th k < n (at most MAX_POINTS, and always the
/// last one), broken where a coordinate is not finite.
fn points(n: usize, f: impl Fn(usize) -> (f64, f64)) -> Lines {
    let stride = n.div_ceil(MAX_POINTS).max(1);
    let last = (n > 0 && (n - 1) % stride != 0).then(|| n - 1);
    let mut out = vec![Vec::new()];
    for k in (0..n).step_by(stride).chain(last) {
        let p = f(k);
        if p.0.is_finite() && p.1.is_finite() {
            if let Some(line) = out.last_mut() {
                line.push(p);
            }
        } else if out.last().is_some_and(|l| !l.is_empty()) {
            out.push(Vec::new());
        }
    }
    out.retain(|l| !l.is_empty());
    out
}

/// [`points`] `(t_k, f(k))`.
fn series(t: &[f64], f: impl Fn(usize) -> f64) -> Lines {
    points(t.len(), |k| (t[k], f(k)))
}

/// Cuts the parts of `lines` above `hi` out (interpolating at the crossings).
fn clip_above(lines: &[Vec<(f64, f64)>], hi: f64) -> Lines {
    let mut out = Vec::new();
    let cross = |a: (f64, f64), b: (f64, f64)| (a.0 + (b.0 - a.0) * (hi - a.1) / (b.1 - a.1), hi);
    for line in lines {
        let mut cur: Vec<(f64, f64)> = Vec::new();
        let mut prev: Option<(f64, f64)> = None;
        for &p in line {
            match prev {
                Some(q) => match (q.1 <= hi, p.1 <= hi) {
                    (true, true) => cur.push(p),
                    (true, false) => {
                        cur.push(cross(q, p));
                        out.push(std::mem::take(&mut cur));
                    }
                    (false, true) => {
                        cur.push(cross(q, p));
                        cur.push(p);
                    }
                    (false, false) => {}
                },
                None if p.1 <= hi => cur.push(p),
                None => {}
            }
            prev = Some(p);
        }
        out.push(cur);
    }
    out.retain(|l| l.len() > 1);
    out
}

fn max_of<'a>(lines: impl IntoIterator<Item = &'a Vec<(f64, f64)>>) -> f64 {
    lines.into_iter().flatten().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max)
}

fn min_positive_of<'a>(lines: impl IntoIterator<Item = &'a Vec<(f64, f64)>>) -> f64 {
    lines.into_iter().flatten().map(|p| p.1).filter(|v| *v > 0.0).fold(f64::INFINITY, f64::min)
}

/// A linear range from 0 to a little above `max` (at least `floor`).
fn zero_to(max: f64, floor: f64) -> Range<f64> {
    let top = if max.is_finite() { max.max(floor) } else { floor };
    0.0..top * 1.08
}

/// A log range of whole decades covering `lo..hi` (`lo` no smaller than `floor`), with a
/// decade of room below `lo` so values at the floor are not on the axis.
fn decades(lo: f64, hi: f64, floor: f64) -> Range<f64> {
    let hi = if hi.is_finite() && hi > 0.0 { hi } else { 1.0 };
    let lo = if lo.is_finite() && lo > 0.0 { lo.max(floor) } else { floor }.min(hi / 10.0);
    10f64.powf((lo.log10() + 1e-9).floor() - 1.0)..10f64.powf((hi.log10() - 1e-9).ceil())
}

/// The smallest "nice" interval (1, 2 or 5 × 10^k) of at least `x`.
fn nice_step(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [1.0, 2.0, 5.0, 10.0].into_iter().map(|m| m * p).find(|s| *s >= x * (1.0 - 1e-9)).unwrap_or(10.0 * p)
}

/// A tick value with no trailing zeros.
fn fmt_tick(v: f64) -> String {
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

type Chart<'a, DB, Y> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>;

/// Axis descriptions and tick counts of a chart.
struct Axes<'s> {
    x_desc: Option<&'s str>,
    y_desc: &'s str,
    x_ticks: usize,
    y_ticks: usize,
    /// Room above the plotting area (px) for labels.
    top: u32,
}

impl<'s> Axes<'s> {
    fn new(y_desc: &'s str, x_desc: Option<&'s str>, y_ticks: usize) -> Self {
        Self { x_desc, y_desc, x_ticks: 12, y_ticks, top: 0 }
    }
}

fn chart_builder<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, top: u32) -> ChartBuilder<'_, '_, DB> {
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

/// Tick labels and axis descriptions of `chart`, built on `panel`.
fn tick_labels<DB, Y>(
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
fn time_chart<'a, DB: DrawingBackend>(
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
fn log_chart<'a, DB: DrawingBackend>(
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
fn pixels<DB: DrawingBackend, Y: Ranged<ValueType = f64>>(
    chart: &Chart<'_, DB, Y>,
) -> (DrawingArea<DB, Shift>, (i32, i32)) {
    let area = chart.plotting_area().strip_coord_spec();
    let base = area.get_base_pixel();
    (area, base)
}

/// Draws `lines` (data coordinates) on `chart`.
fn plot_lines<DB, Y>(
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
fn hline<DB, Y>(chart: &Chart<'_, DB, Y>, y: f64, c: RGBColor, d: Dash) -> anyhow::Result<()>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
    Y: Ranged<ValueType = f64>,
{
    let t = chart.x_range();
    plot_lines(chart, &[vec![(t.start, y), (t.end, y)]], c, 1, d)
}

/// The chart column and the legend column of a figure body.
fn columns<DB: DrawingBackend>(body: &DrawingArea<DB, Shift>) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
    let w = body.dim_in_pixel().0;
    body.split_horizontally(w.saturating_sub(LEGEND_W))
}

/// Two panels, one above the other.
fn two_panels<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> (DrawingArea<DB, Shift>, DrawingArea<DB, Shift>) {
    let h = area.dim_in_pixel().1;
    area.split_vertically(h / 2)
}

/// Line width of follower `i` where followers' lines often coincide: earlier ones wider.
fn layered_width(run: &RunData, i: usize) -> u32 {
    let n = run.robots.len();
    (2 + 2 * (n - 1 - i) as u32).min(8)
}

fn follower_entries(run: &RunData, with_settle: bool) -> Vec<Entry> {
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

fn centred_note<DB: DrawingBackend>(fig: &Fig<'_, DB>, area: &DrawingArea<DB, Shift>, s: &str) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    fig.text(area, s, (w as i32 / 2, h as i32 / 2), Text::new(20.0).color(GREY).at(HPos::Center, VPos::Center))
}

// ---------------------------------------------------------------------------------------------
// (a) Trajectories (Figs. 4, 6, 8)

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
fn trajectories_size(run: &RunData) -> (u32, u32) {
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

fn trajectories<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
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

// ---------------------------------------------------------------------------------------------
// (b) Estimation errors (Figs. 5a, 7a)

fn estimation_errors<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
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

// ---------------------------------------------------------------------------------------------
// (c) Deviations (Figs. 5b, 7b)

fn deviations<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData, log: bool) -> anyhow::Result<()>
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

// ---------------------------------------------------------------------------------------------
// (d) Shape: φ_i and l_i with the IOAA events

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

fn shape<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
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

// ---------------------------------------------------------------------------------------------
// (e) Distances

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

fn distances<DB: DrawingBackend>(fig: &Fig<'_, DB>, run: &RunData) -> anyhow::Result<()>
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
    fn dashes_cover_the_on_parts_only() {
        let segs = dash_segments([(0.0, 0.0), (10.0, 0.0), (26.0, 0.0)].into_iter(), 8.0, 5.0);
        let spans: Vec<(f64, f64)> = segs.iter().map(|s| (s[0].0, s[s.len() - 1].0)).collect();
        assert_eq!(spans, vec![(0.0, 8.0), (13.0, 21.0)]);
    }

    #[test]
    fn clipping_interpolates_at_the_cut() {
        let out = clip_above(&[vec![(0.0, 0.0), (1.0, 2.0), (2.0, 0.0)]], 1.0);
        assert_eq!(out, vec![vec![(0.0, 0.0), (0.5, 1.0)], vec![(1.5, 1.0), (2.0, 0.0)]]);
    }

    #[test]
    fn series_keeps_the_last_point_and_breaks_at_nan() {
        let t: Vec<f64> = (0..10).map(f64::from).collect();
        let s = series(&t, |k| if k == 4 { f64::NAN } else { k as f64 });
        assert_eq!(s.len(), 2);
        assert_eq!(s[1].last(), Some(&(9.0, 9.0)));
    }

    #[test]
    fn wrapping_breaks_at_spaces_and_after_joining_plus() {
        let fits = |s: &str| s.chars().count() <= 28;
        let lines = wrap_text("→ raise_phi1+lower_phi2+remark2_increase_l2", fits);
        assert_eq!(lines, vec!["→ raise_phi1+lower_phi2+", "remark2_increase_l2"]);
        let lines = wrap_text("the slot p_d = p_l\u{a0}+\u{a0}l·(cos,\u{a0}sin)(θ_l\u{a0}+\u{a0}φ)", fits);
        assert_eq!(lines, vec!["the slot p_d =", "p_l\u{a0}+\u{a0}l·(cos,\u{a0}sin)(θ_l\u{a0}+\u{a0}φ)"]);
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

    #[test]
    fn nearby_events_share_a_label() {
        let e = |t: f64, d: &str| Event { t, obstacle: 0, kind: "detected".into(), decision: d.into() };
        let events = [e(8.30, "raise_phi1"), e(8.33, "single_column"), e(16.0, "nominal"), e(16.0, "nominal")];
        let groups = group_events(&events, 0.1);
        assert_eq!(groups.len(), 2);
        assert_eq!(group_label(&groups[0]), "raise_phi1 → single_column");
        assert_eq!(group_label(&groups[1]), "nominal");
    }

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
