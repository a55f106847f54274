//! The viewer driven for real: egui_kittest clicks its widgets by label on the embedded knee,
//! the 3D view is the renderer's output on lavapipe, and the window test runs the built binary
//! under Xvfb.

#![cfg(feature = "gui")]

use std::process::Command;
use std::sync::{Arc, OnceLock};

use eframe::egui;
use egui::accesskit::Role;
use egui_kittest::kittest::Queryable;
use egui_kittest::{Harness, SnapshotOptions, wgpu::WgpuTestRenderer};
use image::RgbaImage;
use kneesim::anatomy::jcs::joint_coordinates;
use kneesim::model::KneeModel;
use kneesim::render::scene::{bodies, isometry_to_transform};
use kneesim::render::{Camera, Colormap, Scene, View};
use kneesim::trajectory::ModelFrames;
use kneesim::ui::headless::render_state;
use kneesim::ui::{StateSource, ViewerApp};

/// The UI size of every test, points (= pixels).
const SIZE: [f32; 2] = [1280.0, 800.0];
/// One frame at 30 frames per second.
const STEP_DT_S: f32 = 1.0 / 30.0;

fn knee() -> Arc<KneeModel> {
    static KNEE: OnceLock<Arc<KneeModel>> = OnceLock::new();
    KNEE.get_or_init(|| Arc::new(kneesim::import::embedded_model().unwrap().0))
        .clone()
}

/// The viewer on the embedded knee with its prescribed-flexion states all in, under a
/// kittest harness that paints with the same egui-wgpu renderer the 3D view registers with.
fn viewer() -> Harness<'static, ViewerApp> {
    let rs = render_state().unwrap();
    let mut app = ViewerApp::new(knee(), StateSource::prescribed(), Some(&rs), || {}).unwrap();
    app.wait_for_states();
    Harness::builder()
        .with_size(SIZE)
        .with_step_dt(STEP_DT_S)
        .renderer(WgpuTestRenderer::from_render_state(rs))
        .build_ui_state(|ui, app: &mut ViewerApp| app.ui(ui), app)
}

/// Pixels inside the 3D view within `tolerance` of `color` (8-bit sRGB) in every channel.
fn count_color(image: &RgbaImage, rect: egui::Rect, color: [u8; 3], tolerance: u8) -> usize {
    let (x0, y0) = (rect.min.x.ceil() as u32, rect.min.y.ceil() as u32);
    let (x1, y1) = (
        (rect.max.x as u32).min(image.width()),
        (rect.max.y as u32).min(image.height()),
    );
    (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let p = image.get_pixel(x, y).0;
            (0..3).all(|c| p[c].abs_diff(color[c]) <= tolerance)
        })
        .count()
}

/// Pixels inside `rect` that differ between two images.
fn count_changed(a: &RgbaImage, b: &RgbaImage, rect: egui::Rect) -> usize {
    let (x0, y0) = (rect.min.x.ceil() as u32, rect.min.y.ceil() as u32);
    let (x1, y1) = (rect.max.x as u32, rect.max.y as u32);
    (y0..y1.min(a.height()))
        .flat_map(|y| (x0..x1.min(a.width())).map(move |x| (x, y)))
        .filter(|&(x, y)| a.get_pixel(x, y) != b.get_pixel(x, y))
        .count()
}

#[test]
fn unchecking_aacl_hides_its_line() {
    let mut harness = viewer();
    // 20° flexion: aACL is taut and the only ligament in its colour; the medial view looks
    // at it across the notch.
    harness.state_mut().state.set_flexion_deg(20.0);
    harness.state_mut().state.set_view(View::Posterior);
    harness.run();
    let app = harness.state();
    let aacl = app.state.ligament_index("aACL").unwrap();
    let force_n = app.state.current().unwrap().ligaments[aacl].force_n;
    assert!(force_n > 20.0, "aACL should be taut at 20°: {force_n} N");
    let scene = Scene::from_model(&knee());
    // Ligaments are unlit: exactly the colormap colour of their tension (shaders/lines.wgsl).
    let color = Colormap::Turbo.srgb8((force_n as f32 / scene.max_force_n).min(1.0));
    let rect = app.scene_rect().unwrap();
    let before = harness.render().unwrap();
    let shown = count_color(&before, rect, color, 3);
    assert!(shown > 150, "aACL colour {color:?}: only {shown} pixels");
    let draws = harness.state().scene_draws();

    harness.get_by_label("aACL").click();
    harness.run();
    assert!(!harness.state().state.ligament_visible[aacl]);
    assert!(
        harness.state().scene_draws() > draws,
        "the view was not redrawn"
    );
    let after = harness.render().unwrap();
    let hidden = count_color(&after, rect, color, 3);
    assert!(
        hidden * 20 < shown,
        "{hidden} pixels of aACL's colour remain of {shown}"
    );
    // The rest of the 3D view is unchanged: the pixels that changed are aACL's.
    let changed = count_changed(&before, &after, rect);
    assert!(
        changed <= shown + shown / 20,
        "{changed} pixels changed, aACL had {shown}"
    );
    harness.snapshot("viewer_aacl_hidden");

    // Its group is now mixed; clicking the group shows the whole ACL again.
    harness.get_by_label("ACL").click();
    harness.run();
    let state = &harness.state().state;
    assert!(state.ligament_visible[aacl]);
    assert!(state.ligament_visible[state.ligament_index("pACL").unwrap()]);
}

#[test]
fn removing_aacl_from_mechanics_recomputes_without_it() {
    let mut harness = viewer();
    harness.state_mut().state.set_flexion_deg(20.0);
    harness.run();
    let aacl = harness.state().state.ligament_index("aACL").unwrap();
    let pacl = harness.state().state.ligament_index("pACL").unwrap();
    let before = harness.state().state.current().unwrap();
    assert!(before.ligaments[aacl].force_n > 20.0);
    harness.get_by_label("aACL").click_secondary();
    harness.run();
    harness.get_by_label("Remove aACL from mechanics").click();
    harness.run_steps(2);
    assert!(
        !harness.state().state.model.file.ligaments[aacl].enabled,
        "computing {}",
        harness.state().state.computing
    );
    harness.state_mut().wait_for_states();
    harness.run();
    let state = &harness.state().state;
    assert!(!state.model.file.ligaments[aacl].enabled);
    assert_eq!(state.trajectory.states.len(), 121, "every state recomputed");
    assert!((state.flexion_deg - 20.0).abs() < 1e-9, "back at 20°");
    let after = state.current().unwrap();
    assert_eq!(after.ligaments[aacl].force_n, 0.0);
    // Prescribed kinematics: the other bundles are where they were.
    assert_eq!(after.ligaments[pacl], before.ligaments[pacl]);
    harness.get_by_label("removed");
    // Still drawn (hiding is the checkbox's job), now slack grey.
    let frame = state.frame_state();
    assert!(
        frame
            .ligaments
            .iter()
            .any(|l| l.visible && l.force_n == 0.0)
    );
}

#[test]
fn mcl_group_checkbox_hides_all_five_bundles() {
    let mut harness = viewer();
    harness.get_by_label("MCL").click();
    harness.run();
    let state = &harness.state().state;
    for name in ["dMCLa", "dMCLp", "oMCLa", "oMCLp", "sMCL"] {
        assert!(
            !state.ligament_visible[state.ligament_index(name).unwrap()],
            "{name}"
        );
    }
    assert!(state.ligament_visible[state.ligament_index("LCL").unwrap()]);
    // A hidden ligament draws nothing.
    let frame = state.frame_state();
    let hidden = frame.ligaments.iter().filter(|l| !l.visible).count();
    assert_eq!(hidden, 5, "one straight segment per MCL bundle");
}

#[test]
fn flexion_slider_moves_angle_readout_and_tibia() {
    let mut harness = viewer();
    harness
        .get_by_role_and_label(Role::Slider, "flexion (°)")
        .set_value_accesskit(37.5);
    harness.run();
    let app = harness.state();
    assert!(
        (app.state.flexion_deg - 37.5).abs() < 1e-9,
        "{}",
        app.state.flexion_deg
    );
    harness.get_by_label("flexion 37.5°");
    // The tibia is where the joint coordinates say 37.5° (independently of the viewer's
    // interpolation: the Grood & Suntay angles of the frames it shows).
    let current = app.state.current().unwrap();
    let side = knee().file.side;
    let jcs = joint_coordinates(&current.femur_frame, &current.tibia_frame, side).unwrap();
    assert!(
        (jcs.flexion_deg() - 37.5).abs() < 1e-6,
        "{}",
        jcs.flexion_deg()
    );
    // …and the renderer gets that pose for the tibia.
    let frames = ModelFrames::of(&knee()).unwrap();
    let expected = isometry_to_transform(&current.body_poses(&frames).tibia);
    let drawn = app.state.frame_state().transform(bodies::TIBIA);
    for (c, e) in drawn.iter().flatten().zip(expected.iter().flatten()) {
        assert!((c - e).abs() < 1e-4, "{drawn:?} vs {expected:?}");
    }
    // Only the flexion differs from 0°: the tibia has turned by exactly 37.5° about the
    // femoral X axis (R_T = R_F R_x(a) R_y(b) R_z(c), module doc of anatomy::jcs).
    let at_zero = kneesim::ui::source::state_at_flexion(&app.state.trajectory, 0.0).unwrap();
    let turn = current.tibia_frame.rotation * at_zero.tibia_frame.rotation.inverse();
    assert!(
        (turn.angle().to_degrees() - 37.5).abs() < 1e-6,
        "{}",
        turn.angle().to_degrees()
    );
    let axis = turn.axis().unwrap();
    assert!(
        axis.dot(&current.femur_frame.axis_x()).abs() > 1.0 - 1e-9,
        "{axis:?}"
    );
}

#[test]
fn play_advances_and_space_pauses() {
    let mut harness = viewer();
    harness.state_mut().state.set_flexion_deg(10.0);
    harness.get_by_label("Play").click();
    harness.step();
    assert!(harness.state().state.playback.playing);
    let start = harness.state().state.flexion_deg;
    harness.run_steps(4);
    let advanced = harness.state().state.flexion_deg - start;
    // Four frames of 1/30 s at the default 15 °/s: 0.5° each.
    let per_frame = harness.state().state.playback.speed_deg_per_s * f64::from(STEP_DT_S);
    assert!(
        (advanced - 4.0 * per_frame).abs() < 1e-6,
        "advanced {advanced}°, expected {}",
        4.0 * per_frame
    );
    harness.get_by_label("Pause");
    harness.key_press(egui::Key::Space);
    harness.step();
    assert!(!harness.state().state.playback.playing);
    let paused = harness.state().state.flexion_deg;
    harness.run_steps(2);
    assert_eq!(harness.state().state.flexion_deg, paused);
}

#[test]
fn arrow_and_number_keys() {
    let mut harness = viewer();
    harness.state_mut().state.set_flexion_deg(30.0);
    harness.key_press(egui::Key::ArrowRight);
    harness.key_press(egui::Key::ArrowRight);
    harness.step();
    assert!((harness.state().state.flexion_deg - 32.0).abs() < 1e-9);
    harness.key_press(egui::Key::ArrowLeft);
    harness.step();
    assert!((harness.state().state.flexion_deg - 31.0).abs() < 1e-9);
    // 4 = lateral: the camera looks from the knee's lateral side.
    harness.key_press(egui::Key::Num4);
    harness.step();
    let scene = Scene::from_model(&knee());
    let camera = harness.state().state.camera();
    let preset = Camera::framing(View::Lateral, &scene);
    for i in 0..3 {
        assert!(
            (camera.eye[i] - preset.eye[i]).abs() < 1e-2,
            "{camera:?} vs {preset:?}"
        );
    }
    harness.snapshot("viewer_lateral");
}

#[test]
fn dragging_the_view_orbits_and_scrolling_zooms() {
    let mut harness = viewer();
    let rect = {
        harness.run();
        harness.state().scene_rect().unwrap()
    };
    let before = harness.state().state.orbit;
    let centre = rect.center();
    harness.event(egui::Event::PointerMoved(centre));
    harness.event(egui::Event::PointerButton {
        pos: centre,
        button: egui::PointerButton::Primary,
        pressed: true,
        modifiers: Default::default(),
    });
    harness.step();
    harness.event(egui::Event::PointerMoved(centre + egui::vec2(100.0, 0.0)));
    harness.step();
    harness.event(egui::Event::PointerButton {
        pos: centre + egui::vec2(100.0, 0.0),
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: Default::default(),
    });
    harness.step();
    let after = harness.state().state.orbit;
    // 100 points at 0.01 rad per point, dragging right turns the camera the other way.
    let turned = (before.azimuth_rad - after.azimuth_rad).rem_euclid(std::f32::consts::TAU);
    assert!((turned - 1.0).abs() < 0.05, "turned {turned} rad");
    harness.event(egui::Event::MouseWheel {
        unit: egui::MouseWheelUnit::Point,
        delta: egui::vec2(0.0, 50.0),
        modifiers: Default::default(),
        phase: egui::TouchPhase::Move,
        source: egui::MouseWheelSource::Wheel,
    });
    harness.run_steps(10);
    assert!(harness.state().state.orbit.distance_mm < after.distance_mm);
}

#[test]
fn whole_ui_snapshots() {
    let mut harness = viewer();
    harness.state_mut().state.set_flexion_deg(0.0);
    harness.run();
    harness.snapshot("viewer_extension");
    harness.state_mut().state.set_flexion_deg(90.0);
    harness.state_mut().state.set_view(View::Medial);
    harness.run();
    harness.snapshot_options("viewer_90deg_medial", &SnapshotOptions::default());
}

/// Distinct colours of an image, and whether a region is all one colour.
fn distinct_colors(image: &RgbaImage) -> usize {
    let mut colors: Vec<[u8; 4]> = image.pixels().map(|p| p.0).collect();
    colors.sort_unstable();
    colors.dedup();
    colors.len()
}

#[test]
fn headless_screenshot_command_writes_the_whole_ui() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("view.png");
    let out = Command::new(env!("CARGO_BIN_EXE_kneesim"))
        .args(["view", "--screenshot"])
        .arg(&file)
        .args(["--flexion", "45", "--width", "1024", "--height", "640"])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let image = image::open(&file).unwrap().to_rgba8();
    assert_eq!(image.dimensions(), (1024, 640));
    assert!(
        distinct_colors(&image) > 500,
        "{} colours",
        distinct_colors(&image)
    );
    // The renderer's background fills the 3D view (right of the ligament panel).
    let bg = kneesim::render::scene::BACKGROUND_SRGB;
    let bg_pixels = image.pixels().filter(|p| p.0[..3] == bg[..]).count();
    assert!(bg_pixels > 50_000, "{bg_pixels} background pixels");
}

#[test]
fn without_a_display_view_points_at_render() {
    let out = Command::new(env!("CARGO_BIN_EXE_kneesim"))
        .arg("view")
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].contains("no display") && lines[0].contains("kneesim render"),
        "{stderr}"
    );
}

/// The real window, once: Xvfb, eframe on wgpu, five frames, ViewportCommand::Screenshot.
#[test]
fn window_screenshot_under_xvfb() {
    let xvfb = Command::new("xvfb-run").arg("--help").output();
    assert!(
        xvfb.is_ok(),
        "xvfb-run is missing: install Debian's xvfb and xauth (scripts/test does)"
    );
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("window.png");
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1400x900x24"])
        .arg(env!("CARGO_BIN_EXE_kneesim"))
        .args(["view", "--flexion", "30", "--screenshot-after", "5"])
        .arg(&file)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "status {:?}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let image = image::open(&file).unwrap().to_rgba8();
    assert!(
        image.width() >= 1000 && image.height() >= 600,
        "{:?}",
        image.dimensions()
    );
    assert!(
        distinct_colors(&image) > 200,
        "{} colours",
        distinct_colors(&image)
    );
    // The 3D view is not uniform: it has the background and the bones.
    let (w, h) = image.dimensions();
    let centre = image::imageops::crop_imm(&image, w / 3, h / 6, w / 2, h / 2).to_image();
    let bg = kneesim::render::scene::BACKGROUND_SRGB;
    let bg_pixels = centre.pixels().filter(|p| p.0[..3] == bg[..]).count();
    let total = (centre.width() * centre.height()) as usize;
    assert!(
        bg_pixels > total / 10 && bg_pixels < total * 9 / 10,
        "{bg_pixels} of {total} background pixels in the view"
    );
}
