//! Smoothing and remeshing of closed manifold surfaces.
//!
//! - [`taubin_smooth`]: Taubin's λ|μ low-pass filter (G. Taubin, "A signal processing
//!   approach to fair surface design", SIGGRAPH 1995), which removes noise without the
//!   shrinkage of plain Laplacian smoothing.
//! - [`isotropic_remesh`]: M. Botsch and L. Kobbelt, "A remeshing approach to multiresolution
//!   modeling", SGP 2004: split edges longer than 4/3 L, collapse edges shorter than 4/5 L,
//!   flip towards valence 6, relax tangentially, project back onto the input surface.
//! - [`connected_components`] and [`triangle_quality_stats`] for splitting and reporting.

mod halfedge;
mod project;

use super::TriMesh;
use halfedge::{HeMesh, NONE, face, prev};
use nalgebra::{Point3, Vector3};
use project::Projector;

/// Taubin λ|μ smoothing (Taubin 1995): alternating shrink (λ > 0) and inflate (μ < −λ) steps
/// of the umbrella operator, which smooths without the shrinkage of plain Laplacian smoothing.
///
/// One iteration is a λ step followed by a μ step of `p += f · (mean(neighbours) − p)` with
/// the uniform (umbrella) Laplacian; typical values are λ = 0.5, μ = −0.53. With `mu = 0`
/// only λ steps are taken (plain Laplacian smoothing). Vertices without neighbours stay put.
pub fn taubin_smooth(mesh: &mut TriMesh, iterations: usize, lambda: f64, mu: f64) {
    let (start, nbrs) = vertex_adjacency(mesh);
    let n = mesh.vertices.len();
    let mut delta = vec![Vector3::zeros(); n];
    for _ in 0..iterations {
        for factor in [lambda, mu] {
            if factor == 0.0 {
                continue;
            }
            for (v, d) in delta.iter_mut().enumerate() {
                let ring = &nbrs[start[v] as usize..start[v + 1] as usize];
                *d = if ring.is_empty() {
                    Vector3::zeros()
                } else {
                    let sum: Vector3<f64> =
                        ring.iter().map(|&w| mesh.vertices[w as usize].coords).sum();
                    sum / ring.len() as f64 - mesh.vertices[v].coords
                };
            }
            for (p, d) in mesh.vertices.iter_mut().zip(&delta) {
                *p += factor * d;
            }
        }
    }
}

/// Unique neighbours of every vertex in CSR form: `nbrs[start[v]..start[v + 1]]`, sorted.
fn vertex_adjacency(mesh: &TriMesh) -> (Vec<u32>, Vec<u32>) {
    let n = mesh.vertices.len();
    let valid = |t: &[u32; 3]| t.iter().all(|&v| (v as usize) < n);
    let mut start = vec![0u32; n + 1];
    for t in mesh.triangles.iter().filter(|t| valid(t)) {
        for &v in t {
            start[v as usize + 1] += 2;
        }
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut nbrs = vec![0u32; start[n] as usize];
    for t in mesh.triangles.iter().filter(|t| valid(t)) {
        for i in 0..3 {
            let (v, a, b) = (t[i], t[(i + 1) % 3], t[(i + 2) % 3]);
            let f = &mut fill[v as usize];
            nbrs[*f as usize] = a;
            nbrs[*f as usize + 1] = b;
            *f += 2;
        }
    }
    // Each neighbour appears twice (once per adjacent face); sort and deduplicate in place.
    let mut compact = vec![0u32; n + 1];
    let mut w = 0;
    for v in 0..n {
        let ring = &mut nbrs[start[v] as usize..start[v + 1] as usize];
        ring.sort_unstable();
        let mut last = u32::MAX;
        for i in start[v] as usize..start[v + 1] as usize {
            let x = nbrs[i];
            if x != last && x as usize != v {
                nbrs[w] = x;
                w += 1;
                last = x;
            }
        }
        compact[v + 1] = w as u32;
    }
    nbrs.truncate(w);
    (compact, nbrs)
}

/// Parameters of [`isotropic_remesh_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct RemeshParams {
    /// Target edge length L in mm.
    pub target_edge_mm: f64,
    /// Split / collapse / flip / relax rounds.
    pub iterations: usize,
    /// Tangential relaxation sweeps per round (the last one projects onto the input).
    pub relax_substeps: usize,
    /// Project relaxed vertices back to the nearest point of the input surface.
    pub project_to_input: bool,
    /// A collapse or flip is refused if it turns a triangle's unit normal so that
    /// `new · old` falls below this (0.5 = 60°); stops folding through thin sheets.
    /// (A relaxation step is refused if it turns any normal by 90° or more.)
    pub min_normal_dot: f64,
    /// At most this many collapse-only passes first, while the input is much finer than L
    /// (none when `iterations` is 0).
    pub max_precollapse_passes: usize,
    /// Finally offset all vertices along their normals by the uniform distance that restores
    /// the input's enclosed volume: flat triangles between vertices on a convex surface cut
    /// off its caps (about 1.5 % on a 2 mm plate at L = 0.8 mm), the offset is about 0.01 mm.
    /// Only for closed input (no locked vertices) with positive volume.
    pub preserve_volume: bool,
}

impl RemeshParams {
    pub fn new(target_edge_mm: f64, iterations: usize) -> Self {
        RemeshParams {
            target_edge_mm,
            iterations,
            relax_substeps: 2,
            project_to_input: true,
            min_normal_dot: 0.5,
            max_precollapse_passes: 10,
            preserve_volume: true,
        }
    }
}

/// Isotropic remeshing (Botsch & Kobbelt 2004): split long edges, collapse short ones, flip
/// towards valence 6, relax tangentially; towards near-equilateral triangles with edges of
/// `target_edge_mm`. Keeps a closed manifold mesh closed and manifold.
///
/// Relaxed vertices are projected back onto the nearest point of the input surface (on the
/// side facing the same way, so thin sheets cannot fold through), and a final normal offset
/// of about 0.01 mm restores the input's enclosed volume (see [`RemeshParams`]). Edges on a
/// boundary or shared by more than two triangles, and pinched vertices, are left untouched.
/// Deterministic (no randomness, index order). The result is compacted (no unused
/// vertices). A non-positive or non-finite target, or an empty mesh, returns a copy.
pub fn isotropic_remesh(mesh: &TriMesh, target_edge_mm: f64, iterations: usize) -> TriMesh {
    isotropic_remesh_with(mesh, &RemeshParams::new(target_edge_mm, iterations))
}

/// [`isotropic_remesh`] with all parameters.
pub fn isotropic_remesh_with(mesh: &TriMesh, params: &RemeshParams) -> TriMesh {
    let l = params.target_edge_mm;
    if !(l > 0.0 && l.is_finite()) || mesh.triangles.is_empty() {
        return mesh.clone();
    }
    let mut r = Remesher {
        he: HeMesh::from_trimesh(mesh),
        proj: params.project_to_input.then(|| Projector::new(mesh)),
        // Botsch & Kobbelt 2004, §4: thresholds 4/3 L and 4/5 L keep edge lengths balanced.
        hi2: (4.0 / 3.0 * l).powi(2),
        lo2: (4.0 / 5.0 * l).powi(2),
        l,
        tau: params.min_normal_dot,
        eps: 1e-12 * l * l,
        areas: Vec::new(),
        hints: Vec::new(),
    };
    // Fine input (marching cubes): collapse first, so that the full rounds below work on a
    // mesh already near the target size.
    let precollapse = if params.iterations > 0 {
        params.max_precollapse_passes
    } else {
        0
    };
    for _ in 0..precollapse {
        let faces = r.he.live_faces;
        if r.collapse_short_edges() * 50 < faces {
            break;
        }
    }
    for _ in 0..params.iterations {
        r.split_long_edges();
        r.collapse_short_edges();
        r.flip_edges();
        for s in 0..params.relax_substeps {
            r.relax(s + 1 == params.relax_substeps);
        }
    }
    if params.preserve_volume {
        r.restore_volume(mesh.signed_volume_mm3());
    }
    r.he.to_trimesh()
}

struct Remesher<'a> {
    he: HeMesh,
    proj: Option<Projector<'a>>,
    hi2: f64,
    lo2: f64,
    l: f64,
    tau: f64,
    /// Twice the smallest admissible triangle area (mm²).
    eps: f64,
    areas: Vec<f64>,
    /// Per vertex, the input triangle it was last projected onto (a search hint).
    hints: Vec<u32>,
}

impl Remesher<'_> {
    fn edge_len2(&self, h: u32) -> f64 {
        (self.he.p(self.he.org[h as usize]) - self.he.p(self.he.dest(h))).norm_squared()
    }

    /// Interior edge processed once per pass: `h` is the lower-indexed half-edge.
    fn is_primary(&self, h: u32) -> bool {
        let o = self.he.opp[h as usize];
        self.he.org[h as usize] != NONE && o != NONE && h < o
    }

    /// One pass over the edges present at its start (as in Botsch & Kobbelt 2004): edges
    /// created by the splits wait for the next round, which bounds the work even on
    /// degenerate (collinear) input triangles, where repeated splitting need not terminate.
    fn split_long_edges(&mut self) -> usize {
        let mut n = 0;
        for h in 0..self.he.num_half_edges() {
            if self.is_primary(h) && self.edge_len2(h) > self.hi2 {
                let mid = nalgebra::center(
                    &self.he.p(self.he.org[h as usize]),
                    &self.he.p(self.he.dest(h)),
                );
                self.he.split(h, mid);
                n += 1;
            }
        }
        n
    }

    fn collapse_short_edges(&mut self) -> usize {
        let mut n = 0;
        for h in 0..self.he.num_half_edges() {
            if !self.is_primary(h) || self.edge_len2(h) >= self.lo2 {
                continue;
            }
            let o = self.he.opp[h as usize];
            let (a, b) = (self.he.org[h as usize], self.he.dest(h));
            // Remove the endpoint of lower valence first (as in PMP's remesher).
            let (first, second) = if self.he.valence[a as usize] <= self.he.valence[b as usize] {
                (h, o)
            } else {
                (o, h)
            };
            if self.collapse_ok(first) {
                self.he.collapse(first);
                n += 1;
            } else if self.collapse_ok(second) {
                self.he.collapse(second);
                n += 1;
            }
        }
        n
    }

    /// Whether collapsing `h` (removing its origin `a` into its destination `b`) keeps the mesh
    /// manifold (link condition), creates no edge longer than 4/3 L, and neither flips nor
    /// degenerates any remaining triangle around `a`.
    fn collapse_ok(&mut self, h: u32) -> bool {
        let he = &self.he;
        let o = he.opp[h as usize];
        let (a, b) = (he.org[h as usize], he.dest(h));
        if o == NONE || he.locked[a as usize] || he.locked[b as usize] || he.live_verts <= 4 {
            return false;
        }
        let (c, d) = (he.org[prev(h) as usize], he.org[prev(o) as usize]);
        if c == d {
            return false;
        }
        let (pa, pb) = (he.p(a), he.p(b));
        let (fh, fo) = (face(h), face(o));
        let mut fan = Vector3::zeros();
        he.for_each_out(a, |e| {
            let (q, r) = (he.p(he.dest(e)), he.p(he.org[prev(e) as usize]));
            fan += (q - pa).cross(&(r - pa));
        });
        let fan = fan.try_normalize(0.0).unwrap_or_default();
        let mut ok = true;
        he.for_each_out(a, |e| {
            let f = face(e);
            if !ok || f == fh || f == fo {
                return;
            }
            let qi = he.dest(e);
            let (q, r) = (he.p(qi), he.p(he.org[prev(e) as usize]));
            // No new edge above 4/3 L, unless it is no longer than the edge it replaces (as
            // when collapsing the zero-length edges of degenerate input).
            let len2 = (pb - q).norm_squared();
            if qi != c && len2 > self.hi2 && len2 > (pa - q).norm_squared() {
                ok = false;
                return;
            }
            let old = (q - pa).cross(&(r - pa));
            let new = (q - pb).cross(&(r - pb));
            ok = normal_ok(&old, &new, &fan, self.tau, self.eps);
        });
        ok && self.he.link_condition(a, b)
    }

    fn flip_edges(&mut self) -> usize {
        let mut n = 0;
        for h in 0..self.he.num_half_edges() {
            if self.is_primary(h) && self.flip_improves(h) {
                self.he.flip(h);
                n += 1;
            }
        }
        n
    }

    /// Whether flipping `h` brings the valences of its four vertices closer to 6 (Botsch &
    /// Kobbelt 2004, §4) without a duplicate edge, a valence below 3, or a normal flip.
    fn flip_improves(&self, h: u32) -> bool {
        let he = &self.he;
        let o = he.opp[h as usize];
        let [a, b, c, d] = [h, halfedge::next(h), prev(h), prev(o)].map(|e| he.org[e as usize]);
        if c == d || [a, b, c, d].iter().any(|&v| he.locked[v as usize]) {
            return false;
        }
        let val = [a, b, c, d].map(|v| he.valence[v as usize] as i64);
        if val[0] <= 3 || val[1] <= 3 {
            return false;
        }
        let dev = |v: [i64; 4]| v.iter().map(|x| (x - 6) * (x - 6)).sum::<i64>();
        let after = [val[0] - 1, val[1] - 1, val[2] + 1, val[3] + 1];
        if dev(after) >= dev(val) {
            return false;
        }
        let [pa, pb, pc, pd] = [a, b, c, d].map(|v| he.p(v));
        let old0 = (pb - pa).cross(&(pc - pa));
        let old1 = (pa - pb).cross(&(pd - pb));
        let reference = (old0.try_normalize(0.0).unwrap_or_default()
            + old1.try_normalize(0.0).unwrap_or_default())
        .try_normalize(0.0)
        .unwrap_or_default();
        let new0 = (pd - pa).cross(&(pc - pa));
        let new1 = (pb - pd).cross(&(pc - pd));
        for new in [new0, new1] {
            for old in [old0, old1] {
                if !normal_ok(&old, &new, &reference, self.tau, self.eps) {
                    return false;
                }
            }
        }
        !he.is_neighbour(c, d)
    }

    /// Offset every vertex along its normal by δ = (V_target − V) / A (twice, to absorb the
    /// second-order term), skipped for open meshes or offsets above L / 10.
    fn restore_volume(&mut self, target: f64) {
        let he = &self.he;
        if target.is_nan()
            || target <= 0.0
            || he.locked.iter().zip(&he.out).any(|(&l, &o)| l && o != NONE)
        {
            return;
        }
        for _ in 0..2 {
            let mut normals = vec![Vector3::zeros(); self.he.pos.len()];
            let (mut volume, mut area) = (0.0, 0.0);
            for f in 0..self.he.num_half_edges() / 3 {
                if !self.he.face_alive(f) {
                    continue;
                }
                let vs = [0, 1, 2].map(|i| self.he.org[(3 * f + i) as usize]);
                let [a, b, c] = vs.map(|v| self.he.p(v));
                let n = (b - a).cross(&(c - a));
                volume += a.coords.dot(&b.coords.cross(&c.coords)) / 6.0;
                area += 0.5 * n.norm();
                for v in vs {
                    normals[v as usize] += n;
                }
            }
            let delta = (target - volume) / area;
            if delta.is_nan() || delta.abs() > 0.1 * self.l {
                return;
            }
            for (p, n) in self.he.pos.iter_mut().zip(&normals) {
                if let Some(n) = n.try_normalize(0.0) {
                    *p += delta * n;
                }
            }
        }
    }

    /// One Gauss–Seidel sweep of tangential relaxation: move each vertex towards the
    /// area-weighted centroid of its neighbours, within its tangent plane (Botsch & Kobbelt
    /// 2004, §4), then optionally onto the nearest point of the input surface. A move that
    /// would flip or degenerate an incident triangle is skipped.
    fn relax(&mut self, project: bool) {
        let he = &self.he;
        self.areas.clear();
        self.areas.resize(he.pos.len(), 0.0);
        self.hints.resize(he.pos.len(), NONE);
        for f in 0..he.num_half_edges() / 3 {
            if he.face_alive(f) {
                let a = he.face_normal(f).norm() / 6.0;
                for i in 0..3 {
                    self.areas[he.org[(3 * f + i) as usize] as usize] += a;
                }
            }
        }
        for v in 0..self.he.pos.len() as u32 {
            let he = &self.he;
            if he.out[v as usize] == NONE || he.locked[v as usize] {
                continue;
            }
            let p = he.p(v);
            let (mut normal, mut centroid, mut weight) = (Vector3::zeros(), Vector3::zeros(), 0.0);
            he.for_each_out(v, |e| {
                let qi = he.dest(e);
                let (q, r) = (he.p(qi), he.p(he.org[prev(e) as usize]));
                normal += (q - p).cross(&(r - p));
                let w = self.areas[qi as usize];
                centroid += w * q.coords;
                weight += w;
            });
            let Some(n) = normal.try_normalize(0.0) else {
                continue;
            };
            if weight <= 0.0 {
                continue;
            }
            let u = centroid / weight - p.coords;
            let mut t = p + (u - n * n.dot(&u));
            if project && let Some(proj) = &self.proj {
                t = proj
                    .project(&t, &n, self.l, 0.05 * self.l, &mut self.hints[v as usize])
                    .unwrap_or(t);
            }
            let mut ok = true;
            he.for_each_out(v, |e| {
                let (q, r) = (he.p(he.dest(e)), he.p(he.org[prev(e) as usize]));
                let old = (q - p).cross(&(r - p));
                let new = (q - t).cross(&(r - t));
                ok &= normal_ok(&old, &new, &n, 0.0, self.eps);
            });
            if ok {
                self.he.pos[v as usize] = t;
            }
        }
    }
}

/// A new triangle normal `new` is acceptable if it is not degenerate and stays within the
/// angle `acos(tau)` of the old normal. An already degenerate old triangle (clusters of
/// coincident vertices in marching-cubes output) may stay degenerate, or else must face along
/// `fallback`.
#[inline]
fn normal_ok(
    old: &Vector3<f64>,
    new: &Vector3<f64>,
    fallback: &Vector3<f64>,
    tau: f64,
    eps: f64,
) -> bool {
    let (lo, ln) = (old.norm(), new.norm());
    if lo <= eps {
        ln <= eps || new.dot(fallback) > tau * ln
    } else {
        ln > eps && new.dot(old) > tau * ln * lo
    }
}

/// Edge-connected components, largest (by triangle count) first.
///
/// Triangles sharing an edge (in either direction, also non-manifold edges) are joined by
/// union-find. Each component is compacted, keeping the relative order of its triangles and
/// numbering vertices by first use; ties in size keep the order of first appearance.
pub fn connected_components(mesh: &TriMesh) -> Vec<TriMesh> {
    let nt = mesh.triangles.len();
    let mut edges: Vec<(u32, u32, u32)> = Vec::with_capacity(3 * nt);
    for (t, tri) in mesh.triangles.iter().enumerate() {
        for i in 0..3 {
            let (a, b) = (tri[i], tri[(i + 1) % 3]);
            if a != b {
                edges.push((a.min(b), a.max(b), t as u32));
            }
        }
    }
    edges.sort_unstable();
    let mut parent: Vec<u32> = (0..nt as u32).collect();
    fn find(parent: &mut [u32], mut x: u32) -> u32 {
        while parent[x as usize] != x {
            let g = parent[parent[x as usize] as usize];
            parent[x as usize] = g;
            x = g;
        }
        x
    }
    for w in edges.windows(2) {
        if (w[0].0, w[0].1) == (w[1].0, w[1].1) {
            let (ra, rb) = (find(&mut parent, w[0].2), find(&mut parent, w[1].2));
            // Union towards the smaller root: deterministic and order-independent.
            parent[ra.max(rb) as usize] = ra.min(rb);
        }
    }
    // Component ids in order of first triangle.
    let mut comp_of_root = vec![u32::MAX; nt];
    let mut members: Vec<Vec<u32>> = Vec::new();
    for t in 0..nt as u32 {
        let r = find(&mut parent, t) as usize;
        if comp_of_root[r] == u32::MAX {
            comp_of_root[r] = members.len() as u32;
            members.push(Vec::new());
        }
        members[comp_of_root[r] as usize].push(t);
    }
    members.sort_by_key(|m| std::cmp::Reverse(m.len()));
    let mut remap = vec![u32::MAX; mesh.vertices.len()];
    members
        .iter()
        .map(|tris| {
            let mut vertices = Vec::new();
            let triangles = tris
                .iter()
                .map(|&t| {
                    mesh.triangles[t as usize].map(|v| {
                        let r = &mut remap[v as usize];
                        if *r == u32::MAX {
                            *r = vertices.len() as u32;
                            vertices.push(mesh.vertices[v as usize]);
                        }
                        *r
                    })
                })
                .collect();
            for tri in tris {
                for &v in &mesh.triangles[*tri as usize] {
                    remap[v as usize] = u32::MAX;
                }
            }
            TriMesh::new(vertices, triangles)
        })
        .collect()
}

/// Triangle shape quality 4√3·area / (sum of squared edge lengths): 1 for an equilateral
/// triangle, 0 for a degenerate one.
pub fn triangle_quality(a: &Point3<f64>, b: &Point3<f64>, c: &Point3<f64>) -> f64 {
    let s = (b - a).norm_squared() + (c - b).norm_squared() + (a - c).norm_squared();
    if s > 0.0 {
        2.0 * 3f64.sqrt() * (b - a).cross(&(c - a)).norm() / s
    } else {
        0.0
    }
}

/// Shape and size statistics of a triangle mesh (see [`triangle_quality_stats`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct QualityStats {
    pub triangles: usize,
    /// [`triangle_quality`]: minimum, mean, and fraction of triangles below 0.5.
    pub min_quality: f64,
    pub mean_quality: f64,
    pub fraction_below_half: f64,
    /// Smallest and largest interior angle over all triangles, degrees.
    pub min_angle_deg: f64,
    pub max_angle_deg: f64,
    /// Edge lengths in mm, each triangle side counted (interior edges twice, equally).
    pub min_edge_mm: f64,
    pub mean_edge_mm: f64,
    pub max_edge_mm: f64,
}

/// Quality statistics of every triangle of `mesh` (all zero for an empty mesh).
pub fn triangle_quality_stats(mesh: &TriMesh) -> QualityStats {
    let n = mesh.triangles.len();
    if n == 0 {
        return QualityStats::default();
    }
    let mut s = QualityStats {
        triangles: n,
        min_quality: f64::INFINITY,
        min_angle_deg: f64::INFINITY,
        min_edge_mm: f64::INFINITY,
        ..Default::default()
    };
    let (mut q_sum, mut e_sum, mut below) = (0.0, 0.0, 0usize);
    for t in 0..n {
        let [a, b, c] = mesh.corners(t);
        let q = triangle_quality(&a, &b, &c);
        s.min_quality = s.min_quality.min(q);
        q_sum += q;
        below += usize::from(q < 0.5);
        for (p, u, w) in [(a, b, c), (b, c, a), (c, a, b)] {
            let (e1, e2) = (u - p, w - p);
            let len = e1.norm();
            s.min_edge_mm = s.min_edge_mm.min(len);
            s.max_edge_mm = s.max_edge_mm.max(len);
            e_sum += len;
            let angle = e1.cross(&e2).norm().atan2(e1.dot(&e2)).to_degrees();
            s.min_angle_deg = s.min_angle_deg.min(angle);
            s.max_angle_deg = s.max_angle_deg.max(angle);
        }
    }
    s.mean_quality = q_sum / n as f64;
    s.fraction_below_half = below as f64 / n as f64;
    s.mean_edge_mm = e_sum / (3 * n) as f64;
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Octahedron subdivided `levels` times, pushed onto the sphere of radius `r`.
    fn sphere(r: f64, levels: usize) -> TriMesh {
        let TriMesh {
            vertices: mut v,
            triangles: mut t,
        } = crate::mesh::test_octahedron();
        for _ in 0..levels {
            let mut mid = std::collections::HashMap::new();
            let mut next = Vec::new();
            for &[a, b, c] in &t {
                let mut m = |x: u32, y: u32| {
                    *mid.entry((x.min(y), x.max(y))).or_insert_with(|| {
                        v.push(nalgebra::center(&v[x as usize], &v[y as usize]));
                        v.len() as u32 - 1
                    })
                };
                let (ab, bc, ca) = (m(a, b), m(b, c), m(c, a));
                next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
            }
            t = next;
        }
        for p in &mut v {
            *p = Point3::from(p.coords.normalize() * r);
        }
        TriMesh::new(v, t)
    }

    /// A flat `n × n` grid of unit squares in z = 0 (an open mesh), normals +z.
    fn grid(n: u32) -> TriMesh {
        let mut m = TriMesh::default();
        for j in 0..=n {
            for i in 0..=n {
                m.vertices.push(Point3::new(i as f64, j as f64, 0.0));
            }
        }
        let v = |i: u32, j: u32| i + (n + 1) * j;
        for j in 0..n {
            for i in 0..n {
                m.triangles.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
                m.triangles.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
            }
        }
        m
    }

    /// Closed and manifold with a single fan per vertex, by rebuilding the half-edge mesh.
    fn assert_closed_manifold(m: &TriMesh) {
        let he = HeMesh::from_trimesh(m);
        he.check_invariants();
        assert!(
            he.locked.iter().all(|&l| !l),
            "boundary or non-manifold parts"
        );
        assert_eq!(he.live_verts, m.vertices.len(), "unused vertices");
        assert_eq!(he.live_faces, m.triangles.len(), "dropped triangles");
        assert!(m.signed_volume_mm3() > 0.0);
    }

    #[test]
    fn adjacency_is_unique_and_sorted() {
        let m = sphere(1.0, 0);
        let (start, nbrs) = vertex_adjacency(&m);
        assert_eq!(start.len(), 7);
        for v in 0..6 {
            let ring = &nbrs[start[v] as usize..start[v + 1] as usize];
            assert_eq!(ring.len(), 4);
            assert!(ring.windows(2).all(|w| w[0] < w[1]));
            // The antipode (v ^ 1) is the only non-neighbour.
            assert!(!ring.contains(&(v as u32 ^ 1)) && !ring.contains(&(v as u32)));
        }
    }

    #[test]
    fn taubin_keeps_planes_and_isolated_vertices() {
        let mut m = grid(6);
        m.vertices.push(Point3::new(5.0, 5.0, 5.0)); // unreferenced
        let before = m.clone();
        taubin_smooth(&mut m, 10, 0.5, -0.53);
        let n = m.vertices.len() - 1;
        assert!(m.vertices[..n].iter().all(|p| p.z == 0.0));
        assert_eq!(m.vertices.last(), before.vertices.last());
        assert_eq!(m.triangles, before.triangles);
        // A regular sphere barely changes under Taubin, shrinks under λ only.
        let s = sphere(10.0, 5);
        let (mut t, mut l) = (s.clone(), s.clone());
        taubin_smooth(&mut t, 20, 0.5, -0.53);
        taubin_smooth(&mut l, 40, 0.5, 0.0);
        let v0 = s.signed_volume_mm3();
        let vt = t.signed_volume_mm3() / v0;
        let vl = l.signed_volume_mm3() / v0;
        println!("volume ratio: Taubin {vt}, Laplacian {vl}");
        assert!((vt - 1.0).abs() < 0.005, "Taubin volume ratio {vt}");
        assert!(
            vl < 0.98 && (1.0 - vl) > 10.0 * (vt - 1.0).abs(),
            "Laplacian volume ratio {vl}"
        );
    }

    #[test]
    fn quality_metric() {
        let s = 3f64.sqrt() / 2.0;
        let eq = [
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.5, s, 0.0),
        ];
        assert!((triangle_quality(&eq[0], &eq[1], &eq[2]) - 1.0).abs() < 1e-12);
        let flat = [
            Point3::origin(),
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
        ];
        assert_eq!(triangle_quality(&flat[0], &flat[1], &flat[2]), 0.0);
        let right = TriMesh::new(
            vec![
                Point3::origin(),
                Point3::new(2.0, 0.0, 0.0),
                Point3::new(0.0, 2.0, 0.0),
            ],
            vec![[0, 1, 2]],
        );
        let q = triangle_quality_stats(&right);
        // Area 2, squared edges 4 + 4 + 8: 8√3 / 16.
        assert!((q.mean_quality - 3f64.sqrt() / 2.0).abs() < 1e-12);
        assert!((q.min_angle_deg - 45.0).abs() < 1e-9 && (q.max_angle_deg - 90.0).abs() < 1e-9);
        assert!((q.max_edge_mm - 8f64.sqrt()).abs() < 1e-12 && q.min_edge_mm == 2.0);
        assert_eq!(q.fraction_below_half, 0.0);
        assert_eq!(
            triangle_quality_stats(&TriMesh::default()),
            QualityStats::default()
        );
    }

    #[test]
    fn components_join_on_edges_only() {
        // Two triangles sharing a vertex only: two components; a third sharing an edge joins.
        let v = [
            [0., 0., 0.],
            [1., 0., 0.],
            [0., 1., 0.],
            [-1., 0., 0.],
            [0., -1., 0.],
            [1., 1., 0.],
        ];
        let m = TriMesh::new(
            v.map(Point3::from).to_vec(),
            vec![[0, 1, 2], [0, 3, 4], [1, 5, 2]],
        );
        let c = connected_components(&m);
        assert_eq!(c.len(), 2);
        assert_eq!(c[0].triangles, vec![[0, 1, 2], [1, 3, 2]]);
        assert_eq!(c[0].vertices.len(), 4);
        assert_eq!(c[1].triangles, vec![[0, 1, 2]]);
        assert_eq!(c[1].vertices, [v[0], v[3], v[4]].map(Point3::from).to_vec());
        // A non-manifold edge (three triangles) still joins all of them.
        let fan = TriMesh::new(
            v.map(Point3::from).to_vec(),
            vec![[0, 1, 2], [1, 0, 4], [0, 1, 5]],
        );
        assert_eq!(connected_components(&fan).len(), 1);
    }

    #[test]
    fn remesh_sphere_closed_regular_and_on_surface() {
        let input = sphere(10.0, 5); // 8192 triangles, edges ≈ 0.4 mm
        let out = isotropic_remesh(&input, 1.2, 8);
        assert_closed_manifold(&out);
        let q = triangle_quality_stats(&out);
        assert!(q.mean_quality > 0.9 && q.min_quality > 0.4, "{q:?}");
        assert!((q.mean_edge_mm / 1.2 - 1.0).abs() < 0.15, "{q:?}");
        let v = out.signed_volume_mm3() / input.signed_volume_mm3();
        assert!((v - 1.0).abs() < 1e-6, "volume ratio {v}");
        // Valence 6 dominates.
        let he = HeMesh::from_trimesh(&out);
        let six = he.valence.iter().filter(|&&n| n == 6).count();
        assert!(six as f64 > 0.6 * out.vertices.len() as f64);
        // Without the volume offset the vertices lie on the input surface.
        let mut params = RemeshParams::new(1.2, 8);
        params.preserve_volume = false;
        let raw = isotropic_remesh_with(&input, &params);
        assert_closed_manifold(&raw);
        assert!(
            raw.vertices
                .iter()
                .all(|p| (p.coords.norm() - 10.0).abs() < 0.01)
        );
        let v = raw.signed_volume_mm3() / input.signed_volume_mm3();
        assert!(v < 1.0 && v > 0.99, "raw volume ratio {v}");
    }

    #[test]
    fn remesh_without_projection_still_closed() {
        let mut params = RemeshParams::new(1.5, 5);
        params.project_to_input = false;
        params.preserve_volume = false;
        let input = sphere(10.0, 4);
        let out = isotropic_remesh_with(&input, &params);
        assert_closed_manifold(&out);
        let v = out.signed_volume_mm3() / input.signed_volume_mm3();
        assert!((v - 1.0).abs() < 0.03, "volume ratio {v}");
    }

    #[test]
    fn open_mesh_keeps_its_boundary() {
        let input = grid(12);
        let out = isotropic_remesh(&input, 0.6, 5);
        // Boundary vertices are locked: all of them are still there, unmoved.
        let on_rim = |p: &Point3<f64>| p.x == 0.0 || p.y == 0.0 || p.x == 12.0 || p.y == 12.0;
        let rim_in = input.vertices.iter().filter(|p| on_rim(p)).count();
        let rim_out = out.vertices.iter().filter(|p| on_rim(p)).count();
        assert!(rim_out >= rim_in);
        assert!(out.vertices.iter().all(|p| p.z == 0.0));
        assert!((out.area_mm2() - 144.0).abs() < 1e-9);
        assert!(out.triangles.len() > 2 * input.triangles.len());
        for t in 0..out.triangles.len() {
            assert!(out.triangle_normal_scaled(t).z > 0.0);
        }
    }

    #[test]
    fn degenerate_arguments() {
        let s = sphere(1.0, 1);
        assert_eq!(isotropic_remesh(&s, 0.0, 3), s);
        assert_eq!(isotropic_remesh(&s, f64::NAN, 3), s);
        assert_eq!(
            isotropic_remesh(&TriMesh::default(), 1.0, 3),
            TriMesh::default()
        );
        let mut empty = TriMesh::default();
        taubin_smooth(&mut empty, 3, 0.5, -0.53);
        // Tiny sphere, huge target: collapses stop at a valid closed mesh.
        let out = isotropic_remesh(&sphere(1.0, 3), 10.0, 3);
        assert_closed_manifold(&out);
        assert!(out.vertices.len() >= 4);
    }
}
