//! protocols (being written).
