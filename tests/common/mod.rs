//! Helpers shared by the integration tests.
#![allow(dead_code)]

use kneesim::mesh::TriMesh;
use kneesim::model::{FrameEntry, KneeModel, Side};
use nalgebra::{Point3, Vector3};
use std::sync::OnceLock;

/// Run the kneesim binary with `args` in `cwd`, waiting for it.
pub fn kneesim(args: &[&str], cwd: &std::path::Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_kneesim"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("kneesim runs")
}

/// The embedded knee, imported once per test binary (a few seconds).
pub fn knee() -> &'static KneeModel {
    static KNEE: OnceLock<KneeModel> = OnceLock::new();
    KNEE.get_or_init(|| kneesim::import::embedded_model().unwrap().0)
}

/// One device per test binary, pinned to the CPU rasteriser so that pictures compare: the
/// first adapter whose name contains "llvmpipe" (Vulkan lavapipe before GL llvmpipe;
/// `WGPU_BACKEND` still narrows the backends).
#[cfg(feature = "gui")]
pub fn gpu() -> &'static kneesim::render::GpuDevice {
    use kneesim::render::{AdapterChoice, GpuDevice};
    static GPU: OnceLock<GpuDevice> = OnceLock::new();
    GPU.get_or_init(|| {
        GpuDevice::new(&AdapterChoice {
            name_contains: Some("llvmpipe".into()),
            ..AdapterChoice::default()
        })
        .expect("the CPU rasteriser (Mesa llvmpipe) is needed for the render tests")
    })
}

/// The model carried by a point map (and its linear part for directions); `mirror` reverses
/// the triangles (so the meshes stay outward), flips the side and keeps the frames
/// right-handed with X to the subject's right: X' = −M X, Y' = M Y, Z' = M Z.
pub fn transform_model(
    model: &KneeModel,
    point: &dyn Fn(&Point3<f64>) -> Point3<f64>,
    vector: &dyn Fn(&Vector3<f64>) -> Vector3<f64>,
    mirror: bool,
) -> KneeModel {
    let mut m = model.clone();
    for mesh in m.meshes.values_mut() {
        let triangles = if mirror {
            mesh.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect()
        } else {
            mesh.triangles.clone()
        };
        *mesh = TriMesh::new(mesh.vertices.iter().map(point).collect(), triangles);
    }
    let p3 = |a: &[f64; 3]| -> [f64; 3] { point(&Point3::from(*a)).coords.into() };
    let v3 = |a: &[f64; 3]| -> [f64; 3] { vector(&Vector3::from(*a)).into() };
    for l in &mut m.file.ligaments {
        for a in &mut l.path {
            a.position_mm = p3(&a.position_mm);
        }
    }
    for lm in m.file.landmarks.values_mut() {
        lm.position_mm = p3(&lm.position_mm);
    }
    for w in &mut m.file.wraps {
        // The map's scale (1 for a rigid motion or a mirror, 1e-3 for metres).
        let centre = Point3::from(w.centre_mm);
        w.radius_mm *= (point(&(centre + Vector3::from(w.axis))) - point(&centre)).norm();
        w.axis = vector(&Vector3::from(w.axis)).normalize().into();
        w.centre_mm = p3(&w.centre_mm);
    }
    for f in m.file.frames.values_mut() {
        let x = v3(&f.x_axis);
        *f = FrameEntry {
            origin_mm: p3(&f.origin_mm),
            x_axis: if mirror { [-x[0], -x[1], -x[2]] } else { x },
            y_axis: v3(&f.y_axis),
            z_axis: v3(&f.z_axis),
            ..f.clone()
        };
    }
    if mirror {
        m.file.side = match m.file.side {
            Side::Right => Side::Left,
            Side::Left => Side::Right,
        };
    }
    // Another knee now: it is no longer the model it was copied from.
    m.origin = kneesim::model::ModelOrigin::in_memory(&m);
    m
}

/// The model mirrored in the scanner's x (a left copy of a right knee, or back).
pub fn mirrored(model: &KneeModel) -> KneeModel {
    let mirror = |p: &Point3<f64>| Point3::new(-p.x, p.y, p.z);
    transform_model(model, &mirror, &|v| Vector3::new(-v.x, v.y, v.z), true)
}

pub mod variants;
