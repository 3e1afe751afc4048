//! traffic (being written).
