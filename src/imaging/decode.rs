//! What the NRRD and NIfTI-1 readers and writers share: sample types and byte order, turning
//! a typed sample buffer into `i32` labels, size guards, gzip, and atomic file writes.
//!
//! Every function here returns [`Error::Invalid`] for bad data (the callers attach the file)
//! and never panics on hostile input.

use super::{IndexToWorld, LabelVolume};
use crate::{Error, Result};
use flate2::Compression;
use flate2::read::MultiGzDecoder;
use flate2::write::GzEncoder;
use nalgebra::{Matrix3, Vector3};
use std::io::{self, Read, Write};

/// Most voxels a reader accepts: 2^31 (a 1290³ grid). Far above any knee MRI (the embedded
/// one has 23.6 M), and it bounds what a hostile header can make us allocate.
pub const MAX_VOXELS: usize = 1 << 31;

pub use crate::binary::{ByteOrder, SampleType};

/// A linear map applied to stored values before rounding them to labels (nifti1.h
/// `scl_slope`, `scl_inter`: `value = scl_slope * stored + scl_inter`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rescale {
    pub slope: f64,
    pub inter: f64,
}

/// Signs that take a RAS world (x to the right, y anterior) to LPS: negate x and y.
/// NIfTI's world is always RAS (nifti1.h "DATA COORDINATES"), NRRD's when `space` says so.
pub const RAS_TO_LPS: [f64; 3] = [-1.0, -1.0, 1.0];

/// The same index-to-world map in a world whose axes are those of `map`'s world times
/// `signs` (each +1 or -1): origin and every direction get their rows scaled. Its own inverse.
pub fn flip_world_axes(map: &IndexToWorld, signs: [f64; 3]) -> IndexToWorld {
    let flip = Matrix3::from_diagonal(&Vector3::from(signs));
    IndexToWorld {
        origin: flip * map.origin,
        directions: flip * map.directions,
    }
}

/// Number of voxels of a `dims` grid, checking each size is at least 1 and the total is at
/// most [`MAX_VOXELS`].
pub fn voxel_count(dims: [usize; 3]) -> Result<usize> {
    let [a, b, c] = dims;
    if dims.contains(&0) {
        crate::bail!("sizes {a} x {b} x {c}: every size must be at least 1");
    }
    match a.checked_mul(b).and_then(|ab| ab.checked_mul(c)) {
        Some(n) if n <= MAX_VOXELS => Ok(n),
        _ => crate::bail!(
            "sizes {a} x {b} x {c} are too large: more than the {MAX_VOXELS} voxels this reader accepts"
        ),
    }
}

/// Bytes that `count` samples of `ty` take.
pub fn data_len(count: usize, ty: SampleType) -> Result<usize> {
    count
        .checked_mul(ty.size())
        .ok_or_else(|| Error::invalid(format!("{count} samples of {} overflow memory", ty.name())))
}

/// One label from a sample value: rounded to the nearest integer (ties away from zero), which
/// must be finite and within `i32`. `voxel` is the linear index, for the message.
pub fn label_from_value(value: f64, voxel: usize) -> Result<i32> {
    if !value.is_finite() {
        crate::bail!("voxel {voxel} has the non-finite value {value}: not a label");
    }
    let rounded = value.round();
    if rounded < f64::from(i32::MIN) || rounded > f64::from(i32::MAX) {
        crate::bail!("voxel {voxel} has the value {value}, outside the 32-bit label range");
    }
    // In range and integral, so the cast is exact.
    Ok(rounded as i32)
}

/// Decode `count` samples of `ty` stored in `order` at the start of `data` into labels,
/// applying `rescale` if given. Extra bytes after the samples are ignored; too few is an error
/// saying how many were expected and found. Allocates only after that check.
pub fn decode_labels(
    data: &[u8],
    ty: SampleType,
    order: ByteOrder,
    count: usize,
    rescale: Option<Rescale>,
) -> Result<Vec<i32>> {
    let needed = data_len(count, ty)?;
    let Some(data) = data.get(..needed) else {
        crate::bail!(
            "data is {} bytes, expected {needed} ({count} voxels of {})",
            data.len(),
            ty.name()
        );
    };
    let mut labels = Vec::with_capacity(count);
    for (voxel, sample) in data.chunks_exact(ty.size()).enumerate() {
        let stored = ty.value(sample, order);
        let value = match rescale {
            Some(r) => r.slope * stored + r.inter,
            None => stored,
        };
        labels.push(label_from_value(value, voxel)?);
    }
    Ok(labels)
}

/// Whether `bytes` start with the gzip magic 1f 8b (RFC 1952 §2.3.1, ID1 ID2).
pub fn is_gzip(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0x1f, 0x8b])
}

/// Decompress gzip data, stopping after `limit` bytes of output (what the caller's header
/// needs: a bomb cannot make us allocate more, and trailing bytes are never looked at). The
/// result may be shorter than `limit` if the stream ends cleanly; a corrupt or truncated
/// stream is an error.
pub fn gunzip(bytes: &[u8], limit: usize) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    let limit = u64::try_from(limit).unwrap_or(u64::MAX);
    MultiGzDecoder::new(bytes)
        .take(limit)
        .read_to_end(&mut out)
        .map_err(|e| Error::invalid(format!("gzip data is truncated or corrupt ({e})")))?;
    Ok(out)
}

/// Check a volume before writing it: sizes match the labels, and the map is usable.
pub fn check_volume(volume: &LabelVolume) -> Result<()> {
    let count = voxel_count(volume.dims)?;
    if count != volume.labels.len() {
        let [a, b, c] = volume.dims;
        crate::bail!(
            "label volume has {} labels but sizes {a} x {b} x {c} need {count}",
            volume.labels.len()
        );
    }
    volume.index_to_world.validate()
}

/// Write `labels` as little-endian `i32`, in chunks so no second copy of the volume is made.
pub fn write_i32_le(out: &mut dyn Write, labels: &[i32]) -> io::Result<()> {
    // 16 Ki labels (64 KiB) per write: any size of that order does.
    const CHUNK: usize = 16 * 1024;
    let mut buf = Vec::with_capacity(4 * CHUNK);
    for chunk in labels.chunks(CHUNK) {
        buf.clear();
        for label in chunk {
            buf.extend_from_slice(&label.to_le_bytes());
        }
        out.write_all(&buf)?;
    }
    Ok(())
}

/// Write what `body` writes through a gzip compressor into `out`.
pub fn write_gzipped(
    out: &mut dyn Write,
    body: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> io::Result<()> {
    let mut gz = GzEncoder::new(out, Compression::default());
    body(&mut gz)?;
    gz.finish()?;
    Ok(())
}

/// Test support shared by the readers' unit tests: encode values as a given sample type.
#[cfg(test)]
pub(crate) fn encode_samples(values: &[f64], ty: SampleType, order: ByteOrder) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.len() * ty.size());
    for &v in values {
        match ty {
            SampleType::U8 => out.extend(order.swap((v as u8).to_le_bytes())),
            SampleType::I8 => out.extend(order.swap((v as i8).to_le_bytes())),
            SampleType::I16 => out.extend(order.swap((v as i16).to_le_bytes())),
            SampleType::U16 => out.extend(order.swap((v as u16).to_le_bytes())),
            SampleType::I32 => out.extend(order.swap((v as i32).to_le_bytes())),
            SampleType::U32 => out.extend(order.swap((v as u32).to_le_bytes())),
            SampleType::F32 => out.extend(order.swap((v as f32).to_le_bytes())),
            SampleType::F64 => out.extend(order.swap(v.to_le_bytes())),
        }
    }
    out
}

/// Test support: the message of an expected error, checked to be one line.
#[cfg(test)]
pub(crate) fn rejection<T: std::fmt::Debug>(result: Result<T>) -> String {
    let message = result.expect_err("should be rejected").to_string();
    assert!(
        !message.contains('\n'),
        "message is more than one line: {message}"
    );
    message
}

/// Test support: every sample type.
#[cfg(test)]
pub(crate) const ALL_SAMPLE_TYPES: [SampleType; 8] = [
    SampleType::U8,
    SampleType::I8,
    SampleType::I16,
    SampleType::U16,
    SampleType::I32,
    SampleType::U32,
    SampleType::F32,
    SampleType::F64,
];

/// Test support: gzip a buffer.
#[cfg(test)]
pub(crate) fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    write_gzipped(&mut out, |w| w.write_all(bytes)).expect("gzip into memory");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_and_order_round_trips() {
        let values = [0.0, 1.0, 7.0, 100.0, 127.0];
        for ty in ALL_SAMPLE_TYPES {
            for order in [ByteOrder::Little, ByteOrder::Big] {
                let bytes = encode_samples(&values, ty, order);
                let labels = decode_labels(&bytes, ty, order, values.len(), None).unwrap();
                assert_eq!(labels, [0, 1, 7, 100, 127], "{ty:?} {order:?}");
            }
        }
    }

    #[test]
    fn big_endian_bytes_are_read_most_significant_first() {
        let labels = decode_labels(&[0x01, 0x02], SampleType::I16, ByteOrder::Big, 1, None);
        assert_eq!(labels.unwrap(), [0x0102]);
        let labels = decode_labels(&[0x01, 0x02], SampleType::I16, ByteOrder::Little, 1, None);
        assert_eq!(labels.unwrap(), [0x0201]);
    }

    #[test]
    fn floats_round_to_nearest_and_rescale_applies_first() {
        let bytes = encode_samples(&[0.4, 0.6, -1.5, 2.5], SampleType::F32, ByteOrder::Little);
        let labels = decode_labels(&bytes, SampleType::F32, ByteOrder::Little, 4, None);
        assert_eq!(labels.unwrap(), [0, 1, -2, 3]);
        let rescale = Some(Rescale {
            slope: 2.0,
            inter: 1.0,
        });
        let bytes = encode_samples(&[0.0, 3.0], SampleType::U8, ByteOrder::Little);
        let labels = decode_labels(&bytes, SampleType::U8, ByteOrder::Little, 2, rescale);
        assert_eq!(labels.unwrap(), [1, 7]);
    }

    #[test]
    fn bad_values_and_short_data_are_errors() {
        let nan = encode_samples(&[f64::NAN], SampleType::F64, ByteOrder::Little);
        let err = decode_labels(&nan, SampleType::F64, ByteOrder::Little, 1, None).unwrap_err();
        assert!(err.to_string().contains("non-finite"), "{err}");
        let big = encode_samples(&[4e9], SampleType::U32, ByteOrder::Little);
        let err = decode_labels(&big, SampleType::U32, ByteOrder::Little, 1, None).unwrap_err();
        assert!(err.to_string().contains("32-bit label range"), "{err}");
        let err = decode_labels(&[0; 7], SampleType::I16, ByteOrder::Little, 4, None).unwrap_err();
        assert_eq!(
            err.to_string(),
            "data is 7 bytes, expected 8 (4 voxels of int16)"
        );
    }

    #[test]
    fn voxel_count_guards_zero_and_overflow() {
        assert_eq!(voxel_count([3, 4, 5]).unwrap(), 60);
        assert!(voxel_count([3, 0, 5]).is_err());
        assert!(voxel_count([usize::MAX, 2, 1]).is_err());
        assert!(voxel_count([1 << 11, 1 << 10, 1 << 11]).is_err());
        assert!(voxel_count([1 << 11, 1 << 10, 1 << 10]).is_ok());
    }

    #[test]
    fn gunzip_limits_output_and_reports_truncation() {
        let data: Vec<u8> = (0..10_000u32).map(|i| (i % 251) as u8).collect();
        let gz = gzip(&data);
        assert_eq!(gunzip(&gz, usize::MAX).unwrap(), data);
        assert_eq!(gunzip(&gz, 100).unwrap(), &data[..100]);
        let err = gunzip(&gz[..gz.len() / 2], usize::MAX).unwrap_err();
        assert!(
            err.to_string()
                .starts_with("gzip data is truncated or corrupt"),
            "{err}"
        );
        assert!(is_gzip(&gz) && !is_gzip(&data));
    }
}
