//! The sensing world: static obstacles indexed once, agents indexed per tick, and the two
//! visibility computations (indexed, and the all-pairs reference it must equal).

use std::collections::HashMap;
use std::hint::select_unpredictable;

use civs_firmware::messages::PerceivedObject;

use super::camera::CameraConfig;
use super::geometry::{fast_atan2, segment_hits_outline, wrap_angle};
use super::grid::UniformGrid;
use core::f32::consts::{PI, TAU};

use super::horizon::Horizon;
use super::occlusion::{
    angular_extent_at, bin_range, circle_distance_at, circle_extent_at, is_large, min_distance_at,
    AngularIndex, Cut, Occluder, Offset, ShapeId, OBSTACLE_BIT,
};
use super::standing::StaticViews;
use super::{Truth, Visibility, FURNITURE};
use crate::world::{Agent, Map, Point};

/// Grid cell side for static obstacles and agents, metres.
const GRID_CELL_M: f32 = 30.0;

/// An outline with its bounding circle.
#[derive(Clone, Debug)]
struct Shape {
    outline: Vec<Point>,
    centre: Point,
    radius: f32,
}

impl Shape {
    fn new(outline: Vec<Point>) -> Self {
        let n = outline.len().max(1) as f32;
        let (sx, sy) = outline
            .iter()
            .fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
        let centre = (sx / n, sy / n);
        let radius = outline
            .iter()
            .map(|p| ((p.0 - centre.0).powi(2) + (p.1 - centre.1).powi(2)).sqrt())
            .fold(0.0, f32::max);
        Shape {
            outline,
            centre,
            radius,
        }
    }

    fn bounding_box(&self) -> (Point, Point) {
        let mut lo = (f32::INFINITY, f32::INFINITY);
        let mut hi = (f32::NEG_INFINITY, f32::NEG_INFINITY);
        for p in &self.outline {
            lo = (lo.0.min(p.0), lo.1.min(p.1));
            hi = (hi.0.max(p.0), hi.1.max(p.1));
        }
        (lo, hi)
    }
}

/// A road user's outline (four corners, inline) with its bounding circle.
#[derive(Clone, Copy, Debug)]
struct AgentShape {
    corners: [Point; 4],
    centre: Point,
    radius: f32,
}

/// A borrowed outline with its bounding circle (a static's or an agent's).
#[derive(Clone, Copy)]
struct ShapeRef<'a> {
    outline: &'a [Point],
    centre: Point,
    radius: f32,
}

/// A static obstacle: its outline, whether it is detectable, and its oriented box for reports.
#[derive(Clone, Debug)]
struct StaticShape {
    shape: Shape,
    /// Street furniture is detectable; buildings are not.
    detectable: bool,
    /// Orientation of the outline (positive signed area).
    counter_clockwise: bool,
    /// Oriented box along the first edge: centre, heading, length, width.
    centre: Point,
    heading: f32,
    length: f32,
    width: f32,
}

impl StaticShape {
    fn new(outline: Vec<Point>, detectable: bool) -> Self {
        let shape = Shape::new(outline);
        let (centre, heading, length, width) = oriented_box(&shape.outline);
        let n = shape.outline.len();
        let twice_area: f32 = (0..n)
            .map(|i| {
                let (p, q) = (shape.outline[i], shape.outline[(i + 1) % n]);
                p.0 * q.1 - q.0 * p.1
            })
            .sum();
        StaticShape {
            shape,
            detectable,
            counter_clockwise: twice_area > 0.0,
            centre,
            heading,
            length,
            width,
        }
    }
}

/// The box aligned with the outline's first edge: `(centre, heading, length, width)`.
fn oriented_box(outline: &[Point]) -> (Point, f32, f32, f32) {
    let Some(&first) = outline.first() else {
        return ((0.0, 0.0), 0.0, 0.0, 0.0);
    };
    let second = outline.get(1).copied().unwrap_or(first);
    let heading = (second.1 - first.1).atan2(second.0 - first.0);
    let (s, c) = heading.sin_cos();
    let (mut a0, mut a1, mut b0, mut b1) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    for p in outline {
        let (a, b) = (c * p.0 + s * p.1, -s * p.0 + c * p.1);
        (a0, a1, b0, b1) = (a0.min(a), a1.max(a), b0.min(b), b1.max(b));
    }
    let (am, bm) = ((a0 + a1) * 0.5, (b0 + b1) * 0.5);
    (
        (c * am - s * bm, s * am + c * bm),
        heading,
        a1 - a0,
        b1 - b0,
    )
}

/// The four corners of an agent's outline in the world frame, counter-clockwise.
fn agent_corners(agent: &Agent) -> [Point; 4] {
    let (s, c) = agent.pose.heading.sin_cos();
    let (hl, hw) = (agent.length * 0.5, agent.width * 0.5);
    let (x, y) = (agent.pose.x, agent.pose.y);
    let corner = |a: f32, b: f32| (x + c * a - s * b, y + s * a + c * b);
    [
        corner(hl, hw),
        corner(-hl, hw),
        corner(-hl, -hw),
        corner(hl, -hw),
    ]
}

/// Map geometry indexed for sensing, plus the current tick's agents.
#[derive(Clone, Debug)]
pub struct SensingWorld {
    statics: Vec<StaticShape>,
    static_grid: UniformGrid,
    /// Indices into `statics` of the buildings (for the horizon), furniture left out. A town has
    /// a few dozen, so each observer tests every one's bounding circle directly: cheaper than a
    /// grid query, which lists a building once per cell it overlaps.
    buildings: Vec<u32>,
    agents: Vec<Agent>,
    agent_shapes: Vec<AgentShape>,
    agent_by_id: HashMap<u32, usize>,
    /// No two agents of this tick share an id (so `agent_by_id` inverts the agent index).
    unique_agent_ids: bool,
    agent_grid: UniformGrid,
    /// When `agent_grid` lies on the cells of `static_grid`: its cell `(ix, iy)` is the static
    /// grid's `(ix + dx, iy + dy)`, so one test per cell serves both (see `visibility_indexed`).
    agent_cells_offset: Option<(i64, i64)>,
    max_agent_radius: f32,
    /// The static halves of the views of standing observers.
    static_views: StaticViews,
}

/// Reusable buffers of one thread's visibility queries.
#[derive(Default)]
pub(super) struct Scratch {
    near_agents: Vec<u32>,
    near_statics: Vec<u32>,
    stamps: Stamps,
    items: Vec<(Occluder, Option<(i64, i64)>)>,
    targets: Vec<ShapeId>,
    cameras: Vec<WorldCamera>,
    index: AngularIndex,
    /// The result of the last [`SensingWorld::visibility_indexed`].
    pub(super) visible: Vec<Visibility>,
    /// The shape of each of `visible`, in the same order.
    pub(super) visible_ids: Vec<ShapeId>,
}

/// A camera's view in the world frame for one observer: centre direction, half-angle, range.
#[derive(Clone, Copy, Debug)]
pub(super) struct WorldCamera {
    centre: f32,
    half: f32,
    range: f32,
}

/// Marks for taking each static once per pass, without clearing between passes.
#[derive(Default)]
struct Stamps {
    marks: Vec<u32>,
    generation: u32,
}

impl Stamps {
    /// Starts a pass over `n` statics: nothing is marked.
    fn next_pass(&mut self, n: usize) {
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 || self.marks.len() != n {
            self.marks.clear();
            self.marks.resize(n, 0);
            self.generation = 1;
        }
    }

    /// Marks `i`; true the first time in this pass.
    #[inline]
    fn first(&mut self, i: u32) -> bool {
        let mark = &mut self.marks[i as usize];
        let first = *mark != self.generation;
        *mark = self.generation;
        first
    }
}

/// One observer's sensor position and cameras, in the world frame.
struct View<'a> {
    sensor: Point,
    max_range: f32,
    cameras: &'a [WorldCamera],
    /// The heading's unit vector when every camera looks into the half-plane ahead (the
    /// default rig): then nothing wholly behind the sensor can be seen or hide anything seen.
    ahead_only: Option<Point>,
}

impl<'a> View<'a> {
    fn new(ego: &Agent, cfg: &CameraConfig, buf: &'a mut Vec<WorldCamera>) -> Self {
        buf.clear();
        buf.extend(cfg.cameras.iter().map(|c| WorldCamera {
            centre: wrap_angle(ego.pose.heading + c.yaw_deg.to_radians()),
            half: c.fov_deg.to_radians() * 0.5,
            range: c.range_m,
        }));
        let ahead = cfg.cameras.iter().all(|c| {
            wrap_angle(c.yaw_deg.to_radians()).abs() + c.fov_deg.to_radians() * 0.5
                <= PI / 2.0 + 1e-6
        });
        let (sin, cos) = ego.pose.heading.sin_cos();
        View {
            sensor: (ego.pose.x, ego.pose.y),
            max_range: cfg.max_range_m(),
            cameras: buf,
            ahead_only: ahead.then_some((cos, sin)),
        }
    }

    /// False only for a disc (an outline's bounding circle) that no camera can look into: wholly
    /// behind the sensor with an ahead-only rig. A cheap cut before any angle is computed.
    #[inline]
    fn may_see(&self, centre: Point, radius: f32) -> bool {
        match self.ahead_only {
            // A margin of 1 cm over the radius against rounding.
            Some((hx, hy)) => {
                (centre.0 - self.sensor.0) * hx + (centre.1 - self.sensor.1) * hy
                    >= -(radius + 0.01)
            }
            None => true,
        }
    }

    /// Whether a point in world direction `angle` (in [−π, π]) at `distance` is in some camera's
    /// view. Both angles lie in [−π, π], so one conditional turn wraps their difference.
    #[inline]
    fn sees(&self, angle: f32, distance: f32) -> bool {
        // Every camera, without a branch (near a view's edge the answer is a coin flip).
        self.cameras.iter().fold(false, |seen, c| {
            let d = angle - c.centre;
            let d = select_unpredictable(d > PI, d - TAU, d);
            let d = select_unpredictable(d < -PI, d + TAU, d);
            seen | ((distance <= c.range) & (d.abs() <= c.half))
        })
    }
}

impl SensingWorld {
    /// Indexes `map.obstacles` (buildings and street furniture) in a uniform grid, once.
    pub fn new(map: &Map) -> Self {
        let statics: Vec<StaticShape> = map
            .obstacles
            .iter()
            .map(|o| StaticShape::new(o.outline.clone(), o.class == Some(FURNITURE)))
            .collect();
        let boxes: Vec<(Point, Point)> = statics.iter().map(|s| s.shape.bounding_box()).collect();
        let buildings = (0..statics.len() as u32)
            .filter(|&i| !statics[i as usize].detectable)
            .collect();
        SensingWorld {
            static_grid: UniformGrid::from_boxes(GRID_CELL_M, &boxes),
            buildings,
            statics,
            agents: Vec::new(),
            agent_shapes: Vec::new(),
            agent_by_id: HashMap::new(),
            unique_agent_ids: true,
            agent_grid: UniformGrid::from_points(GRID_CELL_M, &[]),
            agent_cells_offset: None,
            max_agent_radius: 0.0,
            static_views: StaticViews::default(),
        }
    }

    /// Takes this tick's road users (outlines and their grid index, rebuilt each call).
    pub fn update(&mut self, agents: &[Agent]) {
        self.agents.clear();
        self.agents.extend_from_slice(agents);
        self.agent_shapes.clear();
        self.agent_shapes.extend(agents.iter().map(|a| AgentShape {
            corners: agent_corners(a),
            centre: (a.pose.x, a.pose.y),
            radius: 0.5 * (a.length * a.length + a.width * a.width).sqrt(),
        }));
        self.max_agent_radius = self
            .agent_shapes
            .iter()
            .map(|s| s.radius)
            .fold(0.0, f32::max);
        self.agent_by_id.clear();
        self.agent_by_id
            .extend(agents.iter().enumerate().map(|(i, a)| (a.id, i)));
        self.unique_agent_ids = self.agent_by_id.len() == agents.len();
        let centres: Vec<Point> = self.agent_shapes.iter().map(|s| s.centre).collect();
        (self.agent_grid, self.agent_cells_offset) =
            match UniformGrid::from_points_on(&self.static_grid, &centres) {
                Some((grid, offset)) => (grid, Some(offset)),
                None => (UniformGrid::from_points(GRID_CELL_M, &centres), None),
            };
    }

    /// The road users given to the last [`update`](Self::update).
    pub fn agents(&self) -> &[Agent] {
        &self.agents
    }

    fn outline(&self, id: ShapeId) -> &[Point] {
        if id.0 & OBSTACLE_BIT != 0 {
            &self.statics[(id.0 & !OBSTACLE_BIT) as usize].shape.outline
        } else {
            &self.agent_shapes[id.0 as usize].corners
        }
    }

    #[inline]
    fn shape(&self, id: ShapeId) -> ShapeRef<'_> {
        if id.0 & OBSTACLE_BIT != 0 {
            let s = &self.statics[(id.0 & !OBSTACLE_BIT) as usize].shape;
            ShapeRef {
                outline: &s.outline,
                centre: s.centre,
                radius: s.radius,
            }
        } else {
            let s = &self.agent_shapes[id.0 as usize];
            ShapeRef {
                outline: &s.corners,
                centre: s.centre,
                radius: s.radius,
            }
        }
    }

    /// Counts the target's corners that are in view and not blocked by `blocked(corner, angle,
    /// distance)`, and returns its [`Visibility`] if any is.
    ///
    /// `hidden(corner)` is asked first and may answer true only for a corner whose line of sight
    /// is certainly cut (by an outline other than the target's): such a corner is not visible
    /// whatever its range and view, so it is counted out before any distance or angle is
    /// computed. `|_| false` asks nothing.
    fn target_visibility(
        &self,
        view: &View,
        target: ShapeId,
        truth: Truth,
        mut hidden: impl FnMut(Point) -> bool,
        mut blocked: impl FnMut(Point, f32, f32) -> bool,
    ) -> Option<Visibility> {
        let sensor = view.sensor;
        let shape = self.shape(target);
        let mut visible = 0u32;
        for &corner in shape.outline {
            if hidden(corner) {
                continue;
            }
            let (dx, dy) = (corner.0 - sensor.0, corner.1 - sensor.1);
            let distance = (dx * dx + dy * dy).sqrt();
            if distance > view.max_range {
                continue;
            }
            let angle = fast_atan2(dy, dx);
            if view.sees(angle, distance) && !blocked(corner, angle, distance) {
                visible += 1;
            }
        }
        (visible > 0).then(|| {
            let (dx, dy) = (shape.centre.0 - sensor.0, shape.centre.1 - sensor.1);
            Visibility {
                truth,
                visible_share: visible as f32 / shape.outline.len() as f32,
                distance_m: (dx * dx + dy * dy).sqrt(),
            }
        })
    }

    /// The fast path behind [`SensingWorld::visibility`]: the result is left in `s.visible`.
    pub(super) fn visibility_indexed(&self, ego: &Agent, cfg: &CameraConfig, s: &mut Scratch) {
        let view = View::new(ego, cfg, &mut s.cameras);
        let sensor = view.sensor;
        let range = view.max_range;
        let ego_index = self.agent_by_id.get(&ego.id).copied();
        // The building horizon first, then how far the cameras reach per bin (`horizon_of`).
        //
        // A standing observer's static half (this horizon and reach, and the static items
        // below) may be stored from an earlier tick: see `standing.rs`.
        // A reuse leaves the stored static items and targets in `s.items` and `s.targets`.
        let reused = self.static_views.restore(
            ego,
            &cfg.cameras,
            &mut s.index.horizon,
            &mut s.items,
            &mut s.targets,
        );
        if !reused {
            self.horizon_of(&view, &mut s.index.horizon);
        }

        // Candidates, a grid cell at a time: a cell wholly beyond the reach of its bins (behind
        // buildings, out of view, out of range) holds nothing that can be seen or hide anything
        // seen. Statics (listed in every cell they overlap) are taken once.
        let horizon = &s.index.horizon;
        let cell_survives = |lo: Point, hi: Point, pad: f32| {
            let centre = ((lo.0 + hi.0) * 0.5, (lo.1 + hi.1) * 0.5);
            let radius = 0.5 * ((hi.0 - lo.0).powi(2) + (hi.1 - lo.1).powi(2)).sqrt() + pad;
            // The half-plane test first: it needs no square root.
            if !view.may_see(centre, radius) {
                return false;
            }
            // `max_reach` (at most `range`) bounds the reach of any bins, as for the items below.
            let offset = Offset::new(sensor, centre);
            let dmin = offset.d - radius;
            dmin <= horizon.max_reach
                && dmin <= horizon.reach_over(bin_range(circle_extent_at(offset, radius)))
        };
        s.stamps.next_pass(self.statics.len());
        let (near_statics, stamps) = (&mut s.near_statics, &mut s.stamps);
        near_statics.clear();
        let near_agents = &mut s.near_agents;
        near_agents.clear();
        // Agents are listed by their centre: their cells are padded by the largest agent radius
        // and queried that much farther out.
        let agent_pad = self.max_agent_radius + 0.01;
        let query = range + self.max_agent_radius;
        // The agents of the cells of their own grid that survive.
        let agents_by_cell = |near_agents: &mut Vec<u32>| {
            let (qmin, qmax) = (
                (sensor.0 - query, sensor.1 - query),
                (sensor.0 + query, sensor.1 + query),
            );
            self.agent_grid.for_each_cell(qmin, qmax, |lo, hi, items| {
                if cell_survives(lo, hi, agent_pad) {
                    near_agents.extend(items.iter().filter(|&&i| Some(i as usize) != ego_index));
                }
            });
        };
        if reused {
            // The statics are stored: only the agents' cells.
            agents_by_cell(near_agents);
        } else if let Some(offset) = self.agent_cells_offset {
            // Both grids on the same cells: one test per cell. A cell holding agents is tested
            // with the agents' (larger) pad, and its statics are taken if it survives that: a
            // static taken in excess is only a candidate that the item tests below drop, so the
            // answer is the same. The box is a metre wider than the agents' query against
            // rounding at its edges (again only more candidates).
            let query = query + 1.0;
            UniformGrid::for_each_cell_pair(
                &self.static_grid,
                &self.agent_grid,
                offset,
                (sensor.0 - query, sensor.1 - query),
                (sensor.0 + query, sensor.1 + query),
                |lo, hi, statics, agents| {
                    let pad = if agents.is_empty() { 0.01 } else { agent_pad };
                    if cell_survives(lo, hi, pad) {
                        near_statics.extend(statics.iter().filter(|&&i| stamps.first(i)));
                        near_agents
                            .extend(agents.iter().filter(|&&i| Some(i as usize) != ego_index));
                    }
                },
            );
        } else {
            let (qmin, qmax) = (
                (sensor.0 - range, sensor.1 - range),
                (sensor.0 + range, sensor.1 + range),
            );
            self.static_grid.for_each_cell(qmin, qmax, |lo, hi, items| {
                if cell_survives(lo, hi, 0.01) {
                    near_statics.extend(items.iter().filter(|&&i| stamps.first(i)));
                }
            });
            agents_by_cell(near_agents);
        }

        // Occluders (and target candidates): everything near enough to cut a ray of length
        // <= range and not wholly beyond the horizon. The cheap cuts first: an outline wholly
        // behind the sensor (ahead-only rig; as for the cells above), then one beyond the
        // farthest reach of any bin, which is beyond the reach of its own bins too (a maximum
        // over fewer bins is no larger; and no reach exceeds `range`, the farthest camera).
        let max_reach = s.index.horizon.max_reach;
        let horizon = &s.index.horizon;
        let (items, targets) = (&mut s.items, &mut s.targets);
        if !reused {
            items.clear();
            targets.clear();
        }
        type Items = Vec<(Occluder, Option<(i64, i64)>)>;
        let consider = |id: ShapeId, items: &mut Items, targets: &mut Vec<ShapeId>| {
            let shape = self.shape(id);
            let is_target = id.0 & OBSTACLE_BIT == 0
                || self.statics[(id.0 & !OBSTACLE_BIT) as usize].detectable;
            if !is_large(shape.radius) {
                // A road user or street furniture: its bounds are its bounding circle's (as
                // `min_distance_at` and `angular_extent_at` give them). The two cuts that need
                // no angle first (behind an ahead-only rig, beyond every bin's reach): candidates
                // come a grid cell at a time and a cell's candidates mostly share their fate, so
                // this branch predicts well and spares the extent (an angle, two divisions, a
                // square root) of most rejected candidates (about 3 % of the sensing time of the
                // SUMO co-simulation, 2026-12-17). The
                // horizon's cut is then taken without a branch (a coin flip to the branch
                // predictor): the item is pushed, and popped again unless it is kept.
                let offset = Offset::new(sensor, shape.centre);
                let dmin = circle_distance_at(offset, shape.radius);
                if !(view.may_see(shape.centre, shape.radius) & (dmin <= max_reach)) {
                    return;
                }
                let bins = bin_range(circle_extent_at(offset, shape.radius));
                // (`dmin` is never NaN: `circle_distance_at` takes its maximum with 0.)
                let keep = dmin <= horizon.reach_over(bins);
                let occluder = Occluder {
                    id,
                    min_distance: dmin,
                };
                items.push((occluder, bins));
                items.truncate(items.len() - usize::from(!keep));
                targets.push(id);
                targets.truncate(targets.len() - usize::from(!(keep & is_target)));
                return;
            }
            if !view.may_see(shape.centre, shape.radius) {
                return;
            }
            // A building: its exact bounds cost an angle and a division per vertex, so its
            // bounding circle is tried first. The circle's distance is at most the exact one,
            // and its extent holds the exact one (both padded alike; the circle's half-angle
            // bound exceeds the true half-angle by more than the angle errors whenever the exact
            // extent is used, d <= 4 r), so its bins hold the exact bins and their reach is no
            // less: beyond the circle's reach, beyond the exact one.
            let offset = Offset::new(sensor, shape.centre);
            let near = circle_distance_at(offset, shape.radius);
            let circle_bins = bin_range(circle_extent_at(offset, shape.radius));
            if near > max_reach || near > horizon.reach_over(circle_bins) {
                return;
            }
            let dmin = min_distance_at(sensor, offset, shape.radius, shape.outline);
            if dmin > max_reach {
                return;
            }
            let bins = bin_range(angular_extent_at(
                sensor,
                offset,
                shape.radius,
                shape.outline,
            ));
            if dmin > horizon.reach_over(bins) {
                return; // every ray to or through it is already cut by a building
            }
            items.push((
                Occluder {
                    id,
                    min_distance: dmin,
                },
                bins,
            ));
            if is_target {
                targets.push(id);
            }
        };
        // Statics (unless stored), then agents (their order changes no answer: whether a line
        // of sight is cut does not depend on which occluder is tried first, and the targets are
        // sorted below).
        if !reused {
            for &i in &s.near_statics {
                consider(ShapeId(i | OBSTACLE_BIT), items, targets);
            }
            // Stored for a vehicle at rest, which is likely to have the same pose next tick.
            if ego.speed == 0.0 {
                self.static_views
                    .store(ego, &cfg.cameras, horizon, items, targets);
            }
        }
        for &i in &s.near_agents {
            consider(ShapeId(i), items, targets);
        }
        s.index.rebuild(&s.items);

        let out = &mut s.visible;
        out.clear();
        s.visible_ids.clear();
        let index = &s.index;
        s.targets.sort_unstable();
        for &id in &s.targets {
            let truth = self.truth_of(id);
            // The occluder that blocked the target's previous corner: tried first on the next
            // (the corners of a target are near each other, and one car often hides all of
            // them), before the corner's distance and angle are computed. It is an outline
            // other than the target, so its cutting the segment is a line of sight cut.
            let last_blocker = core::cell::Cell::new(None);
            let hidden = |corner: Point| {
                last_blocker
                    .get()
                    .is_some_and(|o| segment_hits_outline(sensor, corner, self.outline(o)))
            };
            let blocked = |corner: Point, angle: f32, distance: f32| {
                let outline = |o| self.outline(o);
                let skip = last_blocker.get();
                match index.blocked(sensor, corner, angle, distance, id, skip, outline) {
                    Some(Cut::By(o)) => {
                        last_blocker.set(Some(o));
                        true
                    }
                    Some(Cut::Horizon) => true,
                    None => false,
                }
            };
            if let Some(v) = self.target_visibility(&view, id, truth, hidden, blocked) {
                out.push(v);
                s.visible_ids.push(id);
            }
        }
    }

    /// The building horizon of `view` and how far its cameras reach per bin.
    ///
    /// Only buildings whose bounding circle comes within the farthest camera range (plus a metre
    /// against rounding) are added. That changes no answer: the horizon bound an edge gives a bin
    /// is the larger crossing distance of the bin's boundary rays with the edge itself (see
    /// `horizon.rs`), so a building wholly beyond the range only gives bounds beyond it. A bound
    /// beyond the range decides nothing: corners farther are never tested against the horizon,
    /// and a bin's reach is the lesser of the horizon and a camera range (at most the farthest),
    /// so the reach is the same with or without it.
    fn horizon_of(&self, view: &View, horizon: &mut Horizon) {
        let (sensor, range) = (view.sensor, view.max_range);
        horizon.clear();
        for &i in &self.buildings {
            let st = &self.statics[i as usize];
            let (dx, dy) = (st.shape.centre.0 - sensor.0, st.shape.centre.1 - sensor.1);
            let near = range + st.shape.radius + 1.0;
            if dx * dx + dy * dy <= near * near && view.may_see(st.shape.centre, st.shape.radius) {
                horizon.add_outline(sensor, &st.shape.outline, st.counter_clockwise, range);
            }
        }
        horizon.set_reach(view.cameras.iter().map(|c| (c.centre, c.half, c.range)));
    }

    /// How many observer views so far reused the static half stored for a standing observer.
    pub fn reused_static_views(&self) -> u64 {
        self.static_views.reused()
    }

    fn truth_of(&self, id: ShapeId) -> Truth {
        if id.0 & OBSTACLE_BIT != 0 {
            Truth::Obstacle((id.0 & !OBSTACLE_BIT) as usize)
        } else {
            Truth::Agent(self.agents[id.0 as usize].id)
        }
    }

    /// The all-pairs reference: every corner of every object tested against every other outline.
    /// Slow (for tests and benchmarks); equal to [`SensingWorld::visibility`] by construction of
    /// the index.
    pub fn visibility_brute_force(&self, ego: &Agent, cfg: &CameraConfig) -> Vec<Visibility> {
        let mut cameras = Vec::new();
        let view = View::new(ego, cfg, &mut cameras);
        let sensor = view.sensor;
        let ego_index = self.agent_by_id.get(&ego.id).copied();
        let others: Vec<ShapeId> = (0..self.agents.len() as u32)
            .filter(|&i| Some(i as usize) != ego_index)
            .map(ShapeId)
            .chain((0..self.statics.len() as u32).map(|i| ShapeId(i | OBSTACLE_BIT)))
            .collect();
        let blocked = |target: ShapeId| {
            let others = &others;
            move |corner: Point, _angle: f32, _distance: f32| {
                others
                    .iter()
                    .any(|&o| o != target && segment_hits_outline(sensor, corner, self.outline(o)))
            }
        };
        let mut out = Vec::new();
        for (i, a) in self.agents.iter().enumerate() {
            if Some(i) != ego_index {
                let id = ShapeId(i as u32);
                out.extend(self.target_visibility(
                    &view,
                    id,
                    Truth::Agent(a.id),
                    |_| false,
                    blocked(id),
                ));
            }
        }
        for (i, st) in self.statics.iter().enumerate() {
            if st.detectable {
                let id = ShapeId(i as u32 | OBSTACLE_BIT);
                out.extend(self.target_visibility(
                    &view,
                    id,
                    Truth::Obstacle(i),
                    |_| false,
                    blocked(id),
                ));
            }
        }
        out
    }

    /// The noiseless report of `truth` as seen from `ego` (its vehicle frame, confidence 100);
    /// `None` if `truth` names no agent of this tick or no obstacle of the map.
    pub fn true_object(&self, ego: &Agent, truth: Truth) -> Option<PerceivedObject> {
        let index = match truth {
            Truth::Agent(id) => *self.agent_by_id.get(&id)?,
            Truth::Obstacle(i) => i,
        };
        self.true_object_at(ego, truth, index)
    }

    /// [`true_object`](Self::true_object) of the shape `id` that `truth` names, without looking
    /// the agent up by its id when the ids of this tick are unique (then the shape's index is the
    /// one the lookup finds; with repeated ids the lookup finds the last, so it is kept).
    pub(super) fn true_object_of(
        &self,
        ego: &Agent,
        id: ShapeId,
        truth: Truth,
    ) -> Option<PerceivedObject> {
        if id.0 & OBSTACLE_BIT == 0 && !self.unique_agent_ids {
            return self.true_object(ego, truth);
        }
        self.true_object_at(ego, truth, (id.0 & !OBSTACLE_BIT) as usize)
    }

    /// The report of `truth`, which is `agents[index]` or `statics[index]`.
    fn true_object_at(&self, ego: &Agent, truth: Truth, index: usize) -> Option<PerceivedObject> {
        let (centre, heading, speed, length, width, class) = match truth {
            Truth::Agent(_) => {
                let a = self.agents.get(index)?;
                (
                    (a.pose.x, a.pose.y),
                    a.pose.heading,
                    a.speed,
                    a.length,
                    a.width,
                    a.kind.class(),
                )
            }
            Truth::Obstacle(_) => {
                let s = self.statics.get(index)?;
                (s.centre, s.heading, 0.0, s.length, s.width, FURNITURE)
            }
        };
        let (ahead, left) = ego.pose.to_local(centre.0, centre.1);
        Some(PerceivedObject {
            id: truth.track_id(),
            class,
            ahead,
            left,
            heading: wrap_angle(heading - ego.pose.heading),
            speed,
            length,
            width,
            confidence: 100,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::AgentKind;
    use civs_firmware::messages::Pose;

    #[test]
    fn world_frame_view_agrees_with_the_camera_rig_away_from_fov_edges() {
        let cfg = CameraConfig::default();
        let mut disagreements = 0;
        for h in 0..72 {
            let heading = wrap_angle(h as f32 * 5.3f32.to_radians());
            let ego = Agent {
                id: 0,
                kind: AgentKind::ConnectedCar,
                pose: Pose {
                    x: 0.0,
                    y: 0.0,
                    heading,
                },
                speed: 0.0,
                acceleration: 0.0,
                length: 4.54,
                width: 1.76,
            };
            let mut buf = Vec::new();
            let view = View::new(&ego, &cfg, &mut buf);
            for a in 0..720 {
                let angle = wrap_angle(a as f32 * 0.5f32.to_radians() + 0.001);
                let relative = wrap_angle(angle - heading);
                if (relative.abs() - PI / 2.0).abs() < 1e-4 {
                    continue; // on the edge of the field of view
                }
                if view.sees(angle, 50.0) != cfg.sees(relative, 50.0) {
                    disagreements += 1;
                }
            }
        }
        assert_eq!(disagreements, 0);
    }
}
