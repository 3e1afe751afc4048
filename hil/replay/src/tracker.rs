//! The tracker replay: every `SensorFrame` of a script through the firmware's tracker, one
//! printed line per tick; and a dense scene ([`dense_scene`]: 60 cars in view, every one
//! tracked), made by integer arithmetic so that the image and the host build the same bits.
//!
//! ```text
//! tracker tick 103 tracks 9 fingerprint 0x1a2b3c4d instr 45678
//! tracker-dense tick 3 tracks 60 fingerprint 0x0badf00d instr 456789
//! ```
//!
//! The fingerprint ([`Tracker::fingerprint`]) covers every track's state and covariance bits,
//! so equal lines on the image and the host mean bit-identical trackers. Instruction counts are
//! executed instructions on the emulated core (0 on the host).

use core::fmt::Write;

use civs_firmware::messages::{ObjectClass, ObjectList, PerceivedObject, Pose};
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
            step(
                "tracker",
                tick,
                &ego.pose,
                &detections,
                tracker,
                meter,
                out,
                &mut summary,
            )
            .map_err(|e| match e {
                StepError::Tracker(error) => ReplayError::Tracker { offset, error },
                StepError::Output => ReplayError::Output,
            })?;
        }
        offset += used;
    }
    Ok(summary)
}

/// Cars in the dense scene.
pub const DENSE_CARS: usize = 60;
/// Ticks of the dense scene.
pub const DENSE_TICKS: u32 = 20;

/// The dense scene at `tick`: a standing ego at the origin facing east, and [`DENSE_CARS`]
/// cars in ten lanes 6 m apart (y = −27 … 27 m), six per lane 20 m apart, driving east in even
/// lanes and west in odd ones at 5–11 m/s, each report jittered by up to ±0.1 m from an
/// integer hash (exact in f32). Every car stays within 150 m for [`DENSE_TICKS`] ticks.
pub fn dense_scene(tick: u32) -> (Pose, ObjectList) {
    let mut objects = ObjectList::new();
    for i in 0..DENSE_CARS as u32 {
        let lane = i % 10;
        let east = lane % 2 == 0;
        let speed = 5.0 + (i % 7) as f32;
        let start = -50.0 + 20.0 * (i / 10) as f32;
        let travelled = speed * 0.1 * tick as f32;
        let x = if east {
            start + travelled
        } else {
            start - travelled
        };
        let y = -27.0 + 6.0 * lane as f32;
        let jitter = |salt: u32| {
            let h = (i.wrapping_mul(0x9E37_79B9) ^ tick.wrapping_mul(0x85EB_CA6B) ^ salt)
                .wrapping_mul(0xC2B2_AE35);
            ((h >> 16) % 201) as f32 * 0.001 - 0.1
        };
        let object = PerceivedObject {
            id: i as u16,
            class: ObjectClass::Car,
            ahead: x + jitter(1),
            left: y + jitter(2),
            heading: if east { 0.0 } else { core::f32::consts::PI },
            speed,
            length: 4.54,
            width: 1.76,
            confidence: 90,
        };
        // Cannot fail: DENSE_CARS is below the list's capacity (64).
        let _ = objects.push(object);
    }
    let ego = Pose {
        x: 0.0,
        y: 0.0,
        heading: 0.0,
    };
    (ego, objects)
}

/// Track the dense scene for [`DENSE_TICKS`] ticks, one `tracker-dense` line per tick.
pub fn run_dense(
    tracker: &mut Tracker,
    meter: &mut impl Meter,
    out: &mut impl Write,
) -> Result<TrackerSummary, ReplayError> {
    let mut summary = TrackerSummary::default();
    for tick in 0..DENSE_TICKS {
        let (ego, detections) = dense_scene(tick);
        step(
            "tracker-dense",
            tick,
            &ego,
            &detections,
            tracker,
            meter,
            out,
            &mut summary,
        )
        .map_err(|e| match e {
            StepError::Tracker(error) => ReplayError::Tracker { offset: 0, error },
            StepError::Output => ReplayError::Output,
        })?;
    }
    Ok(summary)
}

enum StepError {
    Tracker(civs_firmware::tracker::TrackerError),
    Output,
}

/// One tracker step, timed, printed under `label` and added to `summary`.
#[allow(clippy::too_many_arguments)]
fn step(
    label: &str,
    tick: u32,
    ego: &Pose,
    detections: &[PerceivedObject],
    tracker: &mut Tracker,
    meter: &mut impl Meter,
    out: &mut impl Write,
    summary: &mut TrackerSummary,
) -> Result<(), StepError> {
    let t0 = meter.now();
    let stepped = tracker.step(tick, ego, detections);
    let t1 = meter.now();
    stepped.map_err(StepError::Tracker)?;
    let cost = meter.elapsed(t0, t1);
    let tracks = tracker.tracks().len() as u32;
    writeln!(
        out,
        "{label} tick {tick} tracks {tracks} fingerprint {:#010x} instr {cost}",
        tracker.fingerprint()
    )
    .map_err(|_| StepError::Output)?;
    summary.ticks += 1;
    summary.detections += detections.len() as u32;
    summary.max_tracks = summary.max_tracks.max(tracks);
    summary.instructions += cost;
    summary.max_instructions = summary.max_instructions.max(cost);
    Ok(())
}
