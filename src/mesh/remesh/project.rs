//! Nearest-point projection onto a reference triangle mesh through a uniform grid.

use crate::mesh::{TriMesh, closest_point_on_triangle};
use nalgebra::{Point3, Vector3};

/// The input surface, bucketed into a dense uniform grid of cells (each triangle listed in
/// every cell its bounding box overlaps). Per triangle, a bounding sphere and the normal in
/// single precision reject most candidates without reading their corners. Memory is kept
/// small on purpose: fresh pages cost more than the arithmetic here.
pub(crate) struct Projector<'a> {
    mesh: &'a TriMesh,
    info: Vec<TriInfo>,
    origin: Point3<f64>,
    cell: f64,
    inv_cell: f64,
    dims: [usize; 3],
    cell_start: Vec<u32>,
    cell_tris: Vec<u32>,
}

/// Bounding sphere (radius padded for the f32 rounding of the centre) and unit normal.
#[derive(Clone, Copy, Default)]
struct TriInfo {
    centre: [f32; 3],
    radius: f32,
    normal: [f32; 3],
}

/// Upper bound on the number of grid cells (memory: 4 bytes each).
const MAX_CELLS: f64 = 4.0e6;

impl<'a> Projector<'a> {
    pub fn new(mesh: &'a TriMesh) -> Projector<'a> {
        let nv = mesh.vertices.len();
        let mut info = vec![TriInfo::default(); mesh.triangles.len()];
        let (mut edge_sum, mut used) = (0.0, 0usize);
        let (mut lo, mut hi) = (Point3::origin(), Point3::origin());
        for (t, tri) in mesh.triangles.iter().enumerate() {
            if tri.iter().any(|&v| v as usize >= nv) {
                continue;
            }
            let [a, b, c] = mesh.corners(t);
            let n = (b - a).cross(&(c - a));
            let len = n.norm();
            // Zero-area triangles are covered by their neighbours: left out (radius 0).
            if !(len > 0.0 && len.is_finite()) {
                continue;
            }
            if used == 0 {
                (lo, hi) = (a, a);
            }
            lo = lo.inf(&a).inf(&b).inf(&c);
            hi = hi.sup(&a).sup(&b).sup(&c);
            used += 1;
            edge_sum += (b - a).norm() + (c - b).norm() + (a - c).norm();
            let centre = Point3::from((a.coords + b.coords + c.coords) / 3.0);
            let radius = [a, b, c]
                .iter()
                .map(|p| (p - centre).norm())
                .fold(0.0, f64::max);
            let pad = 1e-6 * (centre.coords.abs().max() + radius) + 1e-9;
            let n = n / len;
            info[t] = TriInfo {
                centre: [centre.x as f32, centre.y as f32, centre.z as f32],
                radius: ((radius + pad) as f32) * (1.0 + 4.0 * f32::EPSILON),
                normal: [n.x as f32, n.y as f32, n.z as f32],
            };
        }
        let mean_edge = if used == 0 {
            1.0
        } else {
            edge_sum / (3 * used) as f64
        };
        let extent = hi - lo;
        // Cells of about two input edges hold a few dozen triangle entries each.
        let mut cell = 2.0 * mean_edge;
        let volume = extent.iter().map(|e| e.max(cell)).product::<f64>();
        cell = cell.max((volume / MAX_CELLS).cbrt());
        let dims = [0, 1, 2].map(|i| ((extent[i] / cell).floor() as usize + 1).max(1));
        let mut proj = Projector {
            mesh,
            info,
            origin: lo,
            cell,
            inv_cell: 1.0 / cell,
            dims,
            cell_start: Vec::new(),
            cell_tris: Vec::new(),
        };
        let ncells = dims[0] * dims[1] * dims[2];
        let mut counts = vec![0u32; ncells + 1];
        for t in 0..mesh.triangles.len() {
            proj.for_each_cell_of(t, |c| counts[c + 1] += 1);
        }
        for i in 0..ncells {
            counts[i + 1] += counts[i];
        }
        let mut fill = counts.clone();
        let mut cell_tris = vec![0u32; counts[ncells] as usize];
        for t in 0..mesh.triangles.len() {
            proj.for_each_cell_of(t, |c| {
                cell_tris[fill[c] as usize] = t as u32;
                fill[c] += 1;
            });
        }
        proj.cell_start = counts;
        proj.cell_tris = cell_tris;
        proj
    }

    /// Cell index along `axis`, clamped to the grid. (Truncation of the clamped non-negative
    /// value is its floor; `f64::floor` is a libm call on baseline x86-64.)
    #[inline]
    fn cell_coord(&self, x: f64, axis: usize) -> usize {
        let i = ((x - self.origin[axis]) * self.inv_cell).max(0.0) as usize;
        i.min(self.dims[axis] - 1)
    }

    #[inline]
    fn cell_coords(&self, p: &Point3<f64>) -> (usize, usize, usize) {
        (
            self.cell_coord(p.x, 0),
            self.cell_coord(p.y, 1),
            self.cell_coord(p.z, 2),
        )
    }

    /// Visit the cells overlapped by triangle `t`'s bounding box (none if it was left out).
    fn for_each_cell_of(&self, t: usize, mut f: impl FnMut(usize)) {
        if self.info[t].radius == 0.0 {
            return;
        }
        let [a, b, c] = self.mesh.corners(t);
        let (x0, y0, z0) = self.cell_coords(&a.inf(&b).inf(&c));
        let (x1, y1, z1) = self.cell_coords(&a.sup(&b).sup(&c));
        for z in z0..=z1 {
            for y in y0..=y1 {
                for x in x0..=x1 {
                    f(x + self.dims[0] * (y + self.dims[1] * z));
                }
            }
        }
    }

    /// Nearest point on the input surface to `p` among triangles facing the same way as
    /// `normal` (`n_tri · normal > 0`), so that a vertex on one side of a thin sheet is never
    /// pulled through to the other side. Searches up to `max_dist`; `None` if nothing found.
    ///
    /// `hint` is a triangle to try first (the vertex's last projection, or `u32::MAX`) and is
    /// updated to the triangle found. If `p` lies within `accept` of the hint's interior, that
    /// foot point is taken without a search: only another sheet closer than `accept` could
    /// beat it, so `accept` must stay well below the thinnest part (we use L / 20).
    pub fn project(
        &self,
        p: &Point3<f64>,
        normal: &Vector3<f64>,
        max_dist: f64,
        accept: f64,
        hint: &mut u32,
    ) -> Option<Point3<f64>> {
        let mut best = Best {
            point: None,
            tri: u32::MAX,
            d2: max_dist * max_dist,
            d: max_dist,
        };
        let exact = |t: u32, best: &mut Best| -> bool {
            let [a, b, cc] = self.mesh.corners(t as usize);
            let (q, interior) = closest_point_on_triangle(p, &a, &b, &cc);
            let d2 = (q - p).norm_squared();
            if d2 < best.d2 {
                *best = Best {
                    point: Some(q),
                    tri: t,
                    d2,
                    d: d2.sqrt(),
                };
            }
            interior
        };
        let faces_along = |t: u32| {
            let n = self.info[t as usize].normal;
            n[0] as f64 * normal.x + n[1] as f64 * normal.y + n[2] as f64 * normal.z > 0.0
        };
        if (*hint as usize) < self.info.len()
            && self.info[*hint as usize].radius > 0.0
            && faces_along(*hint)
            && exact(*hint, &mut best)
            && best.d <= accept
        {
            return best.point;
        }
        let (cx, cy, cz) = self.cell_coords(p);
        let c = [cx as isize, cy as isize, cz as isize];
        // Distance from p to the walls of its own cell (0 if p lies outside the grid).
        let mut wall = f64::INFINITY;
        for i in 0..3 {
            let lo = self.origin[i] + c[i] as f64 * self.cell;
            let d = (p[i] - lo).min(lo + self.cell - p[i]);
            wall = wall.min(d.max(0.0));
        }
        let (pf, nf) = (p.map(|x| x as f32), normal.map(|x| x as f32));
        let max_r = (max_dist / self.cell).ceil() as isize + 1;
        let dims = self.dims.map(|d| d as isize);
        let visit = |x: isize, y: isize, z: isize, best: &mut Best| {
            let id = (x + dims[0] * (y + dims[1] * z)) as usize;
            let (s, e) = (
                self.cell_start[id] as usize,
                self.cell_start[id + 1] as usize,
            );
            for &t in &self.cell_tris[s..e] {
                let r = &self.info[t as usize];
                let n = r.normal;
                if n[0] * nf.x + n[1] * nf.y + n[2] * nf.z <= 0.0 {
                    continue;
                }
                let (dx, dy, dz) = (pf.x - r.centre[0], pf.y - r.centre[1], pf.z - r.centre[2]);
                let reach = best.d as f32 + r.radius;
                if dx * dx + dy * dy + dz * dz < reach * reach {
                    exact(t, best);
                }
            }
        };
        // Shells of cells at Chebyshev distance r from p's cell, until a candidate turns up.
        let mut r = 0;
        loop {
            for z in (c[2] - r).max(0)..=(c[2] + r).min(dims[2] - 1) {
                for y in (c[1] - r).max(0)..=(c[1] + r).min(dims[1] - 1) {
                    if (z - c[2]).abs() == r || (y - c[1]).abs() == r {
                        for x in (c[0] - r).max(0)..=(c[0] + r).min(dims[0] - 1) {
                            visit(x, y, z, &mut best);
                        }
                    } else {
                        for x in [c[0] - r, c[0] + r] {
                            if (0..dims[0]).contains(&x) {
                                visit(x, y, z, &mut best);
                            }
                        }
                    }
                }
            }
            if best.point.is_some() {
                break;
            }
            if r == max_r {
                return None;
            }
            r += 1;
        }
        // Anything closer lies in the box p ± d; visit its cells beyond the shells searched.
        let d = best.d;
        if d > r as f64 * self.cell + wall {
            let lo = [0, 1, 2].map(|i| self.cell_coord(p[i] - d, i) as isize);
            let hi = [0, 1, 2].map(|i| self.cell_coord(p[i] + d, i) as isize);
            for z in lo[2]..=hi[2] {
                for y in lo[1]..=hi[1] {
                    for x in lo[0]..=hi[0] {
                        let cheb = (x - c[0]).abs().max((y - c[1]).abs()).max((z - c[2]).abs());
                        if cheb > r {
                            visit(x, y, z, &mut best);
                        }
                    }
                }
            }
        }
        *hint = best.tri;
        best.point
    }
}

struct Best {
    point: Option<Point3<f64>>,
    tri: u32,
    d2: f64,
    d: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random numbers in [0, 1) (xorshift).
    fn rng(seed: &mut u64) -> f64 {
        *seed ^= *seed << 13;
        *seed ^= *seed >> 7;
        *seed ^= *seed << 17;
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    fn random_point(seed: &mut u64, scale: f64) -> Point3<f64> {
        Point3::new(rng(seed) - 0.5, rng(seed) - 0.5, rng(seed) - 0.5) * scale
    }

    #[test]
    fn closest_point_matches_dense_sampling() {
        let mut seed = 0x9e37_79b9_7f4a_7c15;
        for _ in 0..200 {
            let [a, b, c] = [0; 3].map(|_| random_point(&mut seed, 2.0));
            let p = random_point(&mut seed, 4.0);
            let (q, interior) = closest_point_on_triangle(&p, &a, &b, &c);
            let d = (q - p).norm();
            let n = 60;
            let mut best = f64::INFINITY;
            for i in 0..=n {
                for j in 0..=n - i {
                    let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                    let s = a + (b - a) * u + (c - a) * v;
                    best = best.min((s - p).norm());
                }
            }
            assert!(d <= best + 1e-12, "{d} > {best}");
            assert!(best - d < 0.1, "sampling too coarse? {d} vs {best}");
            if interior {
                // The foot of an interior point is the orthogonal projection.
                let n = (b - a).cross(&(c - a)).normalize();
                assert!((q - p).normalize().cross(&n).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn projection_matches_brute_force_and_respects_facing() {
        // A closed two-sided sheet: a square plate 0.5 thick, as two opposite-facing grids
        // (triangles only; closedness does not matter to the projector).
        let n = 20;
        let mut mesh = TriMesh::default();
        for (z, up) in [(0.25, true), (-0.25, false)] {
            let base = mesh.vertices.len() as u32;
            for j in 0..=n {
                for i in 0..=n {
                    mesh.vertices
                        .push(Point3::new(i as f64 * 0.5, j as f64 * 0.5, z));
                }
            }
            for j in 0..n {
                for i in 0..n {
                    let v = |di: u32, dj: u32| base + (i + di) + (n + 1) * (j + dj);
                    let (mut t1, mut t2) =
                        ([v(0, 0), v(1, 0), v(1, 1)], [v(0, 0), v(1, 1), v(0, 1)]);
                    if !up {
                        t1.swap(1, 2);
                        t2.swap(1, 2);
                    }
                    mesh.triangles.extend([t1, t2]);
                }
            }
        }
        let proj = Projector::new(&mesh);
        let mut seed = 0x1234_5678_9abc_def1;
        for k in 0..500 {
            let p = Point3::new(
                rng(&mut seed) * 12.0 - 1.0,
                rng(&mut seed) * 12.0 - 1.0,
                rng(&mut seed) * 1.6 - 0.8,
            );
            let normal = if k % 2 == 0 {
                Vector3::z()
            } else {
                -Vector3::z()
            };
            let mut brute: Option<(f64, Point3<f64>)> = None;
            for t in 0..mesh.triangles.len() {
                let [a, b, c] = mesh.corners(t);
                if (b - a).cross(&(c - a)).dot(&normal) <= 0.0 {
                    continue;
                }
                let q = closest_point_on_triangle(&p, &a, &b, &c).0;
                let d = (q - p).norm();
                if brute.is_none_or(|(bd, _)| d < bd) {
                    brute = Some((d, q));
                }
            }
            let (bd, _) = brute.unwrap();
            let mut hint = u32::MAX;
            let got = proj.project(&p, &normal, 3.0, 0.0, &mut hint);
            if bd > 3.0 {
                assert!(got.is_none());
                continue;
            }
            let q = got.expect("projection found nothing");
            assert!(
                ((q - p).norm() - bd).abs() < 1e-12,
                "{} vs {bd}",
                (q - p).norm()
            );
            // Facing filter: the foot is on the sheet facing along the normal.
            assert!((q.z - 0.25 * normal.z).abs() < 1e-12);
            // With a hint, the same answer.
            let again = proj.project(&p, &normal, 3.0, 0.01, &mut hint).unwrap();
            assert!(((again - p).norm() - bd).abs() < 1e-12);
        }
    }
}
