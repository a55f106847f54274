//! NIfTI-1 label maps (as ITK-SNAP writes them).
// STUB: to be implemented (helper task).

use super::LabelVolume;
use crate::Result;
use std::path::Path;

/// Parse a NIfTI-1 single file (`.nii`, or gzip-compressed `.nii.gz`, detected by its magic
/// bytes) held in memory.
pub fn parse_nifti(bytes: &[u8]) -> Result<LabelVolume> {
    let _ = bytes;
    crate::bail!("NIfTI reader not implemented")
}

/// Read a `.nii` or `.nii.gz` file. Errors name the file.
pub fn read_nifti(path: &Path) -> Result<LabelVolume> {
    let bytes = std::fs::read(path).map_err(|e| crate::Error::io(path, e))?;
    parse_nifti(&bytes).map_err(|e| e.in_file(path))
}

/// Write a label map as NIfTI-1 (`.nii`, or `.nii.gz` when the name ends so), datatype
/// int32, with the sform set from the index-to-world map (converted to RAS).
pub fn write_nifti(volume: &LabelVolume, path: &Path) -> Result<()> {
    let _ = (volume, path);
    crate::bail!("NIfTI writer not implemented")
}
