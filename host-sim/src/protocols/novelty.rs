//! `novelty`: a reference hand rule for what a learned policy should at least match.
//!
//! Transmit (every perceived object, like the baseline) only when some object it detects now is
//! not within `[novelty] radius_m` (2 m) of an object reported in the CPMs it received the tick
//! before — that is, when its CPM would tell its neighbours something they were not just told.
//! Positions are compared in the world frame: each object placed by its reporter's pose.

use civs_firmware::messages::Cpm;
use serde::{Deserialize, Serialize};

use super::{build_cpm, ObuView, Protocol, SensorInfoClock};

/// `[novelty]`: when an object counts as already reported.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoveltyConfig {
    /// An object within this distance of a received report is not new, metres (2 m).
    pub radius_m: f32,
}

impl Default for NoveltyConfig {
    fn default() -> Self {
        NoveltyConfig { radius_m: 2.0 }
    }
}

/// One vehicle's hand rule.
#[derive(Clone, Debug)]
pub struct Novelty {
    radius_m: f32,
    sensor_info: SensorInfoClock,
    /// World positions of the objects received last tick (reused).
    reported: Vec<(f32, f32)>,
}

impl Novelty {
    /// The rule with `config`'s radius.
    pub fn new(config: NoveltyConfig) -> Self {
        Novelty {
            radius_m: config.radius_m,
            sensor_info: SensorInfoClock::default(),
            reported: Vec::new(),
        }
    }

    /// Whether some detection of `view` is farther than the radius from every received report.
    pub fn has_news(&mut self, view: &ObuView<'_>) -> bool {
        self.reported.clear();
        for cpm in view.received_cpms {
            for o in &cpm.objects {
                self.reported.push(cpm.pose.to_world(o.ahead, o.left));
            }
        }
        let r2 = self.radius_m * self.radius_m;
        view.detections.iter().any(|d| {
            let (x, y) = view.own.pose.to_world(d.ahead, d.left);
            !self.reported.iter().any(|&(rx, ry)| {
                let (dx, dy) = (x - rx, y - ry);
                dx * dx + dy * dy <= r2
            })
        })
    }
}

impl Protocol for Novelty {
    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        if !self.has_news(view) {
            return None;
        }
        let sensor_info = self.sensor_info.take(view.tick);
        Some(build_cpm(view, sensor_info, view.detections))
    }
}
