//! The front of a tick: the traffic source steps and every connected vehicle's cameras sense.
//! Nothing here depends on the protocols, so the next tick's front runs beside this tick's back
//! ([`super::Simulation::step_with`]).

use std::time::Instant;

use civs_firmware::config::MAX_OBJECTS;
use rayon::prelude::*;

use crate::sensors::{sensing_rng, CameraConfig, Detection, SensingWorld};
use crate::world::{Agent, AgentKind, TrafficError, TrafficSource};

use super::stages::{lap, StageTimes};
use super::SimError;

/// The traffic source and the cameras: everything a tick needs before the protocols decide.
pub(super) struct Front<'a> {
    pub(super) traffic: Box<dyn TrafficSource + 'a>,
    pub(super) sensing: SensingWorld,
    pub(super) cameras: CameraConfig,
    pub(super) seed: u64,
}

/// One tick's road users and what the connected vehicles' cameras detect.
pub(super) struct Sensed {
    pub(super) agents: Vec<Agent>,
    /// Per connected vehicle, in the order of `agents` (the tick's station order), nearest
    /// first, at most [`MAX_OBJECTS`].
    pub(super) detections: Vec<Vec<Detection>>,
}

impl Front<'_> {
    /// Tick `t`'s traffic step and cameras; `Ok(None)` when the traffic source ended.
    pub(super) fn sense(
        &mut self,
        t: u32,
        stages: &mut StageTimes,
    ) -> Result<Option<Sensed>, SimError> {
        let mut clock = Instant::now();
        let agents: Vec<Agent> = match self.traffic.step(crate::TICK_S as f32) {
            Ok(agents) => agents.to_vec(),
            Err(TrafficError::Ended { .. }) => return Ok(None),
            Err(source) => return Err(SimError::Traffic { tick: t, source }),
        };
        stages.traffic += lap(&mut clock);
        self.sensing.update(&agents);
        let (sensing, cameras, seed) = (&self.sensing, &self.cameras, self.seed);
        // Pieces of at most 8 road users: the core that finishes the tick's channel and metrics
        // first finds sensing left to take (CPU use 192% → 198% at 200 vehicles).
        let detections = agents
            .par_iter()
            .with_max_len(8)
            .filter(|a| a.kind == AgentKind::ConnectedCar)
            .map(|ego| {
                let mut rng = sensing_rng(seed, t, ego.id);
                let mut detections = sensing.sense(ego, cameras, &mut rng);
                // Stable: equal distances keep the sensor's order.
                detections.sort_by(|a, b| a.distance_m.total_cmp(&b.distance_m));
                detections.truncate(MAX_OBJECTS);
                detections
            })
            .collect();
        stages.sensing += lap(&mut clock);
        Ok(Some(Sensed { agents, detections }))
    }
}
