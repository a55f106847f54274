//! Ligament and capsule attachments from an anatomical atlas (paper §2.3.1): the 15 tensile
//! elements, each placed from a description relative to the landmarks of
//! [`super::landmarks`], in the bone frames, scaled to the patient and snapped to the bone.
//!
//! A site is a reference landmark plus an offset (lateral, anterior, proximal) in mm for a
//! nominal knee, so that the same description serves right and left knees. Femoral offsets
//! are scaled by the epicondylar width |Lepi − Mepi| / [`NOMINAL_EPICONDYLAR_WIDTH_MM`],
//! tibial and fibular ones by the plateau width |Mctc − Lctc| / [`NOMINAL_PLATEAU_WIDTH_MM`].
//! The point is then snapped to the closest point of the bone surface, among the triangles
//! that face the way the site faces (e.g. the medial wall of the lateral condyle for the ACL,
//! which a plain closest point could confuse with the notch roof); when none does, among all.
//!
//! Sources of the descriptions (mm values are theirs where quoted, otherwise estimates from
//! their figures and descriptions, to be refined against more specimens):
//! - LaPrade RF et al. 2007, "The anatomy of the medial part of the knee", J Bone Joint Surg
//!   Am 89:2000–2010: sMCL femoral 3.2 mm proximal and 4.8 mm posterior to the medial
//!   epicondyle, tibial 61.2 mm distal to the joint line; deep MCL meniscofemoral part distal
//!   to the sMCL origin, meniscotibial part just below the joint line; the posterior oblique
//!   ligament (our oMCL) from near the adductor tubercle (taken ≈ 12.6 mm proximal and 8.3 mm
//!   posterior to the epicondyle, the POL ≈ 7.7 mm distal and 6.4 mm posterior to it) to the
//!   posteromedial tibia; semimembranosus (OPL origin) on the posteromedial tibia.
//! - LaPrade RF et al. 2003, "The posterolateral attachments of the knee", Am J Sports Med
//!   31:854–860: LCL femoral 1.4 mm proximal and 3.1 mm posterior to the lateral epicondyle,
//!   distal on the lateral fibular head; arcuate (APL) complex from the fibular styloid.
//! - Claes S et al. 2013, "Anatomy of the anterolateral ligament of the knee", J Anat
//!   223:321–328: ALL from the lateral epicondyle region to the tibia midway between Gerdy's
//!   tubercle and the fibular head, about 6.5 mm below the lateral joint line; Kennedy MI
//!   et al. 2015 (Am J Sports Med 43:1606–1615) put its femoral origin ≈ 4.7 mm proximal and
//!   posterior to the epicondyle.
//! - Girgis FG et al. 1975 (Clin Orthop 106:216–231) and Amis AA & Dawkins GP 1991 (J Bone
//!   Joint Surg Br 73:260–267): ACL femoral on the medial wall of the lateral condyle, posterior
//!   in the notch, anteromedial bundle proximal, posterolateral distal; tibial anterior to and
//!   between the spines. PCL femoral on the lateral wall of the medial condyle, anterior in
//!   the notch; tibial in the posterior intercondylar fossa about 1 cm below the plateau.
//! - Blankevoort L & Huiskes R 1991 (J Biomech Eng 113:263–269): the bundle layout and the
//!   posterior capsule elements (mCAP, lCAP over the condyles to the posterior tibial rim).
//!
//! The embedded tibia is imaged only ~67 mm below the joint: a tibial site is kept at least
//! [`CUT_CLEARANCE_MM`] above the cut end of the imaged bone, which on that knee moves the
//! sMCL insertion up from 61 mm to about 57 mm below the joint line (a shorter sMCL).
//!
//! Without a fibula, LCL and APL attach to the posterolateral tibia and a warning says so.

use super::frames::lateral_sign;
use super::landmarks::DetectedAnatomy;
use crate::mechanics::ligament::{DEFAULT_TRANSITION_STRAIN, default_parameters};
use crate::mesh::{TriMesh, closest_point_on_triangle};
use crate::model::{Attachment, Body, Ligament, PointSource, Side};
use crate::structures::Structure;
use crate::{Error, Result};
use nalgebra::{Point3, Vector3};
use std::collections::BTreeMap;

/// Epicondylar width of the knee the femoral offsets are written for, mm (a typical adult
/// transepicondylar width).
pub const NOMINAL_EPICONDYLAR_WIDTH_MM: f64 = 80.0;

/// Distance between the medial and lateral tibial condyle centres the tibial offsets are
/// written for, mm.
pub const NOMINAL_PLATEAU_WIDTH_MM: f64 = 42.0;

/// Tibial sites stay at least this far above the cut end of the imaged tibia, mm.
pub const CUT_CLEARANCE_MM: f64 = 10.0;

/// A facing triangle's outward normal makes less than ~73° with the site's facing direction.
const FACING_COSINE: f64 = 0.3;

/// The point a site is described from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ref {
    Lepi,
    Mepi,
    Mppc,
    Lppc,
    #[allow(dead_code)]
    Mctc,
    Lctc,
    Otib,
    /// The most proximal point of the fibula (the styloid's tip).
    FibulaTip,
}

/// One attachment description: reference, offset (lateral, anterior, proximal) in mm of the
/// nominal knee, and the direction (same axes) the bone surface there faces.
#[derive(Debug, Clone, Copy)]
struct Site {
    from: Ref,
    offset: [f64; 3],
    facing: [f64; 3],
}

const fn site(from: Ref, offset: [f64; 3], facing: [f64; 3]) -> Site {
    Site {
        from,
        offset,
        facing,
    }
}

const LATERAL: [f64; 3] = [1.0, 0.0, 0.0];
const MEDIAL: [f64; 3] = [-1.0, 0.0, 0.0];
const POSTERIOR: [f64; 3] = [0.0, -1.0, 0.0];
const UP: [f64; 3] = [0.0, 0.0, 1.0];

/// One bundle: femoral site and distal (tibial or fibular) site.
struct Bundle {
    name: &'static str,
    femur: Site,
    distal: Site,
    distal_body: Body,
}

const fn bundle(name: &'static str, femur: Site, distal: Site, distal_body: Body) -> Bundle {
    Bundle {
        name,
        femur,
        distal,
        distal_body,
    }
}

/// The atlas. Offsets: [lateral, anterior, proximal] mm from the reference, nominal knee.
const ATLAS: [Bundle; 15] = {
    use Ref::*;
    [
        // Cruciates (Girgis 1975; Amis & Dawkins 1991). Femoral: the notch walls, described
        // from the posterior condyles (whose inner walls they are), which locate the notch
        // more reliably than Ofem.
        bundle(
            "aACL",
            site(Lppc, [-11.0, 6.0, 3.0], MEDIAL),
            site(Otib, [-2.0, 10.0, -3.0], UP),
            Body::Tibia,
        ),
        bundle(
            "pACL",
            site(Lppc, [-10.0, 4.0, -4.0], MEDIAL),
            site(Otib, [2.0, 5.0, -3.0], UP),
            Body::Tibia,
        ),
        bundle(
            "aPCL",
            site(Mppc, [9.0, 25.0, -4.0], LATERAL),
            site(Otib, [1.0, -16.0, -10.0], [0.0, -1.0, 0.5]),
            Body::Tibia,
        ),
        bundle(
            "pPCL",
            site(Mppc, [8.0, 20.0, -8.0], LATERAL),
            site(Otib, [-1.0, -19.0, -17.0], [0.0, -1.0, 0.3]),
            Body::Tibia,
        ),
        // Lateral side (LaPrade 2003; Claes 2013; Kennedy 2015).
        bundle(
            "LCL",
            site(Lepi, [0.0, -3.1, 1.4], LATERAL),
            site(FibulaTip, [4.0, 2.0, -12.0], [1.0, 0.3, 0.0]),
            Body::Fibula,
        ),
        bundle(
            "ALL",
            site(Lepi, [0.0, -3.3, 3.3], LATERAL),
            site(Lctc, [18.0, 2.0, -9.0], LATERAL),
            Body::Tibia,
        ),
        // Medial side (LaPrade 2007).
        bundle(
            "sMCL",
            site(Mepi, [0.0, -4.8, 3.2], MEDIAL),
            site(Mctc, [-5.0, 5.0, -61.2], [-1.0, 0.3, 0.0]),
            Body::Tibia,
        ),
        bundle(
            "dMCLa",
            site(Mepi, [0.0, 0.0, -8.0], MEDIAL),
            site(Mctc, [-18.0, 4.0, -6.0], MEDIAL),
            Body::Tibia,
        ),
        bundle(
            "dMCLp",
            site(Mepi, [0.0, -8.0, -8.0], MEDIAL),
            site(Mctc, [-18.0, -6.0, -6.0], MEDIAL),
            Body::Tibia,
        ),
        bundle(
            "oMCLa",
            site(Mepi, [0.0, -12.7, 5.9], [-1.0, -0.5, 0.0]),
            site(Mctc, [-15.0, -12.0, -7.0], [-1.0, -1.0, 0.0]),
            Body::Tibia,
        ),
        bundle(
            "oMCLp",
            site(Mepi, [0.0, -16.7, 3.9], [-1.0, -0.5, 0.0]),
            site(Mctc, [-10.0, -18.0, -7.0], [-0.5, -1.0, 0.0]),
            Body::Tibia,
        ),
        // Posterior (LaPrade 2007 semimembranosus; LaPrade 2003 arcuate; Blankevoort 1991).
        bundle(
            "OPL",
            site(Lppc, [-6.0, 0.0, 12.0], POSTERIOR),
            site(Mctc, [-8.0, -18.0, -12.0], POSTERIOR),
            Body::Tibia,
        ),
        bundle(
            "APL",
            site(Lppc, [2.0, 0.0, 8.0], POSTERIOR),
            site(FibulaTip, [0.0, -2.0, -1.0], [0.0, -1.0, 1.0]),
            Body::Fibula,
        ),
        bundle(
            "mCAP",
            site(Mppc, [0.0, 0.0, 12.0], POSTERIOR),
            site(Mctc, [0.0, -20.0, -6.0], POSTERIOR),
            Body::Tibia,
        ),
        bundle(
            "lCAP",
            site(Lppc, [0.0, 0.0, 12.0], POSTERIOR),
            site(Lctc, [0.0, -20.0, -6.0], POSTERIOR),
            Body::Tibia,
        ),
    ]
};

/// Where LCL and APL go on the posterolateral tibia when there is no fibula.
const LCL_WITHOUT_FIBULA: Site = site(Ref::Lctc, [22.0, -8.0, -25.0], LATERAL);
const APL_WITHOUT_FIBULA: Site = site(Ref::Lctc, [12.0, -18.0, -14.0], POSTERIOR);

/// The closest point of `mesh` to `p` and its distance (brute force over the triangles),
/// among the triangles whose outward normal passes `keep`; `None` when none does.
pub fn closest_point_on_mesh_where(
    mesh: &TriMesh,
    p: &Point3<f64>,
    keep: impl Fn(&Vector3<f64>) -> bool,
) -> Option<(Point3<f64>, f64)> {
    let mut best: Option<(Point3<f64>, f64)> = None;
    for t in 0..mesh.triangles.len() {
        let n = mesh.triangle_normal_scaled(t);
        if !keep(&n) {
            continue;
        }
        let [a, b, c] = mesh.corners(t);
        let q = closest_point_on_triangle(p, &a, &b, &c).0;
        let d = (q - p).norm();
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((q, d));
        }
    }
    best
}

/// The closest point of `mesh` to `p` and its distance; `None` for a mesh without triangles.
pub fn closest_point_on_mesh(mesh: &TriMesh, p: &Point3<f64>) -> Option<(Point3<f64>, f64)> {
    closest_point_on_mesh_where(mesh, p, |_| true)
}

/// The structure an attachment body's surface is.
fn structure_of(body: Body) -> Structure {
    match body {
        Body::Femur => Structure::Femur,
        Body::Tibia => Structure::Tibia,
        Body::Fibula => Structure::Fibula,
    }
}

/// The context every site is placed in.
struct Placer<'a> {
    meshes: &'a BTreeMap<Structure, TriMesh>,
    anatomy: &'a DetectedAnatomy,
    side: Side,
    femur_scale: f64,
    tibia_scale: f64,
    /// Lowest height along the tibial axis at which a tibial site may be.
    tibia_floor: f64,
    fibula_tip: Option<Point3<f64>>,
}

impl Placer<'_> {
    /// The world point of a site before snapping.
    fn target(&self, site: &Site, body: Body) -> Result<Point3<f64>> {
        let l = &self.anatomy.landmarks;
        let reference = match site.from {
            Ref::Lepi => l.lepi,
            Ref::Mepi => l.mepi,
            Ref::Mppc => l.mppc,
            Ref::Lppc => l.lppc,
            Ref::Mctc => l.mctc,
            Ref::Lctc => l.lctc,
            Ref::Otib => l.otib,
            Ref::FibulaTip => self
                .fibula_tip
                .ok_or_else(|| Error::invalid("attachments: no fibula"))?,
        };
        let frame = self.anatomy.frame(body);
        let scale = match body {
            Body::Femur => self.femur_scale,
            Body::Tibia | Body::Fibula => self.tibia_scale,
        };
        let [lat, ant, prox] = site.offset;
        let local = Vector3::new(lateral_sign(self.side) * lat, ant, prox) * scale;
        let mut p = reference + frame.vector_to_world(&local);
        if body != Body::Femur {
            let z = frame.axis_z();
            let h = p.coords.dot(&z);
            if h < self.tibia_floor {
                p += z * (self.tibia_floor - h);
            }
        }
        Ok(p)
    }

    /// A site snapped to its bone's surface.
    fn place(&self, site: &Site, body: Body) -> Result<Point3<f64>> {
        let target = self.target(site, body)?;
        let structure = structure_of(body);
        let mesh = self
            .meshes
            .get(&structure)
            .ok_or_else(|| Error::invalid(format!("attachments: no {structure} mesh")))?;
        let [lat, ant, prox] = site.facing;
        let facing = self.anatomy.frame(body).vector_to_world(&Vector3::new(
            lateral_sign(self.side) * lat,
            ant,
            prox,
        ));
        let facing = facing.normalize();
        let snapped = closest_point_on_mesh_where(mesh, &target, |n| {
            n.dot(&facing) > FACING_COSINE * n.norm()
        })
        .or_else(|| closest_point_on_mesh(mesh, &target))
        .ok_or_else(|| Error::invalid(format!("attachments: the {structure} mesh is empty")))?;
        Ok(snapped.0)
    }
}

/// Place the 15 tensile elements of paper §2.3.1 on the bones (method and sources in the
/// module doc), with [`default_parameters`] for stiffness and reference strain. Returns the
/// ligaments (path = [femoral, distal attachment], source automatic) and warnings (e.g. LCL
/// and APL moved to the tibia for want of a fibula).
pub fn place_attachments(
    meshes: &BTreeMap<Structure, TriMesh>,
    anatomy: &DetectedAnatomy,
    side: Side,
) -> Result<(Vec<Ligament>, Vec<String>)> {
    let l = &anatomy.landmarks;
    let femur_scale = (l.lepi - l.mepi).norm() / NOMINAL_EPICONDYLAR_WIDTH_MM;
    let tibia_scale = (l.lctc - l.mctc).norm() / NOMINAL_PLATEAU_WIDTH_MM;
    if !(femur_scale.is_finite()
        && femur_scale > 0.1
        && tibia_scale.is_finite()
        && tibia_scale > 0.1)
    {
        crate::bail!(
            "attachments: the landmarks give an implausible knee size (epicondylar width {:.1} mm, plateau width {:.1} mm)",
            (l.lepi - l.mepi).norm(),
            (l.lctc - l.mctc).norm()
        );
    }
    let z_t = anatomy.tibia_frame.axis_z();
    let tibia = meshes
        .get(&Structure::Tibia)
        .ok_or_else(|| Error::invalid("attachments: no tibia mesh"))?;
    let tibia_floor = tibia
        .vertices
        .iter()
        .map(|p| p.coords.dot(&z_t))
        .fold(f64::MAX, f64::min)
        + CUT_CLEARANCE_MM;
    let fibula_tip = meshes
        .get(&Structure::Fibula)
        .filter(|m| !m.triangles.is_empty())
        .and_then(|m| {
            m.vertices
                .iter()
                .max_by(|a, b| a.coords.dot(&z_t).total_cmp(&b.coords.dot(&z_t)))
                .copied()
        });
    let placer = Placer {
        meshes,
        anatomy,
        side,
        femur_scale,
        tibia_scale,
        tibia_floor,
        fibula_tip,
    };
    let defaults = default_parameters();
    let mut warnings = Vec::new();
    let mut ligaments = Vec::with_capacity(ATLAS.len());
    for b in &ATLAS {
        let (distal, distal_body) = match (b.distal_body, fibula_tip) {
            (Body::Fibula, None) => {
                warnings.push(format!(
                    "{}: no fibula segmented, attached to the posterolateral tibia instead",
                    b.name
                ));
                let s = if b.name == "LCL" {
                    LCL_WITHOUT_FIBULA
                } else {
                    APL_WITHOUT_FIBULA
                };
                (s, Body::Tibia)
            }
            (body, _) => (b.distal, body),
        };
        let femoral = placer.place(&b.femur, Body::Femur)?;
        let distal_point = placer.place(&distal, distal_body)?;
        let params = defaults
            .iter()
            .find(|d| d.name == b.name)
            .ok_or_else(|| Error::invalid(format!("no default parameters for {}", b.name)))?;
        ligaments.push(Ligament {
            name: b.name.to_string(),
            path: vec![
                Attachment {
                    body: Body::Femur,
                    position_mm: femoral.coords.into(),
                    position_bone_mm: None,
                    source: PointSource::Automatic,
                },
                Attachment {
                    body: distal_body,
                    position_mm: distal_point.coords.into(),
                    position_bone_mm: None,
                    source: PointSource::Automatic,
                },
            ],
            stiffness_n_per_strain: params.stiffness_n_per_strain,
            reference_strain: Some(params.reference_strain),
            slack_length_mm: None,
            transition_strain: DEFAULT_TRANSITION_STRAIN,
            enabled: true,
            wrap: Vec::new(),
        });
    }
    Ok((ligaments, warnings))
}

/// Set the attachments a landmarks file gives (`NAME.femur` for the first point of a path,
/// `NAME.tibia` or `NAME.fibula` for the last; see
/// [`read_landmarks_file`](super::landmarks::read_landmarks_file)) as user points. Landmark
/// names are skipped; an attachment of a ligament not in `ligaments` is an error.
pub fn apply_attachment_overrides(
    ligaments: &mut [Ligament],
    overrides: &BTreeMap<String, [f64; 3]>,
) -> Result<()> {
    for (name, p) in overrides {
        let Some((lig, end)) = name.rsplit_once('.') else {
            continue;
        };
        let Some(ligament) = ligaments.iter_mut().find(|l| l.name == lig) else {
            crate::bail!("attachment '{name}': there is no ligament '{lig}'");
        };
        let attachment = match end {
            "femur" => ligament.path.first_mut(),
            "tibia" | "fibula" => ligament.path.last_mut(),
            _ => crate::bail!("attachment '{name}': the end must be femur, tibia or fibula"),
        }
        .expect("a ligament path has two points or more");
        attachment.position_mm = *p;
        attachment.source = PointSource::User;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::structures::LIGAMENT_NAMES;

    fn p(x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new(x, y, z)
    }

    /// Each Voronoi region of the triangle: the three corners, the three edges, the face.
    #[test]
    fn closest_point_on_triangle_covers_every_region() {
        let (a, b, c) = (p(0.0, 0.0, 0.0), p(4.0, 0.0, 0.0), p(0.0, 4.0, 0.0));
        let q = |x, y, z| closest_point_on_triangle(&p(x, y, z), &a, &b, &c).0;
        assert_eq!(q(-1.0, -1.0, 3.0), a);
        assert_eq!(q(6.0, -1.0, 1.0), b);
        assert_eq!(q(-1.0, 7.0, -2.0), c);
        assert!((q(2.0, -3.0, 1.0) - p(2.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((q(-3.0, 2.0, 1.0) - p(0.0, 2.0, 0.0)).norm() < 1e-12);
        assert!((q(3.0, 3.0, 5.0) - p(2.0, 2.0, 0.0)).norm() < 1e-12);
        assert!((q(1.0, 1.0, -5.0) - p(1.0, 1.0, 0.0)).norm() < 1e-12);
    }

    /// Brute force agrees with a dense sampling of the triangle.
    #[test]
    fn closest_point_is_no_farther_than_any_sample() {
        let (a, b, c) = (p(1.0, -2.0, 0.5), p(3.0, 4.0, -1.0), p(-2.0, 1.0, 2.0));
        for (i, q) in [p(5.0, 5.0, 5.0), p(-3.0, 0.0, 0.0), p(0.5, 1.0, 0.4)]
            .iter()
            .enumerate()
        {
            let best = (closest_point_on_triangle(q, &a, &b, &c).0 - q).norm();
            for s in 0..=40 {
                for t in 0..=(40 - s) {
                    let (u, v) = (s as f64 / 40.0, t as f64 / 40.0);
                    let x = a + (b - a) * u + (c - a) * v;
                    assert!(best <= (x - q).norm() + 1e-12, "point {i}");
                }
            }
        }
    }

    #[test]
    fn facing_filter_picks_the_wall_that_faces_the_way_asked() {
        // Two parallel walls facing each other, 10 mm apart; a point 2 mm from the left one
        // snaps to the right one when asked for a left-facing (−x) surface.
        let mesh = TriMesh::new(
            vec![
                p(0.0, 0.0, 0.0),
                p(0.0, 10.0, 0.0),
                p(0.0, 0.0, 10.0),
                p(10.0, 0.0, 0.0),
                p(10.0, 0.0, 10.0),
                p(10.0, 10.0, 0.0),
            ],
            // Left wall facing +x, right wall facing −x.
            vec![[0, 1, 2], [3, 4, 5]],
        );
        assert!(mesh.triangle_normal_scaled(0).x > 0.0 && mesh.triangle_normal_scaled(1).x < 0.0);
        let q = p(2.0, 2.0, 2.0);
        let (any, d) = closest_point_on_mesh(&mesh, &q).unwrap();
        assert!((any.x - 0.0).abs() < 1e-12 && (d - 2.0).abs() < 1e-12);
        let (right, _) = closest_point_on_mesh_where(&mesh, &q, |n| n.x < 0.0).unwrap();
        assert!((right.x - 10.0).abs() < 1e-12);
        assert!(closest_point_on_mesh_where(&mesh, &q, |n| n.z > 0.5).is_none());
    }

    #[test]
    fn the_atlas_has_the_fifteen_bundles_of_the_parameter_table() {
        let names: Vec<_> = ATLAS.iter().map(|b| b.name).collect();
        assert_eq!(names, LIGAMENT_NAMES);
        let defaults: Vec<_> = default_parameters().iter().map(|d| d.name).collect();
        assert_eq!(defaults, LIGAMENT_NAMES);
    }
}
