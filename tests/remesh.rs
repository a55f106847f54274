//! Remeshing, smoothing and component splitting on analytic test surfaces.
//!
//! The inputs mimic what the importer produces: marching tetrahedra over an implicit function
//! sampled on an anisotropic MRI-like grid (many slivers), closed and outward-oriented.

use kneesim::imaging::surface::{ScalarGrid, marching_tetrahedra};
use kneesim::mesh::TriMesh;
use kneesim::mesh::remesh::{
    QualityStats, RemeshParams, connected_components, isotropic_remesh, isotropic_remesh_with,
    taubin_smooth, triangle_quality_stats,
};
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;
use std::time::Instant;

/// The importer's marching tetrahedra of `{f < 0}` over the box `lo..hi` sampled every `h`
/// mm. `f` must be positive on the box boundary.
fn marching_tets(
    f: impl Fn(Point3<f64>) -> f64,
    lo: Point3<f64>,
    hi: Point3<f64>,
    h: [f64; 3],
) -> TriMesh {
    let dims = [0, 1, 2].map(|i| ((hi[i] - lo[i]) / h[i]).ceil() as usize + 1);
    let mut data = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for k in 0..dims[2] {
        for j in 0..dims[1] {
            for i in 0..dims[0] {
                let p = Point3::new(
                    lo.x + i as f64 * h[0],
                    lo.y + j as f64 * h[1],
                    lo.z + k as f64 * h[2],
                );
                // The importer's inside is `value > iso`.
                data.push(-f(p) as f32);
            }
        }
    }
    let grid = ScalarGrid {
        dims,
        data,
        origin_vox: lo.coords.into(),
        step_vox: h,
    };
    marching_tetrahedra(&grid, 0.0)
}

const MRI_SPACING: [f64; 3] = [0.36, 0.36, 0.7];

fn sphere_sdf(r: f64) -> impl Fn(Point3<f64>) -> f64 {
    move |p| p.coords.norm() - r
}

fn mt_sphere(r: f64) -> TriMesh {
    let b = r + 2.0;
    marching_tets(
        sphere_sdf(r),
        Point3::new(-b, -b, -b),
        Point3::new(b, b, b),
        MRI_SPACING,
    )
}

/// Thin ellipsoid 15 × 10 × 1.2 mm (semi-axes): a 2.4 mm sheet with a sharp rim.
fn thin_ellipsoid() -> (TriMesh, impl Fn(Point3<f64>) -> Vector3<f64>) {
    let ax = Vector3::new(15.0, 10.0, 1.2);
    let f = move |p: Point3<f64>| p.coords.component_div(&ax).norm() - 1.0;
    let grad = move |p: Point3<f64>| p.coords.component_div(&ax.component_mul(&ax));
    let b = ax.add_scalar(1.0);
    (
        marching_tets(f, Point3::from(-b), Point3::from(b), [0.2, 0.2, 0.2]),
        grad,
    )
}

/// A 20 × 20 × 2 mm plate whose edges are rounded with radius 1 mm (like a cartilage sheet).
fn rounded_plate_sdf(p: Point3<f64>) -> f64 {
    let half = Vector3::new(10.0, 10.0, 1.0);
    let r = 1.0;
    let q = p.coords.abs() - half.add_scalar(-r);
    q.sup(&Vector3::zeros()).norm() + q.max().min(0.0) - r
}

fn rounded_plate() -> TriMesh {
    let b = Vector3::new(11.5, 11.5, 2.0);
    marching_tets(
        rounded_plate_sdf,
        Point3::from(-b),
        Point3::from(b),
        [0.36, 0.36, 0.2],
    )
}

fn torus() -> TriMesh {
    let (big, small) = (10.0, 3.0);
    let f = move |p: Point3<f64>| (Vector3::new(p.x, p.y, 0.0).norm() - big).hypot(p.z) - small;
    let b = Vector3::new(14.5, 14.5, 4.5);
    marching_tets(f, Point3::from(-b), Point3::from(b), MRI_SPACING)
}

/// Closed, manifold, consistently oriented, compacted, no degenerate triangles: every
/// directed edge used once and its reverse once; every vertex's fan a single cycle.
fn check_closed_manifold(m: &TriMesh) -> Result<(), String> {
    check_topology(m, false)
}

/// [`check_closed_manifold`], optionally accepting zero-area triangles (marching tetrahedra
/// makes some where a grid node lies almost on the surface).
fn check_topology(m: &TriMesh, allow_degenerate: bool) -> Result<(), String> {
    let nv = m.vertices.len() as u32;
    let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
    // Link of each vertex: for triangle (v, a, b), the link edge a → b.
    let mut link: Vec<Vec<(u32, u32)>> = vec![Vec::new(); nv as usize];
    for (t, tri) in m.triangles.iter().enumerate() {
        let [a, b, c] = *tri;
        if tri.iter().any(|&v| v >= nv) || a == b || b == c || c == a {
            return Err(format!("triangle {t} {tri:?} is invalid"));
        }
        if !allow_degenerate && m.triangle_normal_scaled(t).norm() <= 1e-12 {
            return Err(format!("triangle {t} is degenerate"));
        }
        for i in 0..3 {
            *directed.entry((tri[i], tri[(i + 1) % 3])).or_default() += 1;
            link[tri[i] as usize].push((tri[(i + 1) % 3], tri[(i + 2) % 3]));
        }
    }
    for (&(a, b), &n) in &directed {
        if n != 1 || directed.get(&(b, a)) != Some(&1) {
            return Err(format!(
                "edge {a}-{b}: used {n} times, reverse {:?}",
                directed.get(&(b, a))
            ));
        }
    }
    for (v, edges) in link.iter().enumerate() {
        if edges.is_empty() {
            return Err(format!("vertex {v} unused"));
        }
        let next: HashMap<u32, u32> = edges.iter().copied().collect();
        if next.len() != edges.len() {
            return Err(format!("vertex {v}: fan not a cycle"));
        }
        let (mut x, mut steps) = (edges[0].0, 0);
        loop {
            x = next[&x];
            steps += 1;
            if x == edges[0].0 || steps > edges.len() {
                break;
            }
        }
        if steps != edges.len() {
            return Err(format!("vertex {v}: fan has more than one cycle"));
        }
    }
    if m.signed_volume_mm3() <= 0.0 {
        return Err("not outward (volume <= 0)".into());
    }
    Ok(())
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

/// Remesh, print statistics, and assert the properties every remeshed surface must have.
fn remesh_and_check(
    name: &str,
    input: &TriMesh,
    target: f64,
    volume_tol: f64,
) -> (TriMesh, QualityStats) {
    check_topology(input, true).unwrap_or_else(|e| panic!("{name}: test input broken: {e}"));
    let t0 = Instant::now();
    let out = isotropic_remesh(input, target, 10);
    let dt = t0.elapsed();
    let q_in = triangle_quality_stats(input);
    let q = triangle_quality_stats(&out);
    let (v_in, v_out) = (input.signed_volume_mm3(), out.signed_volume_mm3());
    let expected_tris = out.area_mm2() / (3f64.sqrt() / 4.0 * target * target);
    println!(
        "{name}: {} -> {} triangles in {:.1} ms; volume {v_in:.1} -> {v_out:.1} mm³ ({:+.3}%); \
         quality in min {:.3} mean {:.3}; out min {:.3} mean {:.3} (<0.5: {:.2}%), angles {:.1}..{:.1}°; \
         edges {:.3}/{:.3}/{:.3} mm; triangles / ideal {:.3}",
        input.triangles.len(),
        out.triangles.len(),
        dt.as_secs_f64() * 1e3,
        100.0 * (v_out - v_in) / v_in,
        q_in.min_quality,
        q_in.mean_quality,
        q.min_quality,
        q.mean_quality,
        100.0 * q.fraction_below_half,
        q.min_angle_deg,
        q.max_angle_deg,
        q.min_edge_mm,
        q.mean_edge_mm,
        q.max_edge_mm,
        out.triangles.len() as f64 / expected_tris,
    );
    check_closed_manifold(&out).unwrap_or_else(|e| panic!("{name}: remeshed mesh broken: {e}"));
    assert!(
        rel(v_out, v_in) < volume_tol,
        "{name}: volume {v_in} -> {v_out}"
    );
    assert!(
        rel(q.mean_edge_mm, target) < 0.15,
        "{name}: mean edge {}",
        q.mean_edge_mm
    );
    assert!(
        q.mean_quality > 0.85,
        "{name}: mean quality {}",
        q.mean_quality
    );
    assert!(q.min_quality > 0.3, "{name}: min quality {}", q.min_quality);
    let sharpest = sharpest_dihedral(&out);
    assert!(
        sharpest > -0.9,
        "{name}: folded, neighbouring normals dot {sharpest}"
    );
    (out, q)
}

#[test]
fn sphere_from_marching_tets_remeshes_to_target() {
    let input = mt_sphere(10.0);
    for target in [0.8, 1.5] {
        let (out, _) = remesh_and_check(&format!("sphere L={target}"), &input, target, 0.01);
        // Density: area / (√3/4 · L²) triangles, within 20 %.
        let ideal = out.area_mm2() / (3f64.sqrt() / 4.0 * target * target);
        assert!(
            rel(out.triangles.len() as f64, ideal) < 0.2,
            "{} vs {ideal}",
            out.triangles.len()
        );
        // Vertices stay on the input surface (radius 10 up to the input's chordal error).
        for p in &out.vertices {
            assert!(
                (p.coords.norm() - 10.0).abs() < 0.05,
                "vertex off the sphere: {}",
                p.coords.norm()
            );
        }
    }
}

#[test]
fn remesh_is_deterministic() {
    let input = mt_sphere(6.0);
    assert_eq!(
        isotropic_remesh(&input, 1.0, 5),
        isotropic_remesh(&input, 1.0, 5)
    );
}

#[test]
fn thin_ellipsoid_stays_closed_without_folds() {
    let (input, grad) = thin_ellipsoid();
    let (out, _) = remesh_and_check("thin ellipsoid 15x10x1.2 L=0.8", &input, 0.8, 0.03);
    // No fold: every triangle faces the same way as the ellipsoid's normal at its centroid.
    for t in 0..out.triangles.len() {
        let [a, b, c] = out.corners(t);
        let n = out.triangle_normal_scaled(t).normalize();
        let g = grad(Point3::from((a.coords + b.coords + c.coords) / 3.0)).normalize();
        assert!(n.dot(&g) > 0.0, "triangle {t} folded: n·g = {}", n.dot(&g));
    }
    assert!(
        out.triangles.len() as f64 / out.area_mm2() > 2.6,
        "density too low for cartilage"
    );
}

#[test]
fn rounded_plate_keeps_volume_and_orientation() {
    let input = rounded_plate();
    let (out, _) = remesh_and_check("rounded plate 20x20x2 L=0.8", &input, 0.8, 0.01);
    let eps = 1e-4;
    for t in 0..out.triangles.len() {
        let [a, b, c] = out.corners(t);
        let p = Point3::from((a.coords + b.coords + c.coords) / 3.0);
        let d = |v: Vector3<f64>| rounded_plate_sdf(p + v) - rounded_plate_sdf(p - v);
        let g = Vector3::new(
            d(Vector3::x() * eps),
            d(Vector3::y() * eps),
            d(Vector3::z() * eps),
        );
        let n = out.triangle_normal_scaled(t);
        assert!(n.dot(&g) > 0.0, "triangle {t} folded");
    }
    assert!(
        out.triangles.len() as f64 / out.area_mm2() > 2.6,
        "density too low for cartilage"
    );
    // Without the final volume offset, vertices sit on the input surface, and the flat
    // triangles lose only the chordal caps of the rounded rim.
    let mut params = RemeshParams::new(0.8, 10);
    params.preserve_volume = false;
    let raw = isotropic_remesh_with(&input, &params);
    check_closed_manifold(&raw).unwrap();
    let worst = raw
        .vertices
        .iter()
        .map(|p| rounded_plate_sdf(*p).abs())
        .fold(0.0, f64::max);
    let (v_in, v_raw) = (input.signed_volume_mm3(), raw.signed_volume_mm3());
    println!(
        "rounded plate without volume offset: volume {:+.3}%, max |sdf| at vertices {worst:.4} mm",
        100.0 * (v_raw - v_in) / v_in
    );
    // The input itself deviates from the zero set between its vertices (by its own chords).
    let input_dev = (0..input.triangles.len())
        .map(|t| {
            let [a, b, c] = input.corners(t);
            rounded_plate_sdf(Point3::from((a.coords + b.coords + c.coords) / 3.0)).abs()
        })
        .fold(0.0, f64::max);
    assert!(
        worst <= input_dev + 1e-3,
        "vertex off the surface by {worst} (input {input_dev})"
    );
    assert!(v_raw < v_in && rel(v_raw, v_in) < 0.02);
}

#[test]
fn torus_keeps_its_genus() {
    let input = torus();
    let (out, _) = remesh_and_check("torus 10/3 L=1", &input, 1.0, 0.01);
    // Euler characteristic V − E + F = 0 for a torus (E = 3F/2 on a closed mesh).
    let chi = out.vertices.len() as i64 - (3 * out.triangles.len() / 2) as i64
        + out.triangles.len() as i64;
    assert_eq!(chi, 0);
}

#[test]
fn coarse_input_is_refined() {
    // A marching-tets sphere at a coarse 1.5 mm grid, remeshed finer: splits dominate.
    let input = marching_tets(
        sphere_sdf(10.0),
        Point3::new(-12.0, -12.0, -12.0),
        Point3::new(12.0, 12.0, 12.0),
        [1.5; 3],
    );
    let (out, _) = remesh_and_check("coarse sphere L=0.5", &input, 0.5, 0.01);
    assert!(out.triangles.len() > 2 * input.triangles.len());
}

/// Icosphere of radius `r`, subdivided `levels` times.
fn icosphere(r: f64, levels: usize) -> TriMesh {
    let g = (1.0 + 5f64.sqrt()) / 2.0;
    let mut v: Vec<Point3<f64>> = [
        [-1.0, g, 0.0],
        [1.0, g, 0.0],
        [-1.0, -g, 0.0],
        [1.0, -g, 0.0],
        [0.0, -1.0, g],
        [0.0, 1.0, g],
        [0.0, -1.0, -g],
        [0.0, 1.0, -g],
        [g, 0.0, -1.0],
        [g, 0.0, 1.0],
        [-g, 0.0, -1.0],
        [-g, 0.0, 1.0],
    ]
    .iter()
    .map(|c| Point3::from(Vector3::from(*c).normalize() * r))
    .collect();
    let mut t: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(4 * t.len());
        for &[a, b, c] in &t {
            let mut m = |x: u32, y: u32| {
                *mid.entry((x.min(y), x.max(y))).or_insert_with(|| {
                    v.push(Point3::from(
                        (v[x as usize].coords + v[y as usize].coords).normalize() * r,
                    ));
                    v.len() as u32 - 1
                })
            };
            let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        t = next;
    }
    TriMesh::new(v, t)
}

/// Deterministic pseudo-random numbers in [−1, 1) (xorshift).
fn noise(seed: &mut u64) -> f64 {
    *seed ^= *seed << 13;
    *seed ^= *seed >> 7;
    *seed ^= *seed << 17;
    (*seed >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn radius_variance(m: &TriMesh) -> f64 {
    let c = m.vertices.iter().map(|p| p.coords).sum::<Vector3<f64>>() / m.vertices.len() as f64;
    let r: Vec<f64> = m.vertices.iter().map(|p| (p.coords - c).norm()).collect();
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    r.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / r.len() as f64
}

#[test]
fn taubin_smooths_noise_without_shrinking() {
    let mut noisy = icosphere(10.0, 4);
    let mut seed = 0x2545_f491_4f6c_dd1d;
    for p in &mut noisy.vertices {
        let r = 10.0 + 0.2 * noise(&mut seed);
        *p = Point3::from(p.coords.normalize() * r);
    }
    let v0 = noisy.signed_volume_mm3();
    let var0 = radius_variance(&noisy);

    let mut taubin = noisy.clone();
    taubin_smooth(&mut taubin, 20, 0.5, -0.53);
    let mut laplace = noisy.clone();
    taubin_smooth(&mut laplace, 40, 0.5, 0.0);

    let (vt, vl) = (taubin.signed_volume_mm3(), laplace.signed_volume_mm3());
    let (var_t, var_l) = (radius_variance(&taubin), radius_variance(&laplace));
    println!(
        "taubin: radius variance {var0:.5} -> {var_t:.6}, volume {:+.3}%; laplacian: {var_l:.6}, volume {:+.3}%",
        100.0 * (vt - v0) / v0,
        100.0 * (vl - v0) / v0
    );
    assert!(
        var_t < 0.1 * var0,
        "Taubin did not smooth: {var0} -> {var_t}"
    );
    assert!(
        rel(vt, v0) < 0.01,
        "Taubin changed the volume: {v0} -> {vt}"
    );
    assert!(var_l < 0.1 * var0);
    assert!(
        vl < 0.97 * v0,
        "plain Laplacian should shrink: {v0} -> {vl}"
    );
    assert_eq!(taubin.triangles, noisy.triangles);
}

#[test]
fn taubin_then_remesh_of_marching_tets_sphere() {
    // The importer's pipeline: smooth the staircase a little, then remesh.
    let mut input = mt_sphere(10.0);
    taubin_smooth(&mut input, 10, 0.5, -0.53);
    remesh_and_check("smoothed sphere L=1.0", &input, 1.0, 0.01);
}

#[test]
fn components_of_two_spheres_largest_first() {
    let small = icosphere(3.0, 2);
    let mut big = icosphere(5.0, 3);
    big.transform(|p| p + Vector3::new(20.0, 0.0, 0.0));
    // Small first in the input, so sorting must reorder.
    let mut both = small.clone();
    let off = both.vertices.len() as u32;
    both.vertices.extend(&big.vertices);
    both.triangles
        .extend(big.triangles.iter().map(|t| t.map(|v| v + off)));

    let comps = connected_components(&both);
    assert_eq!(comps.len(), 2);
    assert_eq!(comps[0].triangles.len(), big.triangles.len());
    assert_eq!(comps[1].triangles.len(), small.triangles.len());
    assert_eq!(comps[0].vertices.len(), big.vertices.len());
    assert_eq!(comps[1].vertices.len(), small.vertices.len());
    for c in &comps {
        check_closed_manifold(c).unwrap();
    }
    assert!(rel(comps[0].signed_volume_mm3(), big.signed_volume_mm3()) < 1e-12);
    // One component stays one.
    assert_eq!(connected_components(&big).len(), 1);
    assert!(connected_components(&TriMesh::default()).is_empty());
}

/// A bone-sized bumpy ellipsoid (about 90 × 80 × 110 mm) from marching tetrahedra.
fn bone_like() -> TriMesh {
    let ax = Vector3::new(45.0, 40.0, 55.0);
    let f = move |p: Point3<f64>| {
        let bump = 0.03 * (p.x / 7.0).sin() * (p.y / 9.0).sin() * (p.z / 11.0).cos();
        p.coords.component_div(&ax).norm() - 1.0 - bump
    };
    let b = ax.add_scalar(4.0);
    marching_tets(f, Point3::from(-b), Point3::from(b), [0.8, 0.8, 1.4])
}

#[test]
#[ignore = "timing: run with cargo test --release --test remesh -- --ignored --nocapture"]
fn timing_bone_sized_surface() {
    let t0 = Instant::now();
    let input = bone_like();
    println!(
        "marching tets: {} triangles in {:.0} ms",
        input.triangles.len(),
        t0.elapsed().as_secs_f64() * 1e3
    );
    let (out, _) = remesh_and_check("bone-like L=1.5", &input, 1.5, 0.01);
    let t0 = Instant::now();
    let again = isotropic_remesh(&input, 1.5, 10);
    println!("second run: {:.0} ms", t0.elapsed().as_secs_f64() * 1e3);
    assert_eq!(out, again);
}

/// The smallest dot product of the unit normals of two triangles sharing an edge: about −1
/// where the surface folds back onto itself.
fn sharpest_dihedral(m: &TriMesh) -> f64 {
    let mut face_of: HashMap<(u32, u32), usize> = HashMap::new();
    for (t, tri) in m.triangles.iter().enumerate() {
        for i in 0..3 {
            face_of.insert((tri[i], tri[(i + 1) % 3]), t);
        }
    }
    let unit = |t: usize| m.triangle_normal_scaled(t).normalize();
    face_of
        .iter()
        .map(|(&(a, b), &t)| unit(t).dot(&unit(face_of[&(b, a)])))
        .fold(1.0, f64::min)
}

#[test]
fn curved_cartilage_cap_with_sharp_rim_does_not_fold() {
    // A spherical cap shell 1.5 mm thick (radius 25 mm) cut by a plane: a curved sheet like
    // femoral cartilage, with a 53° knife edge along the cut where the outer sphere meets it.
    let shell = |p: Point3<f64>| ((p.coords.norm() - 25.0).abs() - 0.75).max(15.0 - p.z);
    let input = marching_tets(
        shell,
        Point3::new(-22.0, -22.0, 13.0),
        Point3::new(22.0, 22.0, 27.0),
        MRI_SPACING,
    );
    let (out, _) = remesh_and_check("cartilage cap 1.5 mm L=0.8", &input, 0.8, 0.01);
    // Neighbouring normals may differ by the rim's 127°, never by a fold's 180°.
    let sharpest = sharpest_dihedral(&out);
    println!("cartilage cap: sharpest dihedral, normals dot {sharpest:.3}");
    assert!(
        sharpest > -0.9,
        "folded: neighbouring normals dot {sharpest}"
    );
    assert!(out.triangles.len() as f64 / out.area_mm2() > 2.6);
}
