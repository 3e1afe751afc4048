//! Right of way on constructed networks: nobody enters a signalised junction on red, everybody
//! stops at a stop sign before entering, and the light phases follow the configured timing.

use civs_sim::map::grid::GridSpec;
use civs_sim::traffic::driving::Segment;
use civs_sim::traffic::junction::{Aspect, Axis, SignalTiming};
use civs_sim::traffic::{BuiltinTraffic, TrafficConfig};
use civs_sim::world::{JunctionControl, Map, TrafficSource};

/// A 3 × 3 grid at 70 m without obstacles whose centre junction (index 4) has `centre` and
/// all others are priority bends/junctions.
fn cross(centre: JunctionControl) -> Map {
    let mut spec = GridSpec::town02();
    spec.name = "cross".into();
    spec.columns = 3;
    spec.rows = 3;
    spec.spacing_x_m = 70.0;
    spec.spacing_y_m = 70.0;
    spec.with_obstacles = false;
    let mut controls = vec![JunctionControl::Priority; 9];
    controls[4] = centre;
    spec.controls = Some(controls);
    spec.build()
}

#[test]
fn light_phases_follow_the_timing() {
    let map = cross(JunctionControl::TrafficLight);
    let cfg = TrafficConfig {
        connected: 10,
        ..TrafficConfig::default()
    };
    let mut t = BuiltinTraffic::new(&map, &cfg, 5).unwrap();
    // Defaults: green 12 s, amber 3 s, all-red 2 s per axis, cycle 34 s, junction 4 offset by
    // 4 × 7 s = 28 s. East–west phase = (t + 28) mod 34: green in [0, 12), amber [12, 15), red
    // after; north–south runs half a cycle (17 s) later.
    assert_eq!(SignalTiming::default().cycle_s(), 34.0);
    let expect = |time: f64| {
        let ew = (time + 28.0).rem_euclid(34.0);
        let ns = (time + 28.0 + 17.0).rem_euclid(34.0);
        let aspect = |p: f64| {
            if p < 12.0 {
                Aspect::Green
            } else if p < 15.0 {
                Aspect::Amber
            } else {
                Aspect::Red
            }
        };
        (aspect(ew), aspect(ns))
    };
    let (mut green_ew, mut green_ns) = (0, 0);
    for _ in 0..(34 * 10) {
        t.step(0.1).unwrap();
        let now = t.time_s();
        let (ew, ns) = (t.aspect(4, Axis::EastWest), t.aspect(4, Axis::NorthSouth));
        // Avoid comparing exactly at a phase boundary, where float rounding decides.
        let p = (now + 28.0).rem_euclid(17.0);
        if [0.0, 12.0, 15.0, 17.0].iter().all(|b| (p - b).abs() > 1e-3) {
            assert_eq!((ew, ns), expect(now), "t = {now}");
        }
        // Never both axes moving at once.
        assert!(
            ew == Aspect::Red || ns == Aspect::Red,
            "t = {now}: {ew:?} / {ns:?}"
        );
        green_ew += usize::from(ew == Aspect::Green);
        green_ns += usize::from(ns == Aspect::Green);
        // A junction without lights always shows green.
        assert_eq!(t.aspect(0, Axis::NorthSouth), Aspect::Green);
    }
    // 12 s of green per axis per 34 s cycle: 120 ticks each (± 1 for the boundary tick).
    assert!((119..=121).contains(&green_ew), "{green_ew}");
    assert!((119..=121).contains(&green_ns), "{green_ns}");
}

/// One entry into junction 4: from which lane, what the light showed that approach in the tick
/// the vehicle moved in, and its lowest speed while its front was within 2 m of its stop line.
struct Entry {
    lane: usize,
    aspect: Aspect,
    min_speed_near_line: f32,
}

/// Every entry into junction 4 over `seconds`.
fn entries(map: &Map, connected: usize, seconds: f32, seed: u64) -> Vec<Entry> {
    let cfg = TrafficConfig {
        connected,
        ..TrafficConfig::default()
    };
    let mut t = BuiltinTraffic::new(map, &cfg, seed).unwrap();
    let graph = t.lane_graph().clone();
    let mut before: Vec<Segment> = t.vehicles().iter().map(|v| v.segment).collect();
    // NaN until a vehicle has entered a lane during the run: vehicles start at rest, and their
    // first entry says nothing about the junction.
    let mut min_speed: Vec<f32> = vec![f32::NAN; before.len()];
    let mut out = Vec::new();
    for _ in 0..(seconds / 0.1) as usize {
        // The light as it was when the vehicles decided to move this tick.
        let aspects = [t.aspect(4, Axis::EastWest), t.aspect(4, Axis::NorthSouth)];
        t.step(0.1).unwrap();
        for (i, v) in t.vehicles().iter().enumerate() {
            match (before[i], v.segment) {
                (Segment::Lane(l), Segment::Movement(_)) => {
                    if graph.end_junction[l] == 4 && !min_speed[i].is_nan() {
                        let h = map.lanes[l].shape[1];
                        let g = map.lanes[l].shape[0];
                        let axis = Axis::of_heading((h.1 - g.1).atan2(h.0 - g.0));
                        let aspect = if axis == Axis::EastWest {
                            aspects[0]
                        } else {
                            aspects[1]
                        };
                        out.push(Entry {
                            lane: l,
                            aspect,
                            min_speed_near_line: min_speed[i],
                        });
                    }
                    min_speed[i] = f32::NAN;
                }
                (Segment::Movement(_), Segment::Lane(_)) => min_speed[i] = f32::INFINITY,
                (_, Segment::Lane(l)) => {
                    // Front within 2 m of this vehicle's stop line.
                    let line = t.junctions().stop_line[l][v.class];
                    if line - v.s <= 2.0 && !min_speed[i].is_nan() {
                        min_speed[i] = min_speed[i].min(v.v);
                    }
                }
                _ => {}
            }
            before[i] = v.segment;
        }
    }
    out
}

#[test]
fn nobody_enters_on_red() {
    let map = cross(JunctionControl::TrafficLight);
    let list = entries(&map, 30, 240.0, 11);
    // 240 s is 7 cycles: vehicles get through on each of the four approaches.
    assert!(list.len() >= 30, "only {} entries", list.len());
    for lane in 0..map.lanes.len() {
        let through = list.iter().filter(|e| e.lane == lane).count();
        let approaches_centre = map.lanes[lane].id.ends_with(">j1_1");
        assert_eq!(
            through > 0,
            approaches_centre,
            "lane {}: {through}",
            map.lanes[lane].id
        );
    }
    let red = list.iter().filter(|e| e.aspect == Aspect::Red).count();
    assert_eq!(red, 0, "{red} of {} entries on red", list.len());
    // And vehicles do wait for green: some entered after standing at the line.
    assert!(list.iter().any(|e| e.min_speed_near_line < 0.2));
}

#[test]
fn everybody_stops_at_a_stop_sign() {
    let map = cross(JunctionControl::StopSign);
    let list = entries(&map, 30, 240.0, 12);
    assert!(list.len() >= 30, "only {} entries", list.len());
    for e in &list {
        // Stopped (below 0.2 m/s) within 2 m of the line before entering.
        assert!(
            e.min_speed_near_line < 0.2,
            "entered from lane {} at {} m/s",
            e.lane,
            e.min_speed_near_line
        );
    }
}

#[test]
fn priority_junctions_let_vehicles_roll_through() {
    // The same network with a priority centre: vehicles stop there only when a conflicting
    // vehicle holds the box (first come, first served), so a good share passes without ever
    // dropping below the stop-sign threshold of 0.2 m/s, while at the stop sign none does.
    let map = cross(JunctionControl::Priority);
    let list = entries(&map, 20, 240.0, 13);
    assert!(list.len() >= 30, "only {} entries", list.len());
    let rolling = list.iter().filter(|e| e.min_speed_near_line >= 0.2).count();
    assert!(
        rolling * 5 >= list.len(),
        "{rolling} of {} passed rolling",
        list.len()
    );
}

#[test]
fn vehicles_turn_round_at_dead_ends() {
    // One 65 m road with two dead ends: 45 m lanes each way, U-turns at both ends. Four cars
    // keep circulating: each passes a junction 10 times in 120 s (a 90 m lap plus two short
    // U-turns takes about 24 s); a stuck car would pass at most once.
    let mut spec = GridSpec::town02();
    spec.columns = 2;
    spec.rows = 1;
    spec.with_obstacles = false;
    let map = spec.build();
    let cfg = TrafficConfig {
        connected: 4,
        bus_share: 0.0,
        truck_share: 0.0,
        bicycle_share: 0.0,
        pedestrian_share: 0.0,
        ..TrafficConfig::default()
    };
    let mut t = BuiltinTraffic::new(&map, &cfg, 2).unwrap();
    let mut passes = [0usize; 4];
    let mut before: Vec<Segment> = t.vehicles().iter().map(|v| v.segment).collect();
    for _ in 0..1200 {
        t.step(0.1).unwrap();
        for (i, v) in t.vehicles().iter().enumerate() {
            if matches!(
                (before[i], v.segment),
                (Segment::Lane(_), Segment::Movement(_))
            ) {
                passes[i] += 1;
            }
            before[i] = v.segment;
        }
    }
    eprintln!("junction passes per car: {passes:?}");
    assert!(
        passes.iter().all(|&p| p >= 6),
        "junction passes per car: {passes:?}"
    );
}
