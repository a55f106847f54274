//! The interactive viewer (feature `gui`): egui panels around the renderer's 3D view —
//! ligament toggles with their force and strain, a flexion scrub with playback, camera
//! presets and mouse orbit, the cartilage heatmap, plots of the motions and forces.
//!
//! A thin application over plain parts: [`ViewerState`] holds everything the user changes and
//! knows nothing of windows or GPUs; [`ViewerApp`] draws it with egui; states come from a
//! [`source::Worker`] thread. The same UI runs in a window ([`window::run_window`]),
//! headless ([`headless::screenshot`]) and under egui_kittest in the tests.

pub mod app;
pub mod headless;
pub mod source;
pub mod state;
mod view3d;
pub mod window;

use std::path::Path;

use image::RgbaImage;

pub use app::{StateSource, ViewerApp};
pub use state::{HeatmapQuantity, LIGAMENT_GROUPS, LigamentGroup, ViewerState};

use crate::Result;

/// Write `image` as a PNG file, atomically (nothing half-written on failure).
pub fn save_png(image: &RgbaImage, path: &Path) -> Result<()> {
    crate::output::write_atomically(path, |out| {
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(out),
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgba8,
        )
        .map_err(std::io::Error::other)
    })
}
