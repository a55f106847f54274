//! Colormaps for scalar fields (contact penetration, ligament tension): the CPU twin of
//! `shaders/colormap.wgsl`.
//!
//! Keep in sync with `shaders/colormap.wgsl`: the same polynomial coefficients and the same
//! clamping. The GPU evaluates the colormap per fragment; this twin serves legends, CSV/plot
//! colours and the test that checks the shader against it.

/// A colormap from a scalar in [0, 1] to a colour. Values outside are clamped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Colormap {
    /// Turbo (Mikhailov 2019): perceptually ordered rainbow, dark blue → green → dark red.
    #[default]
    Turbo,
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_ends_and_middle() {
        // Dark blue-violet, bright green, dark red: the shape of Turbo.
        assert_eq!(Colormap::Turbo.srgb8(0.0), [35, 23, 27]);
        let mid = Colormap::Turbo.srgb8(0.5);
        assert_eq!(mid, [150, 250, 80]);
        let top = Colormap::Turbo.srgb8(1.0);
        assert_eq!(top, [144, 13, 0]);
        assert_eq!(Colormap::Turbo.srgb(-1.0), Colormap::Turbo.srgb(0.0));
        assert_eq!(Colormap::Turbo.srgb(2.0), Colormap::Turbo.srgb(1.0));
    }

    #[test]
    fn srgb_decoding_known_values() {
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
        // sRGB 0.5 is about 21.4 % linear.
        assert!((srgb_to_linear(0.5) - 0.214_04).abs() < 1e-4);
    }
}
