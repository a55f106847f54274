//! Nearest-point projection onto a reference triangle mesh through a uniform grid.

use crate::mesh::TriMesh;
use nalgebra::{Point3, Vector3};

/// Closest point to `p` on triangle `(a, b, c)` (Ericson, *Real-Time Collision Detection*,
/// 2005, §5.1.5). The triangle must not be degenerate.
pub(crate) fn closest_point_on_triangle(
    p: &Point3<f64>,
    a: &Point3<f64>,
    b: &Point3<f64>,
    c: &Point3<f64>,
) -> Point3<f64> {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// The input surface, bucketed into a dense uniform grid of cells (each triangle listed in
/// every cell its bounding box overlaps).
pub(crate) struct Projector {
    tris: Vec<[Point3<f64>; 3]>,
    normals: Vec<Vector3<f64>>,
    origin: Point3<f64>,
    cell: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    cell_tris: Vec<u32>,
}

/// Upper bound on the number of grid cells (memory: 4 bytes each).
const MAX_CELLS: f64 = 4.0e6;

impl Projector {
    pub fn new(mesh: &TriMesh) -> Projector {
        let mut tris = Vec::with_capacity(mesh.triangles.len());
        let mut normals = Vec::with_capacity(mesh.triangles.len());
        let mut edge_sum = 0.0;
        for t in 0..mesh.triangles.len() {
            if mesh.triangles[t]
                .iter()
                .any(|&v| v as usize >= mesh.vertices.len())
            {
                continue;
            }
            let [a, b, c] = mesh.corners(t);
            let n = (b - a).cross(&(c - a));
            let len = n.norm();
            // Zero-area triangles are covered by their neighbours.
            if len > 0.0 && len.is_finite() {
                edge_sum += (b - a).norm() + (c - b).norm() + (a - c).norm();
                tris.push([a, b, c]);
                normals.push(n / len);
            }
        }
        let (mut lo, mut hi) = (Point3::origin(), Point3::origin());
        if let Some(first) = tris.first() {
            (lo, hi) = (first[0], first[0]);
            for p in tris.iter().flatten() {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
        }
        let mean_edge = if tris.is_empty() {
            1.0
        } else {
            edge_sum / (3 * tris.len()) as f64
        };
        let extent = hi - lo;
        // Cells of about two input edges hold a handful of triangles each.
        let mut cell = 2.0 * mean_edge;
        let volume = extent.iter().map(|e| e.max(cell)).product::<f64>();
        cell = cell.max((volume / MAX_CELLS).cbrt());
        let dims = [0, 1, 2].map(|i| ((extent[i] / cell).floor() as usize + 1).max(1));
        let origin = lo;
        let mut proj = Projector {
            tris,
            normals,
            origin,
            cell,
            dims,
            cell_start: Vec::new(),
            cell_tris: Vec::new(),
        };
        let ncells = dims[0] * dims[1] * dims[2];
        let mut counts = vec![0u32; ncells + 1];
        for t in 0..proj.tris.len() {
            proj.for_each_cell_of(t, |c| counts[c + 1] += 1);
        }
        for i in 0..ncells {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut cell_tris = vec![0u32; counts[ncells] as usize];
        for t in 0..proj.tris.len() {
            proj.for_each_cell_of(t, |c| {
                cell_tris[fill[c] as usize] = t as u32;
                fill[c] += 1;
            });
        }
        proj.cell_start = counts;
        proj.cell_tris = cell_tris;
        proj
    }

    #[inline]
    fn cell_coord(&self, x: f64, axis: usize) -> usize {
        let i = ((x - self.origin[axis]) / self.cell).floor();
        (i.max(0.0) as usize).min(self.dims[axis] - 1)
    }

    fn for_each_cell_of(&self, t: usize, mut f: impl FnMut(usize)) {
        let [a, b, c] = &self.tris[t];
        let lo = a.inf(b).inf(c);
        let hi = a.sup(b).sup(c);
        let l = [0, 1, 2].map(|i| self.cell_coord(lo[i], i));
        let h = [0, 1, 2].map(|i| self.cell_coord(hi[i], i));
        for z in l[2]..=h[2] {
            for y in l[1]..=h[1] {
                for x in l[0]..=h[0] {
                    f(x + self.dims[0] * (y + self.dims[1] * z));
                }
            }
        }
    }

    /// Nearest point on the input surface to `p` among triangles facing the same way as
    /// `normal` (`n_tri · normal > 0`), so that a vertex on one side of a thin sheet is never
    /// pulled through to the other side. Searches up to `max_dist`; `None` if nothing found.
    pub fn project(
        &self,
        p: &Point3<f64>,
        normal: &Vector3<f64>,
        max_dist: f64,
    ) -> Option<Point3<f64>> {
        if self.tris.is_empty() {
            return None;
        }
        let c = [0, 1, 2].map(|i| self.cell_coord(p[i], i) as isize);
        // Distance from p to the walls of its own cell (0 if p lies outside the grid).
        let mut wall = f64::INFINITY;
        for i in 0..3 {
            let lo = self.origin[i] + c[i] as f64 * self.cell;
            let d = (p[i] - lo).min(lo + self.cell - p[i]);
            wall = wall.min(d.max(0.0));
        }
        let mut best: Option<Point3<f64>> = None;
        let mut best_d2 = max_dist * max_dist;
        let max_r = (max_dist / self.cell).ceil() as isize + 1;
        let dims = self.dims.map(|d| d as isize);
        let visit =
            |x: isize, y: isize, z: isize, best: &mut Option<Point3<f64>>, best_d2: &mut f64| {
                let id = (x + dims[0] * (y + dims[1] * z)) as usize;
                let (s, e) = (
                    self.cell_start[id] as usize,
                    self.cell_start[id + 1] as usize,
                );
                for &t in &self.cell_tris[s..e] {
                    let t = t as usize;
                    if self.normals[t].dot(normal) <= 0.0 {
                        continue;
                    }
                    let [a, b, cc] = &self.tris[t];
                    let q = closest_point_on_triangle(p, a, b, cc);
                    let d2 = (q - p).norm_squared();
                    if d2 < *best_d2 {
                        *best_d2 = d2;
                        *best = Some(q);
                    }
                }
            };
        for r in 0..=max_r {
            // The cells at Chebyshev distance exactly r from p's cell.
            for z in (c[2] - r).max(0)..=(c[2] + r).min(dims[2] - 1) {
                for y in (c[1] - r).max(0)..=(c[1] + r).min(dims[1] - 1) {
                    if (z - c[2]).abs() == r || (y - c[1]).abs() == r {
                        for x in (c[0] - r).max(0)..=(c[0] + r).min(dims[0] - 1) {
                            visit(x, y, z, &mut best, &mut best_d2);
                        }
                    } else {
                        for x in [c[0] - r, c[0] + r] {
                            if (0..dims[0]).contains(&x) {
                                visit(x, y, z, &mut best, &mut best_d2);
                            }
                        }
                    }
                }
            }
            let covered = r as f64 * self.cell + wall;
            if best.is_some() && best_d2 <= covered * covered {
                break;
            }
        }
        best
    }
}
