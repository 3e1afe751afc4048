//! sumo (being written).
