//! window (being written).
