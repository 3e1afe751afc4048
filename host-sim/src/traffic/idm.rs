//! Car following by the Intelligent Driver Model (Treiber, Hennecke, Helbing 2000).
//!
//! `a = a_max · [1 − (v/v0)^δ − (s*/s)²]`, `s* = s0 + max(0, v·T + v·Δv / (2·√(a_max·b)))`,
//! with `s` the gap to the leader's rear and `Δv = v − v_leader`. The desired speed `v0` is the
//! lane's limit (lower for bicycles and in turns).

use serde::{Deserialize, Serialize};

/// IDM parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IdmParams {
    /// Safe time headway T, seconds.
    pub time_headway_s: f32,
    /// Maximum acceleration a_max, m/s².
    pub max_accel_mps2: f32,
    /// Comfortable deceleration b, m/s².
    pub comfortable_decel_mps2: f32,
    /// Minimum gap s0 at standstill, metres.
    pub min_gap_m: f32,
    /// Acceleration exponent δ.
    pub delta: f32,
    /// Hardest braking the model may report, m/s² (positive); the position update never lets
    /// a vehicle pass its leader's rear whatever this is.
    pub max_decel_mps2: f32,
}

impl Default for IdmParams {
    fn default() -> Self {
        IdmParams {
            time_headway_s: 1.5,
            max_accel_mps2: 1.5,
            comfortable_decel_mps2: 2.0,
            min_gap_m: 2.0,
            delta: 4.0,
            max_decel_mps2: 9.0,
        }
    }
}

/// The leader as car following sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Leader {
    /// Gap from our front to its rear, metres.
    pub gap_m: f32,
    /// Its speed, m/s.
    pub speed_mps: f32,
}

impl IdmParams {
    /// IDM acceleration at speed `v` with desired speed `v0` behind `leader` (free road if
    /// `None`), limited to `[-max_decel, max_accel]`.
    pub fn acceleration(&self, v: f32, v0: f32, leader: Option<Leader>) -> f32 {
        let free = 1.0 - (v / v0.max(0.1)).powf(self.delta);
        let interaction = match leader {
            None => 0.0,
            Some(l) => {
                let dv = v - l.speed_mps;
                let s_star = self.min_gap_m
                    + (v * self.time_headway_s
                        + v * dv
                            / (2.0 * (self.max_accel_mps2 * self.comfortable_decel_mps2).sqrt()))
                    .max(0.0);
                let s = l.gap_m.max(0.01);
                (s_star / s).powi(2)
            }
        };
        (self.max_accel_mps2 * (free - interaction))
            .clamp(-self.max_decel_mps2, self.max_accel_mps2)
    }
}
