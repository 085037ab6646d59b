//! Text: the embedded DejaVu Sans faces, rasterised with `ab_glyph` in PNGs and `<text>` in SVGs.

use super::data::RunData;
use super::{FAMILY, GREY, INK, TITLE_H};
use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use anyhow::anyhow;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// The embedded faces.
pub(super) struct Fonts {
    regular: FontRef<'static>,
    bold: FontRef<'static>,
}

/// Loads the embedded faces and registers them with plotters (for its SVG text layout), once.
pub(super) fn fonts() -> anyhow::Result<&'static Fonts> {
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
pub(super) struct Text {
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
    pub(super) fn new(size: f32) -> Self {
        Self { size, bold: false, color: INK, h: HPos::Left, v: VPos::Top, up: false }
    }
    pub(super) fn bold(self) -> Self {
        Self { bold: true, ..self }
    }
    pub(super) fn color(self, color: RGBColor) -> Self {
        Self { color, ..self }
    }
    pub(super) fn at(self, h: HPos, v: VPos) -> Self {
        Self { h, v, ..self }
    }
    pub(super) fn up(self) -> Self {
        Self { up: true, ..self }
    }
}

/// A figure being drawn: its root area, the fonts, and whether text is vector (`<text>`).
pub(super) struct Fig<'a, DB: DrawingBackend> {
    pub(super) root: &'a DrawingArea<DB, Shift>,
    pub(super) fonts: &'static Fonts,
    pub(super) vector: bool,
}

impl<DB: DrawingBackend> Fig<'_, DB>
where
    DB::ErrorType: 'static,
{
    fn face(&self, t: &Text) -> &FontRef<'static> {
        if t.bold { &self.fonts.bold } else { &self.fonts.regular }
    }

    /// Width and height of `s` in px (unrotated).
    pub(super) fn measure(&self, s: &str, t: &Text) -> (f32, f32) {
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
    pub(super) fn text(&self, area: &DrawingArea<DB, Shift>, s: &str, at: (i32, i32), t: Text) -> anyhow::Result<()> {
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
    pub(super) fn label(&self, area: &DrawingArea<DB, Shift>, s: &str, at: (i32, i32), t: Text) -> anyhow::Result<()> {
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
    pub(super) fn titled(&self, run: &RunData, what: &str) -> anyhow::Result<DrawingArea<DB, Shift>> {
        let (band, rest) = self.root.split_vertically(TITLE_H);
        let w = band.dim_in_pixel().0 as i32;
        // A narrow figure (an eight-follower wedge's tall run) cut its title off at both sides.
        let room = (w - 2 * TITLE_PAD).max(1) as f32;
        let fit = |s: &str, t: Text| Text { size: fitted_size(t.size, self.measure(s, &t).0, room), ..t };
        let title = format!("{}: {what}", run.name);
        self.text(&band, &title, (w / 2, 10), fit(&title, Text::new(24.0).bold().at(HPos::Center, VPos::Top)))?;
        let mut sub = run.description.clone();
        if let Some(m) = &run.safety_mode {
            sub += &format!("   (safety mode: {m})");
        }
        self.text(&band, &sub, (w / 2, 40), fit(&sub, Text::new(15.0).color(GREY).at(HPos::Center, VPos::Top)))?;
        Ok(rest)
    }
}

/// Space (px) kept clear of a title at either side of the figure.
const TITLE_PAD: i32 = 8;

/// The smallest size (px) a title shrinks to.
const TITLE_MIN_PX: f32 = 9.0;

/// The font size at which text `width` px wide at `size` fits in `room` px (text width scales
/// with the size), never above `size` nor below [`TITLE_MIN_PX`].
fn fitted_size(size: f32, width: f32, room: f32) -> f32 {
    if width <= room || width <= 0.0 { size } else { (size * room / width).max(TITLE_MIN_PX.min(size)) }
}

pub(super) fn centred_note<DB: DrawingBackend>(
    fig: &Fig<'_, DB>,
    area: &DrawingArea<DB, Shift>,
    s: &str,
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    fig.text(area, s, (w as i32 / 2, h as i32 / 2), Text::new(20.0).color(GREY).at(HPos::Center, VPos::Center))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_title_wider_than_its_figure_shrinks_to_fit() {
        assert_eq!(fitted_size(24.0, 500.0, 700.0), 24.0);
        assert!((fitted_size(24.0, 900.0, 744.0) * 900.0 / 24.0 - 744.0).abs() < 1e-3);
        assert_eq!(fitted_size(24.0, 10_000.0, 100.0), TITLE_MIN_PX);
        // The text really fits at that size: its width is proportional to the size.
        let fonts = fonts().unwrap_or_else(|e| panic!("{e}"));
        let s = "branch-b1 (wedge of 8) field 0 (seed 777): trajectories in the x-y plane";
        let width = |size: f32| {
            let f = fonts.bold.as_scaled(PxScale::from(size));
            s.chars().map(|c| f.h_advance(f.glyph_id(c))).sum::<f32>()
        };
        let size = fitted_size(24.0, width(24.0), 744.0);
        assert!(size < 24.0 && width(size) <= 744.0 + 0.5, "{size} px: {} px", width(size));
    }
}
