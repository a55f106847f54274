//! Cost of one frame of the whole viewer while scrubbing: the flexion moves every frame, so
//! the 3D view (1280×720 pixels) is redrawn, copied into egui's texture and painted with the
//! panels and plots; the GPU work is waited for (no readback). Target: ≥ 30 frames per second
//! on the CPU renderer (issue 8).

use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use kneesim::ui::headless::{HeadlessUi, render_state};
use kneesim::ui::{StateSource, ViewerApp};

/// The 3D view's size.
const VIEW_PX: [u32; 2] = [1280, 720];

fn scrubbing_frame(c: &mut Criterion) {
    let model = Arc::new(kneesim::import::embedded_model().unwrap().0);
    let rs = render_state().unwrap();
    let mut app = ViewerApp::new(model, StateSource::prescribed(), Some(&rs), || {}).unwrap();
    app.wait_for_states();
    // Size the window so that the central 3D view is 1280×720: measure the panels once.
    let mut probe = HeadlessUi::new(&rs, 1600, 1000).unwrap();
    probe.frame(&mut app, false).unwrap();
    probe.frame(&mut app, false).unwrap();
    let rect = app.scene_rect().unwrap();
    let width = 1600 - rect.width().round() as u32 + VIEW_PX[0];
    let height = 1000 - rect.height().round() as u32 + VIEW_PX[1];
    let mut ui = HeadlessUi::new(&rs, width, height).unwrap();
    for _ in 0..2 {
        ui.frame(&mut app, false).unwrap();
    }
    let rect = app.scene_rect().unwrap();
    assert_eq!(
        [rect.width().round() as u32, rect.height().round() as u32],
        VIEW_PX,
        "the 3D view's size"
    );
    let mut flexion_deg = 0.0;
    c.bench_function("viewer_frame_scrubbing_view_1280x720", |b| {
        b.iter(|| {
            // 0.7° per frame: between the 1° states, so every frame interpolates.
            flexion_deg = (flexion_deg + 0.7) % 120.0;
            app.state.set_flexion_deg(flexion_deg);
            ui.frame(&mut app, false).unwrap()
        })
    });
    let draws = app.scene_draws();
    c.bench_function("viewer_frame_idle", |b| {
        b.iter(|| ui.frame(&mut app, false).unwrap())
    });
    // Nothing changed: the 3D view was not redrawn.
    assert_eq!(app.scene_draws(), draws);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = scrubbing_frame
}
criterion_main!(benches);
