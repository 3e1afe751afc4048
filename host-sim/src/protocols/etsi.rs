//! ETSI CPM generation rules on the tracked objects of the local environment model, with the
//! optional look-ahead and the optional reactive DCC.
//!
//! Implemented from ETSI TS 103 324 §6.1 and TR 103 562 V2.1.1 §4.3 / §6.1 (the rules as
//! Thandavarayan, Sepulcre and Gozalvez, IEEE TVT 2020, state and evaluate them), read side by
//! side with Artery's `CpService.cc` and ms-van3t's `cpBasicService.cc`; `docs/etsi.md` has the
//! rule-by-rule table.
//!
//! - The objects are the *tracks* of the firmware's tracker (`civs_firmware::tracker`, the
//!   local environment model), not the raw per-frame detections: the rules compare estimated
//!   states (`etsi.objects = "detections"` restores the raw reading for comparison). A track is
//!   a candidate at a tick when a detection was assigned to it at that tick; coasting tracks are
//!   remembered (so an object that returns keeps its id) but not sent.
//! - The CP service checks every `T_GenCpm` (`generation_period_ms`) and starts at a seeded
//!   per-vehicle offset in `[0, T_GenCpmMax)` (`stagger`), as ms-van3t staggers its vehicles
//!   over the first second.
//! - A vehicle-class track (car, bus, truck, street furniture) is selected when
//!   1. it is new (its id was not included before, or not within `max_object_age_ms`);
//!   2. its position moved more than `position_threshold_m` (4 m) since last included;
//!   3. its speed changed by more than `speed_threshold_mps` (0.5 m/s);
//!   4. the orientation of its velocity changed by more than `heading_threshold_deg` (4°) —
//!      compared only while both the state now and the state last included have a course
//!      (speed ≥ the tracker's `min_speed_for_course_mps`): a standing object has none;
//!   5. at least `max_object_age_ms` (1 s) passed since it was last included.
//! - Pedestrians and cyclists (`vru_group`): exempt from 1–5 one by one; all of them are
//!   selected together when any of them is new or any was last included at least
//!   `vru_group_wait_ms` (500 ms, half of T_GenCpmMax) ago (TS 103 324 §6.1.2.3, as Artery).
//! - A CPM is generated when at least one object is selected, when `T_GenCpmMax`
//!   (`max_period_ms`) has passed since the last CPM, or when the sensor-information container
//!   is due (`sensor_info_period_ms` after it was last sent: exactly once a second).
//! - Look-ahead (Thandavarayan et al., §IV-B): when a CPM is generated it also includes every
//!   object that, moving at constant velocity, would be selected at the next check.
//! - DCC (`etsi-dcc`): a CPM is generated only when `T_GenCpmDcc` ([`super::etsi_dcc`]) has
//!   passed since the last one.

use std::collections::BTreeMap;

use civs_firmware::config::ObuConfig;
use civs_firmware::messages::{Cpm, ObjectClass, PerceivedObject};
use civs_firmware::tracker::{Track, Tracker, TrackerConfig};
use serde::{Deserialize, Serialize};

use super::etsi_dcc::{Dcc, DccConfig};
use super::{build_cpm, ObuView, Protocol, ProtocolError, SensorInfoClock, TICK_MS};

/// Which object list the rules run on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RuleObjects {
    /// The tracker's estimates (the standard's local environment model).
    Tracks,
    /// The raw detections of the tick, keyed by the camera's ids (the reading before issue 12).
    Detections,
}

/// When the sensor-information container goes into a CPM.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SensorInfoRule {
    /// Once every `sensor_info_period_ms`, in a CPM of its own if no other is due (ms-van3t,
    /// TS 103 324 §6.1.2.2).
    Periodic,
    /// Only in a CPM generated anyway, once at least a second has passed (the reading before
    /// issue 12: it slips towards 2 s).
    WithOtherCpm,
}

/// The ETSI generation parameters (`[etsi]` in the run configuration).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EtsiConfig {
    /// T_GenCpm: the interval between generation checks, ms; 100–1000, a multiple of the 100 ms
    /// tick. Default 100 (TS 103 324: T_GenCpmMin = 100 ms).
    pub generation_period_ms: u32,
    /// T_GenCpmMax: the longest interval between two CPMs, ms; default 1000.
    pub max_period_ms: u32,
    /// Position change that selects an object, metres (default 4).
    pub position_threshold_m: f32,
    /// Ground-speed change that selects an object, m/s (default 0.5).
    pub speed_threshold_mps: f32,
    /// Velocity-orientation change that selects an object, degrees (default 4).
    pub heading_threshold_deg: f32,
    /// Time since last inclusion that selects an object, ms (default 1000; selected when at
    /// least this much has passed, as Artery compares).
    pub max_object_age_ms: u32,
    /// The objects the rules compare: `tracks` (default) or `detections`.
    pub objects: RuleObjects,
    /// Pedestrians and cyclists included as a group (default true).
    pub vru_group: bool,
    /// The group is included when any member waited at least this long, ms (default 500).
    pub vru_group_wait_ms: u32,
    /// Each vehicle starts its CP service at a seeded offset in [0, T_GenCpmMax) (default true).
    pub stagger: bool,
    /// When the sensor-information container is sent: `periodic` (default) or `with-other-cpm`.
    pub sensor_info: SensorInfoRule,
    /// Period of the sensor-information container, ms (default 1000).
    pub sensor_info_period_ms: u32,
    /// The tracker behind `objects = "tracks"` (`[etsi.tracker]`).
    pub tracker: TrackerConfig,
    /// Reactive DCC, used by `etsi-dcc` (`[etsi.dcc]`).
    pub dcc: DccConfig,
}

impl Default for EtsiConfig {
    fn default() -> Self {
        EtsiConfig {
            generation_period_ms: 100,
            max_period_ms: 1000,
            position_threshold_m: 4.0,
            speed_threshold_mps: 0.5,
            heading_threshold_deg: 4.0,
            max_object_age_ms: 1000,
            objects: RuleObjects::Tracks,
            vru_group: true,
            vru_group_wait_ms: 500,
            stagger: true,
            sensor_info: SensorInfoRule::Periodic,
            sensor_info_period_ms: 1000,
            tracker: TrackerConfig::DEFAULT,
            dcc: DccConfig::default(),
        }
    }
}

impl EtsiConfig {
    /// The rules as this crate ran them before issue 12: raw detections, no group, no
    /// stagger, the container only with other CPMs, and the age rule at 1.1 s (it compared
    /// "more than 1000 ms" on a 100 ms grid).
    pub fn before_issue_12() -> Self {
        EtsiConfig {
            max_object_age_ms: 1100,
            objects: RuleObjects::Detections,
            vru_group: false,
            stagger: false,
            sensor_info: SensorInfoRule::WithOtherCpm,
            ..EtsiConfig::default()
        }
    }

    /// Check every parameter against its allowed range.
    pub fn validate(&self) -> Result<(), ProtocolError> {
        let bad = |key, value: String, allowed| ProtocolError::EtsiParameter {
            key,
            value,
            allowed,
        };
        let p = self.generation_period_ms;
        if !(100..=1000).contains(&p) || !p.is_multiple_of(TICK_MS) {
            return Err(bad(
                "generation_period_ms",
                p.to_string(),
                "100..=1000, a multiple of 100",
            ));
        }
        let m = self.max_period_ms;
        if m < p || !m.is_multiple_of(TICK_MS) {
            return Err(bad(
                "max_period_ms",
                m.to_string(),
                "a multiple of 100, at least generation_period_ms",
            ));
        }
        for (key, value) in [
            ("max_object_age_ms", self.max_object_age_ms),
            ("vru_group_wait_ms", self.vru_group_wait_ms),
            ("sensor_info_period_ms", self.sensor_info_period_ms),
        ] {
            if value == 0 || !value.is_multiple_of(TICK_MS) {
                return Err(bad(
                    key,
                    value.to_string(),
                    "a multiple of 100, at least 100",
                ));
            }
        }
        for (key, value) in [
            ("position_threshold_m", self.position_threshold_m),
            ("speed_threshold_mps", self.speed_threshold_mps),
            ("heading_threshold_deg", self.heading_threshold_deg),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(bad(key, value.to_string(), "a finite number ≥ 0"));
            }
        }
        self.tracker.validate().map_err(ProtocolError::Tracker)?;
        self.dcc.validate()
    }
}

/// An object's state in the world frame, as the rules compare it.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ObjectState {
    x: f32,
    y: f32,
    speed: f32,
    heading: f32,
    /// Whether `heading` is a course (the object moves); rule 4 needs one on both sides.
    has_course: bool,
}

impl ObjectState {
    fn of_detection(view: &ObuView<'_>, object: &PerceivedObject) -> Self {
        let (x, y) = view.own.pose.to_world(object.ahead, object.left);
        ObjectState {
            x,
            y,
            speed: object.speed,
            heading: view.own.pose.heading + object.heading,
            has_course: true,
        }
    }

    fn of_track(track: &Track) -> Self {
        let (x, y) = track.position();
        ObjectState {
            x,
            y,
            speed: track.speed(),
            heading: track.heading(),
            has_course: track.has_course(),
        }
    }

    /// The state `dt_s` later at constant velocity.
    fn predicted(&self, dt_s: f32) -> Self {
        let (s, c) = civs_firmware::messages::sin_cos(self.heading);
        ObjectState {
            x: self.x + c * self.speed * dt_s,
            y: self.y + s * self.speed * dt_s,
            ..*self
        }
    }
}

/// One object the rules look at this tick.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    /// Track id (or the camera's id when the rules run on detections).
    key: u32,
    state: ObjectState,
    /// What goes into the CPM.
    object: PerceivedObject,
}

impl Candidate {
    /// Pedestrians and cyclists: ETSI's vulnerable road users, included as a group.
    fn is_vru(&self) -> bool {
        matches!(
            self.object.class,
            ObjectClass::Pedestrian | ObjectClass::Bicycle
        )
    }
}

/// What the vehicle last included of one object.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Included {
    tick: u32,
    state: ObjectState,
}

/// `a − b` wrapped into (−π, π].
fn angle_difference(a: f32, b: f32) -> f32 {
    let tau = std::f32::consts::TAU;
    let d = (a - b).rem_euclid(tau);
    if d > std::f32::consts::PI {
        d - tau
    } else {
        d
    }
}

/// A per-vehicle start offset in `[0, span)` ticks, a function of the run seed and the station.
fn start_offset(seed: u64, station: u32, span: u32) -> u32 {
    // SplitMix64 (Steele, Lea, Flood 2014) of seed and station: well spread, no RNG state.
    let mut z = seed ^ (u64::from(station).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z % u64::from(span.max(1))) as u32
}

/// The ETSI rules for one vehicle.
#[derive(Clone, Debug)]
pub struct Etsi {
    config: EtsiConfig,
    lookahead: bool,
    seed: u64,
    tracker: Tracker,
    dcc: Option<Dcc>,
    /// Last inclusion per object key.
    included: BTreeMap<u32, Included>,
    /// The tick the CP service starts (first tick seen + the staggered offset).
    start: Option<u32>,
    last_check: Option<u32>,
    last_cpm: Option<u32>,
    last_sensor_info: Option<u32>,
    sensor_info_clock: SensorInfoClock,
}

impl Etsi {
    /// The plain ETSI rules (`lookahead = false`) or the look-ahead variant; `seed` is the
    /// run's, for the staggered starts.
    pub fn new(config: EtsiConfig, lookahead: bool, seed: u64) -> Result<Self, ProtocolError> {
        config.validate()?;
        Ok(Etsi {
            config,
            lookahead,
            seed,
            tracker: Tracker::new(config.tracker).map_err(ProtocolError::Tracker)?,
            dcc: None,
            included: BTreeMap::new(),
            start: None,
            last_check: None,
            last_cpm: None,
            last_sensor_info: None,
            sensor_info_clock: SensorInfoClock::default(),
        })
    }

    /// The plain rules under reactive DCC (`etsi-dcc`), with the OBU's message sizes and
    /// channel capacity for the busy ratio.
    pub fn with_dcc(config: EtsiConfig, seed: u64, obu: ObuConfig) -> Result<Self, ProtocolError> {
        let mut etsi = Etsi::new(config, false, seed)?;
        etsi.dcc = Some(Dcc::new(config.dcc, obu));
        Ok(etsi)
    }

    /// Whether a vehicle-class object in `now` state, last included as `last`, is selected
    /// `ahead_ms` from now (0 for the present check).
    fn selected(
        &self,
        last: Option<&Included>,
        now: &ObjectState,
        tick: u32,
        ahead_ms: u32,
    ) -> bool {
        let Some(last) = last else { return true };
        let c = &self.config;
        let elapsed_ms = tick.saturating_sub(last.tick) * TICK_MS + ahead_ms;
        let moved = ((now.x - last.state.x).powi(2) + (now.y - last.state.y).powi(2)).sqrt();
        let turned = if now.has_course && last.state.has_course {
            angle_difference(now.heading, last.state.heading)
                .abs()
                .to_degrees()
        } else {
            0.0
        };
        elapsed_ms >= c.max_object_age_ms
            || moved > c.position_threshold_m
            || (now.speed - last.state.speed).abs() > c.speed_threshold_mps
            || turned > c.heading_threshold_deg
    }

    /// Whether the pedestrian-and-cyclist group is due `ahead_ms` from now: any member new, or
    /// any member last included at least `vru_group_wait_ms` ago.
    fn vru_group_due(&self, candidates: &[Candidate], tick: u32, ahead_ms: u32) -> bool {
        candidates.iter().filter(|c| c.is_vru()).any(|c| {
            self.included.get(&c.key).is_none_or(|inc| {
                tick.saturating_sub(inc.tick) * TICK_MS + ahead_ms >= self.config.vru_group_wait_ms
            })
        })
    }

    /// This tick's candidates: the tracks seen now, or the raw detections.
    fn candidates(&mut self, view: &ObuView<'_>) -> Vec<Candidate> {
        match self.config.objects {
            RuleObjects::Detections => view
                .detections
                .iter()
                .map(|o| Candidate {
                    key: u32::from(o.id),
                    state: ObjectState::of_detection(view, o),
                    object: *o,
                })
                .collect(),
            RuleObjects::Tracks => {
                if self
                    .tracker
                    .step(view.tick, &view.own.pose, view.detections)
                    .is_err()
                {
                    // Time went back or the pose is broken: start the model afresh.
                    self.tracker.reset();
                    self.included.clear();
                    let _ = self
                        .tracker
                        .step(view.tick, &view.own.pose, view.detections);
                }
                self.tracker
                    .tracks()
                    .iter()
                    .filter(|t| t.seen_at(view.tick))
                    .map(|t| Candidate {
                        key: u32::from(t.id),
                        state: ObjectState::of_track(t),
                        // On air the object keeps the camera's id of the detection behind it
                        // (the simulator's key to ground truth); the track id stays inside.
                        object: t.to_object(&view.own.pose, t.tag),
                    })
                    .collect()
            }
        }
    }

    /// Whether the sensor-information container is due at `tick` under the periodic rule.
    fn sensor_info_due(&self, tick: u32) -> bool {
        let period = self.config.sensor_info_period_ms / TICK_MS;
        self.config.sensor_info == SensorInfoRule::Periodic
            && self
                .last_sensor_info
                .is_none_or(|last| tick.saturating_sub(last) >= period)
    }
}

impl Protocol for Etsi {
    fn reads_received_messages(&self) -> bool {
        // DCC measures the busy ratio from what the vehicle hears.
        self.dcc.is_some()
    }

    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        let t = view.tick;
        let c = self.config;
        if let Some(dcc) = self.dcc.as_mut() {
            dcc.observe(view);
        }
        // Perception runs from the first tick; the CP service from its staggered start.
        let candidates = self.candidates(view);
        let span = if c.stagger {
            c.max_period_ms / TICK_MS
        } else {
            1
        };
        let start = *self
            .start
            .get_or_insert_with(|| t + start_offset(self.seed, view.own.station, span));
        if t < start {
            return None;
        }
        let period_ticks = c.generation_period_ms / TICK_MS;
        if self
            .last_check
            .is_some_and(|check| t.saturating_sub(check) < period_ticks)
        {
            return None;
        }
        if let (Some(dcc), Some(last)) = (self.dcc.as_ref(), self.last_cpm) {
            let interval = dcc.interval_ticks(c.generation_period_ms, c.max_period_ms);
            if t.saturating_sub(last) < interval {
                return None;
            }
        }
        self.last_check = Some(t);
        // Forget objects whose last inclusion is older than the age rule: if seen again they
        // are selected anyway, so this only bounds the memory.
        let age_ticks = c.max_object_age_ms / TICK_MS;
        self.included
            .retain(|_, inc| t.saturating_sub(inc.tick) <= age_ticks);

        let group = c.vru_group && self.vru_group_due(&candidates, t, 0);
        let mut chosen: Vec<bool> = candidates
            .iter()
            .map(|cand| {
                if c.vru_group && cand.is_vru() {
                    group
                } else {
                    self.selected(self.included.get(&cand.key), &cand.state, t, 0)
                }
            })
            .collect();
        let max_ticks = c.max_period_ms / TICK_MS;
        let time_due = self
            .last_cpm
            .is_none_or(|last| t.saturating_sub(last) >= max_ticks);
        let sensor_due = self.sensor_info_due(t);
        if !time_due && !sensor_due && !chosen.contains(&true) {
            return None;
        }
        if self.lookahead {
            let ahead_ms = c.generation_period_ms;
            let dt_s = ahead_ms as f32 / 1000.0;
            let group_next = c.vru_group && !group && self.vru_group_due(&candidates, t, ahead_ms);
            for (cand, pick) in candidates.iter().zip(chosen.iter_mut()) {
                if *pick {
                    continue;
                }
                *pick = if c.vru_group && cand.is_vru() {
                    group_next
                } else {
                    let last = self.included.get(&cand.key);
                    self.selected(last, &cand.state.predicted(dt_s), t, ahead_ms)
                };
            }
        }
        for (cand, pick) in candidates.iter().zip(&chosen) {
            if *pick {
                self.included.insert(
                    cand.key,
                    Included {
                        tick: t,
                        state: cand.state,
                    },
                );
            }
        }
        self.last_cpm = Some(t);
        let sensor_info = match c.sensor_info {
            SensorInfoRule::Periodic => {
                if sensor_due {
                    self.last_sensor_info = Some(t);
                }
                sensor_due
            }
            SensorInfoRule::WithOtherCpm => self.sensor_info_clock.take(t),
        };
        let objects = candidates
            .iter()
            .zip(&chosen)
            .filter(|(_, pick)| **pick)
            .map(|(cand, _)| &cand.object);
        Some(build_cpm(view, sensor_info, objects))
    }
}
