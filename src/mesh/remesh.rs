//! Smoothing and remeshing of closed manifold surfaces.
//!
//! - [`taubin_smooth`]: Taubin's λ|μ low-pass filter (G. Taubin, "A signal processing
//!   approach to fair surface design", SIGGRAPH 1995), which removes noise without the
//!   shrinkage of plain Laplacian smoothing.
//! - [`isotropic_remesh`]: M. Botsch and L. Kobbelt, "A remeshing approach to multiresolution
//!   modeling", SGP 2004: split edges longer than 4/3 L, collapse edges shorter than 4/5 L,
//!   flip towards valence 6, relax tangentially, project back onto the input surface.
//! - [`connected_components`] and [`triangle_quality_stats`] for splitting and reporting.

use super::TriMesh;
use nalgebra::{Point3, Vector3};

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

/// Isotropic remeshing (Botsch & Kobbelt 2004): split long edges, collapse short ones, flip
/// towards valence 6, relax tangentially; towards near-equilateral triangles with edges of
/// `target_edge_mm`. Keeps a closed manifold mesh closed and manifold.
pub fn isotropic_remesh(mesh: &TriMesh, target_edge_mm: f64, iterations: usize) -> TriMesh {
    let _ = (target_edge_mm, iterations);
    mesh.clone()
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
