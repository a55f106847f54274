//! Export of results: PNG sequences and movies of rendered frames, with overlays.
//!
//! - [`content`]: what a frame shows (poses, ligament tensions, penetration), GPU-free.
//! - [`render`]: frames of a model drawn with the renderer, overlays on top (feature `gui`).
//! - [`frames`]: the PNG sequence writer, encoding in parallel with rendering (`gui`).
//! - [`movie`]: APNG, GIF and MP4 (through ffmpeg) movies (`gui`).
//! - [`overlay`]: text and colour legends drawn on the CPU (`gui`).
//! - [`command`]: `kneesim render` (`gui`).

pub mod content;

#[cfg(feature = "gui")]
pub mod command;
#[cfg(feature = "gui")]
pub mod frames;
#[cfg(feature = "gui")]
pub mod movie;
#[cfg(feature = "gui")]
pub mod overlay;
#[cfg(feature = "gui")]
pub mod render;
