//! The CIVS host platform.
pub mod world;
