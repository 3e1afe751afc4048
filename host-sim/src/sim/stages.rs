//! Wall time per stage of the loop, for `civs bench sim`.

use std::time::{Duration, Instant};

/// Wall time spent in each stage of the loop (for `civs bench sim`; never in `metrics.json`).
/// A tick's protocols, channel and metrics run alongside the next tick's traffic and sensing:
/// their times overlap, and the stages add up to more than the run's wall time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Traffic source steps.
    pub traffic: Duration,
    /// Sensing-world updates and every vehicle's cameras.
    pub sensing: Duration,
    /// Protocol decisions.
    pub protocols: Duration,
    /// Message assembly and the channel.
    pub channel: Duration,
    /// Deliveries into inboxes and the metrics.
    pub metrics: Duration,
}

impl std::ops::AddAssign for StageTimes {
    fn add_assign(&mut self, other: StageTimes) {
        self.traffic += other.traffic;
        self.sensing += other.sensing;
        self.protocols += other.protocols;
        self.channel += other.channel;
        self.metrics += other.metrics;
    }
}

/// The time since `clock`, restarting it.
pub(super) fn lap(clock: &mut Instant) -> Duration {
    let now = Instant::now();
    let elapsed = now - *clock;
    *clock = now;
    elapsed
}
