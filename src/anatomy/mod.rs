//! Anatomy from the meshes: which knee it is (this module), and — in later work — the
//! landmarks, the Grood & Suntay bone frames and the ligament attachments.

pub mod frames;
pub mod jcs;
pub mod side;
