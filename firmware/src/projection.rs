//! projection (being written).
