//! Which knee a segmentation shows, from the anatomy alone.
//!
//! Three directions are taken from the structures: superior (tibia → femur), lateral
//! (medial → lateral tibial cartilage plate, whose labels say which is which) and anterior
//! (femur → patella; or, without a patella, tibia → fibula, which is posterolateral, taken
//! backwards). For a right knee lateral is the subject's right, so (lateral, anterior,
//! superior) is right-handed like (right, anterior, superior) in RAS; for a left knee it is
//! left-handed. The test is a triple product: invariant under rotation, flipped by a mirror.

use crate::mesh::TriMesh;
use crate::model::Side;
use crate::structures::Structure;
use nalgebra::Vector3;
use std::collections::BTreeMap;

/// The detected side and how it was found.
#[derive(Debug, Clone, PartialEq)]
pub struct SideDetection {
    pub side: Side,
    /// Which structure gave the anterior direction.
    pub method: &'static str,
    /// |triple product| of the unit directions; near 0 means the call is unreliable.
    pub confidence: f64,
}

/// Detect the side, or `None` when the needed structures are missing.
pub fn detect_side(meshes: &BTreeMap<Structure, TriMesh>) -> Option<SideDetection> {
    let centroid = |s: Structure| meshes.get(&s).map(|m| m.surface_centroid().coords);
    let femur = centroid(Structure::Femur)?;
    let tibia = centroid(Structure::Tibia)?;
    // The plates, or their bone stand-ins ([`super::plates`]).
    let plate = |s: Structure| {
        super::plates::tibial_plate(meshes, s)
            .ok()
            .map(|m| m.surface_centroid().coords)
    };
    let medial = plate(Structure::MedialTibialCartilage)?;
    let lateral = plate(Structure::LateralTibialCartilage)?;
    let superior = (femur - tibia).try_normalize(1e-9)?;
    let lateral_dir = reject(lateral - medial, &superior)?;
    let (anterior, method) = if let Some(patella) = centroid(Structure::Patella) {
        (patella - femur, "patella anterior to the femur")
    } else if let Some(fibula) = centroid(Structure::Fibula) {
        (tibia - fibula, "fibula posterior to the tibia")
    } else {
        return None;
    };
    let anterior = reject(reject(anterior, &superior)?, &lateral_dir)?;
    let triple = lateral_dir.cross(&anterior).dot(&superior);
    Some(SideDetection {
        side: if triple > 0.0 {
            Side::Right
        } else {
            Side::Left
        },
        method,
        confidence: triple.abs(),
    })
}

/// The unit part of `v` perpendicular to the unit vector `axis`.
fn reject(v: Vector3<f64>, axis: &Vector3<f64>) -> Option<Vector3<f64>> {
    (v - axis * v.dot(axis)).try_normalize(1e-9)
}
