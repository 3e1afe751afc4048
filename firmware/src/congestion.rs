//! The network load ψ (paper §III "State"): five levels from the V2X traffic the vehicle hears.
//!
//! The paper computes ψ "from the number of BSMs and CPMs received during the recent time window",
//! level 1 with no surrounding vehicles and level 5 in a congested urban area, without giving the
//! cut points. Our reading (`DESIGN.md` §1): the bits received in the last tick,
//!
//! ```text
//! bits  = 8 · (Σ_BSM bsm_bytes + Σ_CPM Cpm::size_bytes)
//! share = bits / (γ · τ)          γ = 6 Mbit/s, τ = 100 ms  →  γ·τ = 600 000 bit
//! ```
//!
//! is a busy-ratio estimate of the channel, cut at `psi_thresholds` = 0.30 / 0.40 / 0.50 / 0.65,
//! the ETSI DCC reactive thresholds of TS 102 687 (table for packets ≤ 500 µs): ψ = 1 + the
//! number of thresholds `t_k` with `share ≥ t_k`. ψ = 1 when nothing is heard. Messages from the
//! ego's own station id are not counted (a station does not hear itself).
//!
//! With the defaults and 300-byte BSMs: 75 BSMs (180 000 bit) reach ψ = 2, 100 reach 3, 125
//! reach 4, and 48 750 bytes (390 000 bit) reach 5.

use serde::{Deserialize, Serialize};

use crate::config::ObuConfig;
use crate::messages::{Bsm, Cpm, StationId};

/// Lowest network-load level (no neighbour heard).
pub const MIN_LEVEL: u8 = 1;
/// Highest network-load level (congested).
pub const MAX_LEVEL: u8 = 5;

/// A network-load level ψ ∈ 1..=5; the constructor refuses anything else.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub struct NetworkLoad(u8);

/// A ψ level outside 1..=5.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoadOutOfRange(pub u8);

impl NetworkLoad {
    /// ψ = 1: no neighbours.
    pub const IDLE: NetworkLoad = NetworkLoad(MIN_LEVEL);

    /// The level `level`, if it lies in 1..=5.
    pub const fn new(level: u8) -> Result<Self, LoadOutOfRange> {
        if level >= MIN_LEVEL && level <= MAX_LEVEL {
            Ok(NetworkLoad(level))
        } else {
            Err(LoadOutOfRange(level))
        }
    }

    /// The level, 1..=5.
    pub const fn level(self) -> u8 {
        self.0
    }

    /// The value of the network's load plane, `(ψ − 1) / 4` ∈ [0, 1].
    pub fn plane_value(self) -> f32 {
        (self.0 - MIN_LEVEL) as f32 / (MAX_LEVEL - MIN_LEVEL) as f32
    }
}

impl Default for NetworkLoad {
    fn default() -> Self {
        Self::IDLE
    }
}

// Deserialisation goes through the checked constructor, so a ψ from the wire is always 1..=5.
impl<'de> Deserialize<'de> for NetworkLoad {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let level = u8::deserialize(d)?;
        NetworkLoad::new(level).map_err(|_| {
            serde::de::Error::invalid_value(
                serde::de::Unexpected::Unsigned(level.into()),
                &"a network-load level in 1..=5",
            )
        })
    }
}

/// Bits received this tick from stations other than `ego` (saturating, so huge counts cannot
/// overflow).
pub fn received_bits<'c>(
    config: &ObuConfig,
    ego: StationId,
    bsms: &[Bsm],
    cpms: impl IntoIterator<Item = &'c Cpm>,
) -> u64 {
    let bsm_bytes = bsms
        .iter()
        .filter(|b| b.station != ego)
        .fold(0u64, |acc, _| acc.saturating_add(config.bsm_bytes.into()));
    let cpm_bytes = cpms
        .into_iter()
        .filter(|c| c.station != ego)
        .fold(0u64, |acc, c| acc.saturating_add(cpm_bytes(config, c)));
    bsm_bytes.saturating_add(cpm_bytes).saturating_mul(8)
}

/// A CPM's size on air in u64 arithmetic (the `u32` formula of [`Cpm::size_bytes`] without its
/// overflow for absurd configured sizes).
fn cpm_bytes(config: &ObuConfig, cpm: &Cpm) -> u64 {
    let objects = cpm.objects.len() as u64;
    let sensor = if cpm.sensor_info {
        u64::from(config.cpm_sensor_info_bytes)
            .saturating_mul(config.cpm_sensor_descriptions.into())
    } else {
        0
    };
    u64::from(config.cpm_header_bytes)
        .saturating_add(objects.saturating_mul(config.cpm_object_bytes.into()))
        .saturating_add(sensor)
}

/// The channel share `bits / (γ·τ)` of `bits` received in one tick. A non-positive or NaN
/// capacity counts as a saturated channel when anything was received.
pub fn channel_share(config: &ObuConfig, bits: u64) -> f32 {
    let capacity = config.gamma_bps * config.tau_s;
    if bits == 0 {
        0.0
    } else if capacity.is_finite() && capacity > 0.0 {
        bits as f32 / capacity
    } else {
        f32::INFINITY
    }
}

/// The level of a channel share: 1 + the number of thresholds it reaches.
pub fn level_of_share(config: &ObuConfig, share: f32) -> NetworkLoad {
    let reached = config
        .psi_thresholds
        .iter()
        .filter(|&&t| share >= t)
        .count() as u8;
    NetworkLoad(MIN_LEVEL + reached.min(MAX_LEVEL - MIN_LEVEL))
}

/// ψ this tick from the BSMs and CPMs received (see the module docs).
pub fn estimate<'c>(
    config: &ObuConfig,
    ego: StationId,
    bsms: &[Bsm],
    cpms: impl IntoIterator<Item = &'c Cpm>,
) -> NetworkLoad {
    let bits = received_bits(config, ego, bsms, cpms);
    if bits == 0 {
        return NetworkLoad::IDLE;
    }
    level_of_share(config, channel_share(config, bits))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructor_accepts_exactly_one_to_five() {
        assert_eq!(NetworkLoad::new(0), Err(LoadOutOfRange(0)));
        assert_eq!(NetworkLoad::new(1).map(NetworkLoad::level), Ok(1));
        assert_eq!(NetworkLoad::new(5).map(NetworkLoad::level), Ok(5));
        assert_eq!(NetworkLoad::new(6), Err(LoadOutOfRange(6)));
    }

    #[test]
    fn plane_values() {
        let v: [f32; 5] = core::array::from_fn(|i| NetworkLoad(i as u8 + 1).plane_value());
        assert_eq!(v, [0.0, 0.25, 0.5, 0.75, 1.0]);
    }

    #[test]
    fn nan_share_is_level_one_and_infinite_share_is_five() {
        let c = ObuConfig::PAPER;
        assert_eq!(level_of_share(&c, f32::NAN).level(), 1);
        assert_eq!(level_of_share(&c, f32::INFINITY).level(), 5);
    }
}
