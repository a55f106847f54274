//! Render targets and readback: every image (window screenshot, PNG sequence, golden test)
//! comes out through [`Target::read_image`].

use image::RgbaImage;

use crate::{Error, Result};

/// Colour format of every target: sRGB, so shaders write linear light and images are
/// display-ready.
pub const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
/// The non-sRGB view of [`COLOR_FORMAT`] through which the post-process reads the encoded
/// 8-bit values, where the backend has view formats.
pub const ENCODED_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Depth format of every target.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Largest accepted image side, the limit every wgpu device guarantees for 2D textures.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Check an image size before any GPU work.
pub fn check_size(width: u32, height: u32) -> Result<()> {
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(Error::invalid(format!(
            "image size {width}×{height} is out of range: width and height must be 1 to {MAX_IMAGE_SIDE} pixels"
        )));
    }
    Ok(())
}

/// Bytes per row of a texture-to-buffer copy: wgpu wants a multiple of 256.
pub fn padded_bytes_per_row(width: u32) -> u32 {
    let unpadded = width * 4;
    unpadded.div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT
}

/// An offscreen colour + depth target of one size, with its readback buffer.
#[derive(Debug)]
pub struct Target {
    pub width: u32,
    pub height: u32,
    pub sample_count: u32,
    color: wgpu::Texture,
    /// Multisampled colour, resolved into `color`; `None` without MSAA.
    msaa: Option<wgpu::TextureView>,
    /// With a post-process: the frame the scene is drawn into, read by the post-process
    /// that writes `color`.
    post: Option<PostProcessViews>,
    color_view: wgpu::TextureView,
    depth_view: wgpu::TextureView,
    readback: wgpu::Buffer,
}

/// The frame a post-process reads: drawn and read as [`COLOR_FORMAT`] (`scene`), and where
/// the backend allows also as [`ENCODED_FORMAT`] (`scene_encoded`).
#[derive(Debug)]
pub struct PostProcessViews {
    scene_texture: wgpu::Texture,
    pub scene: wgpu::TextureView,
    pub scene_encoded: Option<wgpu::TextureView>,
}

impl Target {
    /// A target whose scene pass draws with `sample_count` samples straight into (or
    /// resolved into) the colour texture.
    pub fn new(
        device: &wgpu::Device,
        width: u32,
        height: u32,
        sample_count: u32,
    ) -> Result<Target> {
        Target::build(device, width, height, sample_count, None, COLOR_FORMAT)
    }

    /// A single-sample target whose colour texture has `format` (4 bytes a pixel) instead of
    /// [`COLOR_FORMAT`]: what a window's non-sRGB surface is, for drawing the way a window
    /// does. Read back, its bytes are what the surface would show.
    pub fn with_color_format(
        device: &wgpu::Device,
        width: u32,
        height: u32,
        format: wgpu::TextureFormat,
    ) -> Result<Target> {
        if format.block_copy_size(None) != Some(4) {
            return Err(Error::invalid(format!(
                "target format {format:?}: not 4 bytes a pixel"
            )));
        }
        Target::build(device, width, height, 1, None, format)
    }

    /// A single-sample target whose scene pass draws into a frame of its own, for a
    /// post-process pass ([`Target::post_process_views`]) to write the colour texture; with
    /// `encoded_view` the frame is also viewable as [`ENCODED_FORMAT`].
    pub fn with_post_process(
        device: &wgpu::Device,
        width: u32,
        height: u32,
        encoded_view: bool,
    ) -> Result<Target> {
        Target::build(device, width, height, 1, Some(encoded_view), COLOR_FORMAT)
    }

    fn build(
        device: &wgpu::Device,
        width: u32,
        height: u32,
        sample_count: u32,
        post_process: Option<bool>,
        color_format: wgpu::TextureFormat,
    ) -> Result<Target> {
        check_size(width, height)?;
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture = |label, format, samples, usage, view_formats: &[wgpu::TextureFormat]| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats,
            })
        };
        let no_views: &[wgpu::TextureFormat] = &[];
        let color = texture(
            "kneesim color",
            color_format,
            1,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::COPY_SRC
                | wgpu::TextureUsages::COPY_DST,
            no_views,
        );
        let post = post_process.map(|encoded_view| {
            let views: &[wgpu::TextureFormat] = if encoded_view { &[ENCODED_FORMAT] } else { &[] };
            let scene = texture(
                "kneesim scene frame",
                COLOR_FORMAT,
                1,
                wgpu::TextureUsages::RENDER_ATTACHMENT
                    | wgpu::TextureUsages::TEXTURE_BINDING
                    | wgpu::TextureUsages::COPY_SRC,
                views,
            );
            PostProcessViews {
                scene: scene.create_view(&Default::default()),
                scene_encoded: encoded_view.then(|| {
                    scene.create_view(&wgpu::TextureViewDescriptor {
                        format: Some(ENCODED_FORMAT),
                        ..Default::default()
                    })
                }),
                scene_texture: scene,
            }
        });
        let msaa = (sample_count > 1).then(|| {
            texture(
                "kneesim color msaa",
                COLOR_FORMAT,
                sample_count,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
                no_views,
            )
            .create_view(&Default::default())
        });
        let depth = texture(
            "kneesim depth",
            DEPTH_FORMAT,
            sample_count,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
            no_views,
        );
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("kneesim readback"),
            size: u64::from(padded_bytes_per_row(width)) * u64::from(height),
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Ok(Target {
            width,
            height,
            sample_count,
            color_view: color.create_view(&Default::default()),
            depth_view: depth.create_view(&Default::default()),
            color,
            msaa,
            post,
            readback,
        })
    }

    /// The single-sample colour texture every frame ends in (resolved, with MSAA).
    pub fn color_texture(&self) -> &wgpu::Texture {
        &self.color
    }

    /// The colour texture's view (the post-process's output).
    pub fn color_view(&self) -> &wgpu::TextureView {
        &self.color_view
    }

    /// The views of the post-process pass, if the target has one.
    pub fn post_process_views(&self) -> Option<&PostProcessViews> {
        self.post.as_ref()
    }

    /// The scene pass's colour attachment clearing to `clear` (linear): the colour texture,
    /// the multisampled one resolving into it, or the post-process's input frame.
    pub fn color_attachment(&self, clear: wgpu::Color) -> wgpu::RenderPassColorAttachment<'_> {
        let (view, resolve_target) = match (&self.msaa, &self.post) {
            (Some(msaa), _) => (msaa, Some(&self.color_view)),
            (None, Some(post)) => (&post.scene, None),
            (None, None) => (&self.color_view, None),
        };
        wgpu::RenderPassColorAttachment {
            view,
            depth_slice: None,
            resolve_target,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(clear),
                store: wgpu::StoreOp::Store,
            },
        }
    }

    /// The depth attachment, cleared to the far plane.
    pub fn depth_attachment(&self) -> wgpu::RenderPassDepthStencilAttachment<'_> {
        wgpu::RenderPassDepthStencilAttachment {
            view: &self.depth_view,
            depth_ops: Some(wgpu::Operations {
                load: wgpu::LoadOp::Clear(1.0),
                store: wgpu::StoreOp::Discard,
            }),
            stencil_ops: None,
        }
    }

    /// Record the copy of the post-process's input frame into the colour texture, which the
    /// post-process then overwrites where it changes a pixel; nothing without a
    /// post-process.
    pub fn copy_scene_to_color(&self, encoder: &mut wgpu::CommandEncoder) {
        if let Some(post) = &self.post {
            encoder.copy_texture_to_texture(
                post.scene_texture.as_image_copy(),
                self.color.as_image_copy(),
                wgpu::Extent3d {
                    width: self.width,
                    height: self.height,
                    depth_or_array_layers: 1,
                },
            );
        }
    }

    /// Record the copy of the colour texture into the readback buffer.
    pub fn copy_to_readback(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.copy_texture_to_buffer(
            self.color.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(padded_bytes_per_row(self.width)),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d {
                width: self.width,
                height: self.height,
                depth_or_array_layers: 1,
            },
        );
    }

    /// Wait for the submitted copy and return the image, dropping each row's padding.
    pub fn read_image(&self, device: &wgpu::Device) -> Result<RgbaImage> {
        let slice = self.readback.slice(..);
        let (sender, receiver) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |result| {
            // The receiver outlives the poll below; a send error cannot happen.
            let _ = sender.send(result);
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::invalid(format!("GPU readback: {e}")))?;
        receiver
            .recv()
            .map_err(|e| Error::invalid(format!("GPU readback: {e}")))?
            .map_err(|e| Error::invalid(format!("GPU readback: {e}")))?;
        let padded = padded_bytes_per_row(self.width) as usize;
        let row = self.width as usize * 4;
        let mut pixels = Vec::with_capacity(row * self.height as usize);
        {
            let mapped = slice
                .get_mapped_range()
                .map_err(|e| Error::invalid(format!("GPU readback: {e}")))?;
            for chunk in mapped.chunks(padded).take(self.height as usize) {
                pixels.extend_from_slice(&chunk[..row]);
            }
        }
        self.readback.unmap();
        RgbaImage::from_raw(self.width, self.height, pixels)
            .ok_or_else(|| Error::invalid("GPU readback: wrong buffer size"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_padded_to_256_bytes() {
        assert_eq!(padded_bytes_per_row(1), 256);
        assert_eq!(padded_bytes_per_row(64), 256);
        assert_eq!(padded_bytes_per_row(65), 512);
        assert_eq!(padded_bytes_per_row(320), 1280);
    }

    #[test]
    fn sizes_out_of_range_are_rejected() {
        assert!(check_size(320, 240).is_ok());
        assert!(check_size(8192, 1).is_ok());
        for (w, h) in [(0, 240), (320, 0), (8193, 10), (10, 9000)] {
            let e = check_size(w, h).unwrap_err().to_string();
            assert!(e.contains("out of range"), "{e}");
        }
    }
}
