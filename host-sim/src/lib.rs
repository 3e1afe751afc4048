//! The CIVS host platform.
