//! Analytic test meshes for the contact tests and benchmark: icospheres and subdivided boxes,
//! counter-clockwise seen from outside.

#![allow(dead_code)]

use kneesim::mesh::TriMesh;
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;

/// A sphere of `radius` about `centre`: an icosahedron with vertices at both poles (so the
/// lowest point is a vertex), subdivided `level` times and projected onto the sphere.
pub fn icosphere(centre: Point3<f64>, radius: f64, level: u32) -> TriMesh {
    let mut v: Vec<Vector3<f64>> = vec![Vector3::z(), -Vector3::z()];
    let (z, r) = (1.0 / 5f64.sqrt(), 2.0 / 5f64.sqrt());
    for k in 0..5 {
        let a = 2.0 * std::f64::consts::PI * k as f64 / 5.0;
        v.push(Vector3::new(r * a.cos(), r * a.sin(), z));
    }
    for k in 0..5 {
        let a = 2.0 * std::f64::consts::PI * (k as f64 + 0.5) / 5.0;
        v.push(Vector3::new(r * a.cos(), r * a.sin(), -z));
    }
    let up = |k: u32| 2 + k % 5;
    let low = |k: u32| 7 + k % 5;
    let mut t: Vec<[u32; 3]> = Vec::new();
    for k in 0..5 {
        t.push([0, up(k), up(k + 1)]);
        t.push([up(k), low(k), up(k + 1)]);
        t.push([up(k + 1), low(k), low(k + 1)]);
        t.push([1, low(k + 1), low(k)]);
    }
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut next = Vec::with_capacity(t.len() * 4);
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<Vector3<f64>>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push((v[a as usize] + v[b as usize]).normalize());
                v.len() as u32 - 1
            })
        };
        for [a, b, c] in t {
            let ab = midpoint(a, b, &mut v);
            let bc = midpoint(b, c, &mut v);
            let ca = midpoint(c, a, &mut v);
            next.extend([[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
        }
        t = next;
    }
    // Orient every triangle outwards (the sphere is convex about its centre).
    for tri in &mut t {
        let [a, b, c] = tri.map(|i| v[i as usize]);
        if (b - a).cross(&(c - a)).dot(&(a + b + c)) < 0.0 {
            tri.swap(1, 2);
        }
    }
    TriMesh::new(v.into_iter().map(|p| centre + p * radius).collect(), t)
}

/// One face of a box: a grid of `m × n` cells from `origin` along `u` and `v` (outward normal
/// u × v), appended to `mesh` with its own vertices.
fn grid_face(
    mesh: &mut TriMesh,
    origin: Point3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    m: usize,
    n: usize,
) {
    let base = mesh.vertices.len() as u32;
    for j in 0..=n {
        for i in 0..=m {
            mesh.vertices
                .push(origin + u * (i as f64 / m as f64) + v * (j as f64 / n as f64));
        }
    }
    let id = |i: usize, j: usize| base + (j * (m + 1) + i) as u32;
    for j in 0..n {
        for i in 0..m {
            mesh.triangles
                .push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            mesh.triangles
                .push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
}

/// A closed box from `lo` to `hi` whose top face (z = hi.z) is a grid of `top × top` cells and
/// whose bottom face is a grid of `bottom × bottom` cells; the sides are single cells. Each
/// face has its own vertices, so the top face's vertex normals are exactly +z.
pub fn cuboid(lo: Point3<f64>, hi: Point3<f64>, top: usize, bottom: usize) -> TriMesh {
    let d = hi - lo;
    let (x, y, z) = (Vector3::x() * d.x, Vector3::y() * d.y, Vector3::z() * d.z);
    let mut mesh = TriMesh::default();
    grid_face(&mut mesh, Point3::new(lo.x, lo.y, hi.z), x, y, top, top);
    grid_face(&mut mesh, lo, y, x, bottom, bottom);
    grid_face(&mut mesh, Point3::new(hi.x, lo.y, lo.z), y, z, 1, 1);
    grid_face(&mut mesh, lo, z, y, 1, 1);
    grid_face(&mut mesh, Point3::new(lo.x, hi.y, lo.z), z, x, 1, 1);
    grid_face(&mut mesh, lo, x, z, 1, 1);
    mesh
}

/// A tibial plate: a `size × size` mm box, `thickness` deep, top face at z = 0 centred on
/// (cx, cy), with `divisions × divisions` cells on top.
pub fn plate(cx: f64, cy: f64, size: f64, thickness: f64, divisions: usize) -> TriMesh {
    let h = size / 2.0;
    cuboid(
        Point3::new(cx - h, cy - h, -thickness),
        Point3::new(cx + h, cy + h, 0.0),
        divisions,
        1,
    )
}

/// Two meshes as one.
pub fn join(mut a: TriMesh, b: &TriMesh) -> TriMesh {
    let base = a.vertices.len() as u32;
    a.vertices.extend_from_slice(&b.vertices);
    a.triangles
        .extend(b.triangles.iter().map(|t| t.map(|v| v + base)));
    a
}
