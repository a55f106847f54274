//! NRRD label maps (teem's format, as 3D Slicer writes them).
// STUB: to be implemented (helper task).

use super::LabelVolume;
use crate::Result;
use std::path::Path;

/// Parse an NRRD file held in memory. `data_dir` is where a detached header's data file is
/// looked up (the header's own directory); `None` refuses detached data.
pub fn parse_nrrd(bytes: &[u8], data_dir: Option<&Path>) -> Result<LabelVolume> {
    let _ = (bytes, data_dir);
    crate::bail!("NRRD reader not implemented")
}

/// Read an `.nrrd` or `.nhdr` file. Errors name the file.
pub fn read_nrrd(path: &Path) -> Result<LabelVolume> {
    let bytes = std::fs::read(path).map_err(|e| crate::Error::io(path, e))?;
    parse_nrrd(&bytes, path.parent()).map_err(|e| e.in_file(path))
}

/// Write a label map as NRRD0004 (`type: int`, gzip-encoded, LPS space).
pub fn write_nrrd(volume: &LabelVolume, path: &Path) -> Result<()> {
    let _ = (volume, path);
    crate::bail!("NRRD writer not implemented")
}
