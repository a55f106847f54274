//! Surface extraction from a label mask.
