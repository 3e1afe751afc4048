//! # civs-firmware — the on-board unit's CPM decision
//!
//! `#![no_std]`, heap-free and panic-free on external data. Every 100 ms tick the OBU is handed its
//! own pose, its local detections and the V2X messages it received, and decides (Aoki, Higuchi,
//! Altintas, IEEE IV 2020) whether to **Transmit** or **Discard** its Cooperative Perception
//! Message with a Deep Q-Network.
//!
//! Modules follow the paper's concepts:
//! - [`messages`] — BSM, CPM, perceived objects and object classes;
//! - [`projection`] — the 5 × 3 circular projection with the 13 cell categories of Table I;
//! - [`congestion`] — the network load ψ in five levels;
//! - [`window`] — the state window of W ticks, producing the network input tensor;
//! - [`qnet`] — the model blob, its validated plan and the int8 / f32 forward passes;
//! - [`policy`] — the per-tick decision that owns all of the above;
//! - [`tracker`] — the local environment model: a constant-velocity Kalman multi-object tracker;
//! - [`wire`] — host ↔ OBU messages, postcard-encoded, framed with a CRC-32 (framing and codec
//!   only);
//! - [`obu`] — the OBU session above `wire`: owns the decision, frames in and frames out over
//!   datagrams, `embedded-io` streams and `embedded-can` buses, and counts every bad frame;
//! - [`crc`] — the CRC-32 shared by the wire framing and the model blob.
//!
//! Time enters only as a tick number handed in; nothing here knows files, threads or sockets.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]
#![deny(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::indexing_slicing,
    clippy::unreachable,
    clippy::todo,
    clippy::unimplemented
)]
#![cfg_attr(
    test,
    allow(
        clippy::unwrap_used,
        clippy::expect_used,
        clippy::indexing_slicing,
        clippy::panic
    )
)]

pub mod config;
pub mod congestion;
pub mod crc;
pub mod messages;
pub mod obu;
pub mod policy;
pub mod projection;
pub mod qnet;
pub mod tracker;
pub mod window;
pub mod wire;
