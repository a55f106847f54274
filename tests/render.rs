//! Renderer tests on the CPU rasteriser (Mesa llvmpipe): content checks (background, bone,
//! heatmap orientation, ligament colours, colormap on the GPU vs its CPU twin), shader
//! validation with naga, and golden images.
#![cfg(feature = "gui")]

use std::path::PathBuf;
use std::sync::OnceLock;

use image::{Rgba, RgbaImage};
use kneesim::model::KneeModel;
use kneesim::render::scene::{BACKGROUND_SRGB, SLACK_SRGB};
use kneesim::render::{
    AdapterChoice, Camera, Colormap, FrameState, GpuDevice, LigamentLine, Material, RenderOptions,
    Renderer, Scene, View, render_to_image,
};
use kneesim::structures::Structure;

const W: u32 = 320;
const H: u32 = 240;

/// One device per test binary, pinned to the CPU rasteriser so goldens compare: the first
/// adapter whose name contains "llvmpipe" (Vulkan lavapipe before GL llvmpipe; `WGPU_BACKEND`
/// still narrows the backends).
fn gpu() -> &'static GpuDevice {
    static GPU: OnceLock<GpuDevice> = OnceLock::new();
    GPU.get_or_init(|| {
        GpuDevice::new(&AdapterChoice {
            name_contains: Some("llvmpipe".into()),
            ..AdapterChoice::default()
        })
        .expect("the CPU rasteriser (Mesa llvmpipe) is needed for render tests")
    })
}

/// The embedded knee, imported once per test binary (a few seconds).
fn knee() -> &'static KneeModel {
    static KNEE: OnceLock<KneeModel> = OnceLock::new();
    KNEE.get_or_init(|| kneesim::import::embedded_model().unwrap().0)
}

// --- golden images ------------------------------------------------------------------------

/// A channel differing by more than this counts the pixel as different.
const SNAPSHOT_CHANNEL_THRESHOLD: u8 = 24;
/// Differing pixels tolerated: edges rasterise slightly differently between CPU drivers.
const SNAPSHOT_TOLERATED_FRACTION: f64 = 0.005;

/// Compare with `tests/snapshots/NAME.png`; on failure write `NAME.new.png` and
/// `NAME.diff.png` beside it. `UPDATE_SNAPSHOTS=1` rewrites the golden.
fn assert_snapshot(name: &str, image: &RgbaImage) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots");
    let golden = dir.join(format!("{name}.png"));
    let new = dir.join(format!("{name}.new.png"));
    let diff_path = dir.join(format!("{name}.diff.png"));
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some_and(|v| v != "0") {
        std::fs::create_dir_all(&dir).unwrap();
        image.save(&golden).unwrap();
        let _ = std::fs::remove_file(&new);
        let _ = std::fs::remove_file(&diff_path);
        return;
    }
    let Ok(expected) = image::open(&golden) else {
        image.save(&new).unwrap();
        panic!("no golden {golden:?}: wrote {new:?}; run with UPDATE_SNAPSHOTS=1 to accept it");
    };
    let expected = expected.to_rgba8();
    assert_eq!(
        expected.dimensions(),
        image.dimensions(),
        "{name}: size changed"
    );
    let mut diff = RgbaImage::new(image.width(), image.height());
    let mut differing = 0usize;
    for (x, y, p) in image.enumerate_pixels() {
        let q = expected.get_pixel(x, y);
        let d = (0..3).map(|c| p[c].abs_diff(q[c])).max().unwrap();
        if d > SNAPSHOT_CHANNEL_THRESHOLD {
            differing += 1;
            diff.put_pixel(x, y, Rgba([255, 0, 255, 255]));
        } else {
            let g = (p[0] / 3 + p[1] / 3 + p[2] / 3) / 2;
            diff.put_pixel(x, y, Rgba([g, g, g, 255]));
        }
    }
    let tolerated =
        (SNAPSHOT_TOLERATED_FRACTION * (image.width() * image.height()) as f64) as usize;
    if differing > tolerated {
        image.save(&new).unwrap();
        diff.save(&diff_path).unwrap();
        panic!(
            "{name}: {differing} pixels differ by more than {SNAPSHOT_CHANNEL_THRESHOLD} \
             (tolerated {tolerated}); wrote {new:?} and {diff_path:?}"
        );
    }
}

// --- helpers --------------------------------------------------------------------------------

fn near(p: &Rgba<u8>, c: [u8; 3], tolerance: u8) -> bool {
    (0..3).all(|i| p[i].abs_diff(c[i]) <= tolerance)
}

/// Lit ivory at any shading: warm (r ≥ g ≥ b), not saturated, not dark.
fn is_bone(p: &Rgba<u8>) -> bool {
    let [r, g, b] = [p[0], p[1], p[2]].map(i32::from);
    r > 60 && r >= g && g >= b && r - b < r / 3 && b > r / 2
}

/// Pixel position of a world point as `camera` sees it in a `W`×`H` image.
fn pixel_of(camera: &Camera, p: [f32; 3]) -> (u32, u32) {
    let m = camera.view_proj(W as f32 / H as f32);
    let clip: [f32; 4] =
        [0, 1, 2, 3].map(|r| (0..4).map(|c| m[c][r] * [p[0], p[1], p[2], 1.0][c]).sum());
    let (x, y) = (clip[0] / clip[3], clip[1] / clip[3]);
    (
        ((x + 1.0) * 0.5 * W as f32) as u32,
        ((1.0 - y) * 0.5 * H as f32) as u32,
    )
}

/// A camera 200 mm anterior of the origin: +x is image right, +z image up.
fn front_camera() -> Camera {
    Camera {
        eye: [0.0, -200.0, 0.0],
        target: [0.0, 0.0, 0.0],
        up: [0.0, 0.0, 1.0],
        fov_y_deg: 30.0,
        near_mm: 10.0,
        far_mm: 1000.0,
    }
}

fn line(from: [f32; 3], to: [f32; 3], force_n: f32, visible: bool) -> LigamentLine {
    LigamentLine {
        from,
        to,
        force_n,
        visible,
    }
}

fn ligament_scene() -> Scene {
    Scene {
        max_force_n: 400.0,
        ligament_width_mm: 4.0,
        ..Scene::default()
    }
}

// --- tests ----------------------------------------------------------------------------------

#[test]
fn adapter_is_the_cpu_rasteriser() {
    let info = &gpu().adapter;
    eprintln!("adapter: {info:?}");
    assert!(
        info.name.to_lowercase().contains("llvmpipe"),
        "{}",
        info.name
    );
    assert_eq!(info.device_type, wgpu::DeviceType::Cpu);
}

#[test]
fn embedded_knee_lateral_and_anterior_views() {
    let scene = Scene::from_model(knee());
    let frame = FrameState::mri_pose(knee());
    let mut renderer = Renderer::new(gpu(), &scene).unwrap();
    for (view, name) in [
        (View::Lateral, "knee_lateral"),
        (View::Anterior, "knee_anterior"),
    ] {
        let image = renderer
            .render(&frame, &Camera::framing(view, &scene), W, H)
            .unwrap();
        for (x, y) in [(0, 0), (W - 1, 0), (0, H - 1), (W - 1, H - 1)] {
            let p = image.get_pixel(x, y);
            assert!(
                near(p, BACKGROUND_SRGB, 1),
                "{name}: corner ({x}, {y}) is {p:?}"
            );
        }
        let centre: Vec<_> = (W / 2 - 20..W / 2 + 20)
            .flat_map(|x| (H / 2 - 20..H / 2 + 20).map(move |y| (x, y)))
            .collect();
        let bone = centre
            .iter()
            .filter(|&&(x, y)| is_bone(image.get_pixel(x, y)))
            .count();
        assert!(
            bone * 3 > centre.len(),
            "{name}: only {bone} of {} central pixels are bone-coloured",
            centre.len()
        );
        assert_snapshot(name, &image);
    }
}

#[test]
fn heatmap_hot_end_is_on_the_scalar_side() {
    let model = knee();
    let mut scene = Scene::from_model(model);
    let cartilage = Structure::FemoralCartilage.name();
    scene.meshes.retain(|m| m.name == cartilage);
    assert_eq!(scene.meshes.len(), 1);
    let along = |axis: usize, vertices: &[[f32; 3]]| -> Vec<f32> {
        let (lo, hi) = vertices.iter().fold((f32::MAX, f32::MIN), |(lo, hi), v| {
            (lo.min(v[axis]), hi.max(v[axis]))
        });
        vertices
            .iter()
            .map(|v| (v[axis] - lo) / (hi - lo))
            .collect()
    };
    // Scalar = height: hot (red) at the top of an anterior view.
    scene.meshes[0].material = Material::Cartilage {
        scalar: Some(along(2, &scene.meshes[0].vertices)),
        scalar_max: 1.0,
    };
    let camera = Camera::framing(View::Anterior, &scene);
    let mut renderer = Renderer::new(gpu(), &scene).unwrap();
    let image = renderer
        .render(&FrameState::default(), &camera, W, H)
        .unwrap();
    assert_snapshot("heatmap_height_anterior", &image);
    let (hot, cold) = hot_and_cold_centroids(&image);
    assert!(hot.1 < cold.1, "hot {hot:?} should be above cold {cold:?}");

    // Per-frame scalars (as penetration would come): towards +x, the patient's left, which
    // faces the viewer's right in an anterior view.
    let frame = FrameState {
        scalars: vec![(0, along(0, &scene.meshes[0].vertices))],
        ..FrameState::default()
    };
    let image = renderer.render(&frame, &camera, W, H).unwrap();
    let (hot, cold) = hot_and_cold_centroids(&image);
    assert!(
        hot.0 > cold.0,
        "hot {hot:?} should be right of cold {cold:?}"
    );
}

/// Mean (x, y) of red-dominated and of blue-dominated pixels.
fn hot_and_cold_centroids(image: &RgbaImage) -> ((f64, f64), (f64, f64)) {
    let mean = |pred: &dyn Fn(i32, i32, i32) -> bool| {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for (x, y, p) in image.enumerate_pixels() {
            let [r, g, b] = [p[0], p[1], p[2]].map(i32::from);
            if pred(r, g, b) {
                sx += f64::from(x);
                sy += f64::from(y);
                n += 1;
            }
        }
        assert!(n > 50, "too few pixels of a colour ({n})");
        (sx / n as f64, sy / n as f64)
    };
    (
        mean(&|r, g, b| r > b + 60 && r > g),
        mean(&|r, _g, b| b > r + 40),
    )
}

#[test]
fn ligaments_slack_grey_taut_coloured_hidden_absent() {
    let scene = ligament_scene();
    let camera = front_camera();
    let (slack_z, hidden_z, taut_z) = (20.0, 0.0, -20.0);
    let frame = FrameState {
        ligaments: vec![
            line([-40.0, 0.0, slack_z], [40.0, 0.0, slack_z], 0.0, true),
            line([-40.0, 0.0, hidden_z], [40.0, 0.0, hidden_z], 200.0, false),
            line(
                [-40.0, 0.0, taut_z],
                [40.0, 0.0, taut_z],
                scene.max_force_n,
                true,
            ),
        ],
        ..FrameState::default()
    };
    let image = render_to_image(&scene, &frame, &camera, W, H).unwrap();
    assert_snapshot("ligaments", &image);
    let taut = Colormap::Turbo.srgb8(1.0);
    for i in 0..=10 {
        let x = -36.0 + 7.2 * i as f32;
        let (px, py) = pixel_of(&camera, [x, 0.0, slack_z]);
        let p = image.get_pixel(px, py);
        assert!(near(p, SLACK_SRGB, 2), "slack at ({px}, {py}) is {p:?}");
        let (px, py) = pixel_of(&camera, [x, 0.0, taut_z]);
        let p = image.get_pixel(px, py);
        assert!(
            near(p, taut, 3),
            "taut at ({px}, {py}) is {p:?}, want {taut:?}"
        );
        let (px, py) = pixel_of(&camera, [x, 0.0, hidden_z]);
        let p = image.get_pixel(px, py);
        assert!(
            near(p, BACKGROUND_SRGB, 1),
            "hidden at ({px}, {py}) is {p:?}"
        );
    }
    // Alone, a hidden ligament leaves the whole image background.
    let hidden_only = FrameState {
        ligaments: vec![frame.ligaments[1]],
        ..FrameState::default()
    };
    let image = render_to_image(&scene, &hidden_only, &camera, W, H).unwrap();
    assert!(image.pixels().all(|p| near(p, BACKGROUND_SRGB, 1)));
}

#[test]
fn colormap_cpu_twin_known_values() {
    // The polynomial fit's values (R. Du 2019), 8-bit sRGB.
    assert_eq!(Colormap::Turbo.srgb8(0.0), [35, 23, 27]);
    assert_eq!(Colormap::Turbo.srgb8(0.5), TURBO_HALF);
    assert_eq!(Colormap::Turbo.srgb8(1.0), TURBO_ONE);
}

const TURBO_HALF: [u8; 3] = [150, 250, 80];
const TURBO_ONE: [u8; 3] = [144, 13, 0];

#[test]
fn wgsl_colormap_matches_cpu_twin() {
    // A strip of vertical taut lines, force rising left to right through the whole scale.
    let scene = ligament_scene();
    let camera = front_camera();
    let n = 21;
    let t_of = |i: usize| (i as f32 / (n - 1) as f32).max(1e-3);
    let x_of = |i: usize| -45.0 + 90.0 * i as f32 / (n - 1) as f32;
    let frame = FrameState {
        ligaments: (0..n)
            .map(|i| {
                let x = x_of(i);
                line(
                    [x, 0.0, -30.0],
                    [x, 0.0, 30.0],
                    t_of(i) * scene.max_force_n,
                    true,
                )
            })
            .collect(),
        ..FrameState::default()
    };
    let image = render_to_image(&scene, &frame, &camera, W, H).unwrap();
    assert_snapshot("colormap_strip", &image);
    for i in 0..n {
        let (px, py) = pixel_of(&camera, [x_of(i), 0.0, 0.0]);
        let got = image.get_pixel(px, py);
        let want = Colormap::Turbo.srgb8(t_of(i));
        assert!(
            near(got, want, 3),
            "t = {}: GPU {got:?}, CPU {want:?}",
            t_of(i)
        );
    }
}

#[test]
fn every_shader_parses_and_validates() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("shaders");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|f| f.ends_with(".wgsl"))
        .collect();
    files.sort();
    assert_eq!(
        files.len(),
        kneesim::render::SHADER_FILES.len(),
        "{files:?}"
    );
    for file in files {
        let source = kneesim::render::shader_source(&file)
            .unwrap_or_else(|| panic!("{file} is not listed in render::SHADER_FILES"));
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(&source, &file)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string_with_path(&source, &file)));
    }
}

#[test]
fn image_sizes_out_of_range_are_rejected() {
    let scene = ligament_scene();
    for (w, h) in [(0, 240), (320, 0), (8193, 240), (320, 10_000)] {
        let e = render_to_image(&scene, &FrameState::default(), &front_camera(), w, h)
            .unwrap_err()
            .to_string();
        assert!(e.contains("out of range"), "{w}×{h}: {e}");
    }
}

#[test]
fn frames_move_bodies_and_reuse_the_renderer() {
    let scene = Scene::from_model(knee());
    let camera = Camera::framing(View::Anterior, &scene);
    let mut renderer = Renderer::new(gpu(), &scene).unwrap();
    let rest = FrameState::default();
    let a = renderer.render(&rest, &camera, 160, 120).unwrap();
    let b = renderer.render(&rest, &camera, 160, 120).unwrap();
    assert_eq!(a, b, "the same frame renders the same image");
    // Move the femur 1 m away: fewer bone pixels remain.
    let mut away = kneesim::render::scene::IDENTITY;
    away[3][2] = 1000.0;
    let moved = FrameState {
        body_transforms: vec![away],
        ..FrameState::default()
    };
    let c = renderer.render(&moved, &camera, 160, 120).unwrap();
    let bone = |i: &RgbaImage| i.pixels().filter(|p| is_bone(p)).count();
    assert!(bone(&c) < bone(&a) * 3 / 4, "{} vs {}", bone(&c), bone(&a));
    // A different size reuses the pipelines with a new target.
    assert_eq!(
        renderer.render(&rest, &camera, W, H).unwrap().dimensions(),
        (W, H)
    );
}

#[test]
fn msaa_renders_the_same_scene() {
    let scene = ligament_scene();
    let frame = FrameState {
        ligaments: vec![line([-40.0, 0.0, 0.0], [40.0, 0.0, 0.0], 0.0, true)],
        ..FrameState::default()
    };
    let options = RenderOptions { msaa_samples: 4 };
    let mut renderer = Renderer::with_options(gpu(), &scene, &options).unwrap();
    let image = renderer.render(&frame, &front_camera(), W, H).unwrap();
    assert!(near(image.get_pixel(0, 0), BACKGROUND_SRGB, 1));
    assert!(near(image.get_pixel(W / 2, H / 2), SLACK_SRGB, 2));
    assert!(Renderer::with_options(gpu(), &scene, &RenderOptions { msaa_samples: 3 }).is_err());
}
