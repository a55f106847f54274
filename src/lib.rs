//! kneesim: a patient-specific multibody model of the tibiofemoral joint built from a
//! segmented knee MRI.
//!
//! Data flow (see `docs/` and the README): a label map ([`imaging`]) becomes one surface mesh
//! per structure ([`mesh`]), which together with the anatomy and mechanics sections form a
//! model directory ([`model`]) that the rest of kneesim reads.
//!
//! Units inside the core: millimetres, newtons, seconds, radians. World coordinates are
//! patient LPS (x towards the patient's left, y posterior, z superior), in millimetres.

pub mod analysis;
pub mod anatomy;
pub mod binary;
pub mod error;
pub mod export;
pub mod imaging;
pub mod import;
pub mod mechanics;
pub mod mesh;
pub mod model;
pub mod osim;
pub mod output;
pub mod protocol;
#[cfg(feature = "gui")]
pub mod render;
pub mod solver;
pub mod state;
pub mod structures;
pub mod table;
pub mod trajectory;
#[cfg(feature = "gui")]
pub mod ui;

pub use error::{Error, Result};
