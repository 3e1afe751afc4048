//! The metric definitions on a hand-built world of three connected vehicles and two other road
//! users, every number worked out by hand in the comments.
//!
//! ```text
//!  A(1)──50 m──B(2)──20 m──C(3, pedestrian)──30 m──D(4, car)            E(5) at x = 310
//!  x=0         x=50        x=70                    x=100
//! ```
//! Within 75 m: of A → B (50), C (70); of B → A (50), C (20), D (50); of E → nobody.

use civs_sim::channel::{Delivery, MessageKind, StationIndex, TickOutcome};
use civs_sim::metrics::{Metrics, MetricsConfig, TickInput, TickRow};
use civs_sim::tick::{Aired, Message, SentCpm, StationTick, TickRecord};
use civs_sim::world::{Agent, AgentKind};

mod common;
use common::agent;

fn world() -> Vec<Agent> {
    vec![
        agent(1, AgentKind::ConnectedCar, 0.0),
        agent(2, AgentKind::ConnectedCar, 50.0),
        agent(3, AgentKind::Pedestrian, 70.0),
        agent(4, AgentKind::Car, 100.0),
        agent(5, AgentKind::ConnectedCar, 310.0),
    ]
}

/// A connected vehicle that sends no CPM (the metrics read no position of a station).
fn vehicle(id: u32, detected: &[u32], psi: u8) -> StationTick {
    StationTick {
        id,
        position: (0.0, 0.0),
        detected: detected.to_vec(),
        psi,
        cpm: None,
    }
}

/// The stations of the busy tick, by index: the three connected vehicles; index 3 names a
/// receiver 9 that is none of them (a reception beyond the stations counts for the PRR only).
const STATIONS: [u32; 4] = [1, 2, 5, 9];

/// An attempt at `receiver` (a station id of [`STATIONS`]), `distance_m` from the sender (the
/// metrics read nothing else).
fn rx(receiver: u32, distance_m: f32, delivered: bool) -> Delivery {
    let station = STATIONS.iter().position(|&id| id == receiver).unwrap();
    Delivery::new(StationIndex::new(station as u32), distance_m, delivered)
}

/// A message from the station of id `sender` (of [`STATIONS`]).
fn message(sender: u32, kind: MessageKind) -> Message {
    let from = STATIONS.iter().position(|&id| id == sender).unwrap();
    Message {
        from: StationIndex::new(from as u32),
        kind,
        bits: 8,
    }
}

/// Account one tick of `stations` whose `messages` had the given receptions, at `channel_load`.
fn record(
    metrics: &mut Metrics,
    agents: &[Agent],
    tick: u32,
    stations: Vec<StationTick>,
    messages: Vec<(Message, Vec<Delivery>)>,
    channel_load: f64,
) -> TickRow {
    let mut outcome = TickOutcome {
        mean_load: channel_load,
        ..TickOutcome::default()
    };
    for (_, receptions) in &messages {
        outcome.starts.push(outcome.deliveries.len());
        outcome.deliveries.extend_from_slice(receptions);
    }
    outcome.starts.push(outcome.deliveries.len());
    let messages = messages.into_iter().map(|(m, _)| m).collect();
    let record = TickRecord::with_messages(tick, stations.into_iter().collect(), messages)
        .expect("every message is from a station");
    let aired = Aired {
        record: &record,
        outcome: &outcome,
    };
    metrics.record_tick(&TickInput { agents, aired })
}

/// Tick 0: A sees nothing, B sees D and C and sends a CPM with both (121 + 2 × 35 = 191 bytes),
/// delivered to A (50 m), lost at E (260 m), and an attempt at 310 m (beyond the PRR range).
/// BSMs: B's reaches A; A's is lost at B.
fn busy_tick(metrics: &mut Metrics, agents: &[Agent]) -> TickRow {
    let b = StationTick {
        cpm: Some(SentCpm {
            bytes: 191,
            objects: 2,
            agents: vec![4, 3],
        }),
        ..vehicle(2, &[4, 3], 1)
    };
    let stations = vec![vehicle(1, &[], 2), b, vehicle(5, &[], 1)];
    let b_cpm = vec![rx(1, 50.0, true), rx(5, 260.0, false), rx(9, 310.0, false)];
    let (b_bsm, a_bsm) = (vec![rx(1, 50.0, true)], vec![rx(2, 50.0, false)]);
    let messages = vec![
        (message(2, MessageKind::Cpm), b_cpm),
        (message(2, MessageKind::Bsm), b_bsm),
        (message(1, MessageKind::Bsm), a_bsm),
    ];
    record(metrics, agents, 0, stations, messages, 0.25)
}

fn quiet_tick(metrics: &mut Metrics, agents: &[Agent], tick: u32) -> TickRow {
    let vehicles = vec![vehicle(1, &[], 1), vehicle(2, &[], 1), vehicle(5, &[], 1)];
    record(metrics, agents, tick, vehicles, Vec::new(), 0.0)
}

#[test]
fn one_tick_by_hand() {
    let agents = world();
    let mut m = Metrics::new(MetricsConfig::default());
    let row = busy_tick(&mut m, &agents);
    let s = m.summary();
    // Ground truth within 75 m: A 2 + B 3 + E 0 = 5.
    // Own cameras: A 0, B 2 (C, D)            → local detection ratio 2/5.
    // With CPMs: A also knows C from B's CPM  → detection ratio 3/5 (D is 100 m from A).
    assert_eq!(s.detection_ratio_local, Some(0.4));
    assert_eq!(s.detection_ratio, Some(0.6));
    assert_eq!(row.detection_ratio, Some(0.6));
    // Through V2X: A knows B (its BSM and CPM) and C (CPM object) = 2; B heard nothing = 0.
    assert_eq!(s.ear, Some(0.4));
    // PRR within 300 m: 1 of 2 (the 310 m attempt does not count).
    assert_eq!(s.packet_reception_ratio, Some(0.5));
    assert_eq!(row.cpm_receptions, 2);
    assert_eq!(row.cpm_delivered, 1);
    let bins: Vec<(f64, f64, u64, Option<f64>)> = s
        .prr_by_distance
        .iter()
        .map(|b| (b.from_m, b.to_m, b.attempted, b.prr))
        .collect();
    assert_eq!(
        bins,
        vec![
            (0.0, 50.0, 0, None),
            (50.0, 100.0, 1, Some(1.0)),
            (100.0, 150.0, 0, None),
            (150.0, 200.0, 0, None),
            (200.0, 250.0, 0, None),
            (250.0, 300.0, 1, Some(0.0)),
        ]
    );
    // BSMs within range: 1 of 2.
    assert_eq!(s.bsm_reception_ratio, Some(0.5));
    // 3 vehicles × 0.1 s = 0.3 vehicle-seconds: 2 objects → 6.666667 /s, 1 CPM → 3.333333 /s.
    assert_eq!(s.vehicle_seconds, 0.3);
    assert_eq!(s.objects_per_vehicle_per_s, Some(6.666667));
    assert_eq!(s.cpms_per_vehicle_per_s, Some(3.333333));
    assert_eq!(s.mean_cpm_bytes, Some(191.0));
    assert_eq!(s.channel_load, Some(0.25));
    // ψ: A at 2, B and E at 1.
    assert_eq!(s.psi_distribution, [0.666667, 0.333333, 0.0, 0.0, 0.0]);
    // AoI: A knows C from a CPM generated this tick: one sample of age 0.
    assert_eq!(s.aoi.samples, 1);
    assert_eq!(s.aoi.mean_ms, Some(0.0));
}

#[test]
fn cpm_knowledge_lasts_the_window_and_ages() {
    let agents = world();
    let mut m = Metrics::new(MetricsConfig::default());
    busy_tick(&mut m, &agents);
    // Ticks 1–9: A still knows C from the CPM received at tick 0 (t − 0 < W = 10), which the
    // tracked reading counts (1 of 5); the per-tick reading (the row's) counts only what is
    // detected or delivered at t: nothing.
    for t in 1..10 {
        assert_eq!(
            quiet_tick(&mut m, &agents, t).detection_ratio,
            Some(0.0),
            "tick {t}"
        );
    }
    // Tick 10: t − 0 = W, forgotten.
    assert_eq!(quiet_tick(&mut m, &agents, 10).detection_ratio, Some(0.0));
    let s = m.summary();
    // Ages 0, 1, …, 9 ticks: mean 450 ms; median: 5th of 10 sorted samples = 400 ms; 95th
    // percentile: the 10th (⌈9.5⌉) = 900 ms.
    assert_eq!(s.aoi.samples, 10);
    assert_eq!(s.aoi.mean_ms, Some(450.0));
    assert_eq!(s.aoi.p50_ms, Some(400.0));
    assert_eq!(s.aoi.p95_ms, Some(900.0));
    // Over 11 ticks, tracked: known (3 + 9 × 1 + 0) / truth (11 × 5) = 12 / 55; per tick, only
    // the busy tick's 3 of 5: 3 / 55.
    assert_eq!(
        s.detection_ratio_tracked,
        Some((12.0f64 / 55.0 * 1e6).round() / 1e6)
    );
    assert_eq!(s.detection_ratio, Some((3.0f64 / 55.0 * 1e6).round() / 1e6));
    // Channel load: mean of 0.25 and ten zeros.
    assert_eq!(s.channel_load, Some(0.022727));
}

#[test]
fn a_vehicle_that_leaves_takes_its_knowledge_and_counts_no_more() {
    let agents = world();
    let mut m = Metrics::new(MetricsConfig::default());
    busy_tick(&mut m, &agents);
    // Tick 1: A has left the traffic; B and E remain, nobody detects anything.
    let remaining: Vec<Agent> = agents.iter().copied().filter(|a| a.id != 1).collect();
    let vehicles = vec![vehicle(2, &[], 1), vehicle(5, &[], 1)];
    let row = record(&mut m, &remaining, 1, vehicles, Vec::new(), 0.0);
    // B's ground truth: C and D (A is gone) = 2, none known.
    assert_eq!(row.detection_ratio, Some(0.0));
    assert_eq!(row.connected, 2);
    // Vehicle-seconds: 0.3 + 0.2.
    assert_eq!(m.summary().vehicle_seconds, 0.5);
}

#[test]
fn empty_runs_report_no_ratio_rather_than_zero() {
    let m = Metrics::new(MetricsConfig::default());
    let s = m.summary();
    assert_eq!(s.detection_ratio, None);
    assert_eq!(s.packet_reception_ratio, None);
    assert_eq!(s.mean_cpm_bytes, None);
    assert_eq!(s.aoi.samples, 0);
}

#[test]
fn knowledge_of_a_road_user_that_left_passes_to_no_newcomer() {
    let agents = world();
    let mut m = Metrics::new(MetricsConfig::default());
    busy_tick(&mut m, &agents);
    // From tick 1 the pedestrian C (3) is gone and a pedestrian F (6) stands where it stood; from
    // tick 10, when C's record has left the window, a third one, G (7), joins them there.
    let f = agent(6, AgentKind::Pedestrian, 70.0);
    let g = agent(7, AgentKind::Pedestrian, 70.0);
    let vehicles = vec![vehicle(1, &[], 1), vehicle(2, &[], 1), vehicle(5, &[], 1)];
    for t in 1..=12 {
        let mut now: Vec<Agent> = agents.iter().copied().filter(|a| a.id != 3).collect();
        now.push(f);
        if t >= 10 {
            now.push(g);
        }
        let row = record(&mut m, &now, t, vehicles.clone(), Vec::new(), 0.0);
        // A's CPM knowledge was of C only: nobody knows F or G, whatever A's memory holds.
        assert_eq!(row.detection_ratio, Some(0.0), "tick {t}");
        // Through V2X A still knows B (heard at tick 0) until tick 9: 1 of A 2 + B 3 (+ 2 with G).
        let expected = match t {
            1..=9 => Some(0.2),
            _ => Some(0.0),
        };
        assert_eq!(row.ear, expected, "tick {t}");
    }
}
