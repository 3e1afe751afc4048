//! Random trips for a SUMO network, written by us with a seeded RNG (no Python needed).
//!
//! Each road user gets one trip that stays in the network for the whole run: it starts on a
//! random edge its class may use and visits further random edges (`via`) until the straight-line
//! distances between the visited edges' midpoints add up to `duration_s ×` its class's
//! [`GeneratedType::cruise_mps`] (real routes are longer and real speeds lower, so it rarely
//! arrives early), at most [`MAX_WAYPOINTS`]. Departures follow one another every
//! `depart_interval_s` in a seeded random order of classes, at a random free position
//! (`departPos="random_free"`, best lane). Persons walk from edge to edge (`<walk>` chains).
//! Trips SUMO cannot route (disconnected parts of a network) are dropped by SUMO
//! (`--ignore-route-errors`), with a warning on its stderr.
//!
//! A class needs at least two edges that admit it ([`NetInfo::holds`]); many converted town maps
//! have no edge open to pedestrians, for instance. [`TripSpec::unfit`] lists the classes a network
//! cannot hold, so that a caller can leave them out ([`TripSpec::set_count`]) and say so;
//! [`random_trips`] refuses a spec that asks for one, naming the network.

use std::fmt::Write as _;
use std::path::Path;

use quick_xml::escape::escape;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::net::{EdgeInfo, NetInfo, TripClass};
use super::SumoError;

/// Most `via` edges of one trip.
pub const MAX_WAYPOINTS: usize = 100;

/// A vehicle type our generated trips define.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeneratedType {
    /// `vType` id.
    pub id: &'static str,
    /// SUMO vClass.
    pub vclass: &'static str,
    /// Length, metres.
    pub length_m: f64,
    /// Width, metres.
    pub width_m: f64,
    /// Height, metres.
    pub height_m: f64,
    /// Speed used to size the trip, m/s.
    pub cruise_mps: f64,
    /// Edge permission class.
    pub class: TripClass,
}

/// Our types: the paper's connected car (4.54 m × 1.76 m × 1.47 m) and SUMO's default sizes of
/// the others.
pub const GENERATED_TYPES: [GeneratedType; 5] = [
    GeneratedType {
        id: "civs_connected",
        vclass: "passenger",
        length_m: 4.54,
        width_m: 1.76,
        height_m: 1.47,
        cruise_mps: 13.89,
        class: TripClass::Passenger,
    },
    GeneratedType {
        id: "civs_bus",
        vclass: "bus",
        length_m: 12.0,
        width_m: 2.5,
        height_m: 3.4,
        cruise_mps: 13.89,
        class: TripClass::Bus,
    },
    GeneratedType {
        id: "civs_truck",
        vclass: "truck",
        length_m: 7.1,
        width_m: 2.4,
        height_m: 2.4,
        cruise_mps: 13.89,
        class: TripClass::Truck,
    },
    GeneratedType {
        id: "civs_bicycle",
        vclass: "bicycle",
        length_m: 1.6,
        width_m: 0.65,
        height_m: 1.7,
        cruise_mps: 5.5,
        class: TripClass::Bicycle,
    },
    GeneratedType {
        id: "civs_pedestrian",
        vclass: "pedestrian",
        length_m: 0.215,
        width_m: 0.478,
        height_m: 1.75,
        cruise_mps: 1.39,
        class: TripClass::Pedestrian,
    },
];

/// How many road users of each class to generate, and for how long they must stay.
#[derive(Clone, Debug, PartialEq)]
pub struct TripSpec {
    /// Connected cars (`passenger`).
    pub connected: usize,
    /// Buses.
    pub buses: usize,
    /// Trucks.
    pub trucks: usize,
    /// Bicycles.
    pub bicycles: usize,
    /// Pedestrians.
    pub pedestrians: usize,
    /// Run length the trips must cover, seconds.
    pub duration_s: f64,
    /// Time between consecutive departures, seconds.
    pub depart_interval_s: f64,
}

impl Default for TripSpec {
    /// 100 connected cars, nobody else, 160 s (the paper's scenario length), a departure every
    /// 0.1 s.
    fn default() -> Self {
        TripSpec {
            connected: 100,
            buses: 0,
            trucks: 0,
            bicycles: 0,
            pedestrians: 0,
            duration_s: 160.0,
            depart_interval_s: 0.1,
        }
    }
}

impl TripSpec {
    /// How many road users of `class` are asked for (`Passenger`: the connected cars).
    pub fn count(&self, class: TripClass) -> usize {
        self.counts()[class as usize]
    }

    /// Ask for `n` road users of `class`.
    pub fn set_count(&mut self, class: TripClass, n: usize) {
        *match class {
            TripClass::Passenger => &mut self.connected,
            TripClass::Bus => &mut self.buses,
            TripClass::Truck => &mut self.trucks,
            TripClass::Bicycle => &mut self.bicycles,
            TripClass::Pedestrian => &mut self.pedestrians,
        } = n;
    }

    /// The counts in the order of [`TripClass::ALL`] (and of [`GENERATED_TYPES`]).
    pub fn counts(&self) -> [usize; 5] {
        [
            self.connected,
            self.buses,
            self.trucks,
            self.bicycles,
            self.pedestrians,
        ]
    }

    /// The classes asked for that `net` cannot hold (fewer than two edges admit them), with how
    /// many of each were asked for.
    pub fn unfit(&self, net: &NetInfo) -> Vec<(TripClass, usize)> {
        TripClass::ALL
            .into_iter()
            .map(|c| (c, self.count(c)))
            .filter(|&(c, n)| n > 0 && !net.holds(c))
            .collect()
    }
}

/// Write random trips for `net` to `out` (a SUMO route file).
pub fn write_random_trips(
    net: &NetInfo,
    spec: &TripSpec,
    seed: u64,
    out: &Path,
) -> Result<(), SumoError> {
    let text = random_trips(net, spec, seed)?;
    std::fs::write(out, text).map_err(|source| SumoError::Write {
        path: out.to_path_buf(),
        source,
    })
}

/// The route-file text of [`write_random_trips`]. A class `net` cannot hold
/// ([`TripSpec::unfit`]) is an error naming the network.
pub fn random_trips(net: &NetInfo, spec: &TripSpec, seed: u64) -> Result<String, SumoError> {
    if let Some(&(class, n)) = spec.unfit(net).first() {
        return Err(SumoError::Net {
            path: net.path.clone(),
            detail: format!(
                "fewer than two edges admit vClass `{}`, cannot generate trips for the {n} road \
                 users of that class asked for",
                class.sumo_name()
            ),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let counts = spec.counts();
    let mut order: Vec<usize> = counts
        .iter()
        .enumerate()
        .flat_map(|(t, &n)| std::iter::repeat_n(t, n))
        .collect();
    order.shuffle(&mut rng);
    let mut text = String::from("<routes>\n");
    for t in GENERATED_TYPES {
        let _ = writeln!(
            text,
            "    <vType id=\"{}\" vClass=\"{}\" length=\"{}\" width=\"{}\" height=\"{}\"/>",
            t.id, t.vclass, t.length_m, t.width_m, t.height_m
        );
    }
    let mut serial = [0usize; 5];
    for (i, &t) in order.iter().enumerate() {
        let ty = GENERATED_TYPES[t];
        let usable: Vec<&EdgeInfo> = net.edges.iter().filter(|e| e.allows(ty.class)).collect();
        let edges = waypoints(&usable, spec.duration_s * ty.cruise_mps, &mut rng);
        let depart = i as f64 * spec.depart_interval_s;
        let id = format!("{}{}", &ty.id[5..], serial[t]);
        serial[t] += 1;
        if ty.class == TripClass::Pedestrian {
            let _ = writeln!(
                text,
                "    <person id=\"{id}\" type=\"{}\" depart=\"{depart:.2}\" departPos=\"random\">",
                ty.id
            );
            for w in edges.windows(2) {
                let _ = writeln!(
                    text,
                    "        <walk from=\"{}\" to=\"{}\"/>",
                    escape(w[0]),
                    escape(w[1])
                );
            }
            text.push_str("    </person>\n");
        } else {
            let via: Vec<String> = edges[1..edges.len() - 1]
                .iter()
                .map(|e| escape(*e).into_owned())
                .collect();
            let _ = writeln!(
                text,
                "    <trip id=\"{id}\" type=\"{}\" depart=\"{depart:.2}\" departLane=\"best\" departPos=\"random_free\" from=\"{}\" to=\"{}\"{}/>",
                ty.id,
                escape(edges[0]),
                escape(edges[edges.len() - 1]),
                if via.is_empty() { String::new() } else { format!(" via=\"{}\"", via.join(" ")) }
            );
        }
    }
    text.push_str("</routes>\n");
    Ok(text)
}

/// Random edges, consecutive ones distinct, until their midpoints are `distance_m` apart in sum.
fn waypoints<'a>(usable: &[&'a EdgeInfo], distance_m: f64, rng: &mut impl Rng) -> Vec<&'a str> {
    let mut chosen = vec![usable[rng.gen_range(0..usable.len())]];
    let mut covered = 0.0;
    while chosen.len() < 2 || (covered < distance_m && chosen.len() < MAX_WAYPOINTS + 2) {
        let next = usable[rng.gen_range(0..usable.len())];
        let last = chosen[chosen.len() - 1];
        if next.id == last.id {
            continue;
        }
        let (dx, dy) = (
            next.midpoint.0 - last.midpoint.0,
            next.midpoint.1 - last.midpoint.1,
        );
        covered += f64::from((dx * dx + dy * dy).sqrt());
        chosen.push(next);
    }
    chosen.into_iter().map(|e| e.id.as_str()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::Map;

    /// Four edges on the corners of a 100 m square (midpoints only matter).
    fn square() -> NetInfo {
        let edge = |id: &str, x: f32, y: f32| EdgeInfo::for_tests(id, (x, y));
        NetInfo {
            path: "square.net.xml".into(),
            map: Map::default(),
            net_offset: (0.0, 0.0),
            edges: vec![
                edge("a", 0.0, 0.0),
                edge("b", 100.0, 0.0),
                edge("c", 100.0, 100.0),
                edge("d", 0.0, 100.0),
            ],
        }
    }

    #[test]
    fn trips_are_deterministic_long_enough_and_typed() {
        let spec = TripSpec {
            connected: 3,
            buses: 1,
            trucks: 0,
            bicycles: 1,
            pedestrians: 1,
            duration_s: 10.0,
            depart_interval_s: 0.5,
        };
        let text = random_trips(&square(), &spec, 42).unwrap();
        assert_eq!(text, random_trips(&square(), &spec, 42).unwrap());
        assert_ne!(text, random_trips(&square(), &spec, 43).unwrap());
        assert_eq!(text.matches("type=\"civs_connected\"").count(), 3);
        assert_eq!(text.matches("type=\"civs_bus\"").count(), 1);
        assert_eq!(text.matches("<person ").count(), 1);
        // Departures every 0.5 s: the sixth road user departs at 2.50 s.
        assert!(text.contains("depart=\"2.50\""));
        // A car must cover 10 s × 13.89 m/s = 138.9 m between the midpoints of its edges
        // (corners of a 100 m square): one diagonal hop (141.4 m) or two sides.
        let at = |id: &str| match id {
            "a" => (0.0, 0.0),
            "b" => (100.0, 0.0),
            "c" => (100.0, 100.0),
            _ => (0.0, 100.0),
        };
        let attr = |line: &str, key: &str| {
            line.split(&format!(" {key}=\""))
                .nth(1)
                .map(|rest| rest[..rest.find('"').unwrap()].to_string())
        };
        for line in text
            .lines()
            .filter(|l| l.contains("civs_connected\" depart"))
        {
            let mut edges = vec![attr(line, "from").unwrap()];
            edges.extend(
                attr(line, "via")
                    .map(|v| v.split(' ').map(String::from).collect::<Vec<_>>())
                    .unwrap_or_default(),
            );
            edges.push(attr(line, "to").unwrap());
            let covered: f64 = edges
                .windows(2)
                .map(|w| {
                    let (p, q): ((f64, f64), (f64, f64)) = (at(&w[0]), at(&w[1]));
                    assert_ne!(w[0], w[1], "{line}");
                    ((q.0 - p.0).powi(2) + (q.1 - p.1).powi(2)).sqrt()
                })
                .sum();
            assert!(covered >= 138.9, "{line}: {covered} m");
        }
        // A pedestrian covers 10 s × 1.39 m/s = 13.9 m: one walk.
        assert_eq!(text.matches("<walk ").count(), 1);
    }

    #[test]
    fn a_network_without_edges_for_a_class_is_an_error() {
        let mut net = square();
        net.edges.truncate(1);
        let spec = TripSpec {
            connected: 1,
            ..TripSpec::default()
        };
        assert_eq!(spec.unfit(&net), [(TripClass::Passenger, 1)]);
        let err = random_trips(&net, &spec, 1).unwrap_err();
        assert_eq!(
            err.to_string(),
            "square.net.xml: fewer than two edges admit vClass `passenger`, cannot generate trips \
             for the 1 road users of that class asked for"
        );
        // Without the class, the rest is generated.
        let mut spec = TripSpec {
            connected: 0,
            pedestrians: 2,
            ..TripSpec::default()
        };
        assert_eq!(spec.unfit(&net), [(TripClass::Pedestrian, 2)]);
        spec.set_count(TripClass::Pedestrian, 0);
        assert!(spec.unfit(&net).is_empty());
        assert!(random_trips(&net, &spec, 1).is_ok());
    }
}
