//! SUMO `.net.xml` → [`Map`]: lanes become roads, junctions junctions, and polygons of an
//! additional file (or occluders placed along the roads) the static obstacles.
//!
//! What is kept, and why:
//! - Lanes of normal edges, with their shape, width (SUMO's default 3.2 m where the file gives
//!   none) and speed. Junction-internal lanes (ids starting with `:`, `function="internal"`),
//!   pedestrian `crossing`s and `walkingarea`s are skipped: junction interiors are represented by
//!   the [`Junction`] itself, as on the built-in maps.
//! - Junctions except `internal` (the sub-nodes of a junction), `dead_end` (the end of a road,
//!   not an intersection) and `district`. `traffic_light*` → [`JunctionControl::TrafficLight`],
//!   `allway_stop` → [`JunctionControl::StopSign`], every other type (`priority`,
//!   `priority_stop`, `right_before_left`, `zipper`, `unregulated`, rail crossings, …) →
//!   [`JunctionControl::Priority`].
//! - Coordinates unchanged (see [`coords`](super::coords)); `netOffset` is recorded in
//!   [`NetInfo::net_offset`].

use std::path::{Path, PathBuf};

use quick_xml::events::Event;

use super::xml::{Attrs, XmlFile};
use super::{occluders, poly, SumoError};
use crate::world::{Junction, JunctionControl, Lane, Map, Point};

/// SUMO's default lane width, metres (`SUMO_const_laneWidth`), used where a lane has no `width`.
pub const DEFAULT_LANE_WIDTH_M: f32 = 3.2;

/// The road-user classes our random trips use, for edge permissions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TripClass {
    /// SUMO `passenger`.
    Passenger,
    /// SUMO `bus`.
    Bus,
    /// SUMO `truck`.
    Truck,
    /// SUMO `bicycle`.
    Bicycle,
    /// SUMO `pedestrian`.
    Pedestrian,
}

impl TripClass {
    /// All classes, in bit order.
    pub const ALL: [TripClass; 5] = [
        TripClass::Passenger,
        TripClass::Bus,
        TripClass::Truck,
        TripClass::Bicycle,
        TripClass::Pedestrian,
    ];

    /// SUMO's vClass name.
    pub fn sumo_name(self) -> &'static str {
        match self {
            TripClass::Passenger => "passenger",
            TripClass::Bus => "bus",
            TripClass::Truck => "truck",
            TripClass::Bicycle => "bicycle",
            TripClass::Pedestrian => "pedestrian",
        }
    }

    fn bit(self) -> u8 {
        1 << (self as u8)
    }
}

/// A normal (non-internal) edge, for generating trips.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeInfo {
    /// SUMO edge id.
    pub id: String,
    /// Midpoint of the edge's first lane, world frame.
    pub midpoint: Point,
    /// Length of its first lane, metres.
    pub length_m: f32,
    allowed: u8,
}

impl EdgeInfo {
    /// An edge open to every class, for unit tests elsewhere in the crate.
    #[cfg(test)]
    pub(crate) fn for_tests(id: &str, midpoint: Point) -> Self {
        EdgeInfo {
            id: id.to_string(),
            midpoint,
            length_m: 100.0,
            allowed: u8::MAX,
        }
    }

    /// Whether some lane of this edge admits `class`.
    pub fn allows(&self, class: TripClass) -> bool {
        self.allowed & class.bit() != 0
    }
}

/// Everything read from a network: the map and what trip generation needs.
#[derive(Clone, Debug, PartialEq)]
pub struct NetInfo {
    /// The network file (named in errors about what it cannot hold).
    pub path: PathBuf,
    /// The map.
    pub map: Map,
    /// `<location netOffset>`, metres; already contained in every coordinate of the map.
    pub net_offset: (f64, f64),
    /// Normal edges in file order.
    pub edges: Vec<EdgeInfo>,
}

impl NetInfo {
    /// Whether trips of `class` can be generated here: at least two edges admit it.
    pub fn holds(&self, class: TripClass) -> bool {
        self.edges
            .iter()
            .filter(|e| e.allows(class))
            .take(2)
            .count()
            == 2
    }
}

/// Read a SUMO network and, optionally, an additional file with `<poly>`/`<poi>` occluders.
///
/// Without an additional file, occluders are placed along the roads deterministically
/// ([`occluders::place_along_roads`], inside the bounding box of the lanes and junctions).
/// The map's bounds cover lanes, junction centres and obstacles.
pub fn read_net(net: &Path, additional: Option<&Path>) -> Result<Map, SumoError> {
    read_net_info(net, additional).map(|info| info.map)
}

/// [`read_net`], also returning the net offset and the edges.
pub fn read_net_info(net: &Path, additional: Option<&Path>) -> Result<NetInfo, SumoError> {
    let mut info = read_roads(net)?;
    let map = &mut info.map;
    map.obstacles = match additional {
        Some(path) => poly::read_obstacles(path)?,
        None => occluders::place_along_roads(&map.lanes, map.bounds),
    };
    let obstacle_points = map.obstacles.iter().flat_map(|o| o.outline.iter().copied());
    map.bounds = bounds_of(obstacle_points.chain([map.bounds.0, map.bounds.1]));
    Ok(info)
}

/// The roads only: lanes, junctions and edges, no obstacles; bounds of lanes and junctions.
pub fn read_roads(net: &Path) -> Result<NetInfo, SumoError> {
    let mut file = XmlFile::open(net)?;
    let mut lanes = Vec::new();
    let mut junctions = Vec::new();
    let mut edges = Vec::new();
    let mut net_offset = (0.0, 0.0);
    let mut saw_net = false;
    // The edge being read: `None` outside edges, `Some(None)` inside a skipped edge.
    let mut edge: Option<Option<EdgeInfo>> = None;
    let mut buf = Vec::new();
    loop {
        let event = file.next_event(&mut buf)?;
        match event {
            Event::Start(ref e) | Event::Empty(ref e) => {
                let empty = matches!(event, Event::Empty(_));
                let attrs = Attrs::of(e, &file)?;
                match attrs.element.as_str() {
                    "net" => saw_net = true,
                    "location" => {
                        if let Some(raw) = attrs.get("netOffset") {
                            net_offset = parse_pair(raw).ok_or_else(|| {
                                file.error(format!("<location netOffset=\"{raw}\">: not `x,y`"))
                            })?;
                        }
                    }
                    "edge" => {
                        let function = attrs.get("function").unwrap_or("normal");
                        let id = attrs.req("id", &file)?;
                        let info =
                            (function == "normal" && !id.starts_with(':')).then(|| EdgeInfo {
                                id: id.to_string(),
                                midpoint: (0.0, 0.0),
                                length_m: 0.0,
                                allowed: 0,
                            });
                        if !empty {
                            edge = Some(info);
                        }
                    }
                    "lane" => {
                        if let Some(Some(info)) = edge.as_mut() {
                            let lane = read_lane(&attrs, &file)?;
                            if info.length_m == 0.0 {
                                // The first lane of the edge gives its midpoint and length.
                                info.midpoint = polyline_midpoint(&lane.shape);
                                info.length_m = attrs.num("length", &file)? as f32;
                            }
                            info.allowed |= permissions(&attrs);
                            lanes.push(lane);
                        }
                    }
                    "junction" => {
                        if let Some(j) = read_junction(&attrs, &file)? {
                            junctions.push(j);
                        }
                    }
                    _ => {}
                }
            }
            Event::End(ref e) if e.name().as_ref() == b"edge" => {
                if let Some(Some(info)) = edge.take() {
                    edges.push(info);
                }
            }
            Event::Eof => break,
            _ => {}
        }
        buf.clear();
    }
    if !saw_net {
        return Err(SumoError::Net {
            path: net.to_path_buf(),
            detail: "no <net> element: not a SUMO network file".into(),
        });
    }
    if lanes.is_empty() {
        return Err(SumoError::Net {
            path: net.to_path_buf(),
            detail: "the network has no lanes outside junctions".into(),
        });
    }
    let bounds = bounds_of(
        lanes
            .iter()
            .flat_map(|l| l.shape.iter().copied())
            .chain(junctions.iter().map(|j| j.center)),
    );
    let map = Map {
        name: map_name(net),
        bounds,
        lanes,
        junctions,
        obstacles: Vec::new(),
    };
    Ok(NetInfo {
        path: net.to_path_buf(),
        map,
        net_offset,
        edges,
    })
}

/// The id of the first normal edge of a network, reading no further than it.
pub fn first_edge(net: &Path) -> Result<String, SumoError> {
    let mut file = XmlFile::open(net)?;
    let mut buf = Vec::new();
    loop {
        match file.next_event(&mut buf)? {
            Event::Start(ref e) | Event::Empty(ref e) if e.name().as_ref() == b"edge" => {
                let attrs = Attrs::of(e, &file)?;
                let id = attrs.req("id", &file)?;
                if attrs.get("function").unwrap_or("normal") == "normal" && !id.starts_with(':') {
                    return Ok(id.to_string());
                }
            }
            Event::Eof => {
                return Err(SumoError::Net {
                    path: net.to_path_buf(),
                    detail: "the network has no normal edge".into(),
                })
            }
            _ => {}
        }
        buf.clear();
    }
}

fn read_lane(attrs: &Attrs, file: &XmlFile) -> Result<Lane, SumoError> {
    let id = attrs.req("id", file)?.to_string();
    let shape = attrs.shape("shape", 2, file)?;
    let width = attrs
        .num_opt("width", file)?
        .map_or(DEFAULT_LANE_WIDTH_M, |w| w as f32);
    let speed_limit = attrs.num("speed", file)? as f32;
    Ok(Lane {
        id,
        shape: shape
            .into_iter()
            .map(|(x, y)| (x as f32, y as f32))
            .collect(),
        width,
        speed_limit,
    })
}

fn read_junction(attrs: &Attrs, file: &XmlFile) -> Result<Option<Junction>, SumoError> {
    let id = attrs.req("id", file)?;
    let kind = attrs.get("type").unwrap_or("priority");
    if id.starts_with(':') || matches!(kind, "internal" | "dead_end" | "district") {
        return Ok(None);
    }
    let control = match kind {
        k if k.starts_with("traffic_light") => JunctionControl::TrafficLight,
        "allway_stop" => JunctionControl::StopSign,
        _ => JunctionControl::Priority,
    };
    let center = (attrs.num("x", file)? as f32, attrs.num("y", file)? as f32);
    Ok(Some(Junction {
        id: id.to_string(),
        center,
        control,
    }))
}

/// The classes of [`TripClass`] a lane admits, as bits (SUMO: `allow` wins, then `disallow`,
/// else everything).
fn permissions(attrs: &Attrs) -> u8 {
    let listed = |list: &str, class: TripClass| {
        list.split_whitespace()
            .any(|c| c == "all" || c == class.sumo_name())
    };
    let mut bits = 0;
    for class in TripClass::ALL {
        let admitted = match (attrs.get("allow"), attrs.get("disallow")) {
            (Some(allow), _) => listed(allow, class),
            (None, Some(disallow)) => !listed(disallow, class),
            (None, None) => true,
        };
        if admitted {
            bits |= class.bit();
        }
    }
    bits
}

fn parse_pair(raw: &str) -> Option<(f64, f64)> {
    let mut it = raw.split(',').map(super::xml::parse_number);
    Some((it.next()??, it.next()??))
}

/// The point halfway along a polyline.
pub(crate) fn polyline_midpoint(shape: &[Point]) -> Point {
    let total: f32 = shape.windows(2).map(|w| dist(w[0], w[1])).sum();
    let mut left = total * 0.5;
    for w in shape.windows(2) {
        let d = dist(w[0], w[1]);
        if d >= left && d > 0.0 {
            let t = left / d;
            return (
                w[0].0 + t * (w[1].0 - w[0].0),
                w[0].1 + t * (w[1].1 - w[0].1),
            );
        }
        left -= d;
    }
    shape.first().copied().unwrap_or((0.0, 0.0))
}

fn dist(a: Point, b: Point) -> f32 {
    ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt()
}

fn bounds_of(points: impl Iterator<Item = Point>) -> (Point, Point) {
    let mut min = (f32::INFINITY, f32::INFINITY);
    let mut max = (f32::NEG_INFINITY, f32::NEG_INFINITY);
    for (x, y) in points {
        min = (min.0.min(x), min.1.min(y));
        max = (max.0.max(x), max.1.max(y));
    }
    (min, max)
}

/// `town.net.xml` → `town`.
fn map_name(net: &Path) -> String {
    let file = net
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    file.split('.').next().unwrap_or("sumo").to_string()
}
