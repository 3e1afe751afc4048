//! `random`: a reference that thins CPMs at random, to tell a learned policy from thinning.
//!
//! Whenever it perceives objects it transmits, like the baseline, every perceived object — but
//! only on a share `[random] transmit_share` of its ticks, each tick an independent draw from a
//! seeded stream of its own (a function of the run's seed and the vehicle, so the result does not
//! depend on threads). A learned policy that transmits the same share must beat it on detection.

use civs_firmware::messages::Cpm;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{build_cpm, ObuView, Protocol, SensorInfoClock};

/// `[random]`: the share of ticks on which a vehicle that perceives objects transmits.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomConfig {
    /// Probability of Transmit at a tick with objects, 0..=1 (0.7: the share the issue measured).
    pub transmit_share: f64,
}

impl Default for RandomConfig {
    fn default() -> Self {
        RandomConfig {
            transmit_share: 0.7,
        }
    }
}

/// One vehicle's random thinning.
#[derive(Clone, Debug)]
pub struct RandomShare {
    share: f64,
    rng: ChaCha8Rng,
    sensor_info: SensorInfoClock,
}

impl RandomShare {
    /// Vehicle `station`'s stream of run `seed`.
    pub fn new(config: RandomConfig, seed: u64, station: u32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7a6d_0000_5eed_0007);
        rng.set_stream(u64::from(station));
        RandomShare {
            share: config.transmit_share,
            rng,
            sensor_info: SensorInfoClock::default(),
        }
    }
}

impl Protocol for RandomShare {
    fn reads_received_messages(&self) -> bool {
        false
    }

    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        if view.detections.is_empty() || !self.rng.gen_bool(self.share) {
            return None;
        }
        let sensor_info = self.sensor_info.take(view.tick);
        Some(build_cpm(view, sensor_info, view.detections))
    }
}
