//! Anatomy from the meshes: which knee it is ([`side`]), the landmarks and bone frames
//! ([`landmarks`], [`frames`]), the Grood & Suntay joint coordinates ([`jcs`]) and the
//! ligament attachments ([`atlas`]).

pub mod atlas;
pub mod frames;
pub mod jcs;
pub mod landmarks;
pub mod plates;
pub mod side;
