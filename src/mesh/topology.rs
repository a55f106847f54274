//! Topology checks: closed, manifold, consistently and outwardly oriented.
//!
//! [`check`] runs in O(n log n) for n triangles: one sort of the 3n directed edges keyed by
//! their (min, max) vertex pair, then union-find over triangles (components), corners
//! (the fans around each vertex) and boundary vertices (holes).

use super::TriMesh;
use nalgebra::Vector3;

/// Triangles with less area than this (mm²) are degenerate.
pub const DEGENERATE_AREA_MM2: f64 = 1e-12;

/// What [`check`] found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TopologyReport {
    pub triangles: usize,
    pub vertices: usize,
    /// Edges used by one triangle only (a hole's rim).
    pub boundary_edges: usize,
    /// Closed loops of boundary edges (connected components of the boundary-edge graph, so
    /// two holes touching at a vertex count as one).
    pub holes: usize,
    /// Edges shared by more than two triangles.
    pub non_manifold_edges: usize,
    /// Vertices whose triangle fan is not a single disc: their incident triangles fall into
    /// more than one group connected through edges at the vertex (e.g. two cones touching
    /// at their tips).
    pub non_manifold_vertices: usize,
    /// Manifold edges whose two triangles traverse it in the same direction.
    pub inconsistently_oriented_edges: usize,
    /// Triangles with zero area (below [`DEGENERATE_AREA_MM2`]), repeated vertex indices or
    /// out-of-range vertex indices. Those with repeated or out-of-range indices take no part
    /// in the edge, vertex and component counts.
    pub degenerate_triangles: usize,
    /// Edge-connected components.
    pub components: usize,
    /// Enclosed volume (mm³), positive when outward-oriented. Computed about the centre of
    /// the bounding box, which for a closed surface gives the same value as
    /// [`TriMesh::signed_volume_mm3`] with less rounding far from the origin.
    pub signed_volume_mm3: f64,
}

impl TopologyReport {
    /// Closed, manifold, consistently oriented with outward normals, no degenerate triangles.
    pub fn is_closed_manifold_outward(&self) -> bool {
        self.triangles > 0
            && self.boundary_edges == 0
            && self.non_manifold_edges == 0
            && self.non_manifold_vertices == 0
            && self.inconsistently_oriented_edges == 0
            && self.degenerate_triangles == 0
            && self.signed_volume_mm3 > 0.0
    }

    /// One line for people: "closed, manifold, outward", or what is wrong, e.g. "3 holes,
    /// 12 boundary edges, 1 non-manifold edge". More than one component is mentioned too.
    pub fn summary(&self) -> String {
        if self.triangles == 0 {
            return "empty mesh (no triangles)".into();
        }
        let count = |n: usize, what: &str| format!("{n} {what}{}", if n == 1 { "" } else { "s" });
        let mut parts = Vec::new();
        if self.boundary_edges == 0 {
            parts.push("closed".to_string());
        } else {
            parts.push(count(self.holes, "hole"));
            parts.push(count(self.boundary_edges, "boundary edge"));
        }
        if self.non_manifold_edges == 0 && self.non_manifold_vertices == 0 {
            parts.push("manifold".into());
        }
        if self.non_manifold_edges > 0 {
            parts.push(count(self.non_manifold_edges, "non-manifold edge"));
        }
        if self.non_manifold_vertices > 0 {
            parts.push(count(self.non_manifold_vertices, "non-manifold vertex"));
        }
        if self.inconsistently_oriented_edges > 0 {
            let n = self.inconsistently_oriented_edges;
            parts.push(count(n, "inconsistently oriented edge"));
        } else if self.boundary_edges == 0 {
            parts.push(
                if self.signed_volume_mm3 > 0.0 {
                    "outward"
                } else if self.signed_volume_mm3 < 0.0 {
                    "inward (negative volume)"
                } else {
                    "zero volume"
                }
                .into(),
            );
        }
        if self.degenerate_triangles > 0 {
            parts.push(count(self.degenerate_triangles, "degenerate triangle"));
        }
        if self.components > 1 {
            parts.push(count(self.components, "component"));
        }
        parts.join(", ").replace("vertexs", "vertices")
    }
}

/// Inspect a mesh's topology. Never panics, whatever the indices.
pub fn check(mesh: &TriMesh) -> TopologyReport {
    let n_vertices = mesh.vertices.len();
    let n_triangles = mesh.triangles.len();
    let centre = mesh
        .bounds()
        .map_or_else(Vector3::zeros, |(lo, hi)| (lo.coords + hi.coords) / 2.0);

    // Directed edges (key = min << 32 | max, corner = 3t + k of the edge's start tri[k]) of
    // the triangles with three distinct, in-range indices.
    let mut edges: Vec<(u64, u32)> = Vec::with_capacity(3 * n_triangles);
    let mut degenerate = 0;
    let mut volume6 = 0.0;
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if !has_edges(tri, n_vertices) {
            degenerate += 1;
            continue;
        }
        let [pa, pb, pc] = tri.map(|v| mesh.vertices[v as usize].coords - centre);
        let normal = (pb - pa).cross(&(pc - pa));
        if 0.5 * normal.norm() < DEGENERATE_AREA_MM2 {
            degenerate += 1; // still a triangle for the edge analysis
        }
        volume6 += pa.dot(&pb.cross(&pc));
        for k in 0..3 {
            let (u, w) = (tri[k] as u64, tri[(k + 1) % 3] as u64);
            edges.push(((u.min(w) << 32) | u.max(w), (3 * t + k) as u32));
        }
    }
    edges.sort_unstable();

    let mut triangle_sets = DisjointSets::new(n_triangles);
    let mut corner_sets = DisjointSets::new(3 * n_triangles);
    let mut boundary_sets = DisjointSets::new(0); // grown on the first boundary edge
    let mut on_boundary = Vec::new();
    let mut report = TopologyReport {
        triangles: n_triangles,
        vertices: n_vertices,
        degenerate_triangles: degenerate,
        signed_volume_mm3: volume6 / 6.0,
        ..TopologyReport::default()
    };
    // The corners of a directed edge's (min, max) vertices, and whether it runs min → max.
    let ends = |corner: u32| {
        let (t, k) = (corner as usize / 3, corner as usize % 3);
        let next = (3 * t + (k + 1) % 3) as u32;
        let tri = mesh.triangles[t];
        if tri[k] < tri[(k + 1) % 3] {
            (corner, next, true)
        } else {
            (next, corner, false)
        }
    };
    for group in edges.chunk_by(|x, y| x.0 == y.0) {
        match group.len() {
            1 => {
                report.boundary_edges += 1;
                let (lo, hi) = ((group[0].0 >> 32) as usize, group[0].0 as u32 as usize);
                if on_boundary.is_empty() {
                    boundary_sets = DisjointSets::new(n_vertices);
                    on_boundary = vec![false; n_vertices];
                }
                on_boundary[lo] = true;
                on_boundary[hi] = true;
                boundary_sets.union(lo, hi);
            }
            2 => {
                if ends(group[0].1).2 == ends(group[1].1).2 {
                    report.inconsistently_oriented_edges += 1;
                }
            }
            _ => report.non_manifold_edges += 1,
        }
        let (lo0, hi0, _) = ends(group[0].1);
        for &(_, corner) in &group[1..] {
            let (lo, hi, _) = ends(corner);
            triangle_sets.union(group[0].1 as usize / 3, corner as usize / 3);
            corner_sets.union(lo0 as usize, lo as usize);
            corner_sets.union(hi0 as usize, hi as usize);
        }
    }

    // A triangle (corner) that is its own root stands for one component (one fan around
    // the corner's vertex).
    let mut fans = vec![0u32; n_vertices];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if !has_edges(tri, n_vertices) {
            continue;
        }
        if triangle_sets.find(t) == t {
            report.components += 1;
        }
        for (k, &v) in tri.iter().enumerate() {
            if corner_sets.find(3 * t + k) == 3 * t + k {
                fans[v as usize] += 1;
            }
        }
    }
    report.non_manifold_vertices = fans.iter().filter(|&&f| f > 1).count();
    report.holes = (0..on_boundary.len())
        .filter(|&v| on_boundary[v] && boundary_sets.find(v) == v)
        .count();
    report
}

/// Whether a triangle takes part in the edge analysis: three distinct, in-range indices.
fn has_edges(&[a, b, c]: &[u32; 3], n_vertices: usize) -> bool {
    let n = n_vertices as u64; // no overflow on 32-bit targets
    (a as u64) < n && (b as u64) < n && (c as u64) < n && a != b && b != c && c != a
}

/// Union-find with path halving.
struct DisjointSets {
    parent: Vec<u32>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        DisjointSets {
            parent: (0..n as u32).collect(),
        }
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] as usize != x {
            let grandparent = self.parent[self.parent[x] as usize];
            self.parent[x] = grandparent;
            x = grandparent as usize;
        }
        x
    }

    fn union(&mut self, a: usize, b: usize) {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra != rb {
            // Keep the smaller index as root, so roots are reproducible.
            let (root, child) = (ra.min(rb), ra.max(rb));
            self.parent[child] = root as u32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    use crate::mesh::test_tetrahedron as tetrahedron;

    /// Append `b` to `a` as a separate set of vertices, shifted by `offset`.
    fn join(a: &TriMesh, b: &TriMesh, offset: [f64; 3]) -> TriMesh {
        let mut out = a.clone();
        let n = a.vertices.len() as u32;
        out.vertices
            .extend(b.vertices.iter().map(|p| p + Vector3::from(offset)));
        out.triangles
            .extend(b.triangles.iter().map(|t| t.map(|v| v + n)));
        out
    }

    #[test]
    fn tetrahedron_is_closed_manifold_outward() {
        let r = check(&tetrahedron());
        assert!(r.is_closed_manifold_outward(), "{r:?}");
        assert_eq!(
            (r.triangles, r.vertices, r.components, r.holes),
            (4, 4, 1, 0)
        );
        assert_eq!(r.signed_volume_mm3, 1.0 / 6.0);
        assert_eq!(r.summary(), "closed, manifold, outward");
    }

    #[test]
    fn volume_is_exact_far_from_the_origin() {
        let mut mesh = tetrahedron();
        mesh.transform(|p| p + Vector3::new(1e6, -2e6, 3e6));
        assert_eq!(check(&mesh).signed_volume_mm3, 1.0 / 6.0);
    }

    #[test]
    fn removed_triangle_is_one_hole() {
        let mut mesh = tetrahedron();
        mesh.triangles.pop();
        let r = check(&mesh);
        assert_eq!(
            (r.boundary_edges, r.holes, r.non_manifold_vertices),
            (3, 1, 0)
        );
        assert!(!r.is_closed_manifold_outward());
        assert_eq!(r.summary(), "1 hole, 3 boundary edges, manifold");
    }

    #[test]
    fn flipped_triangle_is_inconsistent() {
        let mut mesh = tetrahedron();
        mesh.triangles[1].swap(1, 2);
        let r = check(&mesh);
        assert_eq!((r.inconsistently_oriented_edges, r.boundary_edges), (3, 0));
        assert_eq!(
            r.summary(),
            "closed, manifold, 3 inconsistently oriented edges"
        );
    }

    #[test]
    fn flipped_mesh_is_inward() {
        let mut mesh = tetrahedron();
        mesh.flip();
        let r = check(&mesh);
        assert_eq!(r.signed_volume_mm3, -1.0 / 6.0);
        assert_eq!(r.inconsistently_oriented_edges, 0);
        assert!(!r.is_closed_manifold_outward());
        assert_eq!(r.summary(), "closed, manifold, inward (negative volume)");
    }

    #[test]
    fn tetrahedra_touching_at_a_vertex() {
        let a = tetrahedron();
        // The second tetrahedron mirrored through the origin, sharing vertex 0.
        let mut b = tetrahedron();
        b.transform(|p| Point3::from(-p.coords));
        b.flip();
        let mut mesh = join(&a, &b, [0.0; 3]);
        for t in &mut mesh.triangles[4..] {
            for v in t.iter_mut() {
                if *v == 4 {
                    *v = 0;
                }
            }
        }
        let r = check(&mesh);
        assert_eq!(
            (r.non_manifold_vertices, r.non_manifold_edges, r.components),
            (1, 0, 2)
        );
        assert!(r.signed_volume_mm3 > 0.0);
        assert!(!r.is_closed_manifold_outward());
        assert_eq!(
            r.summary(),
            "closed, 1 non-manifold vertex, outward, 2 components"
        );
    }

    #[test]
    fn three_triangles_on_one_edge() {
        let mesh = TriMesh::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(0.0, 1.0, 0.0),
                Point3::new(0.0, -1.0, 0.0),
                Point3::new(0.0, 0.0, 1.0),
            ],
            vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]],
        );
        let r = check(&mesh);
        assert_eq!(
            (r.non_manifold_edges, r.boundary_edges, r.components),
            (1, 6, 1)
        );
        assert_eq!(r.non_manifold_vertices, 0);
        assert_eq!(r.holes, 1); // the rims meet at the shared edge's ends
    }

    #[test]
    fn bowtie_of_two_open_fans() {
        let mesh = TriMesh::new(
            vec![
                Point3::new(0.0, 0.0, 0.0),
                Point3::new(1.0, 0.0, 0.0),
                Point3::new(1.0, 1.0, 0.0),
                Point3::new(-1.0, 0.0, 0.0),
                Point3::new(-1.0, -1.0, 0.0),
            ],
            vec![[0, 1, 2], [0, 3, 4]],
        );
        let r = check(&mesh);
        assert_eq!(
            (r.non_manifold_vertices, r.components, r.boundary_edges),
            (1, 2, 6)
        );
    }

    #[test]
    fn degenerate_and_invalid_triangles_are_counted_not_fatal() {
        let mut mesh = tetrahedron();
        mesh.vertices.push(Point3::new(0.5, 0.0, 0.0)); // on the edge 0–1
        mesh.triangles.push([0, 0, 1]); // repeated index
        mesh.triangles.push([0, 1, 99]); // out of range
        let r = check(&mesh);
        assert_eq!(r.degenerate_triangles, 2);
        assert_eq!(r.boundary_edges, 0);
        mesh.triangles.push([0, 4, 1]); // zero area: counted, and its edges are real
        let r = check(&mesh);
        assert_eq!(r.degenerate_triangles, 3);
        assert_eq!((r.boundary_edges, r.non_manifold_edges), (2, 1));
        assert!(
            r.summary().ends_with("3 degenerate triangles"),
            "{}",
            r.summary()
        );
    }

    #[test]
    fn empty_mesh() {
        let r = check(&TriMesh::default());
        assert_eq!(r, TopologyReport::default());
        assert!(!r.is_closed_manifold_outward());
        assert_eq!(r.summary(), "empty mesh (no triangles)");
    }

    #[test]
    fn disjoint_tetrahedra_are_two_components() {
        let r = check(&join(&tetrahedron(), &tetrahedron(), [5.0, 0.0, 0.0]));
        assert_eq!(r.components, 2);
        assert!(r.is_closed_manifold_outward());
        assert_eq!(r.signed_volume_mm3, 2.0 / 6.0);
        assert_eq!(r.summary(), "closed, manifold, outward, 2 components");
    }
}
