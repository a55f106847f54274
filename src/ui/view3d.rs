//! The 3D view inside egui: the renderer draws on egui-wgpu's own device into its colour
//! target, which is copied on the device into a texture that an egui-wgpu paint callback
//! draws, opaque, into egui's own pass.
//!
//! Why a paint callback with its own pipeline rather than an `egui::Image` of a registered
//! texture: on lavapipe egui-wgpu's fragment shader costs about 70 ns a pixel (measured: one
//! full-screen egui rectangle at 1530×980 takes ~110 ms, the same quad with a one-line
//! opaque shader ~3 ms), so the 3D view drawn as an egui image cost ~100 ms a frame by
//! itself. Our blit is a `textureLoad` per pixel without blending (~3 ms at 1280×720 into a
//! non-sRGB surface). For the same reason the panels' backgrounds are opaque fills
//! ([`FullScreenTriangle`] without a texture) around the 3D view, under transparent panels,
//! rather than egui's own rectangles.
//!
//! Why not draw the scene in the callback directly: the renderer's pipelines have their own
//! sRGB colour and depth targets, which egui's pass (without depth) cannot give them.
//!
//! Why the copy: the renderer's target is `Rgba8UnormSrgb`; the shown texture has the
//! sRGB-ness of egui's target (a non-sRGB surface in a window, the renderer's sRGB format
//! headless), so that a plain load and store keeps the bytes. A texture-to-texture copy
//! between the two keeps the bytes (the formats differ only in their sRGB-ness, which wgpu
//! allows) and works on every backend, unlike a reinterpreting view format.
//!
//! While the user drags (the slider, the view) or the protocol plays, the scene is drawn at
//! [`INTERACTIVE_SCALE`] of the view's resolution and shown enlarged (nearest texel); as soon
//! as the pointer is released the still view is drawn again at full resolution.

use std::sync::Arc;

use eframe::egui;
use eframe::egui_wgpu::{self, RenderState, wgpu};

use crate::Result;
use crate::render::{Camera, FrameState, GpuDevice, Renderer, Scene};

/// Resolution of the 3D view while interacting, relative to the view's pixels: a quarter of
/// the fragments (the renderer's cost on a CPU rasteriser is mostly per fragment).
pub const INTERACTIVE_SCALE: f32 = 0.5;

/// The blit: a full-viewport triangle, each pixel loading the texel under it (nearest, so a
/// reduced-resolution frame is enlarged without a sampler).
const BLIT_WGSL: &str = r"
@group(0) @binding(0) var view_texture: texture_2d<f32>;

struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> VertexOut {
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var out: VertexOut;
    out.position = vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.0, 1.0);
    out.uv = uv;
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    let size = vec2<f32>(textureDimensions(view_texture));
    let texel = min(vec2<i32>(in.uv * size), vec2<i32>(size) - vec2<i32>(1, 1));
    return vec4<f32>(textureLoad(view_texture, texel, 0).rgb, 1.0);
}
";

/// The solid fill: the same triangle in one colour, given in the target's encoding.
fn fill_wgsl(rgb: [f32; 3]) -> String {
    format!(
        "@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> @builtin(position) vec4<f32> {{
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    return vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.0, 1.0);
}}

@fragment
fn fs_main() -> @location(0) vec4<f32> {{
    return vec4<f32>({:?}, {:?}, {:?}, 1.0);
}}
",
        rgb[0], rgb[1], rgb[2]
    )
}

/// An opaque pipeline drawing one triangle over the callback's viewport into egui's target.
fn viewport_pipeline(
    device: &wgpu::Device,
    label: &str,
    source: &str,
    layout: Option<&wgpu::PipelineLayout>,
    format: wgpu::TextureFormat,
) -> wgpu::RenderPipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    });
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(label),
        layout,
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: Default::default(),
        depth_stencil: None,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[Some(wgpu::ColorTargetState {
                format,
                blend: None,
                write_mask: wgpu::ColorWrites::ALL,
            })],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// What the shown texture holds, to skip unchanged frames.
#[derive(Debug, Clone, PartialEq)]
struct Drawn {
    frame: FrameState,
    camera: Camera,
    size_px: [u32; 2],
}

/// The renderer, the texture it is shown from and the pipelines that show it.
pub struct SceneView {
    renderer: Renderer,
    render_state: RenderState,
    blit: wgpu::RenderPipeline,
    blit_layout: wgpu::BindGroupLayout,
    /// The shown texture (the renderer's bytes, drawn size) and its bind group.
    shown: Option<(wgpu::Texture, Arc<wgpu::BindGroup>)>,
    drawn: Option<Drawn>,
    /// Frames actually drawn (for tests and the frame-time readout).
    pub draws: u64,
    /// Frames drawn at [`INTERACTIVE_SCALE`].
    pub interactive_draws: u64,
    fill: Option<(egui::Color32, wgpu::RenderPipeline)>,
}

impl SceneView {
    /// Upload `scene` to the device of `render_state`.
    pub fn new(render_state: &RenderState, scene: &Scene) -> Result<SceneView> {
        let gpu = GpuDevice {
            device: render_state.device.clone(),
            queue: render_state.queue.clone(),
            adapter: render_state.adapter.get_info(),
        };
        let device = &render_state.device;
        let blit_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kneesim view blit"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::FRAGMENT,
                ty: wgpu::BindingType::Texture {
                    sample_type: wgpu::TextureSampleType::Float { filterable: false },
                    view_dimension: wgpu::TextureViewDimension::D2,
                    multisampled: false,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("kneesim view blit"),
            bind_group_layouts: &[Some(&blit_layout)],
            immediate_size: 0,
        });
        let blit = crate::render::device::checked(device, "the 3D view's blit pipeline", || {
            viewport_pipeline(
                device,
                "kneesim view blit",
                BLIT_WGSL,
                Some(&layout),
                render_state.target_format,
            )
        })?;
        Ok(SceneView {
            renderer: Renderer::new(&gpu, scene)?,
            render_state: render_state.clone(),
            blit,
            blit_layout,
            shown: None,
            drawn: None,
            draws: 0,
            interactive_draws: 0,
            fill: None,
        })
    }

    /// The pixel size of the last drawn frame.
    pub fn drawn_size_px(&self) -> Option<[u32; 2]> {
        self.drawn.as_ref().map(|d| d.size_px)
    }

    /// Draw `frame` seen by `camera` into the shown texture at `size_px` (when anything
    /// changed).
    pub fn prepare(
        &mut self,
        frame: &FrameState,
        camera: &Camera,
        size_px: [u32; 2],
    ) -> Result<()> {
        let wanted = Drawn {
            frame: frame.clone(),
            camera: *camera,
            size_px,
        };
        if self.shown.is_some() && self.drawn.as_ref() == Some(&wanted) {
            return Ok(());
        }
        self.renderer.update(frame)?;
        let drawn = self
            .renderer
            .draw_to_texture(camera, size_px[0], size_px[1])?
            .clone();
        self.draws += 1;
        self.drawn = Some(wanted);
        let device = &self.render_state.device;
        if self
            .shown
            .as_ref()
            .is_none_or(|(t, _)| (t.width(), t.height()) != (size_px[0], size_px[1]))
        {
            let texture = shown_texture(device, size_px, self.render_state.target_format);
            let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("kneesim view blit"),
                layout: &self.blit_layout,
                entries: &[wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(
                        &texture.create_view(&Default::default()),
                    ),
                }],
            });
            self.shown = Some((texture, Arc::new(bind_group)));
        }
        let Some((shown, _)) = &self.shown else {
            unreachable!("shown texture created above")
        };
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("kneesim view copy"),
        });
        encoder.copy_texture_to_texture(drawn.as_image_copy(), shown.as_image_copy(), drawn.size());
        self.render_state.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// Draw `frame` for a view of `rect` (points) at `scale` of its pixels and paint it there.
    pub fn show(
        &mut self,
        ui: &mut egui::Ui,
        rect: egui::Rect,
        frame: &FrameState,
        camera: &Camera,
        scale: f32,
    ) -> Result<()> {
        let ppp = ui.ctx().pixels_per_point();
        let size_px = [rect.width(), rect.height()]
            .map(|points| (points * ppp * scale).round().max(1.0) as u32);
        let before = self.draws;
        self.prepare(frame, camera, size_px)?;
        if self.draws > before && scale < 1.0 {
            self.interactive_draws += 1;
        }
        if let Some((_, bind_group)) = &self.shown {
            let blit = FullScreenTriangle {
                pipeline: self.blit.clone(),
                bind_group: Some(bind_group.clone()),
            };
            ui.painter()
                .add(egui_wgpu::Callback::new_paint_callback(rect, blit));
        }
        Ok(())
    }

    /// Whether a frame has been drawn (and so is painted by [`SceneView::show`]).
    pub fn has_frame(&self) -> bool {
        self.shown.is_some()
    }

    /// `rect` painted in `color`, opaque, with one triangle (the panels' background).
    pub fn fill(&mut self, rect: egui::Rect, color: egui::Color32) -> egui::Shape {
        if self.fill.as_ref().is_none_or(|(c, _)| *c != color) {
            let rgb = if self.render_state.target_format.is_srgb() {
                // The target encodes: give it linear values.
                let linear = egui::Rgba::from(color);
                [linear.r(), linear.g(), linear.b()]
            } else {
                color.to_normalized_gamma_f32()[..3]
                    .try_into()
                    .expect("three channels")
            };
            let device = &self.render_state.device;
            let pipeline = viewport_pipeline(
                device,
                "kneesim panel fill",
                &fill_wgsl(rgb),
                None,
                self.render_state.target_format,
            );
            self.fill = Some((color, pipeline));
        }
        match &self.fill {
            Some((_, pipeline)) => egui_wgpu::Callback::new_paint_callback(
                rect,
                FullScreenTriangle {
                    pipeline: pipeline.clone(),
                    bind_group: None,
                },
            )
            .into(),
            None => egui::Shape::Noop,
        }
    }
}

/// A paint callback drawing one viewport-filling triangle with `pipeline`: the 3D view's
/// blit (its texture in `bind_group`) or the panels' opaque background (no bind group).
struct FullScreenTriangle {
    pipeline: wgpu::RenderPipeline,
    bind_group: Option<Arc<wgpu::BindGroup>>,
}

impl egui_wgpu::CallbackTrait for FullScreenTriangle {
    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        pass: &mut wgpu::RenderPass<'static>,
        _resources: &egui_wgpu::CallbackResources,
    ) {
        pass.set_pipeline(&self.pipeline);
        if let Some(bind_group) = &self.bind_group {
            pass.set_bind_group(0, Some(&**bind_group), &[]);
        }
        pass.draw(0..3, 0..1);
    }
}

/// The texture the blit loads: the renderer's bytes, with the sRGB-ness of egui's target.
fn shown_texture(
    device: &wgpu::Device,
    [width, height]: [u32; 2],
    target: wgpu::TextureFormat,
) -> wgpu::Texture {
    device.create_texture(&wgpu::TextureDescriptor {
        label: Some("kneesim view"),
        size: wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format: if target.is_srgb() {
            wgpu::TextureFormat::Rgba8UnormSrgb
        } else {
            wgpu::TextureFormat::Rgba8Unorm
        },
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}
