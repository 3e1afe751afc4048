//! The paper's baseline (Aoki et al. 2020, §V): every connected vehicle broadcasts a CPM every
//! 100 ms carrying every object it perceives, whenever it perceives at least one.

use civs_firmware::messages::Cpm;

use super::{build_cpm, ObuView, Protocol, SensorInfoClock};

/// The periodic baseline for one vehicle.
#[derive(Clone, Debug, Default)]
pub struct Periodic {
    sensor_info: SensorInfoClock,
}

impl Periodic {
    /// A fresh instance.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Protocol for Periodic {
    fn reads_received_messages(&self) -> bool {
        false
    }

    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        if view.detections.is_empty() {
            return None;
        }
        let sensor_info = self.sensor_info.take(view.tick);
        Some(build_cpm(view, sensor_info, view.detections))
    }
}
