//! The 3D view inside egui: the renderer draws on egui-wgpu's own device into its colour
//! texture, which is registered with egui-wgpu as a native texture and shown as an image.
//!
//! Why a native texture rather than a paint callback or a readback: the renderer's pipelines
//! have their own sRGB colour and depth targets, which a paint callback (drawing into egui's
//! pass, without depth) cannot give them; and a readback plus re-upload would copy every frame
//! through the CPU twice, which on lavapipe (where the "GPU" is the CPU) costs as much as the
//! copies themselves. The texture stays on the device; egui samples it in its own pass,
//! submitted after ours on the same queue.

use eframe::egui;
use eframe::egui_wgpu::{RenderState, wgpu};

use crate::Result;
use crate::render::{Camera, FrameState, GpuDevice, Renderer, Scene};

/// The renderer and its registered texture.
pub struct SceneView {
    renderer: Renderer,
    render_state: RenderState,
    /// The egui id of the texture and the texture it currently points at.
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
        let texture = self
            .renderer
            .draw_to_texture(camera, size_px[0], size_px[1])?
            .clone();
        self.draws += 1;
        self.drawn = Some((frame.clone(), *camera, size_px));
        let device = &self.render_state.device;
        let mut egui_renderer = self.render_state.renderer.write();
        let id = match &self.texture {
            Some((id, shown)) if *shown == texture => *id,
            Some((id, _)) => {
                let view = texture.create_view(&Default::default());
                egui_renderer.update_egui_texture_from_wgpu_texture(
                    device,
                    &view,
                    wgpu::FilterMode::Linear,
                    *id,
                );
                *id
            }
            None => {
                let view = texture.create_view(&Default::default());
                egui_renderer.register_native_texture(device, &view, wgpu::FilterMode::Linear)
            }
        };
        self.texture = Some((id, texture));
        Ok(id)
    }
}

impl Drop for SceneView {
    fn drop(&mut self) {
        if let Some((id, _)) = self.texture.take() {
            self.render_state.renderer.write().free_texture(&id);
        }
    }
}
