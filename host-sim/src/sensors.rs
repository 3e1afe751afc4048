//! sensors (being written).
