//! Wrap surfaces fitted to the bones where a straight ligament path would pass through them
//! (issue 15, wrapping): the sMCL over the medial tibial condyle, the capsule over the
//! posterior femoral condyles, and wherever else the patient's bones stand in the way.
//!
//! Each bundle's straight path is tested against the femur and the tibia at the poses of a
//! passive flexion solved with straight paths (the import solves one, [`SWEEP_DEG`]). Where
//! a bone is crossed by more than [`MIN_INSIDE_MM`], a cylinder fixed to that bone is fitted
//! at the pose of the deepest crossing:
//!
//! 1. the direction across the path in which the bone stands out least beyond the line
//!    (the support function of the nearby bone, sampled every 5°) is the side the path
//!    escapes to, as a string pulled taut over the bone does;
//! 2. the cylinder's axis is perpendicular to the plane of the path and that direction;
//! 3. in a slab of that plane, the bone's outline above the line and the path's ends span an
//!    upper convex hull: the taut string over the bone at that pose. A circle is fitted to
//!    the hull's corners (Kåsa 1976, algebraic least squares: "A circle fitting procedure and
//!    its error analysis", IEEE Trans Instrum Meas 25:8–14) and widened to hold the whole
//!    outline;
//! 4. the radius is reduced where needed to keep both ends of the path outside it.
//!
//! A fit is kept when it takes half or more of the path's worst crossing out of the bone
//! over the sweep; what is left is reported by every run. This is what JAM's knee models do by hand (Lenhart et al. 2015: the
//! MCL over an ellipsoid on the proximal tibia, the posterior capsule over a cylinder on the
//! femoral condyles), placed here from the bone surfaces of the scan itself.

use super::contact::CartilageSurface;
use super::wrap::{BundlePath, Cylinder};
use crate::Result;
use crate::mesh::TriMesh;
use crate::model::{Body, ModelFile, PointSource, WrapSurface};
use crate::state::BodyPoses;
use crate::structures::Structure;
use nalgebra::{Matrix3, Point3, Vector3};
use std::collections::BTreeMap;

/// Flexion angles at which the straight paths are tested, deg: the passive flexion's range
/// (`docs/protocols.md`: 0–112°).
pub const SWEEP_DEG: [f64; 9] = [0.0, 14.0, 28.0, 42.0, 56.0, 70.0, 84.0, 98.0, 112.0];

/// Bone a straight path may cross before it is wrapped, mm: the attachments lie on the
/// surface, which the path may graze over a mesh edge (1.5 mm) or two.
pub const MIN_INSIDE_MM: f64 = 2.0;

/// How far from the line the bone is looked at to choose the side, mm: about a condyle's
/// half-width, so the far wall of a bone the path crosses near its edge does not count.
const SIDE_RADIUS_MM: f64 = 25.0;

/// Half-thickness of the slab in which the outline is fitted, mm (two bone mesh edges).
const SLAB_MM: f64 = 3.0;

/// Margin along the path beyond the inside pieces for the outline, mm.
const MARGIN_MM: f64 = 6.0;

/// Radii a fit may have, mm: a bony ridge to a long shallow bump (the sMCL's over the
/// medial tibial flare fits at ~100 mm on the embedded knee; the femoral condyles' sagittal
/// radii are ~15–40 mm, Iwaki et al. 2000). Within `model::WRAP_RADIUS_RANGE`.
const RADIUS_MM: (f64, f64) = (3.0, 150.0);

/// An end of the path stays this far outside the fitted cylinder, mm.
const END_CLEARANCE_MM: f64 = 0.5;

/// A fit is kept when it removes at least this share of the path's worst crossing (chosen:
/// with 0.1 instead, the 2.8 mm slices' passive flexion moved 4.3° and 3.7 mm from the full
/// scan's, against 4.1° and 2.4 mm).
const KEEP_SHARE: f64 = 0.5;

/// What the fitting found for one bundle on one bone.
#[derive(Debug, Clone, PartialEq)]
pub struct WrapFit {
    pub ligament: String,
    pub body: Body,
    /// The straight path's deepest crossing over the sweep, mm, and at which flexion.
    pub straight_inside_mm: f64,
    pub at_flexion_deg: f64,
    /// The same over the surface the bundle keeps (if any), mm.
    pub wrapped_inside_mm: f64,
    pub kept: bool,
}

/// The bones as obstacles, in model coordinates.
struct Bones {
    femur: (CartilageSurface, TriMesh),
    tibia: (CartilageSurface, TriMesh),
}

impl Bones {
    fn of(&self, body: Body) -> &(CartilageSurface, TriMesh) {
        match body {
            Body::Femur => &self.femur,
            Body::Tibia | Body::Fibula => &self.tibia,
        }
    }
}

/// Inside length of a polyline (world) in `body`'s bone at `poses`, mm.
fn inside_mm(bones: &Bones, body: Body, poses: &BodyPoses, points: &[Point3<f64>]) -> f64 {
    bones.of(body).0.path_inside_mm(poses.of_body(body), points)
}

/// Fit wrap surfaces for every two-point bundle of `file` whose path crosses the femur or
/// the tibia at `poses` (flexion in degrees, the bodies' poses), add them to `file.wraps` and to the bundles' `wrap` lists (a bundle that
/// already has wraps keeps them), and report each fit. A model without frames or bone
/// meshes is left as is.
pub fn fit_wraps(
    file: &mut ModelFile,
    meshes: &BTreeMap<Structure, TriMesh>,
    poses: &[(f64, BodyPoses)],
) -> Result<Vec<WrapFit>> {
    let (Some(f), Some(t)) = (meshes.get(&Structure::Femur), meshes.get(&Structure::Tibia)) else {
        return Ok(Vec::new());
    };
    let bones = Bones {
        femur: (CartilageSurface::named(f.clone(), "femur")?, f.clone()),
        tibia: (CartilageSurface::named(t.clone(), "tibia")?, t.clone()),
    };
    if poses.is_empty() {
        return Ok(Vec::new());
    }
    let mut fits = Vec::new();
    for i in 0..file.ligaments.len() {
        if !file.ligaments[i].wrap.is_empty() {
            continue; // the user's (or an OpenSim model's) wraps stay
        }
        let Some(straight) = BundlePath::of(file, &file.ligaments[i])? else {
            continue;
        };
        let name = file.ligaments[i].name.clone();
        let mut surfaces = Vec::new();
        let mut crossings = Vec::new();
        for body in [Body::Femur, Body::Tibia] {
            let (worst_deg, worst_poses, worst_mm) = poses
                .iter()
                .map(|(deg, p)| {
                    (
                        *deg,
                        p,
                        inside_mm(&bones, body, p, &straight.at(p).points()),
                    )
                })
                .fold(
                    (0.0, &poses[0].1, 0.0),
                    |best, x| if x.2 > best.2 { x } else { best },
                );
            if worst_mm < MIN_INSIDE_MM {
                continue;
            }
            crossings.push((body, worst_deg, worst_mm));
            let pose = worst_poses.of_body(body);
            let path = straight.at(worst_poses);
            let (a, b) = (
                pose.inverse_transform_point(&path.a),
                pose.inverse_transform_point(&path.b),
            );
            let candidates = fit_cylinders(&bones.of(body).0, &bones.of(body).1, &a, &b);
            // The candidate that leaves least of the path in this bone over the sweep.
            let best = candidates
                .into_iter()
                .map(|(centre, axis, radius_mm)| {
                    let surface = WrapSurface {
                        name: format!("{name} over {}", structure_name(body)),
                        body,
                        centre_mm: centre.coords.into(),
                        axis: axis.into(),
                        radius_mm,
                        source: PointSource::Automatic,
                        method: Some(format!(
                            "fitted to the {} where the straight path crossed {worst_mm:.1} mm of it at {worst_deg:.0}° flexion",
                            structure_name(body)
                        )),
                    };
                    let path = over(&straight, std::slice::from_ref(&surface));
                    (worst_inside_mm(&bones, body, &path, poses), surface)
                })
                .min_by(|x, y| x.0.total_cmp(&y.0));
            if let Some((_, surface)) = best {
                surfaces.push(surface);
            }
        }
        if crossings.is_empty() {
            continue;
        }
        // The bundle with some of the fitted surfaces: the worst crossing of each bone over
        // the sweep.
        let worst_with = |chosen: &[WrapSurface]| -> Vec<f64> {
            let wrapped = over(&straight, chosen);
            crossings
                .iter()
                .map(|(body, _, _)| worst_inside_mm(&bones, *body, &wrapped, poses))
                .collect()
        };
        // A surface is kept if it halves its bone's worst crossing.
        let worst = worst_with(&surfaces);
        for ((body, _, straight_mm), w) in crossings.iter().zip(&worst) {
            if *w > (1.0 - KEEP_SHARE) * straight_mm {
                surfaces.retain(|s| s.body != *body);
            }
        }
        let worst = worst_with(&surfaces);
        for ((body, deg, straight_mm), w) in crossings.into_iter().zip(worst) {
            fits.push(WrapFit {
                ligament: name.clone(),
                body,
                straight_inside_mm: straight_mm,
                at_flexion_deg: deg,
                wrapped_inside_mm: w,
                kept: surfaces.iter().any(|s| s.body == body),
            });
        }
        file.ligaments[i].wrap = surfaces.iter().map(|s| s.name.clone()).collect();
        file.wraps.extend(surfaces);
    }
    Ok(fits)
}

/// The bundle's straight path over `surfaces` (femoral ones first, as they are fitted).
fn over(straight: &BundlePath, surfaces: &[WrapSurface]) -> BundlePath {
    BundlePath {
        chain: surfaces
            .iter()
            .map(|s| Cylinder::of(s).expect("a fitted cylinder is valid"))
            .collect(),
        femoral: surfaces.iter().filter(|s| s.body == Body::Femur).count(),
        ..straight.clone()
    }
}

/// The deepest crossing of `body`'s bone by `path` over the sweep's `poses`, mm.
fn worst_inside_mm(
    bones: &Bones,
    body: Body,
    path: &BundlePath,
    poses: &[(f64, BodyPoses)],
) -> f64 {
    poses
        .iter()
        .map(|(_, p)| inside_mm(bones, body, p, &path.at(p).points()))
        .fold(0.0, f64::max)
}

fn structure_name(body: Body) -> &'static str {
    match body {
        Body::Femur => "femur",
        Body::Tibia | Body::Fibula => "tibia",
    }
}

/// A cylinder (point on the axis, unit axis, radius) over the bone where the segment
/// `a`→`b` crosses it, in the bone's coordinates.
type Fit = (Point3<f64>, Vector3<f64>, f64);

/// Candidate cylinders over the bone where the segment `a`→`b` crosses it (none when the
/// bone gives no convex outline to fit).
fn fit_cylinders(
    surface: &CartilageSurface,
    mesh: &TriMesh,
    a: &Point3<f64>,
    b: &Point3<f64>,
) -> Vec<Fit> {
    let length = (b - a).norm();
    let u = (b - a) / length;
    let pieces = surface.segment_inside_pieces(a, b);
    let (Some(first), Some(last)) = (pieces.first(), pieces.last()) else {
        return Vec::new();
    };
    let (first, last) = (first.0, last.1);
    let (lo, hi) = ((first - MARGIN_MM).max(0.0), (last + MARGIN_MM).min(length));
    // Nearby bone: (along the path, offset across it).
    let near: Vec<(f64, Vector3<f64>)> = mesh
        .vertices
        .iter()
        .filter_map(|v| {
            let r = v - a;
            let t = r.dot(&u);
            let w = r - t * u;
            (t >= lo && t <= hi && w.norm() < SIDE_RADIUS_MM).then_some((t, w))
        })
        .collect();
    // 1. The side the path escapes to: the least support of the nearby bone, sampled every
    // 5° and refined by golden-section search within the best sample's neighbours, so that
    // it does not depend on where the sampling starts (the scan's orientation).
    let e1 = u
        .cross(&if u.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        })
        .normalize();
    let e2 = u.cross(&e1);
    let direction = |angle: f64| angle.cos() * e1 + angle.sin() * e2;
    let support = |angle: f64| {
        let n = direction(angle);
        near.iter().map(|(_, w)| w.dot(&n)).fold(f64::MIN, f64::max)
    };
    let step = 5f64.to_radians();
    let coarse = (0..72)
        .map(|k| k as f64 * step)
        .min_by(|x, y| support(*x).total_cmp(&support(*y)))
        .expect("72 directions");
    let escape = direction(golden_minimum(&support, coarse - step, coarse + step));
    // 2. The axis, across the plane of the path and the escape.
    let axis = u.cross(&escape);
    // 3. The outline above the line in the slab: the highest point per 1 mm along the path.
    let bins = ((hi - lo).ceil() as usize).max(1);
    let mut top = vec![f64::MIN; bins];
    for (t, w) in &near {
        if w.dot(&axis).abs() < SLAB_MM {
            let k = (((t - lo).floor()) as usize).min(bins - 1);
            top[k] = top[k].max(w.dot(&escape));
        }
    }
    let outline: Vec<(f64, f64)> = top
        .iter()
        .enumerate()
        .filter(|(_, s)| **s > 0.0)
        .map(|(k, s)| (lo + k as f64 + 0.5, *s))
        .collect();
    // Three circles: through the whole outline, through the hull's corners, and that one
    // widened to hold the outline; the caller keeps the one that clears the bone best.
    let corners = upper_hull(&outline, length);
    let mut circles = Vec::new();
    for (points, hold) in [(&outline, false), (&corners, false), (&corners, true)] {
        let Some((tc, sc, fitted)) = fit_circle(points) else {
            continue;
        };
        // The centre must lie beneath the outline (a convex bump), not above the path.
        if sc >= 0.0 {
            continue;
        }
        let held = if hold {
            outline
                .iter()
                .map(|(t, s)| (t - tc).hypot(s - sc))
                .fold(fitted, f64::max)
        } else {
            fitted
        };
        // 4. Both ends outside.
        let clearance = tc.hypot(sc).min((length - tc).hypot(sc)) - END_CLEARANCE_MM;
        let radius = held.min(clearance);
        if (RADIUS_MM.0..=RADIUS_MM.1).contains(&radius) {
            circles.push((a + tc * u + sc * escape, axis, radius));
        }
    }
    circles
}

/// The minimum of `f` on [lo, hi] by golden-section search (Kiefer 1953), to 1e-9 of the
/// interval.
fn golden_minimum(f: &dyn Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let ratio = (5f64.sqrt() - 1.0) / 2.0;
    let (mut x1, mut x2) = (hi - ratio * (hi - lo), lo + ratio * (hi - lo));
    let (mut f1, mut f2) = (f(x1), f(x2));
    while hi - lo > 1e-9 {
        if f1 <= f2 {
            hi = x2;
            (x2, f2) = (x1, f1);
            x1 = hi - ratio * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            (x1, f1) = (x2, f2);
            x2 = lo + ratio * (hi - lo);
            f2 = f(x2);
        }
    }
    0.5 * (lo + hi)
}

/// The corners of the upper convex hull of `outline` (points (t, s) above the path, in
/// order of t) closed by the path's ends (0, 0) and (`length`, 0), ends excluded: where a
/// string pulled taut over the outline touches it (Andrew's monotone chain, 1979).
fn upper_hull(outline: &[(f64, f64)], length: f64) -> Vec<(f64, f64)> {
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(outline.len() + 2);
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    for p in std::iter::once((0.0, 0.0))
        .chain(outline.iter().copied())
        .chain(std::iter::once((length, 0.0)))
    {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) >= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull[1..hull.len() - 1].to_vec()
}

/// Kåsa's algebraic circle fit: the (x, y, r) minimising Σ (x_i² + y_i² + D x_i + E y_i +
/// F)²; `None` for fewer than three points or a degenerate set.
fn fit_circle(points: &[(f64, f64)]) -> Option<(f64, f64, f64)> {
    if points.len() < 3 {
        return None;
    }
    // Centred for conditioning.
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p.0 / n, y + p.1 / n));
    let mut m = Matrix3::zeros();
    let mut rhs = Vector3::zeros();
    for (x, y) in points {
        let (x, y) = (x - mx, y - my);
        let row = Vector3::new(x, y, 1.0);
        m += row * row.transpose();
        rhs -= row * (x * x + y * y);
    }
    let s = m.lu().solve(&rhs)?;
    let (cx, cy) = (-s.x / 2.0, -s.y / 2.0);
    let r2 = cx * cx + cy * cy - s.z;
    (r2 > 0.0 && r2.is_finite()).then(|| (cx + mx, cy + my, r2.sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_upper_hull_is_where_a_string_touches() {
        let outline = [(2.0, 1.0), (4.0, 3.0), (5.0, 2.0), (6.0, 3.0), (8.0, 1.0)];
        // A bump with a dent, and shoulders under the lines from the ends to its tops: only
        // the tops are touched.
        assert_eq!(upper_hull(&outline, 10.0), vec![(4.0, 3.0), (6.0, 3.0)]);
        // A dome: every point.
        let dome: Vec<(f64, f64)> = (1..10)
            .map(|t| (t as f64, (25.0 - (t as f64 - 5.0).powi(2)).sqrt()))
            .collect();
        assert_eq!(upper_hull(&dome, 10.0), dome);
    }

    #[test]
    fn golden_section_finds_the_minimum_of_a_max_of_lines() {
        // The support of two points at ±40° of a unit circle, least at 180°.
        let f = |a: f64| {
            (a - 40f64.to_radians())
                .cos()
                .max((a + 40f64.to_radians()).cos())
        };
        let m = golden_minimum(&f, 3.0, 3.3);
        assert!((m - std::f64::consts::PI).abs() < 1e-8, "{m}");
    }

    #[test]
    fn kasa_fits_an_arc_exactly() {
        let points: Vec<(f64, f64)> = (0..10)
            .map(|k| {
                let a = 0.3 + 0.1 * k as f64;
                (4.0 + 7.5 * a.cos(), -2.0 + 7.5 * a.sin())
            })
            .collect();
        let (x, y, r) = fit_circle(&points).unwrap();
        assert!((x - 4.0).abs() < 1e-9 && (y + 2.0).abs() < 1e-9 && (r - 7.5).abs() < 1e-9);
        assert!(fit_circle(&points[..2]).is_none());
        // Collinear points have no circle.
        assert!(fit_circle(&[(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)]).is_none());
    }
}
