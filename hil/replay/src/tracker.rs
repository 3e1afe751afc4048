//! The tracker replay: every `SensorFrame` of a script through the firmware's tracker, one
//! printed line per tick.
//!
//! ```text
//! tracker tick 103 tracks 9 fingerprint 0x1a2b3c4d instr 45678
//! ```
//!
//! The fingerprint ([`Tracker::fingerprint`]) covers every track's state and covariance bits,
//! so equal lines on the image and the host mean bit-identical trackers. Instruction counts are
//! executed instructions on the emulated core (0 on the host).

use core::fmt::Write;

use civs_firmware::tracker::Tracker;
use civs_firmware::wire::{self, WireMessage};

use crate::replay::ReplayError;
use crate::Meter;

/// Totals of a tracker replay.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TrackerSummary {
    /// Ticks tracked.
    pub ticks: u32,
    /// Detections handed in, over all ticks.
    pub detections: u32,
    /// Most live tracks after a tick.
    pub max_tracks: u32,
    /// Instructions over all ticks.
    pub instructions: u64,
    /// Most instructions of one tick.
    pub max_instructions: u64,
}

/// Feed every sensor frame of `script` to `tracker`, writing one line per tick to `out`. A
/// tick the tracker refuses is an error naming the frame's offset.
pub fn run(
    script: &[u8],
    tracker: &mut Tracker,
    meter: &mut impl Meter,
    out: &mut impl Write,
) -> Result<TrackerSummary, ReplayError> {
    let mut summary = TrackerSummary::default();
    let mut offset = 0;
    while let Some(rest) = script.get(offset..).filter(|r| !r.is_empty()) {
        let (message, used) =
            wire::decode(rest).map_err(|error| ReplayError::Frame { offset, error })?;
        if let WireMessage::SensorFrame {
            tick,
            ego,
            detections,
        } = message
        {
            let t0 = meter.now();
            let stepped = tracker.step(tick, &ego.pose, &detections);
            let t1 = meter.now();
            stepped.map_err(|error| ReplayError::Tracker { offset, error })?;
            let cost = meter.elapsed(t0, t1);
            let tracks = tracker.tracks().len() as u32;
            writeln!(
                out,
                "tracker tick {tick} tracks {tracks} fingerprint {:#010x} instr {cost}",
                tracker.fingerprint()
            )
            .map_err(|_| ReplayError::Output)?;
            summary.ticks += 1;
            summary.detections += detections.len() as u32;
            summary.max_tracks = summary.max_tracks.max(tracks);
            summary.instructions += cost;
            summary.max_instructions = summary.max_instructions.max(cost);
        }
        offset += used;
    }
    Ok(summary)
}
