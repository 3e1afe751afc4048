//! V2X messages: the Basic Safety Message, the Cooperative Perception Message and what it carries.
//!
//! Frames: the *world frame* has x east, y north, metres, and headings in radians
//! counter-clockwise from +x. The *vehicle frame* of a station has x ahead, y to its left.
//! A perceived object is given in the vehicle frame of whoever perceived it, as the ETSI CPM
//! gives objects relative to the sending station.

use heapless::Vec;
use serde::{Deserialize, Serialize};

use crate::config::{ObuConfig, MAX_OBJECTS};

/// A station (vehicle) identifier, as in the ETSI `StationID`.
pub type StationId = u32;

/// The class of a road user or obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ObjectClass {
    /// A passenger car (connected or not).
    Car,
    /// A bus.
    Bus,
    /// A truck.
    Truck,
    /// A bicycle with its rider.
    Bicycle,
    /// A pedestrian.
    Pedestrian,
    /// A static obstacle: tree, pole, traffic sign, bus stop.
    StaticObstacle,
}

/// The two actions of the paper's agent on its CPM (a message-level fact, so that the wire
/// format can name it without depending on the decision that takes it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Action {
    /// Broadcast the CPM this tick.
    Transmit,
    /// Do not broadcast it.
    Discard,
}

/// Position and heading in the world frame.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// East, metres.
    pub x: f32,
    /// North, metres.
    pub y: f32,
    /// Radians counter-clockwise from east.
    pub heading: f32,
}

impl Pose {
    /// The world-frame point of a point given in this pose's vehicle frame.
    pub fn to_world(&self, ahead: f32, left: f32) -> (f32, f32) {
        self.frame().to_world(ahead, left)
    }

    /// The vehicle-frame point (ahead, left) of a world-frame point.
    pub fn to_local(&self, x: f32, y: f32) -> (f32, f32) {
        self.frame().to_local(x, y)
    }

    /// This pose with its heading's sine and cosine computed once, for many points.
    pub fn frame(&self) -> Frame {
        let (sin, cos) = sin_cos(self.heading);
        Frame {
            x: self.x,
            y: self.y,
            sin,
            cos,
        }
    }
}

/// A [`Pose`] with `sin_cos(heading)` computed once: the same results as the pose's own
/// conversions, point after point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    x: f32,
    y: f32,
    sin: f32,
    cos: f32,
}

impl Frame {
    /// The world-frame point of a point given in the vehicle frame.
    pub fn to_world(&self, ahead: f32, left: f32) -> (f32, f32) {
        let (s, c) = (self.sin, self.cos);
        (self.x + c * ahead - s * left, self.y + s * ahead + c * left)
    }

    /// The vehicle-frame point (ahead, left) of a world-frame point.
    pub fn to_local(&self, x: f32, y: f32) -> (f32, f32) {
        let (s, c) = (self.sin, self.cos);
        let (dx, dy) = (x - self.x, y - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }
}

/// `(sin, cos)` through micromath, so host and target compute the same bits.
pub fn sin_cos(angle: f32) -> (f32, f32) {
    // Called through the trait explicitly: on the host `f32::sin` (libm) would win method
    // resolution and give different bits from the target.
    (micromath::F32Ext::sin(angle), micromath::F32Ext::cos(angle))
}

/// Basic Safety Message: a connected vehicle's own state, broadcast at 10 Hz.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bsm {
    /// Sender.
    pub station: StationId,
    /// Tick (100 ms) at which it was generated.
    pub tick: u32,
    /// Sender's pose in the world frame.
    pub pose: Pose,
    /// Speed, m/s.
    pub speed: f32,
    /// Longitudinal acceleration, m/s².
    pub acceleration: f32,
}

/// One object in a CPM or in the local detection list, relative to the observer.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerceivedObject {
    /// The observer's track identifier (ETSI `objectID`), stable while the object is tracked.
    pub id: u16,
    /// Class of the object.
    pub class: ObjectClass,
    /// Metres ahead of the observer (its vehicle frame).
    pub ahead: f32,
    /// Metres to the observer's left.
    pub left: f32,
    /// Heading relative to the observer's heading, radians.
    pub heading: f32,
    /// Speed over ground, m/s.
    pub speed: f32,
    /// Extent along its heading, metres.
    pub length: f32,
    /// Extent across its heading, metres.
    pub width: f32,
    /// Detection confidence, percent (0–100).
    pub confidence: u8,
}

impl PerceivedObject {
    /// The four corners of the object's outline in the observer's vehicle frame, counter-clockwise.
    pub fn corners(&self) -> [(f32, f32); 4] {
        let (s, c) = sin_cos(self.heading);
        let (hl, hw) = (self.length * 0.5, self.width * 0.5);
        let corner = |a: f32, b: f32| (self.ahead + c * a - s * b, self.left + s * a + c * b);
        [
            corner(hl, hw),
            corner(-hl, hw),
            corner(-hl, -hw),
            corner(hl, -hw),
        ]
    }
}

/// The bounded list of perceived objects a CPM (or a sensor frame) carries.
pub type ObjectList = Vec<PerceivedObject, MAX_OBJECTS>;

/// Cooperative Perception Message: the sender's state and the objects its own sensors perceive.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cpm {
    /// Sender.
    pub station: StationId,
    /// Tick (100 ms) at which it was generated.
    pub tick: u32,
    /// Sender's pose in the world frame (the CPM's station data container).
    pub pose: Pose,
    /// Sender's speed, m/s.
    pub speed: f32,
    /// Whether the sensor-information container is included (once a second).
    pub sensor_info: bool,
    /// Perceived objects, relative to the sender.
    pub objects: ObjectList,
}

/// The CPMs an OBU received in one tick, in order: its own copies, or references to CPMs held
/// elsewhere (a host simulating many OBUs hands each one references into the tick's CPMs instead
/// of a copy of every one it received).
#[derive(Clone, Copy, Debug)]
pub enum Cpms<'a> {
    /// The CPMs themselves.
    Slice(&'a [Cpm]),
    /// References to them.
    Refs(&'a [&'a Cpm]),
}

impl Default for Cpms<'_> {
    fn default() -> Self {
        Cpms::Slice(&[])
    }
}

impl<'a> Cpms<'a> {
    /// How many.
    pub fn len(self) -> usize {
        match self {
            Cpms::Slice(s) => s.len(),
            Cpms::Refs(r) => r.len(),
        }
    }

    /// Whether there are none.
    pub fn is_empty(self) -> bool {
        self.len() == 0
    }

    /// The CPMs in order.
    pub fn iter(self) -> CpmsIter<'a> {
        match self {
            Cpms::Slice(s) => CpmsIter::Slice(s.iter()),
            Cpms::Refs(r) => CpmsIter::Refs(r.iter()),
        }
    }
}

impl<'a> From<&'a [Cpm]> for Cpms<'a> {
    fn from(s: &'a [Cpm]) -> Self {
        Cpms::Slice(s)
    }
}

impl<'a> From<&'a [&'a Cpm]> for Cpms<'a> {
    fn from(r: &'a [&'a Cpm]) -> Self {
        Cpms::Refs(r)
    }
}

impl<'a> IntoIterator for Cpms<'a> {
    type Item = &'a Cpm;
    type IntoIter = CpmsIter<'a>;
    fn into_iter(self) -> CpmsIter<'a> {
        self.iter()
    }
}

/// The iterator of [`Cpms::iter`].
#[derive(Clone, Debug)]
pub enum CpmsIter<'a> {
    /// Over copies.
    Slice(core::slice::Iter<'a, Cpm>),
    /// Over references.
    Refs(core::slice::Iter<'a, &'a Cpm>),
}

impl<'a> Iterator for CpmsIter<'a> {
    type Item = &'a Cpm;

    #[inline]
    fn next(&mut self) -> Option<&'a Cpm> {
        match self {
            CpmsIter::Slice(i) => i.next(),
            CpmsIter::Refs(i) => i.next().copied(),
        }
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        match self {
            CpmsIter::Slice(i) => i.size_hint(),
            CpmsIter::Refs(i) => i.size_hint(),
        }
    }
}

impl ExactSizeIterator for CpmsIter<'_> {}

impl Cpm {
    /// Size on air, bytes: header + per object (+ per sensor description, once a second),
    /// `DESIGN.md` §1. Saturates rather than overflows for absurd configured sizes.
    pub fn size_bytes(&self, config: &ObuConfig) -> u32 {
        let objects = self.objects.len() as u32;
        let sensors = if self.sensor_info {
            config
                .cpm_sensor_descriptions
                .saturating_mul(config.cpm_sensor_info_bytes)
        } else {
            0
        };
        config
            .cpm_header_bytes
            .saturating_add(objects.saturating_mul(config.cpm_object_bytes))
            .saturating_add(sensors)
    }
}
