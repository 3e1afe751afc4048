//! The circular projection (paper §III, Fig. 2, Table I): the field of view split into 5 × 3
//! cells, each given one of the 13 categories of Table I.
//!
//! # Geometry
//! The field of view is the half-plane ahead of the ego (`fov_half_angle_rad` = π/2 either side
//! of the heading), cut into [`SLICES`] angular slices of 36° and [`RINGS`] range rings of
//! `ring_width_m` = 25 m out to 75 m. Slice 0 is the rightmost, starting at heading − 90° and
//! counting counter-clockwise; cell = `ring * SLICES + slice`. A point belongs to slice `j` when
//! its bearing lies in `[−90° + 36°·j, −90° + 36°·(j+1))` (bearing +90° itself belongs to slice 4)
//! and to ring `k` when its range lies in `[25·k, 25·(k+1))` m. Points outside, and points with a
//! non-finite coordinate, are ignored. The ego's own position has bearing 0 (slice 2, ring 0).
//! Bearings use micromath's `atan2` (error ≤ 0.003 rad), so points within 0.2° of a slice edge may
//! fall either side — identically on host and target.
//!
//! # Cell state, per tick
//! - **Occupied**: the centre of a local detection lies in the cell (any number of them).
//! - **Occluded**: not Occupied, and the union of the angular shadows of the detections whose
//!   nearest corner is nearer than the cell's mid-radius (37.5 m for ring 1) covers at least
//!   `occlusion_min_share` (default ½) of the cell's 36°. A detection's shadow is the interval
//!   between its extreme corner bearings (measured from its centre's bearing, so outlines behind
//!   the ego that straddle ±180° shadow only the narrow interval around 180°). An outline that
//!   contains or touches the ego, or is centred on it, shadows all bearings from range 0. Only
//!   the first [`MAX_OBJECTS`](crate::config::MAX_OBJECTS) detections with finite outlines cast
//!   shadows; detections whose centre lies outside the view still do. A cell with no shadow at
//!   all is never Occluded, whatever the share.
//! - **Empty**: neither.
//! - **BSM flag**: a received BSM's or CPM's sender position lies in the cell (a CPM carries the
//!   sender's station data, so its sender counts as a BSM sender).
//! - **CPM flag**: a received CPM's sender position lies in the cell.
//! - **CPM-object flag**: an object reported in a received CPM lies in the cell (its position,
//!   given in the sender's frame, is taken to the world frame by the sender's pose, then to the
//!   ego frame).
//!
//! Messages from the ego's own station id are ignored (a station does not hear itself).
//! [`CellState::category`] turns the state into a Table I category.

mod category;
mod occlusion;
mod sector;

pub use category::{Category, CellState, Local};

use crate::config::{ObuConfig, CELLS, RINGS, SLICES};
use crate::messages::{Bsm, Cpm, PerceivedObject};

use occlusion::{covered_width, shadows_of};
use sector::Sector;

/// Received objects taken to the ego's frame at once (see `project_states`).
const LANES: usize = 8;

/// The state of every cell this tick (see the module docs for the rules).
pub fn project_states<'c>(
    config: &ObuConfig,
    ego: &Bsm,
    detections: &[PerceivedObject],
    bsms: &[Bsm],
    cpms: impl IntoIterator<Item = &'c Cpm>,
) -> [CellState; CELLS] {
    let sector = Sector::new(config);
    let mut cells = [CellState::default(); CELLS];
    let mut mark = |cell: Option<usize>, set: &dyn Fn(&mut CellState)| {
        if let Some(state) = cell.and_then(|c| cells.get_mut(c)) {
            set(state);
        }
    };
    // Every received position goes through the ego's frame: its sine and cosine once.
    let ego_frame = ego.pose.frame();
    let ego_cell_of_world = |x: f32, y: f32| {
        let (ahead, left) = ego_frame.to_local(x, y);
        sector.cell_of(ahead, left)
    };

    for d in detections {
        mark(sector.cell_of(d.ahead, d.left), &|s| {
            s.local = Local::Occupied
        });
    }
    for b in bsms.iter().filter(|b| b.station != ego.station) {
        mark(ego_cell_of_world(b.pose.x, b.pose.y), &|s| s.bsm = true);
    }
    for c in cpms.into_iter().filter(|c| c.station != ego.station) {
        mark(ego_cell_of_world(c.pose.x, c.pose.y), &|s| {
            s.bsm = true;
            s.cpm = true;
        });
        // Most reported objects lie beyond the rings: first, without a branch and eight objects
        // at a time in arrays of one coordinate each (so that the compiler computes them in
        // vector registers), each object's ego-frame point and whether it can be in a cell
        // (within the outer ring and not the ego reported back to itself, which is no object of
        // its surroundings); then the cells of those only. The same arithmetic, in the same
        // order, as `cell_of` on each object alone, so the same cells.
        let sender = c.pose.frame();
        let r = config.self_report_radius_m;
        for chunk in c.objects.chunks(LANES) {
            let mut ahead_in = [0.0f32; LANES];
            let mut left_in = [0.0f32; LANES];
            for ((a, l), o) in ahead_in.iter_mut().zip(left_in.iter_mut()).zip(chunk) {
                *a = o.ahead;
                *l = o.left;
            }
            let mut points = [(0.0f32, 0.0f32); LANES];
            let mut keep = [false; LANES];
            for (((point, keep), &a), &l) in points
                .iter_mut()
                .zip(keep.iter_mut())
                .zip(&ahead_in)
                .zip(&left_in)
            {
                let (x, y) = sender.to_world(a, l);
                let (dx, dy) = (x - ego.pose.x, y - ego.pose.y);
                let (ahead, left) = ego_frame.to_local(x, y);
                let inside = sector.within_rings(ahead * ahead + left * left);
                let self_report = dx * dx + dy * dy <= r * r;
                *point = (ahead, left);
                *keep = inside & !self_report;
            }
            // Padding lanes past the chunk's objects are never marked.
            for (&(ahead, left), _) in points.iter().zip(keep).take(chunk.len()).filter(|p| p.1) {
                mark(sector.cell_of(ahead, left), &|s| s.cpm_object = true);
            }
        }
    }

    let shadows = shadows_of(detections);
    for ring in 0..RINGS {
        let mid_sq = sector.mid_radius_sq(ring);
        for slice in 0..SLICES {
            let Some(state) = cells.get_mut(ring * SLICES + slice) else {
                continue;
            };
            if state.local == Local::Occupied {
                continue;
            }
            let (a, b) = sector.slice_bounds(slice);
            let covered = covered_width(&shadows, a, b, mid_sq);
            if covered > 0.0 && covered >= config.occlusion_min_share * (b - a) {
                state.local = Local::Occluded;
            }
        }
    }
    cells
}

/// The Table I category of every cell this tick.
pub fn project<'c>(
    config: &ObuConfig,
    ego: &Bsm,
    detections: &[PerceivedObject],
    bsms: &[Bsm],
    cpms: impl IntoIterator<Item = &'c Cpm>,
) -> [Category; CELLS] {
    project_states(config, ego, detections, bsms, cpms).map(|s| s.category())
}
