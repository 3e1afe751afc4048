//! The local environment model: a multi-object tracker over the OBU's own detections.
//!
//! ETSI's CPM generation rules (TS 103 324 §6.1.2.3) compare the *estimated* state of each
//! object in the station's local environment model with the state last included in a CPM; a raw
//! per-frame detection is too noisy for that (the heading noise alone exceeds the 4° rule). This
//! module is that model:
//!
//! - one constant-velocity Kalman filter per track, in the world frame ([`kalman`]);
//! - every tick: predict every track to the tick, gate each detection against the tracks of its
//!   class (squared Mahalanobis distance of the position innovation ≤ [`TrackerConfig::gate`]),
//!   assign greedily by increasing distance (global nearest neighbour), update the assigned
//!   tracks, start a track for every detection left over;
//! - a track keeps its id ([`Track::id`]) for as long as it lives; a track not seen *coasts*
//!   (predicted, not updated) and ends when it has not been seen for more than
//!   [`TrackerConfig::max_coast_ticks`] ticks;
//! - fixed capacity ([`MAX_TRACKS`]) in `heapless` vectors, no heap.
//!
//! Detection ids handed in are not used for association: they are carried on the track as
//! [`Track::tag`] (the detection last assigned to it), so that the host can tell which ground
//! truth a track stood for. Time enters only as a tick number.

pub mod kalman;

use heapless::Vec;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::config::{MAX_OBJECTS, MAX_TRACKS};
use crate::crc::Crc32;
use crate::messages::{sin_cos, ObjectClass, PerceivedObject, Pose};
use kalman::{CvFilter, Measurement};

/// Seconds per tick (100 ms).
const TICK_S: f32 = 0.1;
/// Candidate tracks kept per detection for the assignment.
const CANDIDATES_PER_DETECTION: usize = 4;
/// Most candidate (track, detection) pairs of one tick.
const MAX_PAIRS: usize = CANDIDATES_PER_DETECTION * MAX_OBJECTS;

/// The tracker's parameters, each with its unit and where its default comes from.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Standard deviation of the white acceleration noise of the constant-velocity model, m/s²
    /// (1: smooth enough that a standing object's speed noise does not re-trigger the 0.5 m/s rule;
    /// braking and turning at 2–3 m/s² lag by a few ticks).
    pub accel_sigma: f32,
    /// Position noise of a detection, `base + per_m · distance`, metres (0.1 + 0.01/m, the
    /// simulator's camera noise: a tracker is tuned to its sensor).
    pub position_sigma_m: f32,
    /// Growth of the position noise per metre of distance.
    pub position_sigma_per_m: f32,
    /// Heading noise of a detection, degrees, `base + per_m · distance` (1° + 0.05°/m).
    pub heading_sigma_deg: f32,
    /// Growth of the heading noise per metre of distance, degrees.
    pub heading_sigma_per_m_deg: f32,
    /// Speed noise of a detection, m/s, `base + per_m · distance` (0.1 + 0.005/m).
    pub speed_sigma_mps: f32,
    /// Growth of the speed noise per metre of distance.
    pub speed_sigma_per_m: f32,
    /// Gate on the squared Mahalanobis distance of the position innovation (25: five standard
    /// deviations; a true detection falls outside with probability e^(−25/2) ≈ 4·10⁻⁶ per tick.
    /// The textbook 99 % point of χ²₂, 9.21, splits a converged track about once in 100 ticks,
    /// and every split is a "new" object for the ETSI rules).
    pub gate: f32,
    /// Ticks a track may go unseen before it ends (10: one second).
    pub max_coast_ticks: u32,
    /// Below this estimated speed, m/s, a track's velocity has no meaningful orientation and
    /// [`Track::heading`] reports the last measured heading instead (1 m/s).
    pub min_speed_for_course_mps: f32,
}

impl TrackerConfig {
    /// The defaults (see each field).
    pub const DEFAULT: TrackerConfig = TrackerConfig {
        accel_sigma: 1.0,
        position_sigma_m: 0.1,
        position_sigma_per_m: 0.01,
        heading_sigma_deg: 1.0,
        heading_sigma_per_m_deg: 0.05,
        speed_sigma_mps: 0.1,
        speed_sigma_per_m: 0.005,
        gate: 25.0,
        max_coast_ticks: 10,
        min_speed_for_course_mps: 1.0,
    };

    /// Check every parameter; the first one out of range is named in the error.
    pub fn validate(&self) -> Result<(), TrackerError> {
        let positive = [
            ("accel_sigma", self.accel_sigma),
            ("position_sigma_m", self.position_sigma_m),
            ("heading_sigma_deg", self.heading_sigma_deg),
            ("speed_sigma_mps", self.speed_sigma_mps),
            ("gate", self.gate),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(TrackerError::BadParameter {
                    field,
                    allowed: "a finite number > 0",
                });
            }
        }
        let non_negative = [
            ("position_sigma_per_m", self.position_sigma_per_m),
            ("heading_sigma_per_m_deg", self.heading_sigma_per_m_deg),
            ("speed_sigma_per_m", self.speed_sigma_per_m),
            ("min_speed_for_course_mps", self.min_speed_for_course_mps),
        ];
        for (field, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(TrackerError::BadParameter {
                    field,
                    allowed: "a finite number >= 0",
                });
            }
        }
        Ok(())
    }
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// Why the tracker refused a configuration or a tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TrackerError {
    /// A configuration parameter is out of range.
    BadParameter {
        /// The [`TrackerConfig`] field.
        field: &'static str,
        /// Its allowed range.
        allowed: &'static str,
    },
    /// A tick at or before the last one: the tracker only moves forward in time.
    TickNotAfterLast {
        /// The tick handed in.
        tick: u32,
        /// The last tick processed.
        last: u32,
    },
    /// The ego pose handed in has a non-finite coordinate or heading.
    NonFiniteEgoPose {
        /// The tick handed in.
        tick: u32,
    },
}

impl core::fmt::Display for TrackerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            TrackerError::BadParameter { field, allowed } => {
                write!(
                    f,
                    "tracker parameter {field} is out of range: allowed {allowed}"
                )
            }
            TrackerError::TickNotAfterLast { tick, last } => write!(
                f,
                "tracker handed tick {tick}, not after the last tick {last}: reset it first"
            ),
            TrackerError::NonFiniteEgoPose { tick } => {
                write!(f, "tracker handed a non-finite ego pose at tick {tick}")
            }
        }
    }
}

impl core::error::Error for TrackerError {}

/// One tracked object: its estimate in the world frame and its bookkeeping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    /// The track id, unique among live tracks and kept for the track's whole life.
    pub id: u16,
    /// The class of the detection that started it (only detections of this class join it).
    pub class: ObjectClass,
    /// The constant-velocity estimate.
    pub filter: CvFilter,
    /// Extent along and across the heading, metres, as last measured.
    pub length: f32,
    /// Extent across the heading, metres.
    pub width: f32,
    /// The heading last measured, world frame, radians.
    pub measured_heading: f32,
    /// Confidence of the last detection assigned, percent.
    pub confidence: u8,
    /// Id of the detection last assigned to it (the host's key to ground truth).
    pub tag: u16,
    /// The tick it was started.
    pub first_seen: u32,
    /// The tick a detection was last assigned to it.
    pub last_seen: u32,
    /// Detections assigned to it so far.
    pub hits: u32,
    /// Speed below which [`Track::heading`] falls back on the measured heading.
    min_speed_for_course: f32,
}

impl Track {
    /// Position east, north, metres.
    pub fn position(&self) -> (f32, f32) {
        (self.filter.state.x, self.filter.state.y)
    }

    /// Estimated speed over ground, m/s.
    pub fn speed(&self) -> f32 {
        let v = self.filter.velocity();
        libm::sqrtf(v.x * v.x + v.y * v.y)
    }

    /// Orientation of the estimated velocity (the ETSI rule's "orientation of the ground
    /// velocity"), radians counter-clockwise from east; the last measured heading when the
    /// object is slower than [`TrackerConfig::min_speed_for_course_mps`].
    pub fn heading(&self) -> f32 {
        if self.speed() < self.min_speed_for_course {
            return self.measured_heading;
        }
        let v = self.filter.velocity();
        libm::atan2f(v.y, v.x)
    }

    /// Whether the course ([`Track::heading`]) comes from the velocity estimate.
    pub fn has_course(&self) -> bool {
        self.speed() >= self.min_speed_for_course
    }

    /// Whether a detection was assigned to it at `tick`.
    pub fn seen_at(&self, tick: u32) -> bool {
        self.last_seen == tick
    }

    /// The track as a perceived object in the vehicle frame of `ego`, with id `id`.
    pub fn to_object(&self, ego: &Pose, id: u16) -> PerceivedObject {
        let (x, y) = self.position();
        let (ahead, left) = ego.to_local(x, y);
        PerceivedObject {
            id,
            class: self.class,
            ahead,
            left,
            heading: wrap_angle(self.heading() - ego.heading),
            speed: self.speed(),
            length: self.length,
            width: self.width,
            confidence: self.confidence,
        }
    }
}

/// What one tick did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TickSummary {
    /// Detections assigned to an existing track.
    pub assigned: u16,
    /// Tracks started.
    pub started: u16,
    /// Tracks ended (unseen for too long).
    pub ended: u16,
    /// Detections left out because a coordinate was not finite.
    pub rejected: u16,
    /// Detections left untracked because all [`MAX_TRACKS`] tracks were in use.
    pub untracked: u16,
}

/// The multi-object tracker of one OBU.
#[derive(Clone, Debug)]
pub struct Tracker {
    config: TrackerConfig,
    tracks: Vec<Track, MAX_TRACKS>,
    last_tick: Option<u32>,
    next_id: u16,
}

/// A gated (track, detection) pair.
#[derive(Clone, Copy, Debug)]
struct Pair {
    d2: f32,
    track: u8,
    detection: u8,
}

impl Tracker {
    /// An empty tracker, after checking `config`.
    pub fn new(config: TrackerConfig) -> Result<Self, TrackerError> {
        config.validate()?;
        Ok(Tracker {
            config,
            tracks: Vec::new(),
            last_tick: None,
            next_id: 0,
        })
    }

    /// An empty tracker with [`TrackerConfig::DEFAULT`] (valid by construction; `const`, so a
    /// static can hold one without a copy on the stack).
    pub const fn with_defaults() -> Self {
        Tracker {
            config: TrackerConfig::DEFAULT,
            tracks: Vec::new(),
            last_tick: None,
            next_id: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The live tracks, oldest first.
    pub fn tracks(&self) -> &[Track] {
        &self.tracks
    }

    /// The last tick processed.
    pub fn last_tick(&self) -> Option<u32> {
        self.last_tick
    }

    /// A CRC-32 over every live track's id, tag, ticks, state and covariance bits (little
    /// endian, oldest track first): equal fingerprints mean bit-identical trackers, which is how
    /// the Cortex-M4F image is compared with the host.
    pub fn fingerprint(&self) -> u32 {
        let mut crc = Crc32::new();
        for t in &self.tracks {
            crc.update(&t.id.to_le_bytes());
            crc.update(&t.tag.to_le_bytes());
            crc.update(&t.first_seen.to_le_bytes());
            crc.update(&t.last_seen.to_le_bytes());
            for v in t.filter.state.iter().chain(t.filter.covariance.iter()) {
                crc.update(&v.to_bits().to_le_bytes());
            }
        }
        crc.finish()
    }

    /// Drop every track and forget time (the next tick may be any number).
    pub fn reset(&mut self) {
        self.tracks.clear();
        self.last_tick = None;
    }

    /// Fold in the detections of `tick`, seen from `ego` (vehicle frame, as the cameras report
    /// them). At most [`MAX_OBJECTS`] detections are read; more are ignored.
    pub fn step(
        &mut self,
        tick: u32,
        ego: &Pose,
        detections: &[PerceivedObject],
    ) -> Result<TickSummary, TrackerError> {
        if let Some(last) = self.last_tick {
            if tick <= last {
                return Err(TrackerError::TickNotAfterLast { tick, last });
            }
        }
        if !(ego.x.is_finite() && ego.y.is_finite() && ego.heading.is_finite()) {
            return Err(TrackerError::NonFiniteEgoPose { tick });
        }
        let mut summary = TickSummary::default();

        // 1. Predict every track to this tick.
        let dt_s = self
            .last_tick
            .map_or(0.0, |last| (tick - last) as f32 * TICK_S);
        for track in self.tracks.iter_mut() {
            track.filter.predict(dt_s, self.config.accel_sigma);
        }
        self.last_tick = Some(tick);

        // 2. Detections as world-frame measurements.
        let mut measurements: Vec<Option<Measurement>, MAX_OBJECTS> = Vec::new();
        for object in detections.iter().take(MAX_OBJECTS) {
            let z = self.measurement(ego, object);
            if z.is_none() {
                summary.rejected += 1;
            }
            // Cannot fail: `take(MAX_OBJECTS)` bounds the count by the capacity.
            let _ = measurements.push(z);
        }

        // 3. Gate and assign, nearest pairs first.
        let pairs = self.gated_pairs(detections, &measurements);
        let mut track_taken = [false; MAX_TRACKS];
        let mut detection_taken = [false; MAX_OBJECTS];
        for pair in &pairs {
            let (t, d) = (usize::from(pair.track), usize::from(pair.detection));
            let free = !track_taken.get(t).copied().unwrap_or(true)
                && !detection_taken.get(d).copied().unwrap_or(true);
            if !free {
                continue;
            }
            let (Some(track), Some(Some(z)), Some(object)) = (
                self.tracks.get_mut(t),
                measurements.get(d),
                detections.get(d),
            ) else {
                continue;
            };
            if track.filter.update(z) {
                absorb(track, ego, object, tick);
                summary.assigned += 1;
                if let Some(taken) = track_taken.get_mut(t) {
                    *taken = true;
                }
                if let Some(taken) = detection_taken.get_mut(d) {
                    *taken = true;
                }
            }
        }

        // 4. End tracks unseen for too long.
        let before = self.tracks.len();
        let max_coast = self.config.max_coast_ticks;
        self.tracks
            .retain(|t| tick.saturating_sub(t.last_seen) <= max_coast);
        summary.ended = (before - self.tracks.len()) as u16;

        // 5. Start a track for every detection left over.
        for (d, (z, object)) in measurements.iter().zip(detections).enumerate() {
            let (false, Some(z)) = (detection_taken.get(d).copied().unwrap_or(true), z) else {
                continue;
            };
            if self.tracks.is_full() {
                summary.untracked += 1;
                continue;
            }
            let id = self.fresh_id();
            let mut track = Track {
                id,
                class: object.class,
                filter: CvFilter::start(z),
                length: object.length,
                width: object.width,
                measured_heading: 0.0,
                confidence: object.confidence,
                tag: object.id,
                first_seen: tick,
                last_seen: tick,
                hits: 0,
                min_speed_for_course: self.config.min_speed_for_course_mps,
            };
            absorb(&mut track, ego, object, tick);
            // Cannot fail: checked `is_full` above.
            let _ = self.tracks.push(track);
            summary.started += 1;
        }
        Ok(summary)
    }

    /// A detection as a world-frame measurement with its noise; `None` if not finite.
    fn measurement(&self, ego: &Pose, object: &PerceivedObject) -> Option<Measurement> {
        let c = &self.config;
        let values = [object.ahead, object.left, object.heading, object.speed];
        if !values.iter().all(|v| v.is_finite()) {
            return None;
        }
        let distance = libm::sqrtf(object.ahead * object.ahead + object.left * object.left);
        let (x, y) = ego.to_world(object.ahead, object.left);
        let heading = ego.heading + object.heading;
        let (s, co) = sin_cos(heading);
        let speed_sigma = c.speed_sigma_mps + c.speed_sigma_per_m * distance;
        let heading_sigma =
            (c.heading_sigma_deg + c.heading_sigma_per_m_deg * distance) * DEG_TO_RAD;
        let across = object.speed * heading_sigma;
        let velocity_sigma = libm::sqrtf(speed_sigma * speed_sigma + across * across);
        let z = Measurement {
            position: Vector2::new(x, y),
            velocity: Vector2::new(co * object.speed, s * object.speed),
            position_sigma: c.position_sigma_m + c.position_sigma_per_m * distance,
            velocity_sigma,
        };
        let finite = [
            z.position.x,
            z.position.y,
            z.velocity.x,
            z.velocity.y,
            z.position_sigma,
            z.velocity_sigma,
        ]
        .iter()
        .all(|v| v.is_finite());
        finite.then_some(z)
    }

    /// Every (track, detection) pair of the same class inside the gate, keeping each
    /// detection's [`CANDIDATES_PER_DETECTION`] nearest tracks, sorted by distance (ties by
    /// track, then detection, so the order never depends on the sort).
    fn gated_pairs(
        &self,
        detections: &[PerceivedObject],
        measurements: &[Option<Measurement>],
    ) -> Vec<Pair, MAX_PAIRS> {
        let mut pairs: Vec<Pair, MAX_PAIRS> = Vec::new();
        for (d, (z, object)) in measurements.iter().zip(detections).enumerate() {
            let Some(z) = z else { continue };
            let mut best: Vec<Pair, CANDIDATES_PER_DETECTION> = Vec::new();
            for (t, track) in self.tracks.iter().enumerate() {
                if track.class != object.class {
                    continue;
                }
                let Some(d2) = track.filter.gate_distance(z) else {
                    continue;
                };
                if d2 > self.config.gate {
                    continue;
                }
                let pair = Pair {
                    d2,
                    track: t as u8,
                    detection: d as u8,
                };
                if best.is_full() {
                    // Replace the farthest candidate if this one is nearer.
                    let worst = best
                        .iter_mut()
                        .max_by(|a, b| a.d2.total_cmp(&b.d2).then(a.track.cmp(&b.track)));
                    if let Some(worst) = worst {
                        if d2 < worst.d2 {
                            *worst = pair;
                        }
                    }
                } else {
                    let _ = best.push(pair);
                }
            }
            for pair in best {
                // Cannot fail: at most CANDIDATES_PER_DETECTION per detection.
                let _ = pairs.push(pair);
            }
        }
        pairs.sort_unstable_by(|a, b| {
            a.d2.total_cmp(&b.d2)
                .then(a.track.cmp(&b.track))
                .then(a.detection.cmp(&b.detection))
        });
        pairs
    }

    /// The next id not held by a live track (ids wrap after 65 535).
    fn fresh_id(&mut self) -> u16 {
        loop {
            let id = self.next_id;
            self.next_id = self.next_id.wrapping_add(1);
            if !self.tracks.iter().any(|t| t.id == id) {
                return id;
            }
        }
    }
}

/// Degrees to radians.
const DEG_TO_RAD: f32 = core::f32::consts::PI / 180.0;

/// Record the bookkeeping of a detection assigned to `track` at `tick`.
fn absorb(track: &mut Track, ego: &Pose, object: &PerceivedObject, tick: u32) {
    track.length = object.length;
    track.width = object.width;
    track.measured_heading = wrap_angle(ego.heading + object.heading);
    track.confidence = object.confidence;
    track.tag = object.id;
    track.last_seen = tick;
    track.hits = track.hits.saturating_add(1);
}

/// An angle wrapped into (−π, π].
pub fn wrap_angle(a: f32) -> f32 {
    let tau = core::f32::consts::TAU;
    let pi = core::f32::consts::PI;
    if !a.is_finite() {
        return a;
    }
    let mut w = a - tau * libm::floorf((a + pi) / tau);
    if w <= -pi {
        w += tau;
    }
    if w > pi {
        w -= tau;
    }
    w
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angles_wrap_into_the_half_open_interval() {
        let pi = core::f32::consts::PI;
        assert_eq!(wrap_angle(0.5), 0.5);
        assert!((wrap_angle(3.0 * pi) - pi).abs() < 1e-5);
        assert!((wrap_angle(-0.5 - 2.0 * pi) + 0.5).abs() < 1e-5);
        assert!(wrap_angle(-pi) > 0.0);
    }

    #[test]
    fn a_zero_sigma_is_refused_by_name() {
        let config = TrackerConfig {
            position_sigma_m: 0.0,
            ..TrackerConfig::DEFAULT
        };
        assert_eq!(
            Tracker::new(config).unwrap_err(),
            TrackerError::BadParameter {
                field: "position_sigma_m",
                allowed: "a finite number > 0"
            }
        );
    }
}
