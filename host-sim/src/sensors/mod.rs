//! The roof cameras of connected vehicles: what each one sees, with occlusion, and what its
//! detector reports.
//!
//! [`SensingWorld::new`] indexes the map's static obstacles once; [`SensingWorld::update`] indexes
//! the agents of a tick; [`SensingWorld::sense`] then answers, for one observer, the objects its
//! cameras detect, as [`Detection`]s carrying the firmware's [`PerceivedObject`] in the observer's
//! vehicle frame. `sense` takes `&self`, so all observers of a tick can be sensed in parallel; each
//! call's randomness comes only from the RNG passed in (see [`sensing_rng`]), so a parallel run
//! equals a sequential one.
//!
//! Visibility follows Artery's FoV sensor ([`occlusion`]); detection probability and noise are
//! our stand-in for YOLOv3 ([`detection`]).

mod camera;
pub mod detection;
mod geometry;
pub mod grid;
mod horizon;
pub mod occlusion;
mod standing;
mod validate;
mod world_index;

use std::cell::RefCell;

use civs_firmware::messages::{ObjectClass, PerceivedObject};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use camera::{Camera, CameraConfig};
pub use detection::{DetectionModel, NoiseModel};
pub use geometry::{fast_atan2, segments_intersect, wrap_angle};
pub use validate::SensorConfigError;
pub use world_index::SensingWorld;

use crate::world::Agent;
use occlusion::ShapeId;

/// What a detection really is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Truth {
    /// A road user, by [`Agent::id`].
    Agent(u32),
    /// A piece of street furniture, by its index in `Map::obstacles`.
    Obstacle(usize),
}

impl Truth {
    /// The observer's track id of this object (ETSI `objectID`): stable for the whole run and the
    /// same for every observer, so protocols can follow tracks. Road users get `id mod 2¹⁵`,
    /// obstacles `2¹⁵ + index mod 2¹⁵` (ids repeat only after 32 768 road users).
    pub fn track_id(self) -> u16 {
        match self {
            Truth::Agent(id) => (id & 0x7fff) as u16,
            Truth::Obstacle(index) => 0x8000 | (index & 0x7fff) as u16,
        }
    }
}

/// An object some camera has line of sight to (before the detector's draw).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Visibility {
    /// What it is.
    pub truth: Truth,
    /// Visible outline corners / outline corners (0 < share ≤ 1).
    pub visible_share: f32,
    /// Distance from the sensor to the object's centre, metres.
    pub distance_m: f32,
}

/// One detected object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// What it really is.
    pub truth: Truth,
    /// What the detector reports, in the observer's vehicle frame, with noise.
    pub object: PerceivedObject,
    /// Visible outline corners / outline corners.
    pub visible_share: f32,
    /// The detection probability it was drawn with (Eq. D1); `object.confidence` is this in %.
    pub probability: f32,
    /// True distance from the sensor to the object's centre, metres.
    pub distance_m: f32,
}

/// The RNG for observer `observer`'s sensing at `tick` of a run seeded `seed`: a function of the
/// three numbers only, so sensing in any order or on any thread draws the same values.
pub fn sensing_rng(seed: u64, tick: u32, observer: u32) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e45_0b5e_c0de_0001);
    rng.set_stream(((tick as u64) << 32) | observer as u64);
    rng
}

thread_local! {
    static SCRATCH: RefCell<world_index::Scratch> = RefCell::new(world_index::Scratch::default());
}

impl SensingWorld {
    /// Every object the observer `ego`'s cameras have line of sight to (fast path), in a fixed
    /// order: road users in the order given to [`update`](Self::update), then obstacles by index.
    pub fn visibility(&self, ego: &Agent, cfg: &CameraConfig) -> Vec<Visibility> {
        SCRATCH.with(|s| {
            let s = &mut *s.borrow_mut();
            self.visibility_indexed(ego, cfg, s);
            s.visible.clone()
        })
    }

    /// What `ego`'s cameras detect this tick: each visible object is detected with probability
    /// [`DetectionModel::probability`] (one uniform draw), then reported with noise (four normal
    /// draws, [`NoiseModel::draw`]), in the order of [`visibility`](Self::visibility).
    pub fn sense(&self, ego: &Agent, cfg: &CameraConfig, rng: &mut impl Rng) -> Vec<Detection> {
        SCRATCH.with(|s| {
            let s = &mut *s.borrow_mut();
            self.visibility_indexed(ego, cfg, s);
            self.detect(ego, cfg, &s.visible, &s.visible_ids, rng)
        })
    }

    /// The detector's draws on `visible` (see [`sense`](Self::sense)).
    fn detect(
        &self,
        ego: &Agent,
        cfg: &CameraConfig,
        visible: &[Visibility],
        ids: &[ShapeId],
        rng: &mut impl Rng,
    ) -> Vec<Detection> {
        let mut out = Vec::with_capacity(visible.len());
        for (&v, &id) in visible.iter().zip(ids) {
            let p = cfg.detection.probability(v.distance_m, v.visible_share);
            if rng.gen::<f32>() >= p {
                continue;
            }
            let noise = cfg.noise.draw(v.distance_m, rng);
            let Some(truth) = self.true_object_of(ego, id, v.truth) else {
                continue;
            };
            let object = PerceivedObject {
                ahead: truth.ahead + noise.ahead_m,
                left: truth.left + noise.left_m,
                heading: wrap_angle(truth.heading + noise.heading_rad),
                speed: (truth.speed + noise.speed_mps).max(0.0),
                confidence: (p * 100.0).round().clamp(0.0, 100.0) as u8,
                ..truth
            };
            out.push(Detection {
                truth: v.truth,
                object,
                visible_share: v.visible_share,
                probability: p,
                distance_m: v.distance_m,
            });
        }
        out
    }
}

/// The firmware class of an obstacle's detection (street furniture only; buildings are never
/// targets).
pub(crate) const FURNITURE: ObjectClass = ObjectClass::StaticObstacle;
