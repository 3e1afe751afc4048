//! Grid road networks: junctions on a rectangular grid, two-way roads between neighbours.
//!
//! [`GridSpec`] describes a grid (node counts, spacing, which segments are missing, which
//! junctions get which control) and [`GridSpec::build`] turns it into a [`Map`]. The built-in
//! towns are two such specs; tests build small ones of their own.

use crate::world::{Junction, JunctionControl, Lane, Map, Point};

use super::furniture;

/// A grid node, `(column, row)`, column 0 west, row 0 south.
pub type Node = (usize, usize);

/// A road segment between two neighbouring nodes, stored with the smaller node first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Segment {
    /// West or south end.
    pub a: Node,
    /// East or north end.
    pub b: Node,
}

impl Segment {
    /// The segment from `(i, j)` to its east neighbour.
    pub fn east_of(i: usize, j: usize) -> Segment {
        Segment {
            a: (i, j),
            b: (i + 1, j),
        }
    }

    /// The segment from `(i, j)` to its north neighbour.
    pub fn north_of(i: usize, j: usize) -> Segment {
        Segment {
            a: (i, j),
            b: (i, j + 1),
        }
    }
}

/// A grid network description.
#[derive(Clone, Debug, PartialEq)]
pub struct GridSpec {
    /// Map name.
    pub name: String,
    /// Nodes per row (columns).
    pub columns: usize,
    /// Nodes per column (rows).
    pub rows: usize,
    /// Distance between neighbouring columns, metres.
    pub spacing_x_m: f32,
    /// Distance between neighbouring rows, metres.
    pub spacing_y_m: f32,
    /// Segments left out of the full grid.
    pub missing: Vec<Segment>,
    /// Lane width, metres (one lane each way, so the road is twice this wide).
    pub lane_width_m: f32,
    /// Half the side of a junction box: lanes end this far from the junction centre, metres.
    /// With 10 m a right turn has an 8.25 m radius and a 12 m bus turns with only its own stop
    /// line and release point moved (the traffic model works these out per junction).
    pub junction_half_size_m: f32,
    /// Speed limit on every lane, m/s.
    pub speed_limit_mps: f32,
    /// Control of each junction, row-major (`row * columns + column`); `None`: the default rule
    /// (corner bends `Priority`, outer-ring junctions `StopSign`, inner ones `TrafficLight`).
    pub controls: Option<Vec<JunctionControl>>,
    /// Seed of the street-furniture pattern (a property of the map, not of a run).
    pub furniture_seed: u64,
    /// Whether to place buildings and street furniture.
    pub with_obstacles: bool,
}

/// 30 km/h, the urban limit of CARLA's towns.
pub const TOWN_SPEED_LIMIT_MPS: f32 = 30.0 / 3.6;

impl GridSpec {
    /// CARLA Town01's scale: 394 m × 329 m of road surface, 20 junctions, T-junctions on a
    /// 5 × 4 grid whose three inner vertical segments between rows 1 and 2 are missing.
    pub fn town01() -> GridSpec {
        let lane = 3.5;
        GridSpec {
            name: "town01".into(),
            columns: 5,
            rows: 4,
            // Road-surface extent = 4 spacings + one road width (2 lanes).
            spacing_x_m: (394.0 - 2.0 * lane) / 4.0,
            spacing_y_m: (329.0 - 2.0 * lane) / 3.0,
            missing: (1..4).map(|i| Segment::north_of(i, 1)).collect(),
            lane_width_m: lane,
            junction_half_size_m: 10.0,
            speed_limit_mps: TOWN_SPEED_LIMIT_MPS,
            controls: None,
            furniture_seed: 0x70_01,
            with_obstacles: true,
        }
    }

    /// CARLA Town02's scale: a 4 × 4 grid at 65 m (the SUMO grid of `DESIGN.md` §5), 16 junctions.
    pub fn town02() -> GridSpec {
        GridSpec {
            name: "town02".into(),
            columns: 4,
            rows: 4,
            spacing_x_m: 65.0,
            spacing_y_m: 65.0,
            missing: Vec::new(),
            lane_width_m: 3.5,
            junction_half_size_m: 10.0,
            speed_limit_mps: TOWN_SPEED_LIMIT_MPS,
            controls: None,
            furniture_seed: 0x70_02,
            with_obstacles: true,
        }
    }

    /// World position of a node's centre.
    pub fn node_center(&self, (i, j): Node) -> Point {
        (i as f32 * self.spacing_x_m, j as f32 * self.spacing_y_m)
    }

    /// Junction id of a node: `j{column}_{row}`.
    pub fn node_id((i, j): Node) -> String {
        format!("j{i}_{j}")
    }

    /// The segments present, in a fixed order (horizontal ones row by row, then vertical ones).
    pub fn segments(&self) -> Vec<Segment> {
        let mut all = Vec::new();
        for j in 0..self.rows {
            for i in 0..self.columns.saturating_sub(1) {
                all.push(Segment::east_of(i, j));
            }
        }
        for i in 0..self.columns {
            for j in 0..self.rows.saturating_sub(1) {
                all.push(Segment::north_of(i, j));
            }
        }
        all.retain(|s| !self.missing.contains(s));
        all
    }

    /// Number of segments meeting at a node.
    pub fn degree(&self, node: Node) -> usize {
        self.segments()
            .iter()
            .filter(|s| s.a == node || s.b == node)
            .count()
    }

    /// The default control rule (see [`GridSpec::controls`]).
    pub fn default_control(&self, (i, j): Node) -> JunctionControl {
        let on_ring = i == 0 || j == 0 || i + 1 == self.columns || j + 1 == self.rows;
        if self.degree((i, j)) <= 2 {
            JunctionControl::Priority
        } else if on_ring {
            JunctionControl::StopSign
        } else {
            JunctionControl::TrafficLight
        }
    }

    /// The control of a node: from [`GridSpec::controls`] if given (`Priority` where that list
    /// is short), else the default rule.
    pub fn control(&self, (i, j): Node) -> JunctionControl {
        match &self.controls {
            Some(c) => c
                .get(j * self.columns + i)
                .copied()
                .unwrap_or(JunctionControl::Priority),
            None => self.default_control((i, j)),
        }
    }

    /// The two lanes of a segment, `a → b` first, each half a lane width
    /// right of the road centre line, running from junction-box edge to junction-box edge.
    pub fn segment_lanes(&self, seg: Segment) -> [Lane; 2] {
        let lane = |from: Node, to: Node| {
            let (ax, ay) = self.node_center(from);
            let (bx, by) = self.node_center(to);
            let len = ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt();
            let (dx, dy) = ((bx - ax) / len, (by - ay) / len);
            // Right-hand traffic: the lane lies right of the direction of travel.
            let (rx, ry) = (dy, -dx);
            let off = self.lane_width_m * 0.5;
            let h = self.junction_half_size_m;
            Lane {
                id: format!("{}>{}", Self::node_id(from), Self::node_id(to)),
                shape: vec![
                    (ax + dx * h + rx * off, ay + dy * h + ry * off),
                    (bx - dx * h + rx * off, by - dy * h + ry * off),
                ],
                width: self.lane_width_m,
                speed_limit: self.speed_limit_mps,
            }
        };
        [lane(seg.a, seg.b), lane(seg.b, seg.a)]
    }

    /// Build the map: junctions row-major, lanes two per segment, then buildings and furniture.
    pub fn build(&self) -> Map {
        let mut junctions = Vec::with_capacity(self.columns * self.rows);
        for j in 0..self.rows {
            for i in 0..self.columns {
                let (id, center, control) = (
                    Self::node_id((i, j)),
                    self.node_center((i, j)),
                    self.control((i, j)),
                );
                junctions.push(Junction {
                    id,
                    center,
                    control,
                });
            }
        }
        let segments = self.segments();
        let lanes: Vec<Lane> = segments
            .iter()
            .flat_map(|&s| self.segment_lanes(s))
            .collect();
        let road_half = self.lane_width_m;
        let (max_x, max_y) = self.node_center((self.columns - 1, self.rows - 1));
        let bounds = (
            (-road_half, -road_half),
            (max_x + road_half, max_y + road_half),
        );
        let obstacles = if self.with_obstacles {
            furniture::place(self, &segments)
        } else {
            Vec::new()
        };
        Map {
            name: self.name.clone(),
            bounds,
            lanes,
            junctions,
            obstacles,
        }
    }

    /// City blocks as rectangles between road centre lines, `((x0, y0), (x1, y1))`: grid cells,
    /// merged across missing segments (a merged group that is not a rectangle stays as cells).
    pub fn blocks(&self) -> Vec<(Point, Point)> {
        let (cw, ch) = (self.columns.saturating_sub(1), self.rows.saturating_sub(1));
        let cell = |i: usize, j: usize| j * cw + i;
        let mut parent: Vec<usize> = (0..cw * ch).collect();
        fn root(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        for s in &self.missing {
            let (i, j) = s.a;
            let pair = if s.b.1 == j {
                // Horizontal segment: separates the cell below from the cell above.
                (j >= 1 && j < self.rows - 1 && i < cw).then(|| (cell(i, j - 1), cell(i, j)))
            } else {
                // Vertical segment: separates the cell west from the cell east.
                (i >= 1 && i < self.columns - 1 && j < ch).then(|| (cell(i - 1, j), cell(i, j)))
            };
            if let Some((p, q)) = pair {
                let (rp, rq) = (root(&mut parent, p), root(&mut parent, q));
                parent[rp] = rq;
            }
        }
        let mut groups: Vec<(usize, Vec<(usize, usize)>)> = Vec::new();
        for j in 0..ch {
            for i in 0..cw {
                let r = root(&mut parent, cell(i, j));
                match groups.iter_mut().find(|(g, _)| *g == r) {
                    Some((_, cells)) => cells.push((i, j)),
                    None => groups.push((r, vec![(i, j)])),
                }
            }
        }
        let mut blocks = Vec::new();
        for (_, cells) in groups {
            let i0 = cells.iter().map(|c| c.0).min().unwrap_or(0);
            let i1 = cells.iter().map(|c| c.0).max().unwrap_or(0);
            let j0 = cells.iter().map(|c| c.1).min().unwrap_or(0);
            let j1 = cells.iter().map(|c| c.1).max().unwrap_or(0);
            let rect =
                |a: (usize, usize), b: (usize, usize)| (self.node_center(a), self.node_center(b));
            if (i1 - i0 + 1) * (j1 - j0 + 1) == cells.len() {
                blocks.push(rect((i0, j0), (i1 + 1, j1 + 1)));
            } else {
                blocks.extend(cells.iter().map(|&(i, j)| rect((i, j), (i + 1, j + 1))));
            }
        }
        blocks
    }
}
