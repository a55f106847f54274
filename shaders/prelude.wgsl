// What every scene pipeline (mesh.wgsl, lines.wgsl) shares: the per-frame globals, bound at
// group 0. Prepended at load (src/render/mod.rs `shader_source`), so this struct is written
// once in WGSL; tests/render.rs checks its size against `Globals` in src/render/mod.rs with
// naga, so a field added on one side only fails `cargo test`.
struct Globals {
    view_proj: mat4x4<f32>,
    // xyz: eye position (world mm).
    eye: vec4<f32>,
    // x, y: viewport size (px); z: ligament width (mm); w: force at the top of the colormap (N).
    viewport: vec4<f32>,
    // x: projection scale (proj[1][1], i.e. 1 / tan(fov_y / 2)).
    projection: vec4<f32>,
    // rgb: slack-ligament colour (linear).
    slack_color: vec4<f32>,
    // rgb: a heatmap's colour where there is no contact (linear).
    no_contact_color: vec4<f32>,
};

@group(0) @binding(0) var<uniform> globals: Globals;
