//! Colormaps for scalar fields (contact penetration, ligament tension): the CPU twin of
//! `shaders/colormap.wgsl`.
//!
//! Keep in sync with `shaders/colormap.wgsl`: the same polynomial coefficients and the same
//! clamping. The GPU evaluates the colormap per fragment; this twin serves legends, CSV/plot
//! colours and the test that checks the shader against it.

/// A colormap from a scalar in [0, 1] to a colour. Values outside are clamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Colormap {
    /// Turbo (Mikhailov 2019): perceptually ordered rainbow, blue → green → red, on
    /// [`TURBO_RANGE`] of the full map so that both ends stand out from the dark background.
    #[default]
    Turbo,
}

/// The part of Turbo a scale spans: t = 0 is Turbo(0.12), a bright blue, and t = 1 is
/// Turbo(0.87), a red, instead of Turbo's near-black ends (Turbo(0) = (35, 23, 27) on the
/// (28, 32, 40) background is a contrast of 1.06:1, invisible). Both ends have at least the
/// 3:1 contrast WCAG 2.1 asks of graphics (success criterion 1.4.11) against
/// [`BACKGROUND_SRGB`](super::scene::BACKGROUND_SRGB): 3.4:1 and 3.1:1. Keep in sync with
/// `TURBO_RANGE` in `shaders/colormap.wgsl`.
pub const TURBO_RANGE: [f32; 2] = [0.12, 0.87];

impl Colormap {
    /// sRGB-encoded colour in [0, 1] for `t` (clamped to [0, 1]).
    pub fn srgb(self, t: f32) -> [f32; 3] {
        match self {
            Colormap::Turbo => turbo_srgb(t),
        }
    }

    /// 8-bit sRGB colour for `t`, as it appears in a rendered image.
    pub fn srgb8(self, t: f32) -> [u8; 3] {
        self.srgb(t).map(|c| (c * 255.0).round() as u8)
    }
}

/// Turbo, 6th-order polynomial fit by R. Du (2019), as in `colormap_turbo_srgb` of
/// `shaders/colormap.wgsl`. Keep in sync.
fn turbo_srgb(t: f32) -> [f32; 3] {
    let t = TURBO_RANGE[0] + (TURBO_RANGE[1] - TURBO_RANGE[0]) * t.clamp(0.0, 1.0);
    // The literals of shaders/colormap.wgsl, digit for digit, so the two are easy to compare.
    #[allow(clippy::excessive_precision)]
    const RED4: [f32; 4] = [0.13572138, 4.61539260, -42.66032258, 132.13108234];
    #[allow(clippy::excessive_precision)]
    const GREEN4: [f32; 4] = [0.09140261, 2.19418839, 4.84296658, -14.18503333];
    #[allow(clippy::excessive_precision)]
    const BLUE4: [f32; 4] = [0.10667330, 12.64194608, -60.58204836, 110.36276771];
    #[allow(clippy::excessive_precision)]
    const RED2: [f32; 2] = [-152.94239396, 59.28637943];
    #[allow(clippy::excessive_precision)]
    const GREEN2: [f32; 2] = [4.27729857, 2.82956604];
    #[allow(clippy::excessive_precision)]
    const BLUE2: [f32; 2] = [-89.90310912, 27.34824973];
    let x = t.clamp(0.0, 1.0);
    let v4 = [1.0, x, x * x, x * x * x];
    let v2 = [v4[2] * v4[2], v4[3] * v4[2]];
    let dot4 = |c: [f32; 4]| c.iter().zip(v4).map(|(c, v)| c * v).sum::<f32>();
    let dot2 = |c: [f32; 2]| c[0] * v2[0] + c[1] * v2[1];
    [
        dot4(RED4) + dot2(RED2),
        dot4(GREEN4) + dot2(GREEN2),
        dot4(BLUE4) + dot2(BLUE2),
    ]
    .map(|c| c.clamp(0.0, 1.0))
}

/// sRGB decoding (IEC 61966-2-1): the linear value of an sRGB-encoded channel in [0, 1].
pub fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.040_45 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear RGB of an 8-bit sRGB colour.
pub fn srgb8_to_linear(c: [u8; 3]) -> [f32; 3] {
    c.map(|c| srgb_to_linear(f32::from(c) / 255.0))
}

/// Relative luminance of an 8-bit sRGB colour (WCAG 2.1, after IEC 61966-2-1 and the
/// Rec. 709 primaries' weights).
pub fn relative_luminance(c: [u8; 3]) -> f32 {
    let [r, g, b] = srgb8_to_linear(c);
    0.2126 * r + 0.7152 * g + 0.0722 * b
}

/// Contrast ratio (L₁ + 0.05) / (L₂ + 0.05) of two colours, lighter over darker (WCAG 2.1):
/// 1 for equal colours, 21 for white on black.
pub fn contrast_ratio(a: [u8; 3], b: [u8; 3]) -> f32 {
    let (la, lb) = (relative_luminance(a), relative_luminance(b));
    (la.max(lb) + 0.05) / (la.min(lb) + 0.05)
}

/// CIELAB (L*, a*, b*) of an 8-bit sRGB colour, D65 white (CIE 15:2004; the sRGB → XYZ
/// matrix of IEC 61966-2-1).
pub fn srgb8_to_lab(c: [u8; 3]) -> [f32; 3] {
    let [r, g, b] = srgb8_to_linear(c);
    let x = 0.412_456_4 * r + 0.357_576_1 * g + 0.180_437_5 * b;
    let y = 0.212_672_9 * r + 0.715_152_2 * g + 0.072_175 * b;
    let z = 0.019_333_9 * r + 0.119_192 * g + 0.950_304_1 * b;
    // D65 reference white.
    let [xn, yn, zn] = [0.950_47, 1.0, 1.088_83];
    let f = |t: f32| {
        let d = 6.0 / 29.0;
        if t > d * d * d {
            t.cbrt()
        } else {
            t / (3.0 * d * d) + 4.0 / 29.0
        }
    };
    let (fx, fy, fz) = (f(x / xn), f(y / yn), f(z / zn));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// Colour difference ΔE*ab (CIE 1976): the distance of two colours in CIELAB; about 2.3 is
/// just noticeable (Mahy, Van Eycken & Oosterlinck 1994, Color Res. Appl. 19:105).
pub fn delta_e76(a: [u8; 3], b: [u8; 3]) -> f32 {
    let (a, b) = (srgb8_to_lab(a), srgb8_to_lab(b));
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_ends_and_middle() {
        // Bright blue, green, red: Turbo(0.12), Turbo(0.495), Turbo(0.87).
        assert_eq!(Colormap::Turbo.srgb8(0.0), [70, 102, 236]);
        let mid = Colormap::Turbo.srgb8(0.5);
        assert_eq!(mid, [146, 251, 82]);
        let top = Colormap::Turbo.srgb8(1.0);
        assert_eq!(top, [204, 47, 13]);
        assert_eq!(Colormap::Turbo.srgb(-1.0), Colormap::Turbo.srgb(0.0));
        assert_eq!(Colormap::Turbo.srgb(2.0), Colormap::Turbo.srgb(1.0));
    }

    #[test]
    fn both_ends_of_the_scale_stand_out_from_the_background() {
        use crate::render::scene::BACKGROUND_SRGB;
        // WCAG 2.1 SC 1.4.11: 3:1 for graphics. Turbo's own ends were 1.06:1 and 1.74:1.
        for t in [0.0, 1.0] {
            let c = Colormap::Turbo.srgb8(t);
            let ratio = contrast_ratio(c, BACKGROUND_SRGB);
            assert!(ratio >= 3.0, "t = {t}: {c:?} at {ratio}:1");
        }
    }

    #[test]
    fn contrast_and_lab_known_values() {
        assert!((contrast_ratio([255; 3], [0; 3]) - 21.0).abs() < 1e-3);
        assert_eq!(contrast_ratio([90, 10, 200], [90, 10, 200]), 1.0);
        // White is L* 100, a* = b* = 0; sRGB red is about (53.2, 80.1, 67.2).
        let white = srgb8_to_lab([255; 3]);
        assert!((white[0] - 100.0).abs() < 0.05 && white[1].abs() < 0.05 && white[2].abs() < 0.05);
        let red = srgb8_to_lab([255, 0, 0]);
        assert!((red[0] - 53.24).abs() < 0.05, "{red:?}");
        assert!(
            (red[1] - 80.09).abs() < 0.1 && (red[2] - 67.20).abs() < 0.1,
            "{red:?}"
        );
        assert!((delta_e76([255; 3], [0; 3]) - 100.0).abs() < 0.01);
    }

    #[test]
    fn srgb_decoding_known_values() {
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
        // sRGB 0.5 is about 21.4 % linear.
        assert!((srgb_to_linear(0.5) - 0.214_04).abs() < 1e-4);
    }
}
