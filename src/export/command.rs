//! `kneesim render`: its arguments and the library call behind them, so `main.rs` stays a
//! thin dispatcher.

use std::path::{Path, PathBuf};

use super::content::{HeatmapQuantity, StatesArgs};
use super::frames::{SequenceReport, SequenceTarget, check_target};
use super::movie::FPS_RANGE;
use super::render::{RenderSettings, render_trajectory};
use crate::model::KneeModel;
use crate::render::{Antialiasing, GpuDevice, View};
use crate::{Error, Result};

/// Render frames of the knee: a PNG sequence `FRAMES/frame_00000.png`, … and optionally a
/// movie of them.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub states: StatesArgs,
    /// Camera: lateral, anterior, posterior, medial, superior or isometric.
    #[arg(long, default_value = "lateral")]
    pub view: View,
    /// Image width, px (1 to 8192).
    #[arg(long, default_value_t = 1280)]
    pub width: u32,
    /// Image height, px (1 to 8192).
    #[arg(long, default_value_t = 720)]
    pub height: u32,
    /// Frames directory (created; an earlier kneesim output there is replaced).
    #[arg(short, long, value_name = "FRAMES")]
    pub output: PathBuf,
    /// Also write a movie: FILE.apng, FILE.gif or FILE.mp4 (MP4 needs ffmpeg on PATH).
    #[arg(long, value_name = "FILE")]
    pub movie: Option<PathBuf>,
    /// Movie frame rate.
    #[arg(long, default_value_t = 24)]
    pub fps: u32,
    /// Edge anti-aliasing: fxaa (a post-process on one sample per pixel), msaa4 (4× MSAA:
    /// on a CPU rasteriser about twice fxaa's time) or off.
    #[arg(long, default_value_t = Antialiasing::Fxaa)]
    pub aa: Antialiasing,
    /// MSAA samples per pixel, 4 or 1: the same as `--aa msaa4` or `--aa off`.
    #[arg(long, conflicts_with = "aa")]
    pub msaa: Option<u32>,
    /// Leave out the text and colour legends.
    #[arg(long)]
    pub no_overlay: bool,
    /// Leave out the ligaments.
    #[arg(long)]
    pub no_ligaments: bool,
    /// What colours the tibial plates: penetration (mm), pressure (MPa) or none.
    #[arg(long, value_enum, default_value_t = HeatmapQuantity::Penetration)]
    pub heatmap: HeatmapQuantity,
}

/// Run `kneesim render`: check every argument and find the GPU before loading the model
/// with `load_model(args.states.model)`, then solve the sweep (or read the simulation) and write
/// the frames. `solving(done, total)` follows the solved angles, `progress(done, total)`
/// the rendered frames.
pub fn run(
    args: &RenderArgs,
    load_model: impl FnOnce(Option<&Path>) -> Result<KneeModel>,
    solving: &dyn Fn(usize, usize),
    progress: &dyn Fn(usize, usize),
) -> Result<SequenceReport> {
    crate::render::readback::check_size(args.width, args.height)?;
    let antialiasing = match args.msaa {
        Some(samples @ (1 | 4)) => Antialiasing::of_msaa_samples(samples)?,
        Some(samples) => crate::bail!("--msaa {samples}: use 1 or 4 samples per pixel"),
        None => args.aa,
    };
    let target = SequenceTarget {
        frames_dir: args.output.clone(),
        movie: args.movie.clone(),
        fps: args.fps,
    };
    check_target(&target)?;
    let inputs = args.states.inputs();
    crate::output::check_output_dir(&args.output, &inputs)?;
    if let Some(movie) = &args.movie {
        crate::output::check_not_an_input(movie, &inputs)?;
    }
    if let Some(movie) = &args.movie
        && !FPS_RANGE.contains(&args.fps)
    {
        return Err(Error::file(
            movie,
            format!(
                "--fps {} is out of range {}..={}",
                args.fps,
                FPS_RANGE.start(),
                FPS_RANGE.end()
            ),
        ));
    }
    let gpu = GpuDevice::headless()?;
    let model = args.states.load_model(load_model)?;
    let trajectory = args.states.states(&model, solving)?;
    let settings = RenderSettings {
        view: args.view,
        width: args.width,
        height: args.height,
        antialiasing,
        overlay: !args.no_overlay,
        ligaments: !args.no_ligaments,
        heatmap: args.heatmap,
        ..RenderSettings::default()
    };
    render_trajectory(&gpu, &model, &trajectory, &settings, &target, progress)
}
