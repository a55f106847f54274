//! Text for the PNG figures: a drawing backend that forwards everything to the bitmap backend
//! except text, which it lays out with ab_glyph itself.
//!
//! Why: plotters 0.3.7's ab_glyph text drawing places each glyph's ink at the pen position,
//! dropping the glyph's left side bearing (`px_bounds().min.x`), so letters crowd or gap
//! unevenly ("cycles" reads "cyd es"). Here each glyph is positioned at pen + kerning by
//! ab_glyph and drawn where its own bounds say, which is the standard ab_glyph layout. The
//! layout box, anchors and rotation are plotters' (`layout_box`, `anchor`, `transform`), so
//! text lands where the chart code placed it.

use ab_glyph::{Font, FontRef, ScaleFont, point};
use plotters::backend::DrawingBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
};

/// The face every figure uses (registered with plotters under the same bytes).
pub(super) const FACE: &[u8] = epaint_default_fonts::UBUNTU_LIGHT;

fn face() -> &'static FontRef<'static> {
    static FACE_REF: std::sync::OnceLock<FontRef<'static>> = std::sync::OnceLock::new();
    FACE_REF.get_or_init(|| FontRef::try_from_slice(FACE).expect("the embedded face parses"))
}

/// `inner` with its text drawn by ab_glyph's own layout.
pub(super) struct GlyphText<B>(pub(super) B);

impl<B: DrawingBackend> DrawingBackend for GlyphText<B> {
    type ErrorType = B::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.0.get_size()
    }

    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.ensure_prepared()
    }

    fn present(&mut self) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.present()
    }

    fn draw_pixel(
        &mut self,
        point: BackendCoord,
        color: BackendColor,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_pixel(point, color)
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_line(from, to, style)
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.draw_rect(upper_left, bottom_right, style, fill)
    }

    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        self.0.blit_bitmap(pos, size, src)
    }

    fn draw_text<TStyle: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &TStyle,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<Self::ErrorType>> {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        // The box plotters laid the text out in, and the anchor within it (as plotters'
        // default `draw_text`).
        let ((min_x, min_y), (max_x, max_y)) = style
            .layout_box(text)
            .map_err(|e| DrawingErrorKind::FontError(Box::new(e)))?;
        let (width, height) = (max_x - min_x, max_y - min_y);
        let dx = match style.anchor().h_pos {
            HPos::Left => 0,
            HPos::Right => -width,
            HPos::Center => -width / 2,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0,
            VPos::Center => -height / 2,
            VPos::Bottom => -height,
        };
        let font = face().as_scaled(style.size() as f32);
        // Capital letters centred in the box: baseline half a cap height below its middle.
        let cap_px = font
            .outline_glyph(font.scaled_glyph('H'))
            .map_or(0.7 * style.size() as f32, |g| g.px_bounds().height());
        let baseline = (height as f32 + cap_px) / 2.0;
        let transform = style.transform();
        let (w, h) = self.get_size();
        let mut pen = 0.0f32;
        let mut previous = None;
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = previous {
                pen += font.kern(p, id);
            }
            previous = Some(id);
            let glyph = id.with_scale_and_position(font.scale(), point(pen, baseline));
            pen += font.h_advance(id);
            let Some(outline) = font.outline_glyph(glyph) else {
                continue;
            };
            let bounds = outline.px_bounds();
            let mut result = Ok(());
            outline.draw(|gx, gy, coverage| {
                if result.is_err() || coverage <= 0.0 {
                    return;
                }
                let local = (
                    bounds.min.x as i32 + gx as i32 + dx,
                    bounds.min.y as i32 + gy as i32 + dy,
                );
                let (x, y) = transform.transform(local.0, local.1);
                let (x, y) = (pos.0 + x, pos.1 + y);
                if x >= 0 && x < w as i32 && y >= 0 && y < h as i32 {
                    let ink = BackendColor {
                        alpha: color.alpha * f64::from(coverage.min(1.0)),
                        rgb: color.rgb,
                    };
                    result = self.0.draw_pixel((x, y), ink);
                }
            });
            result?;
        }
        Ok(())
    }
}
