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
    const RED4: [f32; 4] = [0.135_721_38, 4.615_392_6, -42.660_324, 132.131_08];
    const GREEN4: [f32; 4] = [0.091_402_61, 2.194_188_4, 4.842_966_6, -14.185_033];
    const BLUE4: [f32; 4] = [0.106_673_3, 12.641_946, -60.582_047, 110.362_77];
    const RED2: [f32; 2] = [-152.942_4, 59.286_38];
    const GREEN2: [f32; 2] = [4.277_298_7, 2.829_566];
    const BLUE2: [f32; 2] = [-89.903_11, 27.348_25];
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
