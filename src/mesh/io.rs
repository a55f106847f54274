//! Mesh files: STL (ASCII and binary), OBJ and PLY (ASCII and binary little-endian).
// STUB: to be implemented (helper task).

use super::TriMesh;
use crate::Result;
use std::path::Path;

/// Read a mesh, choosing the format from the extension (`.stl`, `.obj`, `.ply`).
pub fn read_mesh(path: &Path) -> Result<TriMesh> {
    let _ = path;
    crate::bail!("mesh reader not implemented")
}

/// Write a mesh, choosing the format from the extension (`.stl` is written binary).
pub fn write_mesh(mesh: &TriMesh, path: &Path) -> Result<()> {
    let _ = (mesh, path);
    crate::bail!("mesh writer not implemented")
}
