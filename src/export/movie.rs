//! Movies from a frame sequence: APNG (always; pure Rust, the `png` crate), GIF (`image`'s
//! encoder; its 256-colour palette bands the heatmaps, so it comes last) and MP4 (raw frames
//! piped to `ffmpeg` when it is on `PATH`).
//!
//! No pure-Rust MP4 path: the candidates (openh264 compiling its bundled C++ encoder, plus
//! an MP4 muxer) are not pure Rust, add minutes to a 2-core build and an H.264 patent
//! licence question, while APNG already gives a lossless movie with no external program.
//!
//! Frames are encoded on a thread of their own as they arrive, into a temporary sibling of
//! the movie that is renamed into place only when the whole movie is written
//! ([`AtomicFile`]).

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use image::RgbaImage;

use crate::output::AtomicFile;
use crate::{Error, Result};

/// A movie container, from the file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MovieFormat {
    Apng,
    Gif,
    Mp4,
}

/// Frames per second of a movie, the accepted range.
pub const FPS_RANGE: std::ops::RangeInclusive<u32> = 1..=120;

impl MovieFormat {
    /// The format of `path` by its extension (case-insensitive), or a one-line error naming
    /// it. `.png` is accepted as APNG.
    pub fn of_path(path: &Path) -> Result<MovieFormat> {
        let extension = path
            .extension()
            .map(|e| e.to_string_lossy().to_lowercase())
            .unwrap_or_default();
        match extension.as_str() {
            "apng" | "png" => Ok(MovieFormat::Apng),
            "gif" => Ok(MovieFormat::Gif),
            "mp4" => Ok(MovieFormat::Mp4),
            "" => Err(Error::file(
                path,
                "a movie needs an extension: .apng, .gif or .mp4",
            )),
            other => Err(Error::file(
                path,
                format!("unknown movie format '.{other}': use .apng, .gif or .mp4"),
            )),
        }
    }

    /// Check that the format can be written here: MP4 needs `ffmpeg` on `PATH`.
    pub fn check_available(self, path: &Path) -> Result<()> {
        if self == MovieFormat::Mp4 && ffmpeg().is_none() {
            return Err(Error::file(
                path,
                "writing MP4 needs ffmpeg on PATH and none was found; install ffmpeg, or write \
                 .apng or .gif, which need nothing else (so do the PNG frames)",
            ));
        }
        Ok(())
    }
}

/// The `ffmpeg` executable on `PATH`, if any.
pub fn ffmpeg() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|dir| dir.join("ffmpeg"))
        .find(|candidate| is_executable(candidate))
}

fn is_executable(path: &Path) -> bool {
    let Ok(meta) = std::fs::metadata(path) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        meta.is_file() && meta.permissions().mode() & 0o111 != 0
    }
    #[cfg(not(unix))]
    {
        meta.is_file()
    }
}

/// What the encoder thread writes into.
enum Sink {
    /// APNG and GIF: the temporary file itself.
    File(AtomicFile),
    /// MP4: ffmpeg's stdin; ffmpeg writes the temporary file.
    Ffmpeg {
        file: AtomicFile,
        child: Child,
        stdin: ChildStdin,
    },
}

/// A movie being written, frame by frame, on its own thread.
#[derive(Debug)]
pub struct MovieWriter {
    path: PathBuf,
    sender: Option<SyncSender<Arc<RgbaImage>>>,
    thread: Option<JoinHandle<Result<AtomicFile>>>,
}

impl MovieWriter {
    /// Start a movie of `frames` frames of `width`×`height` at `fps`. Fails at once for an
    /// unknown extension, a missing ffmpeg, an out-of-range fps or an unwritable directory.
    pub fn start(path: &Path, width: u32, height: u32, frames: u32, fps: u32) -> Result<Self> {
        let format = MovieFormat::of_path(path)?;
        format.check_available(path)?;
        if !FPS_RANGE.contains(&fps) {
            return Err(Error::file(
                path,
                format!(
                    "{fps} frames per second is out of range {}..={}",
                    FPS_RANGE.start(),
                    FPS_RANGE.end()
                ),
            ));
        }
        if frames == 0 {
            return Err(Error::file(path, "a movie needs at least one frame"));
        }
        let file = AtomicFile::create(path)?;
        let sink = match format {
            MovieFormat::Apng | MovieFormat::Gif => Sink::File(file),
            MovieFormat::Mp4 => spawn_ffmpeg(file, width, height, fps)?,
        };
        // Two frames in flight: the encoder works on one while the next is rendered.
        let (sender, receiver) = sync_channel(2);
        let owned_path = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("kneesim movie".into())
            .spawn(move || {
                encode(format, sink, width, height, frames, fps, receiver)
                    .map_err(|e| e.in_file(&owned_path))
            })
            .map_err(|e| Error::io(path, e))?;
        Ok(MovieWriter {
            path: path.to_path_buf(),
            sender: Some(sender),
            thread: Some(thread),
        })
    }

    /// Queue the next frame (blocks while two are waiting). An encoder that stopped makes
    /// this fail; [`MovieWriter::finish`] then says why.
    pub fn push(&self, frame: Arc<RgbaImage>) -> Result<()> {
        let sender = self.sender.as_ref().expect("not finished");
        sender
            .send(frame)
            .map_err(|_| Error::file(&self.path, "the movie encoder stopped"))
    }

    /// Wait for the last frame to be encoded; the movie is then complete in its temporary
    /// file, to be [`AtomicFile::commit`]ted.
    pub fn finish(mut self) -> Result<AtomicFile> {
        drop(self.sender.take());
        let thread = self.thread.take().expect("finished once");
        thread
            .join()
            .map_err(|_| Error::file(&self.path, "the movie encoder panicked"))?
    }
}

fn spawn_ffmpeg(file: AtomicFile, width: u32, height: u32, fps: u32) -> Result<Sink> {
    let program = ffmpeg().ok_or_else(|| Error::invalid("ffmpeg is not on PATH"))?;
    let size = format!("{width}x{height}");
    let rate = fps.to_string();
    let mut command = Command::new(&program);
    command
        .args(["-hide_banner", "-loglevel", "error", "-nostdin", "-y"])
        .args(["-f", "rawvideo", "-pix_fmt", "rgba", "-s", &size])
        .args(["-framerate", &rate, "-i", "pipe:0"])
        // yuv420p (what players expect) needs even sides: pad odd ones by a pixel.
        .args([
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-pix_fmt",
            "yuv420p",
        ])
        // The temporary file has no .mp4 extension: name the container.
        .args(["-movflags", "+faststart", "-f", "mp4"])
        .arg(file.temp_path())
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let mut child = command
        .spawn()
        .map_err(|e| Error::invalid(format!("cannot run {}: {e}", program.display())))?;
    let stdin = child.stdin.take().expect("stdin is piped");
    Ok(Sink::Ffmpeg { file, child, stdin })
}

fn encode(
    format: MovieFormat,
    sink: Sink,
    width: u32,
    height: u32,
    frames: u32,
    fps: u32,
    receiver: Receiver<Arc<RgbaImage>>,
) -> Result<AtomicFile> {
    let io = |e: std::io::Error| Error::invalid(e.to_string());
    let check = |frame: &RgbaImage| -> Result<()> {
        if frame.dimensions() != (width, height) {
            crate::bail!(
                "a frame is {}×{}, the movie {width}×{height}",
                frame.width(),
                frame.height()
            );
        }
        Ok(())
    };
    let mut written = 0u32;
    let file = match (format, sink) {
        (MovieFormat::Apng, Sink::File(mut file)) => {
            {
                let mut encoder = png::Encoder::new(BufWriter::new(file.file()), width, height);
                encoder.set_color(png::ColorType::Rgba);
                encoder.set_depth(png::BitDepth::Eight);
                encoder.set_compression(png::Compression::Fast);
                let png_error = |e: png::EncodingError| Error::invalid(format!("APNG: {e}"));
                // Loop forever (0 plays); each frame shows for 1/fps s.
                encoder.set_animated(frames, 0).map_err(png_error)?;
                encoder.set_frame_delay(1, fps as u16).map_err(png_error)?;
                let mut writer = encoder.write_header().map_err(png_error)?;
                for frame in receiver.iter().take(frames as usize) {
                    check(&frame)?;
                    writer.write_image_data(frame.as_raw()).map_err(png_error)?;
                    written += 1;
                }
                if written == frames {
                    writer.finish().map_err(png_error)?;
                }
            }
            file
        }
        (MovieFormat::Gif, Sink::File(mut file)) => {
            {
                use image::codecs::gif::{GifEncoder, Repeat};
                let gif_error = |e: image::ImageError| Error::invalid(format!("GIF: {e}"));
                let mut out = BufWriter::new(file.file());
                // Speed 10 of NeuQuant's 1 (best) to 30: the image crate's suggested balance.
                let mut encoder = GifEncoder::new_with_speed(&mut out, 10);
                encoder.set_repeat(Repeat::Infinite).map_err(gif_error)?;
                let delay = image::Delay::from_numer_denom_ms(1000, fps);
                for frame in receiver.iter().take(frames as usize) {
                    check(&frame)?;
                    let frame = image::Frame::from_parts((*frame).clone(), 0, 0, delay);
                    encoder.encode_frame(frame).map_err(gif_error)?;
                    written += 1;
                }
                drop(encoder);
                out.flush().map_err(io)?;
            }
            file
        }
        (
            MovieFormat::Mp4,
            Sink::Ffmpeg {
                file,
                child,
                mut stdin,
            },
        ) => {
            let mut piped = Ok(());
            for frame in receiver.iter().take(frames as usize) {
                check(&frame)?;
                piped = stdin.write_all(frame.as_raw());
                if piped.is_err() {
                    break;
                }
                written += 1;
            }
            drop(stdin);
            let output = child.wait_with_output().map_err(io)?;
            if !output.status.success() {
                let stderr = String::from_utf8_lossy(&output.stderr);
                let last = stderr
                    .lines()
                    .rev()
                    .find(|l| !l.trim().is_empty())
                    .unwrap_or("no message");
                crate::bail!("ffmpeg failed ({}): {}", output.status, last.trim());
            }
            piped.map_err(|e| Error::invalid(format!("writing frames to ffmpeg: {e}")))?;
            file
        }
        _ => unreachable!("the sink matches the format"),
    };
    if written != frames {
        crate::bail!("the movie got {written} of {frames} frames");
    }
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_come_from_the_extension() {
        assert_eq!(
            MovieFormat::of_path(Path::new("a/knee.APNG")).unwrap(),
            MovieFormat::Apng
        );
        assert_eq!(
            MovieFormat::of_path(Path::new("knee.gif")).unwrap(),
            MovieFormat::Gif
        );
        assert_eq!(
            MovieFormat::of_path(Path::new("knee.mp4")).unwrap(),
            MovieFormat::Mp4
        );
        let e = MovieFormat::of_path(Path::new("out/knee.avi"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "out/knee.avi: unknown movie format '.avi': use .apng, .gif or .mp4"
        );
        let e = MovieFormat::of_path(Path::new("knee"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("knee: a movie needs an extension"), "{e}");
    }
}
