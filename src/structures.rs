//! Structures of the knee and which label values they carry.
