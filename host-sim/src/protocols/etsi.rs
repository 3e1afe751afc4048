//! ETSI CPM generation rules, with the optional look-ahead.
//!
//! Implemented from ETSI TR 103 562 V2.1.1 §4.3 / §6.1 and TS 103 324 §6.1 (the rules as
//! Thandavarayan, Sepulcre and Gozalvez, "Generation of Cooperative Perception Messages for
//! Connected and Automated Vehicles", IEEE TVT 2020, state and evaluate them):
//!
//! - The CP service checks every `T_GenCpm` (`generation_period_ms`, 100 ms ≤ T_GenCpm ≤
//!   1000 ms) whether a CPM is generated.
//! - At a check, a perceived object is *selected for inclusion* when
//!   1. it is new (its track id was not included before, or not within `max_object_age_ms`);
//!   2. its reference point moved more than `position_threshold_m` (4 m) since it was last
//!      included;
//!   3. its ground speed changed by more than `speed_threshold_mps` (0.5 m/s);
//!   4. the orientation of its velocity changed by more than `heading_threshold_deg` (4°);
//!   5. more than `max_object_age_ms` (1 s) passed since it was last included.
//!
//!   All comparisons are strict ("exceeds"), against the state *as last included*.
//! - A CPM is generated when at least one object is selected, or when `T_GenCpmMax`
//!   (`max_period_ms`, 1000 ms) has passed since the last CPM (then possibly without objects).
//!   Never more often than `T_GenCpm`.
//! - Look-ahead (Thandavarayan et al., §IV-B): when a CPM is generated, it also includes every
//!   object that, moving at constant velocity, would be selected at the next check (one
//!   `T_GenCpm` later) — so those objects do not trigger a CPM of their own right after.
//!
//! Positions and headings are compared in the world frame (the ETSI reference point is absolute),
//! computed from the OBU's own pose and the object's vehicle-frame report, as a real OBU does.

use std::collections::BTreeMap;

use civs_firmware::messages::{Cpm, PerceivedObject};
use serde::{Deserialize, Serialize};

use super::{build_cpm, ObuView, Protocol, ProtocolError, SensorInfoClock, TICK_MS};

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
    /// Time since last inclusion that selects an object, ms (default 1000).
    pub max_object_age_ms: u32,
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
        }
    }
}

impl EtsiConfig {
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
        let age = self.max_object_age_ms;
        if age == 0 || !age.is_multiple_of(TICK_MS) {
            return Err(bad(
                "max_object_age_ms",
                age.to_string(),
                "a multiple of 100, at least 100",
            ));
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
        Ok(())
    }
}

/// An object's state in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ObjectState {
    x: f32,
    y: f32,
    speed: f32,
    heading: f32,
}

impl ObjectState {
    fn of(view: &ObuView<'_>, object: &PerceivedObject) -> Self {
        let (x, y) = view.own.pose.to_world(object.ahead, object.left);
        ObjectState {
            x,
            y,
            speed: object.speed,
            heading: view.own.pose.heading + object.heading,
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

/// What the vehicle last included of one track.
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

/// The ETSI rules for one vehicle.
#[derive(Clone, Debug)]
pub struct Etsi {
    config: EtsiConfig,
    lookahead: bool,
    /// Last inclusion per track id.
    included: BTreeMap<u16, Included>,
    last_check: Option<u32>,
    last_cpm: Option<u32>,
    sensor_info: SensorInfoClock,
}

impl Etsi {
    /// The plain ETSI rules (`lookahead = false`) or the look-ahead variant.
    pub fn new(config: EtsiConfig, lookahead: bool) -> Result<Self, ProtocolError> {
        config.validate()?;
        Ok(Etsi {
            config,
            lookahead,
            included: BTreeMap::new(),
            last_check: None,
            last_cpm: None,
            sensor_info: SensorInfoClock::default(),
        })
    }

    /// Whether an object in `now` state, last included as `last`, is selected `ahead_ms` from
    /// now (0 for the present check).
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
        let turned = angle_difference(now.heading, last.state.heading)
            .abs()
            .to_degrees();
        elapsed_ms > c.max_object_age_ms
            || moved > c.position_threshold_m
            || (now.speed - last.state.speed).abs() > c.speed_threshold_mps
            || turned > c.heading_threshold_deg
    }
}

impl Protocol for Etsi {
    fn reads_received_messages(&self) -> bool {
        false
    }

    fn decide(&mut self, view: &ObuView<'_>) -> Option<Cpm> {
        let period_ticks = self.config.generation_period_ms / TICK_MS;
        let t = view.tick;
        if self
            .last_check
            .is_some_and(|c| t.saturating_sub(c) < period_ticks)
        {
            return None;
        }
        self.last_check = Some(t);
        // Forget tracks whose last inclusion is older than the age rule: if seen again they are
        // selected anyway, so this only bounds the memory.
        let age_ticks = self.config.max_object_age_ms / TICK_MS;
        self.included
            .retain(|_, inc| t.saturating_sub(inc.tick) <= age_ticks);

        let states: Vec<ObjectState> = view
            .detections
            .iter()
            .map(|o| ObjectState::of(view, o))
            .collect();
        let mut chosen: Vec<bool> = view
            .detections
            .iter()
            .zip(&states)
            .map(|(o, s)| self.selected(self.included.get(&o.id), s, t, 0))
            .collect();
        let max_ticks = self.config.max_period_ms / TICK_MS;
        let time_due = self
            .last_cpm
            .is_none_or(|last| t.saturating_sub(last) >= max_ticks);
        if !time_due && !chosen.contains(&true) {
            return None;
        }
        if self.lookahead {
            let dt_s = self.config.generation_period_ms as f32 / 1000.0;
            for ((o, s), pick) in view.detections.iter().zip(&states).zip(chosen.iter_mut()) {
                if !*pick {
                    let last = self.included.get(&o.id);
                    *pick = self.selected(
                        last,
                        &s.predicted(dt_s),
                        t,
                        self.config.generation_period_ms,
                    );
                }
            }
        }
        for ((o, s), pick) in view.detections.iter().zip(&states).zip(&chosen) {
            if *pick {
                self.included.insert(o.id, Included { tick: t, state: *s });
            }
        }
        self.last_cpm = Some(t);
        let sensor_info = self.sensor_info.take(t);
        let objects = view
            .detections
            .iter()
            .zip(&chosen)
            .filter(|(_, pick)| **pick)
            .map(|(o, _)| o);
        Some(build_cpm(view, sensor_info, objects))
    }
}
