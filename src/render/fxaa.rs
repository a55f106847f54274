//! Post-process edge anti-aliasing of a single-sample frame (FXAA, `shaders/fxaa.wgsl`): the
//! frame the scene was drawn into is copied to the target's colour texture, then one pass,
//! clipped to the region that holds geometry, rewrites the pixels on edges. On a CPU
//! rasteriser it costs a tenth of 4× MSAA's extra time (`benches/render.rs`).

use super::readback::{COLOR_FORMAT, PostProcessViews};

/// The FXAA pipeline, its bind group layout and sampler; one per renderer.
#[derive(Debug)]
pub(crate) struct Fxaa {
    /// Whether luma is read through an encoded (`Rgba8Unorm`) view of the frame: the
    /// backend has view formats (not GL).
    pub(crate) encoded_view: bool,
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
}

impl Fxaa {
    pub(crate) fn new(device: &wgpu::Device, encoded_view: bool) -> Fxaa {
        let texture_entry = wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Texture {
                sample_type: wgpu::TextureSampleType::Float { filterable: true },
                view_dimension: wgpu::TextureViewDimension::D2,
                multisampled: false,
            },
            count: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("kneesim fxaa"),
            entries: &[
                texture_entry,
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    ..texture_entry
                },
            ],
        });
        let module = super::shader_module(device, "fxaa.wgsl");
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("kneesim fxaa"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("kneesim fxaa"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &module,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: None,
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &module,
                entry_point: Some("fs_main"),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[("ENCODED_VIEW", f64::from(u8::from(encoded_view)))],
                    ..Default::default()
                },
                targets: &[Some(COLOR_FORMAT.into())],
            }),
            multiview_mask: None,
            cache: None,
        });
        // Bilinear, clamped: the edge search samples between texels, never outside.
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("kneesim fxaa"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        Fxaa {
            encoded_view,
            pipeline,
            layout,
            sampler,
        }
    }

    /// The bind group reading a target's scene frame.
    pub(crate) fn bind_group(
        &self,
        device: &wgpu::Device,
        views: &PostProcessViews,
    ) -> wgpu::BindGroup {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("kneesim fxaa"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(
                        views.scene_encoded.as_ref().unwrap_or(&views.scene),
                    ),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: wgpu::BindingResource::TextureView(&views.scene),
                },
            ],
        })
    }

    /// Record the pass from the frame `source` reads into `output` (the target's colour
    /// texture, already holding a copy of the frame), writing the pixels on edges inside
    /// `region` (x, y, width, height in px; outside it the frame has no edges).
    pub(crate) fn encode(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        source: &wgpu::BindGroup,
        output: &wgpu::TextureView,
        region: [u32; 4],
    ) {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("kneesim fxaa"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: output,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    // The copy of the frame, kept where the pass discards.
                    load: wgpu::LoadOp::Load,
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, source, &[]);
        let [x, y, width, height] = region;
        pass.set_scissor_rect(x, y, width, height);
        pass.draw(0..3, 0..1);
    }
}
