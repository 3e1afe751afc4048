//! congestion (being written).
