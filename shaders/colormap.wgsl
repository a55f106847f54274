// Colormaps as small polynomial fits, evaluated per fragment: no lookup texture whose
// filtering differs between drivers.
//
// Keep in sync with src/render/colormap.rs (`Colormap::Turbo`, `turbo_srgb`): the same
// coefficients, the same clamping. tests/render.rs renders a strip through this function and
// compares it with the CPU twin.
//
// Turbo (A. Mikhailov, Google AI blog, 2019), polynomial approximation by R. Du (2019, as used
// by rerun's re_renderer), on TURBO_RANGE of the full map: its near-black ends vanish on the
// dark background (src/render/colormap.rs `TURBO_RANGE` says why these two). Output is
// sRGB-encoded in [0, 1].
const TURBO_RANGE = vec2<f32>(0.12, 0.87);

fn colormap_turbo_srgb(t: f32) -> vec3<f32> {
    let x = TURBO_RANGE.x + (TURBO_RANGE.y - TURBO_RANGE.x) * saturate(t);
    let v4 = vec4<f32>(1.0, x, x * x, x * x * x);
    let v2 = v4.zw * v4.z;
    let r = dot(v4, vec4<f32>(0.13572138, 4.61539260, -42.66032258, 132.13108234))
        + dot(v2, vec2<f32>(-152.94239396, 59.28637943));
    let g = dot(v4, vec4<f32>(0.09140261, 2.19418839, 4.84296658, -14.18503333))
        + dot(v2, vec2<f32>(4.27729857, 2.82956604));
    let b = dot(v4, vec4<f32>(0.10667330, 12.64194608, -60.58204836, 110.36276771))
        + dot(v2, vec2<f32>(-89.90310912, 27.34824973));
    return saturate(vec3<f32>(r, g, b));
}

// sRGB transfer function (IEC 61966-2-1), decoding: the render target is `*UnormSrgb`, so
// fragments write linear values and the hardware encodes them.
fn srgb_to_linear(c: vec3<f32>) -> vec3<f32> {
    let lo = c / 12.92;
    let hi = pow((c + vec3<f32>(0.055)) / 1.055, vec3<f32>(2.4));
    return select(hi, lo, c <= vec3<f32>(0.04045));
}

// Turbo as linear RGB, ready to be written to an sRGB target.
fn colormap_turbo_linear(t: f32) -> vec3<f32> {
    return srgb_to_linear(colormap_turbo_srgb(t));
}
