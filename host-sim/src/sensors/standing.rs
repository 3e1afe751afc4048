//! The static half of an observer's view, kept for an observer that stands still.
//!
//! What the buildings and street furniture give an observer — the building horizon with the
//! cameras' reach, and the static outlines that survive it as occluders and targets — depends
//! only on the observer's pose and camera rig, never on the other road users. A vehicle waiting
//! at a junction or in a queue (about a fifth of the vehicle-ticks of a dense run) has the same
//! pose, bit for bit, tick after tick; its static half is computed once and reused, and only the
//! road users are indexed again. A reuse needs the same observer id, the same pose bits and the
//! same cameras, so it gives exactly what computing afresh gives.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use super::camera::Camera;
use super::horizon::Horizon;
use super::occlusion::{Occluder, ShapeId};
use crate::world::Agent;

/// Slots of the store: observer `id` goes to slot `id mod SLOTS` (two observers standing at the
/// same time in one slot only evict each other: a recomputation, never a different answer).
const SLOTS: usize = 1024;

/// The pose and cameras a static view was computed for.
#[derive(Clone, Debug, PartialEq)]
struct Key {
    observer: u32,
    /// `x`, `y`, heading: bits, so equal means identical.
    pose: [u32; 3],
    cameras: Vec<Camera>,
}

impl Key {
    fn matches(&self, ego: &Agent, cameras: &[Camera]) -> bool {
        self.observer == ego.id && self.pose == pose_bits(ego) && self.cameras == cameras
    }
}

fn pose_bits(ego: &Agent) -> [u32; 3] {
    [
        ego.pose.x.to_bits(),
        ego.pose.y.to_bits(),
        ego.pose.heading.to_bits(),
    ]
}

/// One observer's static half of the view.
#[derive(Clone)]
pub(super) struct StaticView {
    key: Key,
    /// The building horizon with the reach of the cameras set.
    pub horizon: Horizon,
    /// The static outlines kept as occluders, with their bins.
    pub items: Vec<(Occluder, Option<(i64, i64)>)>,
    /// Those of them that are targets (street furniture).
    pub targets: Vec<ShapeId>,
}

/// The static views of standing observers, shared by the threads sensing a tick.
pub(super) struct StaticViews {
    slots: Vec<Mutex<Option<Box<StaticView>>>>,
    reused: AtomicU64,
}

impl Default for StaticViews {
    fn default() -> Self {
        StaticViews {
            slots: (0..SLOTS).map(|_| Mutex::new(None)).collect(),
            reused: AtomicU64::new(0),
        }
    }
}

/// A clone starts empty: the store is a cache.
impl Clone for StaticViews {
    fn clone(&self) -> Self {
        StaticViews::default()
    }
}

impl std::fmt::Debug for StaticViews {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StaticViews")
            .field("reused", &self.reused())
            .finish_non_exhaustive()
    }
}

impl StaticViews {
    fn slot(&self, observer: u32) -> std::sync::MutexGuard<'_, Option<Box<StaticView>>> {
        let slot = &self.slots[observer as usize % SLOTS];
        // A panic elsewhere while the slot was held leaves a whole view or the previous one.
        slot.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Copies `ego`'s static view into `horizon`, `items` and `targets` if one was stored for
    /// its pose and `cameras`; true if so (the three are left alone otherwise).
    pub fn restore(
        &self,
        ego: &Agent,
        cameras: &[Camera],
        horizon: &mut Horizon,
        items: &mut Vec<(Occluder, Option<(i64, i64)>)>,
        targets: &mut Vec<ShapeId>,
    ) -> bool {
        let slot = self.slot(ego.id);
        let Some(view) = slot.as_deref().filter(|v| v.key.matches(ego, cameras)) else {
            return false;
        };
        horizon.clone_from(&view.horizon);
        items.clear();
        items.extend_from_slice(&view.items);
        targets.clear();
        targets.extend_from_slice(&view.targets);
        self.reused.fetch_add(1, Ordering::Relaxed);
        true
    }

    /// Stores `ego`'s static view (replacing what its slot held).
    pub fn store(
        &self,
        ego: &Agent,
        cameras: &[Camera],
        horizon: &Horizon,
        items: &[(Occluder, Option<(i64, i64)>)],
        targets: &[ShapeId],
    ) {
        let key = Key {
            observer: ego.id,
            pose: pose_bits(ego),
            cameras: cameras.to_vec(),
        };
        let mut slot = self.slot(ego.id);
        match slot.as_deref_mut() {
            Some(view) => {
                view.key = key;
                view.horizon.clone_from(horizon);
                view.items.clear();
                view.items.extend_from_slice(items);
                view.targets.clear();
                view.targets.extend_from_slice(targets);
            }
            None => {
                *slot = Some(Box::new(StaticView {
                    key,
                    horizon: horizon.clone(),
                    items: items.to_vec(),
                    targets: targets.to_vec(),
                }))
            }
        }
    }

    /// How many observer views reused a stored static half so far.
    pub fn reused(&self) -> u64 {
        self.reused.load(Ordering::Relaxed)
    }
}
