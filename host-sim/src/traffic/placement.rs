//! Initial placement of the road vehicles: spread over the lanes, at rest, with safe gaps.
//!
//! Vehicles are taken longest first, in a random order (from the run's RNG) among equal
//! lengths; each goes to the lane with the
//! most free length left, counting [`INITIAL_GAP_M`] behind every vehicle. A lane's vehicles are
//! then spread evenly between its stop line (less [`STOP_BACKOFF_M`]) and its release point
//! ([`Junctions::release_at`]), so no one starts inside a junction box.

use rand::seq::SliceRandom;
use rand::Rng;

use super::geometry::Path;
use super::junction::{Junctions, STOP_BACKOFF_M};
use super::{BuiltinTrafficError, CAR_SIZE_M};

/// Least initial gap between vehicles, metres: IDM's s0 = 2 m plus the queue slack of
/// [`driving::QUEUE_SLACK_M`](super::driving::QUEUE_SLACK_M), the gap the junction room
/// accounting counts, so a lane filled at the start is exactly "full".
pub const INITIAL_GAP_M: f32 = 2.5;

fn usable(junctions: &Junctions, lane: usize) -> f32 {
    junctions.capacity(lane)
}

/// For each vehicle (by its size class in [`Junctions::classes`]), its lane and front position
/// on it. A lane's vehicles take `length + gap + class extra` each
/// ([`Junctions::extra_claim`]), the accounting the junction room check uses.
pub fn place(
    lanes: &[Path],
    junctions: &Junctions,
    classes: &[usize],
    rng: &mut impl Rng,
) -> Result<Vec<(usize, f32)>, BuiltinTrafficError> {
    let lengths: Vec<f32> = classes.iter().map(|&c| junctions.classes[c].0).collect();
    let mut order: Vec<usize> = (0..lengths.len()).collect();
    order.shuffle(rng);
    // Longest first (stable, so equal ones keep the random order): big vehicles find a lane
    // before the small ones have fragmented the free length.
    order.sort_by(|&a, &b| lengths[b].total_cmp(&lengths[a]));
    let mut used = vec![0.0f32; lanes.len()];
    let mut assigned: Vec<Vec<usize>> = vec![Vec::new(); lanes.len()];
    for (placed, &v) in order.iter().enumerate() {
        let need = |l: usize| lengths[v] + INITIAL_GAP_M + junctions.extra_claim(l, classes[v]);
        let best = (0..lanes.len())
            .map(|l| (l, usable(junctions, l) - used[l]))
            .filter(|&(l, free)| free >= need(l))
            .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)));
        let Some((l, _)) = best else {
            let car_capacity = (0..lanes.len())
                .map(|l| (usable(junctions, l).max(0.0) / (CAR_SIZE_M.0 + INITIAL_GAP_M)) as usize)
                .sum();
            return Err(BuiltinTrafficError::TooManyVehicles {
                requested: lengths.len(),
                placed,
                car_capacity,
                gap_m: INITIAL_GAP_M,
            });
        };
        used[l] += need(l);
        assigned[l].push(v);
    }
    let mut spots = vec![(0usize, 0.0f32); lengths.len()];
    for (l, list) in assigned.iter().enumerate() {
        if list.is_empty() {
            continue;
        }
        let extra = (usable(junctions, l) - used[l]) / list.len() as f32;
        // The first one stands at its own stop line; each later one a gap behind the one ahead.
        let mut front = junctions.stop_line[l][classes[list[0]]] - STOP_BACKOFF_M - extra * 0.5;
        for &v in list {
            spots[v] = (l, front);
            front -= lengths[v] + INITIAL_GAP_M + extra;
        }
    }
    Ok(spots)
}
