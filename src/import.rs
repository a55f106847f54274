//! Segmentation to model directory.
