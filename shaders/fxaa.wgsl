// Post-process edge anti-aliasing of a single-sample frame: FXAA 3.11, "quality" variant
// (T. Lottes, "FXAA", NVIDIA white paper, 2009; FXAA 3.11 source, 2011), in the compact form
// of S. Rodriguez, "Implementing FXAA" (2014). A pixel whose 3×3 neighbourhood has a small luma
// contrast is copied exactly; on an edge the pixel is re-sampled bilinearly, moved across the
// edge by the fraction of it the edge would cover, found by walking along the edge to its
// ends. The knee's silhouette against the background is the edge that matters. The frame is
// copied to the output first; this pass writes only the edge pixels.
//
// Luma (FXAA's edge detection and search) is read from the sRGB-encoded values, which are
// perceptual as FXAA expects: through an `Rgba8Unorm` view of the `Rgba8UnormSrgb` frame
// where the backend has view formats (`ENCODED_VIEW`), otherwise (GL, e.g. llvmpipe through
// EGL) from the linear view, encoded here and interpolated by hand. The final bilinear
// re-sample goes through the sRGB view, so that the blend across the edge is in linear
// light, as a coverage average (MSAA's resolve) is.

// Whether `frame` is the encoded view (true) or the linear one.
override ENCODED_VIEW: bool = true;

@group(0) @binding(0) var frame: texture_2d<f32>;
@group(0) @binding(1) var bilinear: sampler;
@group(0) @binding(2) var frame_linear: texture_2d<f32>;

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
};

// One triangle covering the viewport: (-1,-1), (3,-1), (-1,3).
@vertex
fn vs_main(@builtin(vertex_index) vertex: u32) -> VertexOut {
    let x = f32(vertex & 1u) * 4.0 - 1.0;
    let y = f32(vertex >> 1u) * 4.0 - 1.0;
    var out: VertexOut;
    out.clip = vec4<f32>(x, y, 0.0, 1.0);
    return out;
}

// Thresholds from FXAA 3.11's quality presets: a contrast below
// max(EDGE_THRESHOLD_MIN, EDGE_THRESHOLD_MAX × local maximum) is not an edge
// ("0.0312 visible limit", "0.125 leans towards quality"); SUBPIXEL 0.75 is the default
// sub-pixel blend.
const EDGE_THRESHOLD_MIN: f32 = 0.0312;
const EDGE_THRESHOLD_MAX: f32 = 0.125;
const SUBPIXEL_QUALITY: f32 = 0.75;
// Edge search: steps along the edge in pixels after the first (FXAA 3.11 preset 12's
// 1.0, 1.5, 2.0, 2.0, 4.0 and a last 8.0 step instead of its 12.0).
const SEARCH_STEPS: i32 = 5;
const SEARCH_STEP_PX = array<f32, 5>(1.5, 2.0, 2.0, 4.0, 8.0);

// Rec. 601 luma weights, as FXAA 3.11 uses (FxaaLuma on RGB), of the sRGB-encoded colour
// of a pixel of `frame` (the transfer function of IEC 61966-2-1 where it is linear).
fn luma(c: vec3<f32>) -> f32 {
    var encoded = c;
    if !ENCODED_VIEW {
        encoded = select(1.055 * pow(c, vec3<f32>(1.0 / 2.4)) - 0.055, 12.92 * c, c <= vec3<f32>(0.0031308));
    }
    return dot(encoded, vec3<f32>(0.299, 0.587, 0.114));
}

// The luma at `uv`, interpolated bilinearly between the four pixels around it in encoded
// values: one filtered fetch of the encoded view, or by hand from the linear one
// (interpolating linear colours instead skews the edge-end test across a high-contrast
// edge).
fn luma_at(uv: vec2<f32>) -> f32 {
    if ENCODED_VIEW {
        return luma(textureSampleLevel(frame, bilinear, uv, 0.0).rgb);
    }
    let f = uv * vec2<f32>(textureDimensions(frame)) - 0.5;
    let i = vec2<i32>(floor(f));
    let t = f - floor(f);
    let top = mix(luma(pixel(i, vec2<i32>(0, 0)).rgb), luma(pixel(i, vec2<i32>(1, 0)).rgb), t.x);
    let bottom = mix(luma(pixel(i, vec2<i32>(0, 1)).rgb), luma(pixel(i, vec2<i32>(1, 1)).rgb), t.x);
    return mix(top, bottom, t.y);
}

// The 8-bit pixel at `p` + `d`, clamped to the image.
fn pixel(p: vec2<i32>, d: vec2<i32>) -> vec4<f32> {
    let high = vec2<i32>(textureDimensions(frame)) - vec2<i32>(1);
    return textureLoad(frame, clamp(p + d, vec2<i32>(0), high), 0);
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let texel = 1.0 / vec2<f32>(textureDimensions(frame));
    let p = vec2<i32>(in.clip.xy);
    // The pixel's centre in texture coordinates (the framebuffer's y points down, as v does).
    let uv = in.clip.xy * texel;
    let m = luma(pixel(p, vec2<i32>(0, 0)).rgb);
    let n = luma(pixel(p, vec2<i32>(0, -1)).rgb);
    let s = luma(pixel(p, vec2<i32>(0, 1)).rgb);
    let w = luma(pixel(p, vec2<i32>(-1, 0)).rgb);
    let e = luma(pixel(p, vec2<i32>(1, 0)).rgb);
    let range_max = max(m, max(max(n, s), max(w, e)));
    let range_min = min(m, min(min(n, s), min(w, e)));
    let range = range_max - range_min;
    if range < max(EDGE_THRESHOLD_MIN, range_max * EDGE_THRESHOLD_MAX) {
        // Not an edge: the output already holds this pixel, copied before this pass, exactly.
        // (llvmpipe still runs the rest of the shader, masked, for these pixels: the pass is
        // clipped to the region holding geometry for that reason, src/render/mod.rs.)
        discard;
    }
    let nw = luma(pixel(p, vec2<i32>(-1, -1)).rgb);
    let ne = luma(pixel(p, vec2<i32>(1, -1)).rgb);
    let sw = luma(pixel(p, vec2<i32>(-1, 1)).rgb);
    let se = luma(pixel(p, vec2<i32>(1, 1)).rgb);

    // Is the edge horizontal (luma changes along y) or vertical?
    let edge_horizontal = abs(nw + sw - 2.0 * w) + 2.0 * abs(n + s - 2.0 * m)
        + abs(ne + se - 2.0 * e);
    let edge_vertical = abs(nw + ne - 2.0 * n) + 2.0 * abs(w + e - 2.0 * m)
        + abs(sw + se - 2.0 * s);
    let horizontal = edge_horizontal >= edge_vertical;

    // Which side of the pixel the edge lies on: the neighbour across it with the larger
    // contrast.
    var luma1 = w;
    var luma2 = e;
    var step = texel.x;
    if horizontal {
        luma1 = n;
        luma2 = s;
        step = texel.y;
    }
    let gradient1 = luma1 - m;
    let gradient2 = luma2 - m;
    let side1 = abs(gradient1) >= abs(gradient2);
    let gradient_scaled = 0.25 * max(abs(gradient1), abs(gradient2));
    var local_average = 0.5 * (luma2 + m);
    if side1 {
        step = -step;
        local_average = 0.5 * (luma1 + m);
    }

    // Walk both ways along the edge, half a pixel towards it, until the luma there leaves
    // the edge's average by a quarter of its gradient: the edge's ends.
    var edge_uv = uv;
    var along = vec2<f32>(0.0, texel.y);
    if horizontal {
        edge_uv.y += 0.5 * step;
        along = vec2<f32>(texel.x, 0.0);
    } else {
        edge_uv.x += 0.5 * step;
    }
    var uv1 = edge_uv - along;
    var uv2 = edge_uv + along;
    var end1 = luma_at(uv1) - local_average;
    var end2 = luma_at(uv2) - local_average;
    var done1 = abs(end1) >= gradient_scaled;
    var done2 = abs(end2) >= gradient_scaled;
    var steps_px = SEARCH_STEP_PX;
    for (var i = 0; i < SEARCH_STEPS && !(done1 && done2); i++) {
        if !done1 {
            uv1 -= along * steps_px[i];
            end1 = luma_at(uv1) - local_average;
            done1 = abs(end1) >= gradient_scaled;
        }
        if !done2 {
            uv2 += along * steps_px[i];
            end2 = luma_at(uv2) - local_average;
            done2 = abs(end2) >= gradient_scaled;
        }
    }

    // Distance to the nearer end, and whether the edge runs towards this pixel from there:
    // the pixel is then covered by the fraction 0.5 - distance / length of the edge's step.
    var distance1 = uv.y - uv1.y;
    var distance2 = uv2.y - uv.y;
    if horizontal {
        distance1 = uv.x - uv1.x;
        distance2 = uv2.x - uv.x;
    }
    let nearer1 = distance1 < distance2;
    let distance = min(distance1, distance2);
    let pixel_offset = 0.5 - distance / (distance1 + distance2);
    var nearer_end = end2;
    if nearer1 {
        nearer_end = end1;
    }
    var offset = 0.0;
    if (nearer_end < 0.0) != (m < local_average) {
        offset = pixel_offset;
    }

    // Sub-pixel aliasing (features thinner than a pixel): blend by how far the pixel is from
    // its 3×3 neighbourhood's average, smoothstepped.
    let average = (2.0 * (n + s + w + e) + nw + ne + sw + se) / 12.0;
    let sub1 = clamp(abs(average - m) / range, 0.0, 1.0);
    let sub2 = (-2.0 * sub1 + 3.0) * sub1 * sub1;
    offset = max(offset, sub2 * sub2 * SUBPIXEL_QUALITY);

    var final_uv = uv;
    if horizontal {
        final_uv.y += offset * step;
    } else {
        final_uv.x += offset * step;
    }
    return vec4<f32>(textureSampleLevel(frame_linear, bilinear, final_uv, 0.0).rgb, 1.0);
}
