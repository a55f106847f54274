//! The viewer without a window: an egui-wgpu render state on a headless adapter, and the
//! whole UI (panels and 3D view) rendered into an image.

use std::sync::Arc;

use eframe::egui;
use eframe::egui_wgpu::{self, RenderState, WgpuSetup, WgpuSetupCreateNew, wgpu};
use image::RgbaImage;

use super::app::ViewerApp;
use crate::render::AdapterChoice;
use crate::render::readback::{self, COLOR_FORMAT, Target};
use crate::{Error, Result};

/// How egui-wgpu chooses the adapter of `choice` (the renderer's environment variables,
/// `WGPU_BACKEND` and `WGPU_ADAPTER_NAME`): the first adapter whose name matches, in wgpu's
/// order (Vulkan before GL), GL started only without a match elsewhere
/// ([`AdapterChoice::primary_first`]).
pub fn wgpu_setup(choice: &AdapterChoice) -> WgpuSetup {
    let choice = choice.primary_first();
    let mut setup = WgpuSetupCreateNew::without_display_handle();
    setup.instance_descriptor.backends = choice.backends;
    let name = choice.name_contains.as_ref().map(|n| n.to_lowercase());
    setup.native_adapter_selector = Some(Arc::new(move |adapters, _surface| {
        let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
        adapters
            .iter()
            .find(|a| {
                name.as_ref()
                    .is_none_or(|n| a.get_info().name.to_lowercase().contains(n))
            })
            .cloned()
            .ok_or_else(|| format!("no GPU adapter matching {name:?}; found {names:?}"))
    }));
    WgpuSetup::CreateNew(setup)
}

/// How the headless UI paints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Painting {
    /// Reproducible pixels: the renderer's sRGB colour format (so that every image leaves
    /// through [`readback::Target`]) and egui's software texture filtering (screenshots and
    /// snapshot tests).
    Predictable,
    /// What eframe's window does: a non-sRGB surface format (the one egui-wgpu's
    /// `preferred_framebuffer_format` picks) and egui-wgpu's default renderer options
    /// (hardware filtering, dithering), for measuring what a frame in a window costs.
    AsWindow,
}

/// A render state without a window on the adapter the environment names, drawing egui
/// for screenshots ([`Painting::Predictable`]).
pub fn render_state() -> Result<RenderState> {
    render_state_painting(Painting::Predictable)
}

/// A render state without a window on the adapter the environment names, painting egui
/// as `painting` says.
pub fn render_state_painting(painting: Painting) -> Result<RenderState> {
    let setup = wgpu_setup(&AdapterChoice::default());
    let instance = pollster::block_on(setup.new_instance());
    let config = egui_wgpu::WgpuConfiguration {
        wgpu_setup: setup,
        ..Default::default()
    };
    let (options, format) = match painting {
        Painting::Predictable => (egui_wgpu::RendererOptions::PREDICTABLE, COLOR_FORMAT),
        Painting::AsWindow => (
            egui_wgpu::RendererOptions::default(),
            wgpu::TextureFormat::Rgba8Unorm,
        ),
    };
    let mut state = pollster::block_on(RenderState::create(&config, &instance, None, options))
        .map_err(|e| Error::invalid(format!("GPU adapter for the viewer: {e}")))?;
    state.target_format = format;
    state.renderer = Arc::new(egui::mutex::RwLock::new(egui_wgpu::Renderer::new(
        &state.device,
        format,
        options,
    )));
    Ok(state)
}

/// The whole UI painted off screen, frame after frame, into one target.
pub struct HeadlessUi {
    ctx: egui::Context,
    render_state: RenderState,
    target: Target,
    frames: u32,
    /// Input events for the next frame (a pressed pointer stays pressed until released).
    events: Vec<egui::Event>,
}

impl HeadlessUi {
    /// A `width`×`height` pixel UI (1 pixel per point) on `render_state`'s device.
    pub fn new(render_state: &RenderState, width: u32, height: u32) -> Result<HeadlessUi> {
        Ok(HeadlessUi {
            ctx: egui::Context::default(),
            render_state: render_state.clone(),
            target: Target::with_color_format(
                &render_state.device,
                width,
                height,
                render_state.target_format,
            )?,
            frames: 0,
            events: Vec::new(),
        })
    }

    /// Give the next frame this input event (e.g. a pointer press, as while dragging).
    pub fn push_event(&mut self, event: egui::Event) {
        self.events.push(event);
    }

    /// Run one frame of `app` (at 60 frames per second of simulated time), paint it and
    /// wait for the GPU; with `readback`, return the picture.
    pub fn frame(&mut self, app: &mut ViewerApp, readback: bool) -> Result<Option<RgbaImage>> {
        let (width, height) = (self.target.width, self.target.height);
        let input = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(
                egui::Pos2::ZERO,
                egui::vec2(width as f32, height as f32),
            )),
            time: Some(f64::from(self.frames) / 60.0),
            predicted_dt: 1.0 / 60.0,
            events: std::mem::take(&mut self.events),
            ..Default::default()
        };
        self.frames += 1;
        let output = self.ctx.run_ui(input, |ui| app.ui(ui));
        let rs = &self.render_state;
        let screen = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [width, height],
            pixels_per_point: output.pixels_per_point,
        };
        let jobs = self.ctx.tessellate(output.shapes, output.pixels_per_point);
        let mut textures = output.textures_delta;
        let mut renderer = rs.renderer.write();
        for (id, deltas) in textures.set.drain() {
            for delta in &deltas {
                renderer.update_texture(&rs.device, &rs.queue, id, delta);
            }
        }
        let mut encoder = rs
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("kneesim ui"),
            });
        let user_buffers =
            renderer.update_buffers(&rs.device, &rs.queue, &mut encoder, &jobs, &screen);
        {
            let mut pass = encoder
                .begin_render_pass(&wgpu::RenderPassDescriptor {
                    label: Some("kneesim ui"),
                    color_attachments: &[Some(self.target.color_attachment(wgpu::Color::BLACK))],
                    ..Default::default()
                })
                .forget_lifetime();
            renderer.render(&mut pass, &jobs, &screen);
        }
        if readback {
            self.target.copy_to_readback(&mut encoder);
        }
        rs.queue
            .submit(user_buffers.into_iter().chain([encoder.finish()]));
        for id in textures.free.drain() {
            renderer.free_texture(&id);
        }
        drop(renderer);
        if readback {
            return self.target.read_image(&rs.device).map(Some);
        }
        rs.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::invalid(format!("GPU: {e}")))?;
        Ok(None)
    }
}

/// The whole UI (panels and 3D view) at `width`×`height` pixels, once every state is in.
pub fn screenshot(
    app: &mut ViewerApp,
    render_state: &RenderState,
    width: u32,
    height: u32,
) -> Result<RgbaImage> {
    readback::check_size(width, height)?;
    app.wait_for_states();
    let mut ui = HeadlessUi::new(render_state, width, height)?;
    // Frames until the layout settles (egui sizes panels from the previous frame).
    for _ in 0..2 {
        ui.frame(app, false)?;
    }
    let Some(image) = ui.frame(app, true)? else {
        unreachable!("a readback frame returns its image")
    };
    Ok(image)
}
