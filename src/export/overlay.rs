//! Overlays drawn on the CPU onto a read-back frame: text lines (flexion angle, protocol
//! step and phase) at the top left and colour legends (ligament tension, contact
//! penetration) at the bottom right, each on a translucent dark panel.
//!
//! Font: Noto Sans Mono pre-rasterised at 16 and 24 px (crate `noto-sans-mono-bitmap`):
//! anti-aliased 8-bit coverage as const data, no font file to ship or load, no rasteriser,
//! no dependencies, and the same pixels on every machine (golden images stay stable). ab_glyph
//! would need a TTF shipped beside the binary and a rasteriser; font8x8 is 1-bit at 8 px and
//! looks blocky when scaled. A monospace font also makes layout arithmetic exact.
//!
//! Legend bars use the CPU twin of the shader's colormap ([`Colormap::srgb8`]), column `i`
//! of a bar `w` pixels wide showing t = i / (w − 1) of the scale, so a legend and the
//! rendered colours agree to the 8-bit value.

use image::{Rgba, RgbaImage};
use noto_sans_mono_bitmap::{FontWeight, RasterHeight, get_raster, get_raster_width};

use crate::render::Colormap;

/// Text colour, 8-bit sRGB.
pub const TEXT_SRGB: [u8; 3] = [240, 240, 240];
/// Panel colour behind overlays, 8-bit sRGB, and its opacity.
pub const PANEL_SRGB: [u8; 3] = [0, 0, 0];
pub const PANEL_ALPHA: f32 = 0.55;

/// A pixel rectangle: left, top, width, height.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Rect {
    pub fn contains(&self, x: u32, y: u32) -> bool {
        x >= self.x && y >= self.y && x < self.x + self.width && y < self.y + self.height
    }
}

/// One of the two fixed text sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Font {
    height: RasterHeight,
}

impl Font {
    /// 16 px text below 600 px of image height, 24 px from there (about 3 % of 720 p).
    pub fn for_image_height(height: u32) -> Font {
        Font {
            height: if height < 600 {
                RasterHeight::Size16
            } else {
                RasterHeight::Size24
            },
        }
    }

    /// Line height, px.
    pub fn line_height(&self) -> u32 {
        self.height.val() as u32
    }

    /// Advance of one character, px (monospace).
    pub fn char_width(&self) -> u32 {
        get_raster_width(FontWeight::Regular, self.height) as u32
    }

    /// Width of `text` in px.
    pub fn text_width(&self, text: &str) -> u32 {
        self.char_width() * text.chars().count() as u32
    }
}

/// Blend `color` over the pixel at (x, y) with opacity `alpha` in [0, 1] (in sRGB values,
/// as the eye sees them); pixels outside the image are skipped.
fn blend(image: &mut RgbaImage, x: u32, y: u32, color: [u8; 3], alpha: f32) {
    if x >= image.width() || y >= image.height() || alpha <= 0.0 {
        return;
    }
    let p = image.get_pixel_mut(x, y);
    for c in 0..3 {
        let mixed = f32::from(p[c]) * (1.0 - alpha) + f32::from(color[c]) * alpha;
        p[c] = mixed.round().clamp(0.0, 255.0) as u8;
    }
}

fn fill(image: &mut RgbaImage, rect: Rect, color: [u8; 3], alpha: f32) {
    for y in rect.y..rect.y + rect.height {
        for x in rect.x..rect.x + rect.width {
            blend(image, x, y, color, alpha);
        }
    }
}

/// Draw `text` with its top-left corner at (x, y); a character the font lacks is drawn as
/// `?`. Returns the box the text occupies.
pub fn draw_text(image: &mut RgbaImage, x: u32, y: u32, text: &str, font: Font) -> Rect {
    let advance = font.char_width();
    for (i, c) in text.chars().enumerate() {
        let Some(glyph) = get_raster(c, FontWeight::Regular, font.height)
            .or_else(|| get_raster('?', FontWeight::Regular, font.height))
        else {
            continue;
        };
        let left = x + i as u32 * advance;
        for (row, coverage) in glyph.rows().enumerate() {
            for (col, &a) in coverage.iter().enumerate() {
                blend(
                    image,
                    left + col as u32,
                    y + row as u32,
                    TEXT_SRGB,
                    f32::from(a) / 255.0,
                );
            }
        }
    }
    Rect {
        x,
        y,
        width: font.text_width(text),
        height: font.line_height(),
    }
}

/// A colour scale from 0 to `max` in `unit`, with a swatch for the value that is not on
/// the scale (slack ligament, no contact).
#[derive(Debug, Clone, PartialEq)]
pub struct Legend {
    pub title: String,
    pub max: f32,
    pub unit: &'static str,
    /// Label and 8-bit sRGB colour of the off-scale swatch.
    pub swatch: Option<(&'static str, [u8; 3])>,
}

/// Where a legend's parts landed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LegendLayout {
    pub panel: Rect,
    /// The colour bar: column `i` shows t = i / (width − 1) of the scale.
    pub bar: Rect,
    pub swatch: Option<Rect>,
}

/// A scale's end value as printed: no decimals from 100, one from 10, two below; no
/// trailing zeros.
pub fn format_value(v: f32) -> String {
    let digits = if v >= 100.0 {
        0
    } else if v >= 10.0 {
        1
    } else {
        2
    };
    let text = format!("{v:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

impl Legend {
    fn max_label(&self) -> String {
        format!("{} {}", format_value(self.max), self.unit)
    }

    /// Panel size for `font`: title, bar, end labels and swatch rows.
    fn size(&self, font: Font) -> (u32, u32) {
        let (pad, line) = (padding(font), font.line_height());
        let bar_width = bar_width(font);
        let text = [
            font.text_width(&self.title),
            bar_width,
            font.text_width(&format!("0  {}", self.max_label())),
            self.swatch
                .map_or(0, |(label, _)| line + pad + font.text_width(label)),
        ]
        .into_iter()
        .max()
        .unwrap_or(0);
        // Title, bar, end labels, swatch.
        let text_rows = if self.swatch.is_some() { 3 } else { 2 };
        (
            text + 2 * pad,
            text_rows * line + bar_height(font) + 2 * pad,
        )
    }

    /// Draw the legend with its panel's top-left corner at (x, y).
    pub fn draw(&self, image: &mut RgbaImage, x: u32, y: u32, font: Font) -> LegendLayout {
        let (width, height) = self.size(font);
        let (pad, line) = (padding(font), font.line_height());
        let panel = Rect {
            x,
            y,
            width,
            height,
        };
        fill(image, panel, PANEL_SRGB, PANEL_ALPHA);
        let left = x + pad;
        let mut top = y + pad;
        draw_text(image, left, top, &self.title, font);
        top += line;
        let bar = Rect {
            x: left,
            y: top + pad / 2,
            width: bar_width(font),
            height: bar_height(font) - pad,
        };
        for i in 0..bar.width {
            let t = i as f32 / (bar.width - 1) as f32;
            fill(
                image,
                Rect {
                    x: bar.x + i,
                    width: 1,
                    ..bar
                },
                Colormap::Turbo.srgb8(t),
                1.0,
            );
        }
        top += bar_height(font);
        draw_text(image, left, top, "0", font);
        let max_label = self.max_label();
        let label_width = font.text_width(&max_label);
        draw_text(
            image,
            (bar.x + bar.width).saturating_sub(label_width),
            top,
            &max_label,
            font,
        );
        top += line;
        let swatch = self.swatch.map(|(label, color)| {
            let swatch = Rect {
                x: left,
                y: top + pad / 2,
                width: line - pad,
                height: line - pad,
            };
            fill(image, swatch, color, 1.0);
            draw_text(image, left + line + pad, top, label, font);
            swatch
        });
        LegendLayout { panel, bar, swatch }
    }
}

fn padding(font: Font) -> u32 {
    font.line_height() / 3
}

fn bar_width(font: Font) -> u32 {
    16 * font.char_width()
}

fn bar_height(font: Font) -> u32 {
    font.line_height()
}

/// Text lines and legends for one frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Overlay {
    /// Drawn top-left, one per line.
    pub lines: Vec<String>,
    /// Drawn bottom-right, stacked upwards in order.
    pub legends: Vec<Legend>,
}

/// Where an overlay's parts landed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OverlayLayout {
    /// One box per text line.
    pub lines: Vec<Rect>,
    pub legends: Vec<LegendLayout>,
}

impl Overlay {
    /// Draw onto `image` at the size its height calls for ([`Font::for_image_height`]).
    pub fn draw(&self, image: &mut RgbaImage) -> OverlayLayout {
        let font = Font::for_image_height(image.height());
        let (pad, line) = (padding(font), font.line_height());
        let mut layout = OverlayLayout::default();
        if !self.lines.is_empty() {
            let width = self
                .lines
                .iter()
                .map(|l| font.text_width(l))
                .max()
                .unwrap_or(0);
            let panel = Rect {
                x: pad,
                y: pad,
                width: width + 2 * pad,
                height: self.lines.len() as u32 * line + 2 * pad,
            };
            fill(image, panel, PANEL_SRGB, PANEL_ALPHA);
            for (i, text) in self.lines.iter().enumerate() {
                let rect = draw_text(image, 2 * pad, 2 * pad + i as u32 * line, text, font);
                layout.lines.push(rect);
            }
        }
        let mut bottom = image.height().saturating_sub(pad);
        for legend in &self.legends {
            let (width, height) = legend.size(font);
            let x = image.width().saturating_sub(pad + width);
            let y = bottom.saturating_sub(height);
            layout.legends.push(legend.draw(image, x, y, font));
            bottom = y.saturating_sub(pad);
        }
        layout
    }
}

/// The pixel of `image` at (x, y) as 8-bit sRGB.
pub fn rgb(image: &RgbaImage, x: u32, y: u32) -> [u8; 3] {
    let Rgba([r, g, b, _]) = *image.get_pixel(x, y);
    [r, g, b]
}

#[cfg(test)]
mod tests {
    use super::*;

    const GROUND: [u8; 3] = [28, 32, 40];

    fn blank(width: u32, height: u32) -> RgbaImage {
        RgbaImage::from_pixel(width, height, Rgba([GROUND[0], GROUND[1], GROUND[2], 255]))
    }

    #[test]
    fn legend_bar_columns_are_the_cpu_colormap() {
        let mut image = blank(640, 480);
        let legend = Legend {
            title: "ligament tension".into(),
            max: 350.0,
            unit: "N",
            swatch: Some(("slack", [140, 140, 140])),
        };
        let font = Font::for_image_height(480);
        let layout = legend.draw(&mut image, 300, 200, font);
        let bar = layout.bar;
        assert_eq!(bar.width, 16 * font.char_width());
        assert!(bar.height >= 4, "{bar:?}");
        for i in [
            0,
            1,
            bar.width / 4,
            bar.width / 2,
            bar.width - 2,
            bar.width - 1,
        ] {
            let t = i as f32 / (bar.width - 1) as f32;
            for y in [bar.y, bar.y + bar.height / 2, bar.y + bar.height - 1] {
                assert_eq!(
                    rgb(&image, bar.x + i, y),
                    Colormap::Turbo.srgb8(t),
                    "column {i}"
                );
            }
        }
        // Ends: the scale's bright blue at 0, its red at the maximum (colormap::TURBO_RANGE).
        assert_eq!(rgb(&image, bar.x, bar.y), [70, 102, 236]);
        assert_eq!(rgb(&image, bar.x + bar.width - 1, bar.y), [204, 47, 13]);
        let swatch = layout.swatch.unwrap();
        assert_eq!(
            rgb(
                &image,
                swatch.x + swatch.width / 2,
                swatch.y + swatch.height / 2
            ),
            [140, 140, 140]
        );
        // Outside the panel nothing changed; inside, away from the bar and text, the panel
        // darkened the ground by PANEL_ALPHA.
        let panel = layout.panel;
        assert_eq!(rgb(&image, panel.x - 1, panel.y), GROUND);
        assert_eq!(
            rgb(&image, panel.x + panel.width, panel.y + panel.height),
            GROUND
        );
        let darkened = GROUND.map(|c| (f32::from(c) * (1.0 - PANEL_ALPHA)).round() as u8);
        assert_eq!(rgb(&image, panel.x + 1, panel.y + 1), darkened);
    }

    #[test]
    fn text_ink_lands_inside_its_box_and_only_there() {
        let mut image = blank(200, 60);
        let font = Font::for_image_height(60);
        let rect = draw_text(&mut image, 20, 10, "flexion 45.0°", font);
        assert_eq!(rect.width, 13 * font.char_width());
        assert_eq!(rect.height, 16);
        let inked = |r: Rect| {
            image
                .enumerate_pixels()
                .filter(|&(x, y, _)| r.contains(x, y))
                .filter(|&(x, y, _)| rgb(&image, x, y) != GROUND)
                .count()
        };
        let everywhere = inked(Rect {
            x: 0,
            y: 0,
            width: 200,
            height: 60,
        });
        assert_eq!(inked(rect), everywhere, "ink outside the text box");
        assert!(everywhere > 100, "only {everywhere} inked pixels");
        // Each character cell holds ink except the space (the 8th character).
        let cell = |i: u32| Rect {
            x: rect.x + i * font.char_width(),
            width: font.char_width(),
            ..rect
        };
        for i in 0..13 {
            assert_eq!(inked(cell(i)) == 0, i == 7, "character {i}");
        }
        // The stem of 'l' (2nd character) is nearly full text colour somewhere.
        let brightest = (0..font.char_width())
            .flat_map(|dx| (0..16).map(move |dy| (dx, dy)))
            .map(|(dx, dy)| rgb(&image, cell(1).x + dx, rect.y + dy)[0])
            .max()
            .unwrap();
        assert!(brightest > 200, "{brightest}");
        // The degree sign is in the font (latin-1 supplement), not the '?' fallback.
        let mut a = blank(40, 20);
        let mut b = blank(40, 20);
        draw_text(&mut a, 0, 0, "°", font);
        draw_text(&mut b, 0, 0, "?", font);
        assert_ne!(a, b);
    }

    #[test]
    fn overlay_puts_text_top_left_and_legends_bottom_right() {
        let mut image = blank(1280, 720);
        let overlay = Overlay {
            lines: vec!["flexion 45.0°".into(), "step 10 of 0–90 · flexing".into()],
            legends: vec![
                Legend {
                    title: "penetration".into(),
                    max: 0.5,
                    unit: "mm",
                    swatch: None,
                },
                Legend {
                    title: "ligament tension".into(),
                    max: 120.0,
                    unit: "N",
                    swatch: Some(("slack", [140, 140, 140])),
                },
            ],
        };
        let layout = overlay.draw(&mut image);
        assert_eq!(layout.lines.len(), 2);
        assert_eq!(layout.lines[0].height, 24, "24 px text at 720 p");
        assert!(layout.lines[0].x < 40 && layout.lines[0].y < 40);
        assert!(layout.lines[1].y > layout.lines[0].y);
        let [first, second] = [layout.legends[0].panel, layout.legends[1].panel];
        assert!(first.x + first.width > 1240 && first.y + first.height > 680);
        assert!(second.y + second.height < first.y, "stacked upwards");
        let bar = layout.legends[0].bar;
        let t = (bar.width / 2) as f32 / (bar.width - 1) as f32;
        assert_eq!(
            rgb(&image, bar.x + bar.width / 2, bar.y),
            Colormap::Turbo.srgb8(t)
        );
        assert_eq!(rgb(&image, 640, 360), GROUND, "the middle stays clear");
    }

    #[test]
    fn values_print_with_few_digits() {
        assert_eq!(format_value(350.0), "350");
        assert_eq!(format_value(12.5), "12.5");
        assert_eq!(format_value(0.5), "0.5");
        assert_eq!(format_value(0.126), "0.13");
        assert_eq!(format_value(250.4), "250");
        assert_eq!(format_value(2.0), "2");
    }
}
