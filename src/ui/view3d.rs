//! The 3D view inside egui: the renderer draws on egui-wgpu's own device into its colour
//! target, which is copied on the device into a texture registered with egui-wgpu as a native
//! texture and shown as an image.
//!
//! Why a native texture rather than a paint callback or a readback: the renderer's pipelines
//! have their own sRGB colour and depth targets, which a paint callback (drawing into egui's
//! pass, without depth) cannot give them; and a readback plus re-upload moves every frame
//! through a mapped buffer and egui's texture upload, on lavapipe twice the copying. The
//! frame stays on the device; egui samples it in its own pass, submitted after ours on the
//! same queue.
//!
//! Why the copy: egui-wgpu samples textures as `Rgba8Unorm` holding sRGB-encoded bytes and
//! blends in gamma space, while the renderer's target is `Rgba8UnormSrgb` (sampling it would
//! decode to linear and darken everything). A texture-to-texture copy between the two keeps
//! the bytes (the formats differ only in their sRGB-ness, which wgpu allows) and works on every
//! backend, unlike a reinterpreting view format.

use eframe::egui;
use eframe::egui_wgpu::{RenderState, wgpu};

use crate::Result;
use crate::render::{Camera, FrameState, GpuDevice, Renderer, Scene};

/// The renderer and its registered texture.
pub struct SceneView {
    renderer: Renderer,
    render_state: RenderState,
    /// The egui id of the shown texture and that texture (`Rgba8Unorm`, frame-sized).
    texture: Option<(egui::TextureId, wgpu::Texture)>,
    /// What the texture shows, to skip unchanged frames.
    drawn: Option<(FrameState, Camera, [u32; 2])>,
    /// Frames actually drawn (for tests and the frame-time readout).
    pub draws: u64,
}

impl SceneView {
    /// Upload `scene` to the device of `render_state`.
    pub fn new(render_state: &RenderState, scene: &Scene) -> Result<SceneView> {
        let gpu = GpuDevice {
            device: render_state.device.clone(),
            queue: render_state.queue.clone(),
            adapter: render_state.adapter.get_info(),
        };
        Ok(SceneView {
            renderer: Renderer::new(&gpu, scene)?,
            render_state: render_state.clone(),
            texture: None,
            drawn: None,
            draws: 0,
        })
    }

    /// Draw `frame` seen by `camera` at `size_px` (when anything changed) and return the
    /// texture to show.
    pub fn texture(
        &mut self,
        frame: &FrameState,
        camera: &Camera,
        size_px: [u32; 2],
    ) -> Result<egui::TextureId> {
        let unchanged = self
            .drawn
            .as_ref()
            .is_some_and(|(f, c, s)| f == frame && c == camera && *s == size_px);
        if let (true, Some((id, _))) = (unchanged, &self.texture) {
            return Ok(*id);
        }
        self.renderer.update(frame)?;
        let drawn = self
            .renderer
            .draw_to_texture(camera, size_px[0], size_px[1])?
            .clone();
        self.draws += 1;
        self.drawn = Some((frame.clone(), *camera, size_px));
        let device = &self.render_state.device;
        let id = match &self.texture {
            Some((id, shown)) if (shown.width(), shown.height()) == (size_px[0], size_px[1]) => *id,
            _ => {
                let shown = shown_texture(device, size_px);
                let view = shown.create_view(&Default::default());
                let mut egui_renderer = self.render_state.renderer.write();
                let id = match &self.texture {
                    Some((id, _)) => {
                        egui_renderer.update_egui_texture_from_wgpu_texture(
                            device,
                            &view,
                            wgpu::FilterMode::Linear,
                            *id,
                        );
                        *id
                    }
                    None => egui_renderer.register_native_texture(
                        device,
                        &view,
                        wgpu::FilterMode::Linear,
                    ),
                };
                self.texture = Some((id, shown));
                id
            }
        };
        let Some((_, shown)) = &self.texture else {
            unreachable!("texture set above")
        };
        let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("kneesim view copy"),
        });
        encoder.copy_texture_to_texture(drawn.as_image_copy(), shown.as_image_copy(), drawn.size());
        self.render_state.queue.submit([encoder.finish()]);
        Ok(id)
    }
}

/// The texture egui samples: the renderer's bytes as `Rgba8Unorm`.
fn shown_texture(device: &wgpu::Device, [width, height]: [u32; 2]) -> wgpu::Texture {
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
        format: wgpu::TextureFormat::Rgba8Unorm,
        usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
        view_formats: &[],
    })
}

impl Drop for SceneView {
    fn drop(&mut self) {
        if let Some((id, _)) = self.texture.take() {
            self.render_state.renderer.write().free_texture(&id);
        }
    }
}
