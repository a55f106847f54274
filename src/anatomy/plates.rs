//! The articular surfaces of the tibiofemoral joint: the femoral cartilage and each
//! compartment's tibial plate, or, where the segmentation has none (cartilage worn through
//! to bone, or not labelled), the bone: the femur, and the tibia's own proximal surface on
//! that side (issue 4: "a compartment without cartilage falls back to bone"). The contact,
//! the side detection and the landmarks all take the surfaces from here.

use std::borrow::Cow;
use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};

use crate::mesh::TriMesh;
use crate::structures::Structure;
use crate::{Error, Result, bail};

/// How far below the tibia's most proximal point (the tip of the intercondylar eminence,
/// which stands several millimetres above the plateau) its surface counts as the plateau, mm:
/// enough to hold both condyles' articular surfaces on the embedded knee (tested), little of
/// the metaphysis below.
pub const PLATEAU_BAND_MM: f64 = 12.0;

/// A bone-plate triangle faces the femur: its normal within ~70° of the superior direction.
const FACING_COSINE: f64 = 0.35;

/// A bone-plate triangle lies at least this far to its compartment's side of the plateau's
/// centre, mm (the eminence between the condyles is neither compartment's).
const CENTRE_GAP_MM: f64 = 3.0;

/// ... and within this distance of the femoral cartilage as imaged, mm: under the condyle,
/// where the tibial cartilage would have been (a few mm thick, e.g. Eckstein et al. 2001,
/// Arthritis Rheum 44(10): 1.5–3 mm), not the plateau's rim beyond it.
const UNDER_CONDYLE_MM: f64 = 6.0;

/// The femoral cartilage, or the femur where the model has none.
pub fn femoral_surface(meshes: &BTreeMap<Structure, TriMesh>) -> Result<&TriMesh> {
    meshes
        .get(&Structure::FemoralCartilage)
        .or_else(|| meshes.get(&Structure::Femur))
        .ok_or_else(|| Error::invalid("no femoral cartilage and no femur"))
}

/// The plate `plate` (medial or lateral tibial cartilage) as the model has it, or built from
/// the tibia's proximal surface on that side when it has none.
pub fn tibial_plate(
    meshes: &BTreeMap<Structure, TriMesh>,
    plate: Structure,
) -> Result<Cow<'_, TriMesh>> {
    let (lateral_sign, other) = match plate {
        Structure::LateralTibialCartilage => (1.0, Structure::MedialTibialCartilage),
        Structure::MedialTibialCartilage => (-1.0, Structure::LateralTibialCartilage),
        _ => bail!("{plate} is not a tibial cartilage plate"),
    };
    if let Some(mesh) = meshes.get(&plate) {
        return Ok(Cow::Borrowed(mesh));
    }
    let get = |s: Structure| {
        meshes
            .get(&s)
            .ok_or_else(|| Error::invalid(format!("no {plate} and no {s} to stand in for it")))
    };
    let (femur, tibia) = (get(Structure::Femur)?, get(Structure::Tibia)?);
    // Under the condyle: near the femoral cartilage, or, without it, near the femur by its
    // thickness more (Eckstein et al. 2001: about as thick as the tibia's).
    let under = match meshes.get(&Structure::FemoralCartilage) {
        Some(cartilage) => Proximity::new(cartilage, UNDER_CONDYLE_MM),
        None => Proximity::new(femur, 2.0 * UNDER_CONDYLE_MM),
    };
    let superior = (femur.surface_centroid() - tibia.surface_centroid())
        .try_normalize(1e-9)
        .ok_or_else(|| Error::invalid("the femur's and tibia's centroids coincide"))?;
    let height = |p: &Point3<f64>| p.coords.dot(&superior);
    let top = tibia.vertices.iter().map(height).fold(f64::MIN, f64::max);
    let band: Vec<&Point3<f64>> = tibia
        .vertices
        .iter()
        .filter(|p| height(p) >= top - PLATEAU_BAND_MM)
        .collect();
    let centre = Point3::from(
        band.iter().map(|p| p.coords).sum::<Vector3<f64>>() / band.len().max(1) as f64,
    );
    // Towards the subject's lateral side: from the other plate, or towards the fibula.
    let towards = match (meshes.get(&other), meshes.get(&Structure::Fibula)) {
        (Some(o), _) => (o.surface_centroid() - centre) * -lateral_sign,
        (None, Some(fibula)) => fibula.surface_centroid() - tibia.surface_centroid(),
        (None, None) => bail!(
            "no {plate}: its bone stand-in needs the other plate or the fibula to tell the sides apart"
        ),
    };
    let lateral = (towards - superior * towards.dot(&superior))
        .try_normalize(1e-9)
        .ok_or_else(|| Error::invalid(format!("no {plate}: the sides lie along the tibia")))?;
    let on_side = |p: &Point3<f64>| {
        height(p) >= top - PLATEAU_BAND_MM
            && lateral_sign * (p - centre).dot(&lateral) >= CENTRE_GAP_MM
            && under.within(p)
    };
    let mut index = vec![u32::MAX; tibia.vertices.len()];
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for (t, tri) in tibia.triangles.iter().enumerate() {
        let n = tibia.triangle_normal_scaled(t);
        let facing = n.dot(&superior) > FACING_COSINE * n.norm();
        if !facing || !tri.iter().all(|&v| on_side(&tibia.vertices[v as usize])) {
            continue;
        }
        triangles.push(tri.map(|v| {
            let slot = &mut index[v as usize];
            if *slot == u32::MAX {
                *slot = vertices.len() as u32;
                vertices.push(tibia.vertices[v as usize]);
            }
            *slot
        }));
    }
    if triangles.is_empty() {
        bail!("no {plate}, and the tibia has no proximal surface on that side to stand in");
    }
    Ok(Cow::Owned(TriMesh::new(vertices, triangles)))
}

/// Whether points lie within `radius` of any vertex of a mesh: its vertices hashed into
/// cubic cells of that size, so a query looks at the 27 cells around a point.
struct Proximity<'a> {
    mesh: &'a TriMesh,
    radius: f64,
    cells: std::collections::HashMap<[i64; 3], Vec<u32>>,
}

impl<'a> Proximity<'a> {
    fn new(mesh: &'a TriMesh, radius: f64) -> Self {
        let mut cells: std::collections::HashMap<[i64; 3], Vec<u32>> = Default::default();
        for (i, p) in mesh.vertices.iter().enumerate() {
            cells
                .entry(Self::cell(p, radius))
                .or_default()
                .push(i as u32);
        }
        Proximity {
            mesh,
            radius,
            cells,
        }
    }

    fn cell(p: &Point3<f64>, size: f64) -> [i64; 3] {
        [p.x, p.y, p.z].map(|c| (c / size).floor() as i64)
    }

    fn within(&self, p: &Point3<f64>) -> bool {
        let [x, y, z] = Self::cell(p, self.radius);
        (-1..=1).any(|dx| {
            (-1..=1).any(|dy| {
                (-1..=1).any(|dz| {
                    self.cells.get(&[x + dx, y + dy, z + dz]).is_some_and(|v| {
                        v.iter().any(|&i| {
                            (self.mesh.vertices[i as usize] - p).norm_squared()
                                <= self.radius * self.radius
                        })
                    })
                })
            })
        })
    }
}
