//! Export tests on the CPU rasteriser: PNG sequences and movies of the embedded knee (the
//! movie's frames are the PNGs'), overlays on exported frames, atomic output on failure,
//! one-line errors for bad paths, formats and a missing GPU adapter, and `kneesim render`
//! end to end from a simulation directory.
#![cfg(feature = "gui")]

mod common;
use common::{gpu, knee};

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use image::RgbaImage;
use kneesim::export::content::{FlexionSweep, HeatmapQuantity, frames_of};
use kneesim::export::frames::{SequenceTarget, frame_file_name, write_sequence};
use kneesim::export::overlay::rgb;
use kneesim::export::render::{
    ColourScales, FrameRenderer, RenderSettings, frame_overlay, render_trajectory,
};
use kneesim::render::{Colormap, View};
use kneesim::trajectory::Trajectory;

const W: u32 = 160;
const H: u32 = 120;

/// Rigid flexion of the embedded knee at 0°, 45° and 90°.
fn three_states() -> &'static Trajectory {
    static T: OnceLock<Trajectory> = OnceLock::new();
    T.get_or_init(|| {
        let sweep: FlexionSweep = "0:90:45".parse().unwrap();
        kneesim::protocol::prescribed_flexion(knee(), &sweep.angles_deg()).unwrap()
    })
}

fn small_settings() -> RenderSettings {
    RenderSettings {
        view: View::Lateral,
        width: W,
        height: H,
        ..RenderSettings::default()
    }
}

/// Frames in `dir/frames` and the movie `dir/NAME` at `fps`.
fn movie_target(dir: &Path, name: &str, fps: u32) -> SequenceTarget {
    SequenceTarget {
        frames_dir: dir.join("frames"),
        movie: Some(dir.join(name)),
        fps,
    }
}

/// The three rigid-flexion states rendered small into `target`.
fn render_three(target: &SequenceTarget) -> kneesim::export::frames::SequenceReport {
    render_trajectory(
        gpu(),
        knee(),
        three_states(),
        &small_settings(),
        target,
        &|_, _| {},
    )
    .unwrap()
}

fn entries(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    names
}

fn decode_apng(path: &Path) -> Vec<Vec<u8>> {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let frames = reader.info().animation_control.unwrap().num_frames;
    (0..frames)
        .map(|_| {
            let mut buf = vec![0; reader.output_buffer_size().unwrap()];
            let info = reader.next_frame(&mut buf).unwrap();
            assert_eq!((info.width, info.height), (W, H));
            buf.truncate(info.buffer_size());
            buf
        })
        .collect()
}

#[test]
fn png_sequence_and_apng_hold_the_same_frames() {
    let dir = tempfile::tempdir().unwrap();
    let target = movie_target(dir.path(), "knee.apng", 10);
    let report = render_three(&target);
    assert_eq!(report.frames, 3);
    assert_eq!(
        entries(dir.path()),
        ["frames", "knee.apng"],
        "no temporaries left"
    );
    assert_eq!(
        entries(&target.frames_dir),
        [
            ".kneesim-output",
            "frame_00000.png",
            "frame_00001.png",
            "frame_00002.png"
        ]
    );
    let pngs: Vec<RgbaImage> = (0..3)
        .map(|i| {
            image::open(target.frames_dir.join(frame_file_name(i)))
                .unwrap()
                .to_rgba8()
        })
        .collect();
    assert!(pngs.iter().all(|p| p.dimensions() == (W, H)));
    // The knee moves: consecutive frames differ.
    assert_ne!(pngs[0], pngs[1]);
    assert_ne!(pngs[1], pngs[2]);
    // The APNG is lossless: its frames are the PNGs, byte for byte.
    let movie = decode_apng(target.movie.as_ref().unwrap());
    assert_eq!(movie.len(), 3);
    for (frame, png) in movie.iter().zip(&pngs) {
        assert_eq!(frame, png.as_raw());
    }
    // Running again replaces the earlier output.
    render_three(&target);
    assert_eq!(entries(dir.path()), ["frames", "knee.apng"]);
}

#[test]
fn gif_movie_has_every_frame_at_the_frame_rate() {
    use image::AnimationDecoder;
    let dir = tempfile::tempdir().unwrap();
    let target = movie_target(dir.path(), "knee.gif", 20);
    render_three(&target);
    let file = std::io::BufReader::new(std::fs::File::open(dir.path().join("knee.gif")).unwrap());
    let frames = image::codecs::gif::GifDecoder::new(file)
        .unwrap()
        .into_frames()
        .collect_frames()
        .unwrap();
    assert_eq!(frames.len(), 3);
    let png = image::open(target.frames_dir.join(frame_file_name(1)))
        .unwrap()
        .to_rgba8();
    for frame in &frames {
        // GIF delays are centiseconds: 1/20 s is 5 cs.
        assert_eq!(frame.delay().numer_denom_ms(), (50, 1));
        assert_eq!(frame.buffer().dimensions(), (W, H));
    }
    // The palette approximates colours: mean channel error stays small.
    let gif = frames[1].buffer();
    let error: f64 = gif
        .pixels()
        .zip(png.pixels())
        .map(|(a, b)| (0..3).map(|c| f64::from(a[c].abs_diff(b[c]))).sum::<f64>())
        .sum::<f64>()
        / f64::from(3 * W * H);
    assert!(error < 6.0, "mean channel error {error}");
}

#[test]
fn overlay_legends_carry_the_colormap_and_text_is_drawn() {
    let settings = RenderSettings {
        width: 640,
        height: 480,
        ..small_settings()
    };
    let trajectory = three_states();
    let frames = frames_of(knee(), trajectory, HeatmapQuantity::Penetration).unwrap();
    let mut renderer = FrameRenderer::new(gpu(), knee(), &frames, &settings).unwrap();
    let image = renderer.render(knee(), &frames[1]).unwrap();
    let bare = {
        let mut plain = FrameRenderer::new(
            gpu(),
            knee(),
            &frames,
            &RenderSettings {
                overlay: false,
                ..settings.clone()
            },
        )
        .unwrap();
        plain.render(knee(), &frames[1]).unwrap()
    };
    // The overlay's layout depends only on the image size: draw it on a copy to find it.
    let scales = *renderer.scales();
    assert_eq!(scales, ColourScales::of_frames(&frames));
    let overlay = frame_overlay(&frames[1], &scales, &settings);
    assert_eq!(overlay.lines[0], "flexion 45.0°");
    // The rigid-flexion states are not equilibria, and the overlay says so.
    assert_eq!(overlay.lines[1], "step 1 of 0–2 · flexing · not converged");
    assert_eq!(overlay.legends[1].max, scales.max_force_n);
    let layout = overlay.draw(&mut bare.clone());
    for legend in &layout.legends {
        let bar = legend.bar;
        for i in 0..bar.width {
            let t = i as f32 / (bar.width - 1) as f32;
            assert_eq!(
                rgb(&image, bar.x + i, bar.y + bar.height / 2),
                Colormap::Turbo.srgb8(t),
                "legend column {i}"
            );
        }
    }
    // Text: near-white ink inside each line's box, none of it in the bare render there.
    for rect in &layout.lines {
        let ink = |img: &RgbaImage| {
            (rect.x..rect.x + rect.width)
                .flat_map(|x| (rect.y..rect.y + rect.height).map(move |y| (x, y)))
                .filter(|&(x, y)| rgb(img, x, y).iter().all(|&c| c > 200))
                .count()
        };
        assert!(ink(&image) > 40, "{rect:?}: {} ink pixels", ink(&image));
        assert_eq!(ink(&bare), 0, "{rect:?}");
    }
    // Away from the overlay the frame is the bare render.
    let (cx, cy) = (settings.width / 2, settings.height / 2);
    assert_eq!(rgb(&image, cx, cy), rgb(&bare, cx, cy));
}

#[test]
fn a_failure_midway_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let target = movie_target(dir.path(), "knee.apng", 10);
    let e = write_sequence(
        &target,
        5,
        (8, 8),
        |i| {
            if i == 3 {
                Err(kneesim::Error::invalid("GPU fell over at frame 3"))
            } else {
                Ok(RgbaImage::new(8, 8))
            }
        },
        &|_, _| {},
    )
    .unwrap_err();
    assert_eq!(e.to_string(), "GPU fell over at frame 3");
    assert!(entries(dir.path()).is_empty(), "{:?}", entries(dir.path()));
    // A frame of the wrong size is an error too, and also leaves nothing.
    let e = write_sequence(
        &target,
        2,
        (8, 8),
        |i| Ok(RgbaImage::new(8 + i as u32, 8)),
        &|_, _| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("frame 1 is 9×8"), "{e}");
    assert!(entries(dir.path()).is_empty(), "{:?}", entries(dir.path()));
}

#[test]
fn bad_output_paths_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let image = |_| Ok(RgbaImage::new(4, 4));
    let target = |frames: PathBuf, movie: Option<PathBuf>| SequenceTarget {
        frames_dir: frames,
        movie,
        fps: 10,
    };
    // A directory of someone else's files is never replaced.
    let foreign = dir.path().join("photos");
    std::fs::create_dir(&foreign).unwrap();
    std::fs::write(foreign.join("holiday.png"), b"mine").unwrap();
    let e = write_sequence(&target(foreign.clone(), None), 1, (4, 4), image, &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a kneesim output directory"), "{e}");
    assert_eq!(std::fs::read(foreign.join("holiday.png")).unwrap(), b"mine");
    // A file where the directory should go.
    let file = dir.path().join("file");
    std::fs::write(&file, b"x").unwrap();
    let e = write_sequence(&target(file.clone(), None), 1, (4, 4), image, &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("exists and is not a directory"), "{e}");
    // Movies: unknown extension, missing directory, inside the frames directory.
    let frames = dir.path().join("frames");
    for (movie, needle) in [
        (dir.path().join("knee.avi"), "unknown movie format '.avi'"),
        (dir.path().join("knee"), "a movie needs an extension"),
        (dir.path().join("nowhere/knee.gif"), "does not exist"),
        (frames.join("knee.apng"), "inside the frames directory"),
    ] {
        let e = write_sequence(
            &target(frames.clone(), Some(movie.clone())),
            1,
            (4, 4),
            image,
            &|_, _| {},
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(needle), "{movie:?}: {e}");
        assert!(e.starts_with(&movie.display().to_string()), "{e}");
        assert!(!e.contains('\n'));
    }
    assert_eq!(entries(dir.path()), ["file", "photos"]);
}

#[test]
fn mp4_goes_through_ffmpeg_when_it_is_on_path() {
    let dir = tempfile::tempdir().unwrap();
    let target = movie_target(dir.path(), "knee.mp4", 10);
    // Odd sides: the encoder pads them to even ones for yuv420p.
    let (w, h) = (33, 21);
    let frame = |i: usize| {
        Ok(RgbaImage::from_fn(w, h, |x, _| {
            image::Rgba([(x * 7) as u8, (i * 60) as u8, 128, 255])
        }))
    };
    let result = write_sequence(&target, 4, (w, h), frame, &|_, _| {});
    if kneesim::export::movie::ffmpeg().is_none() {
        let e = result.unwrap_err().to_string();
        assert!(
            e.contains("needs ffmpeg on PATH") && e.contains(".apng"),
            "{e}"
        );
        assert!(entries(dir.path()).is_empty());
        return;
    }
    result.unwrap();
    assert_eq!(entries(dir.path()), ["frames", "knee.mp4"]);
    let bytes = std::fs::read(dir.path().join("knee.mp4")).unwrap();
    assert_eq!(&bytes[4..8], b"ftyp", "an MP4 file");
    if let Ok(probe) = Command::new("ffprobe")
        .args(["-v", "error", "-count_frames", "-select_streams", "v:0"])
        .args(["-show_entries", "stream=nb_read_frames,width,height"])
        .args(["-of", "csv=p=0"])
        .arg(dir.path().join("knee.mp4"))
        .output()
    {
        let text = String::from_utf8_lossy(&probe.stdout);
        assert_eq!(text.trim(), "34,22,4");
    }
}

// --- the command line ---------------------------------------------------------------------

fn kneesim(args: &[&str], env: &[(&str, &str)]) -> (i32, String, String) {
    let runtime = tempfile::tempdir().unwrap();
    let mut command = Command::new(env!("CARGO_BIN_EXE_kneesim"));
    command
        .args(args)
        // Mesa's Wayland probe complains without it.
        .env("XDG_RUNTIME_DIR", runtime.path());
    for (k, v) in env {
        command.env(k, v);
    }
    let out = command.output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The stderr lines that are kneesim's own (not the adapter log).
fn error_lines(stderr: &str) -> Vec<&str> {
    stderr
        .lines()
        .filter(|l| l.starts_with("kneesim: error"))
        .collect()
}

#[test]
fn render_without_an_adapter_fails_in_one_line_and_the_rest_works() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    let frames = frames.to_str().unwrap();
    for env in [
        ("WGPU_ADAPTER_NAME", "nonexistent"),
        ("WGPU_BACKEND", "metal"),
    ] {
        let (code, _, stderr) = kneesim(&["render", "-o", frames], &[env]);
        assert_eq!(code, 1, "{stderr}");
        assert_eq!(stderr.lines().count(), 1, "{stderr}");
        assert!(
            stderr.starts_with("kneesim: error: no GPU adapter ("),
            "{stderr}"
        );
        assert!(stderr.contains(&format!("{}={}", env.0, env.1)), "{stderr}");
    }
    assert!(entries(dir.path()).is_empty());
    // The GPU-free commands do not care.
    let stl = dir.path().join("tetra.stl");
    std::fs::write(
        &stl,
        "solid t\n\
         facet normal 0 0 -1\nouter loop\nvertex 0 0 0\nvertex 0 1 0\nvertex 1 0 0\nendloop\nendfacet\n\
         facet normal 0 -1 0\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 0 1\nendloop\nendfacet\n\
         facet normal -1 0 0\nouter loop\nvertex 0 0 0\nvertex 0 0 1\nvertex 0 1 0\nendloop\nendfacet\n\
         facet normal 1 1 1\nouter loop\nvertex 1 0 0\nvertex 0 1 0\nvertex 0 0 1\nendloop\nendfacet\n\
         endsolid t\n",
    )
    .unwrap();
    let (code, stdout, stderr) = kneesim(
        &["check-mesh", stl.to_str().unwrap()],
        &[("WGPU_ADAPTER_NAME", "nonexistent")],
    );
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("4 triangles"), "{stdout}");
}

#[test]
fn render_argument_errors_come_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    let frames = frames.to_str().unwrap();
    let avi = dir.path().join("knee.avi");
    let mp4 = dir.path().join("knee.mp4");
    let empty_path = tempfile::tempdir().unwrap();
    for (args, env, needle) in [
        (
            vec!["--movie", avi.to_str().unwrap()],
            vec![],
            "unknown movie format '.avi': use .apng, .gif or .mp4",
        ),
        (
            vec!["--movie", mp4.to_str().unwrap()],
            vec![("PATH", empty_path.path().to_str().unwrap())],
            "writing MP4 needs ffmpeg on PATH and none was found; install ffmpeg, or write .apng or .gif",
        ),
        (
            vec!["--width", "0"],
            vec![],
            "image size 0×720 is out of range",
        ),
        (vec!["--height", "9000"], vec![], "out of range"),
        (vec!["--msaa", "2"], vec![], "--msaa 2: use 1 or 4"),
        (
            vec![
                "--movie",
                avi.with_extension("gif").to_str().unwrap(),
                "--fps",
                "0",
            ],
            vec![],
            "--fps 0 is out of range",
        ),
    ] {
        let mut all = vec!["render", "-o", frames];
        all.extend(args.iter().copied());
        let (code, _, stderr) = kneesim(&all, &env);
        assert_eq!(code, 1, "{args:?}: {stderr}");
        let errors = error_lines(&stderr);
        assert_eq!(errors.len(), 1, "{stderr}");
        assert!(errors[0].contains(needle), "{args:?}: {stderr}");
        // Rejected before the GPU is even opened.
        assert!(!stderr.contains("adapter"), "{stderr}");
    }
    let (code, _, stderr) = kneesim(&["render", "-o", frames, "--view", "sideways"], &[]);
    assert_eq!(code, 2, "clap's usage error: {stderr}");
    assert!(stderr.contains("unknown view 'sideways'"), "{stderr}");
    let (code, _, stderr) = kneesim(&["render", "-o", frames, "--aa", "ssaa"], &[]);
    assert_eq!(code, 2, "clap's usage error: {stderr}");
    assert!(
        stderr.contains("unknown anti-aliasing 'ssaa': use one of fxaa, msaa4, off"),
        "{stderr}"
    );
    let (code, _, stderr) = kneesim(&["render", "-o", frames, "--aa", "off", "--msaa", "4"], &[]);
    assert_eq!(code, 2, "--aa and --msaa conflict: {stderr}");
    assert!(entries(dir.path()).is_empty());
}

#[test]
fn render_reads_a_simulation_directory() {
    let dir = tempfile::tempdir().unwrap();
    let simulation = dir.path().join("sim");
    let mut trajectory = three_states().clone();
    for state in &mut trajectory.states {
        // The CSV holds finite numbers only; the rigid-flexion hook's residuals are NaN.
        state.residual_force_n = 0.0;
        state.residual_moment_nmm = 0.0;
    }
    trajectory
        .write_dir(&simulation, &serde_json::json!({}))
        .unwrap();
    // Read back, the states have no per-vertex penetration; the export recomputes it at the
    // states' poses and gets what the hook computed.
    let read = Trajectory::read_dir(&simulation).unwrap();
    assert!(read.states.iter().all(|s| s.plates.is_none()));
    let penetration = HeatmapQuantity::Penetration;
    let recomputed = frames_of(knee(), &read, penetration).unwrap();
    let original = frames_of(knee(), three_states(), penetration).unwrap();
    for (a, b) in recomputed.iter().zip(&original) {
        assert!((a.flexion_deg - b.flexion_deg).abs() < 1e-9);
        assert_eq!(a.ligament_forces_n, b.ligament_forces_n);
        for c in 0..2 {
            let worst = a.heatmap[c]
                .iter()
                .zip(&b.heatmap[c])
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-3, "compartment {c}: {worst} mm");
        }
    }
    assert!(
        original[2].heatmap.iter().flatten().any(|&d| d > 0.0),
        "rigid flexion to 90° puts the plates into the femoral cartilage"
    );

    let frames = dir.path().join("frames");
    let movie = dir.path().join("knee.apng");
    let (code, stdout, stderr) = kneesim(
        &[
            "render",
            "--simulated",
            simulation.to_str().unwrap(),
            "--view",
            "anterior",
            "--width",
            "96",
            "--height",
            "64",
            "-o",
            frames.to_str().unwrap(),
            "--movie",
            movie.to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("3 frames written to"), "{stdout}");
    assert!(
        stderr.contains("adapter"),
        "the chosen adapter is logged: {stderr}"
    );
    assert_eq!(entries(&frames).len(), 4);
    let frame = image::open(frames.join("frame_00002.png")).unwrap();
    assert_eq!((frame.width(), frame.height()), (96, 64));

    // A simulation of the other side is refused in one line.
    let mut mirrored = trajectory.clone();
    mirrored.side = kneesim::model::Side::Left;
    let other = dir.path().join("left");
    mirrored.write_dir(&other, &serde_json::json!({})).unwrap();
    let (code, _, stderr) = kneesim(
        &[
            "render",
            "--simulated",
            other.to_str().unwrap(),
            "-o",
            dir.path().join("f2").to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(code, 1);
    let errors = error_lines(&stderr);
    assert_eq!(
        errors,
        ["kneesim: error: the simulation is of a left knee, the model a right one"]
    );
}

#[test]
fn render_solves_a_flexion_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let frames = dir.path().join("frames");
    let (code, stdout, stderr) = kneesim(
        &[
            "render",
            "--flexion",
            "0:2:1",
            "--width",
            "64",
            "--height",
            "48",
            "--msaa",
            "1",
            "-o",
            frames.to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains("3 frames written to"), "{stdout}");
    assert_eq!(entries(&frames).len(), 4);
    let first = image::open(frames.join("frame_00000.png"))
        .unwrap()
        .to_rgba8();
    let last = image::open(frames.join("frame_00002.png"))
        .unwrap()
        .to_rgba8();
    assert_ne!(first, last, "the knee moved between 0° and 2°");
}

/// `--heatmap pressure` colours the plates by contact pressure: per frame and compartment
/// the pressure adds up, over the plate's vertex areas, to the contact force of the state,
/// and the legend says pressure in MPa. `--heatmap none` draws plain cartilage and no
/// heatmap legend.
#[test]
fn pressure_and_no_heatmap_exports() {
    use kneesim::mechanics::contact::{Compartment, TibiofemoralContact};
    let trajectory = three_states();
    let frames = frames_of(knee(), trajectory, HeatmapQuantity::Pressure).unwrap();
    let contact = TibiofemoralContact::from_model(knee()).unwrap();
    let mut most_n = 0.0f64;
    for (frame, state) in frames.iter().zip(&trajectory.states) {
        for c in Compartment::ALL {
            let areas = contact.plate(c).vertex_areas_mm2();
            let force_n: f64 = frame.heatmap[c.index()]
                .iter()
                .zip(areas)
                .map(|(&p, a)| f64::from(p) * a)
                .sum();
            let expected_n = state.contact[c.index()].force_n;
            assert!(
                (force_n - expected_n).abs() <= 1e-3 * expected_n + 1e-3,
                "{c:?} at {}°: Σ P A = {force_n} N, contact force {expected_n} N",
                frame.flexion_deg
            );
            most_n = most_n.max(force_n);
        }
    }
    assert!(most_n > 50.0, "some frame is in contact: {most_n} N");
    let settings = RenderSettings {
        heatmap: HeatmapQuantity::Pressure,
        ..small_settings()
    };
    let scales = ColourScales::of_frames(&frames);
    let overlay = frame_overlay(&frames[2], &scales, &settings);
    assert_eq!(overlay.legends[0].title, "pressure");
    assert_eq!(overlay.legends[0].unit, "MPa");
    let top = frames
        .iter()
        .flat_map(|f| f.heatmap.iter().flatten())
        .fold(0.0f32, |m, &v| m.max(v));
    assert!(scales.max_heatmap >= top && scales.max_heatmap < 2.5 * top);

    let plain = frames_of(knee(), trajectory, HeatmapQuantity::None).unwrap();
    assert!(plain.iter().all(|f| f.heatmap.iter().all(Vec::is_empty)));
    let settings = RenderSettings {
        heatmap: HeatmapQuantity::None,
        ..small_settings()
    };
    let overlay = frame_overlay(&plain[2], &ColourScales::of_frames(&plain), &settings);
    let titles: Vec<_> = overlay.legends.iter().map(|l| l.title.as_str()).collect();
    assert_eq!(titles, ["ligament tension"]);
}
