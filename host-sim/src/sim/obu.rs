//! What a connected vehicle's OBU is handed: its configuration, its own BSM, and ψ from the bits
//! it received.

use civs_firmware::config::ObuConfig;
use civs_firmware::congestion;
use civs_firmware::messages::Bsm;

use crate::config::RunConfig;
use crate::world::Agent;

/// The OBU parameters of a run: the paper's, with the channel's γ and τ, the message sizes and ψ
/// thresholds of `[obu]`, and one sensor description per configured camera.
pub fn obu_config(config: &RunConfig) -> ObuConfig {
    // `Into<f64>` then `as f32`: the channel keeps its parameters in f32 or f64.
    fn narrow(x: impl Into<f64>) -> f32 {
        x.into() as f32
    }
    let obu = &config.obu;
    ObuConfig {
        gamma_bps: narrow(config.channel.gamma_bps),
        tau_s: narrow(config.channel.tau_s),
        cpm_sensor_descriptions: u32::try_from(config.sensors.cameras.len()).unwrap_or(u32::MAX),
        bsm_bytes: obu.bsm_bytes,
        cpm_header_bytes: obu.cpm_header_bytes,
        cpm_object_bytes: obu.cpm_object_bytes,
        cpm_sensor_info_bytes: obu.cpm_sensor_info_bytes,
        psi_thresholds: obu.psi_thresholds,
        ..ObuConfig::PAPER
    }
}

/// A connected vehicle's BSM at tick `t`.
pub(super) fn own_bsm(a: &Agent, t: u32) -> Bsm {
    Bsm {
        station: a.id,
        tick: t,
        pose: a.pose,
        speed: a.speed,
        acceleration: a.acceleration,
    }
}

/// ψ from the bits received in the previous tick, as the firmware's `congestion::estimate`
/// computes it from the messages themselves.
pub(super) fn psi_level(obu: &ObuConfig, received_bits: u64) -> u8 {
    if received_bits == 0 {
        return congestion::NetworkLoad::IDLE.level();
    }
    congestion::level_of_share(obu, congestion::channel_share(obu, received_bits)).level()
}
