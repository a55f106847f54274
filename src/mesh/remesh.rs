//! Smoothing and remeshing of closed manifold surfaces.
// STUB: to be implemented (helper task).

use super::TriMesh;

/// Taubin λ|μ smoothing (Taubin 1995): alternating shrink (λ > 0) and inflate (μ < −λ) steps
/// of the umbrella operator, which smooths without the shrinkage of plain Laplacian smoothing.
pub fn taubin_smooth(mesh: &mut TriMesh, iterations: usize, lambda: f64, mu: f64) {
    let _ = (mesh, iterations, lambda, mu);
}

/// Isotropic remeshing (Botsch & Kobbelt 2004): split long edges, collapse short ones, flip
/// towards valence 6, relax tangentially; towards near-equilateral triangles with edges of
/// `target_edge_mm`. Keeps a closed manifold mesh closed and manifold.
pub fn isotropic_remesh(mesh: &TriMesh, target_edge_mm: f64, iterations: usize) -> TriMesh {
    let _ = (target_edge_mm, iterations);
    mesh.clone()
}

/// Edge-connected components, largest (by triangle count) first.
pub fn connected_components(mesh: &TriMesh) -> Vec<TriMesh> {
    vec![mesh.clone()]
}

/// Triangle shape statistics. Quality = 4√3·area / Σ edge² (1 for equilateral).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct QualityStats {
    pub min_quality: f64,
    pub mean_quality: f64,
    pub mean_edge_mm: f64,
}

pub fn triangle_quality_stats(mesh: &TriMesh) -> QualityStats {
    let _ = mesh;
    QualityStats::default()
}
