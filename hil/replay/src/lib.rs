//! # civs-replay — one replay for the Cortex-M4F image and its host twin
//!
//! The image under QEMU and `cargo xtask qemu` on the host run this same code on the same
//! scripted input, and print the same [`record::Record`] per decision; the xtask parses both and
//! requires the decisions and the int8 Q accumulators to be bit-identical. Only the instruction
//! counts differ: the image measures them through a [`Meter`], the host passes [`NoMeter`].
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod record;
pub mod replay;
pub mod tracker;

/// A source of "instructions executed so far" for per-stage costs.
pub trait Meter {
    /// A reading; only differences between readings mean anything.
    fn now(&mut self) -> u64;
    /// Instructions between two readings, less the cost of reading.
    fn elapsed(&self, start: u64, end: u64) -> u64;
}

/// A meter that measures nothing (every cost is 0): the host side.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoMeter;

impl Meter for NoMeter {
    fn now(&mut self) -> u64 {
        0
    }
    fn elapsed(&self, _start: u64, _end: u64) -> u64 {
        0
    }
}
