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

use anyhow::{Context, bail};
use plotters::prelude::*;
use std::path::{Path, PathBuf};

mod axes;
mod data;
mod deviations;
mod distances;
mod estimation_errors;
mod marks;
mod shape;
mod text;
mod trajectories;

pub use data::RunData;
use deviations::deviations;
use distances::distances;
use estimation_errors::estimation_errors;
use shape::shape;
use text::{Fig, fonts};
use trajectories::{trajectories, trajectories_size};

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
