//! Numbers in binary files: the sample types and byte orders that the label-map readers
//! and the PLY reader share.

/// How one number is stored in a binary file: the sample types of NRRD (teem format §5
/// "type") and NIfTI-1 (nifti1.h `DT_*` codes), and the scalar types of PLY (Turk 1994).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleType {
    U8,
    I8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl SampleType {
    /// Bytes per sample.
    pub fn size(self) -> usize {
        match self {
            SampleType::U8 | SampleType::I8 => 1,
            SampleType::I16 | SampleType::U16 => 2,
            SampleType::I32 | SampleType::U32 | SampleType::F32 => 4,
            SampleType::F64 => 8,
        }
    }

    /// The range of an integer type (every one of which f64 holds exactly); `None` for floats.
    pub fn int_range(self) -> Option<(i64, i64)> {
        Some(match self {
            SampleType::I8 => (i8::MIN.into(), i8::MAX.into()),
            SampleType::U8 => (0, u8::MAX.into()),
            SampleType::I16 => (i16::MIN.into(), i16::MAX.into()),
            SampleType::U16 => (0, u16::MAX.into()),
            SampleType::I32 => (i32::MIN.into(), i32::MAX.into()),
            SampleType::U32 => (0, u32::MAX.into()),
            SampleType::F32 | SampleType::F64 => return None,
        })
    }

    /// Name for messages.
    pub fn name(self) -> &'static str {
        match self {
            SampleType::U8 => "uint8",
            SampleType::I8 => "int8",
            SampleType::I16 => "int16",
            SampleType::U16 => "uint16",
            SampleType::I32 => "int32",
            SampleType::U32 => "uint32",
            SampleType::F32 => "float32",
            SampleType::F64 => "float64",
        }
    }

    /// The value of one sample; `sample` is exactly [`SampleType::size`] bytes. Every type
    /// here converts to `f64` exactly, so integer labels survive unchanged.
    pub fn value(self, sample: &[u8], order: ByteOrder) -> f64 {
        match self {
            SampleType::U8 => f64::from(u8::from_le_bytes(order.bytes(sample))),
            SampleType::I8 => f64::from(i8::from_le_bytes(order.bytes(sample))),
            SampleType::I16 => f64::from(i16::from_le_bytes(order.bytes(sample))),
            SampleType::U16 => f64::from(u16::from_le_bytes(order.bytes(sample))),
            SampleType::I32 => f64::from(i32::from_le_bytes(order.bytes(sample))),
            SampleType::U32 => f64::from(u32::from_le_bytes(order.bytes(sample))),
            SampleType::F32 => f64::from(f32::from_le_bytes(order.bytes(sample))),
            SampleType::F64 => f64::from_le_bytes(order.bytes(sample)),
        }
    }
}

/// Byte order of multi-byte values on disk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    Little,
    Big,
}

impl ByteOrder {
    /// Reorder `N` bytes between this order and little-endian (the same swap both ways).
    pub fn swap<const N: usize>(self, mut bytes: [u8; N]) -> [u8; N] {
        if self == ByteOrder::Big {
            bytes.reverse();
        }
        bytes
    }

    /// `bytes` (exactly `N` long; callers slice it so) in little-endian order.
    pub fn bytes<const N: usize>(self, bytes: &[u8]) -> [u8; N] {
        let mut array = [0; N];
        array.copy_from_slice(bytes);
        self.swap(array)
    }
}
