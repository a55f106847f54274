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
/// order (Vulkan before GL).
pub fn wgpu_setup(choice: &AdapterChoice) -> WgpuSetup {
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

/// A render state without a window on the adapter the environment names, drawing egui into
/// the renderer's sRGB colour format (so that every image leaves through
/// [`readback::Target`]).
pub fn render_state() -> Result<RenderState> {
    let setup = wgpu_setup(&AdapterChoice::default());
    let instance = pollster::block_on(setup.new_instance());
    let config = egui_wgpu::WgpuConfiguration {
        wgpu_setup: setup,
        ..Default::default()
    };
    let options = egui_wgpu::RendererOptions::PREDICTABLE;
    let mut state = pollster::block_on(RenderState::create(&config, &instance, None, options))
        .map_err(|e| Error::invalid(format!("GPU adapter for the viewer: {e}")))?;
    state.target_format = COLOR_FORMAT;
    state.renderer = Arc::new(egui::mutex::RwLock::new(egui_wgpu::Renderer::new(
        &state.device,
        COLOR_FORMAT,
        options,
    )));
    Ok(state)
}

/// Run `frames` frames of the whole UI at `width`×`height` physical pixels (1 pixel per
/// point) and return the last one as an image. The states are complete first.
pub fn screenshot(
    app: &mut ViewerApp,
    render_state: &RenderState,
    width: u32,
    height: u32,
) -> Result<RgbaImage> {
    readback::check_size(width, height)?;
    app.wait_for_states();
    let ctx = egui::Context::default();
    let mut textures = egui::TexturesDelta::default();
    let mut output = None;
    // Frames until the layout settles (egui sizes panels from the previous frame).
    for frame in 0..3 {
        let input = egui::RawInput {
            screen_rect: Some(egui::Rect::from_min_size(
                egui::Pos2::ZERO,
                egui::vec2(width as f32, height as f32),
            )),
            time: Some(f64::from(frame) / 60.0),
            ..Default::default()
        };
        let mut out = ctx.run_ui(input, |ui| app.ui(ui));
        textures.append(std::mem::take(&mut out.textures_delta));
        output = Some(out);
    }
    let Some(output) = output else {
        unreachable!("three frames ran")
    };
    paint(&ctx, render_state, &output.shapes, textures, width, height)
}

/// Paint egui's shapes with egui-wgpu into a new target and read it back.
fn paint(
    ctx: &egui::Context,
    rs: &RenderState,
    shapes: &[egui::epaint::ClippedShape],
    mut textures: egui::TexturesDelta,
    width: u32,
    height: u32,
) -> Result<RgbaImage> {
    let target = Target::new(&rs.device, width, height, 1)?;
    let screen = egui_wgpu::ScreenDescriptor {
        size_in_pixels: [width, height],
        pixels_per_point: ctx.pixels_per_point(),
    };
    let jobs = ctx.tessellate(shapes.to_vec(), ctx.pixels_per_point());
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
    let user_buffers = renderer.update_buffers(&rs.device, &rs.queue, &mut encoder, &jobs, &screen);
    {
        let mut pass = encoder
            .begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("kneesim ui"),
                color_attachments: &[Some(target.color_attachment(wgpu::Color::BLACK))],
                ..Default::default()
            })
            .forget_lifetime();
        renderer.render(&mut pass, &jobs, &screen);
    }
    target.copy_to_readback(&mut encoder);
    rs.queue
        .submit(user_buffers.into_iter().chain([encoder.finish()]));
    for id in textures.free.drain() {
        renderer.free_texture(&id);
    }
    drop(renderer);
    target.read_image(&rs.device)
}
