//! Cost of one 1280×720 frame of the embedded knee, rendered and read back (the loop body of
//! a PNG sequence or a movie export), on whatever adapter the environment selects.

use criterion::{Criterion, criterion_group, criterion_main};
use kneesim::render::{Camera, FrameState, GpuDevice, Renderer, Scene, View};

fn frame_1280x720(c: &mut Criterion) {
    let (model, _) = kneesim::import::embedded_model().unwrap();
    let scene = Scene::from_model(&model);
    let frame = FrameState::mri_pose(&model);
    let camera = Camera::framing(View::Isometric, &scene);
    let gpu = GpuDevice::headless().unwrap();
    let mut renderer = Renderer::new(&gpu, &scene).unwrap();
    c.bench_function("render_knee_1280x720_readback", |b| {
        b.iter(|| renderer.render(&frame, &camera, 1280, 720).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = frame_1280x720
}
criterion_main!(benches);
