//! Topology checks: closed, manifold, consistently and outwardly oriented.
// STUB: to be implemented (helper task).

use super::TriMesh;

/// What [`check`] found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TopologyReport {
    pub triangles: usize,
    pub vertices: usize,
    /// Edges used by one triangle only (a hole's rim).
    pub boundary_edges: usize,
    /// Closed loops of boundary edges.
    pub holes: usize,
    /// Edges shared by more than two triangles.
    pub non_manifold_edges: usize,
    /// Vertices whose triangle fan is not a single disc.
    pub non_manifold_vertices: usize,
    /// Manifold edges whose two triangles traverse it in the same direction.
    pub inconsistently_oriented_edges: usize,
    /// Triangles with zero area or repeated vertex indices.
    pub degenerate_triangles: usize,
    /// Edge-connected components.
    pub components: usize,
    /// Enclosed volume (mm³), positive when outward-oriented.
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
}

/// Inspect a mesh's topology.
pub fn check(mesh: &TriMesh) -> TopologyReport {
    let _ = mesh;
    TopologyReport::default()
}

impl TopologyReport {
    /// One line: "closed, manifold, outward" or what is wrong.
    pub fn summary(&self) -> String {
        String::from("unchecked")
    }
}
