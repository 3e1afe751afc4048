//! ETSI generation rules and the look-ahead on constructed object reports, with the rules run
//! on the raw reports (`EtsiConfig::before_issue_12`: no tracker, no group, no stagger, the
//! sensor-information container only in CPMs sent anyway, the age rule at 1.1 s), so that each
//! report is exactly the state compared. `protocols_etsi_tracks.rs` tests the same rules on
//! the tracker's estimates.
//!
//! The ego sits at the origin heading east, so an object's vehicle-frame report equals its world
//! position; every threshold is tested just below and just above.

use civs_firmware::messages::{Bsm, Cpm, ObjectClass, PerceivedObject, Pose};
use civs_sim::protocols::etsi::{Etsi, EtsiConfig};
use civs_sim::protocols::periodic::Periodic;
use civs_sim::protocols::{ObuView, Protocol};

fn object(id: u16, ahead: f32, speed: f32, heading_deg: f32) -> PerceivedObject {
    PerceivedObject {
        id,
        class: ObjectClass::Car,
        ahead,
        left: 0.0,
        heading: heading_deg.to_radians(),
        speed,
        length: 4.54,
        width: 1.76,
        confidence: 90,
    }
}

fn own(tick: u32) -> Bsm {
    Bsm {
        station: 7,
        tick,
        pose: Pose {
            x: 0.0,
            y: 0.0,
            heading: 0.0,
        },
        speed: 0.0,
        acceleration: 0.0,
    }
}

fn decide(p: &mut impl Protocol, tick: u32, detections: &[PerceivedObject]) -> Option<Cpm> {
    let view = ObuView {
        tick,
        own: own(tick),
        detections,
        received_bsms: &[],
        received_cpms: Default::default(),
    };
    p.decide(&view)
}

fn ids(cpm: &Cpm) -> Vec<u16> {
    cpm.objects.iter().map(|o| o.id).collect()
}

fn raw() -> EtsiConfig {
    EtsiConfig::before_issue_12()
}

fn etsi() -> Etsi {
    Etsi::new(raw(), false, 1).unwrap()
}

#[test]
fn a_new_object_is_included_and_an_unchanged_one_is_not() {
    let mut p = etsi();
    let first = decide(&mut p, 0, &[object(1, 20.0, 0.0, 0.0)]).unwrap();
    assert_eq!(ids(&first), vec![1]);
    assert_eq!(first.station, 7);
    assert!(
        first.sensor_info,
        "the first CPM carries the sensor information"
    );
    // Unchanged at tick 1: nothing qualifies and 1000 ms have not passed: no CPM.
    assert_eq!(decide(&mut p, 1, &[object(1, 20.0, 0.0, 0.0)]), None);
    // A second object appears: only the new one goes in.
    let cpm = decide(
        &mut p,
        2,
        &[object(1, 20.0, 0.0, 0.0), object(2, 30.0, 0.0, 0.0)],
    )
    .unwrap();
    assert_eq!(ids(&cpm), vec![2]);
    assert!(!cpm.sensor_info, "sensor information only once a second");
}

#[test]
fn position_change_threshold_is_4_m() {
    let mut p = etsi();
    decide(&mut p, 0, &[object(1, 20.0, 0.0, 0.0)]).unwrap();
    assert_eq!(
        decide(&mut p, 1, &[object(1, 23.9, 0.0, 0.0)]),
        None,
        "moved 3.9 m"
    );
    let cpm = decide(&mut p, 2, &[object(1, 24.1, 0.0, 0.0)]).expect("moved 4.1 m");
    assert_eq!(ids(&cpm), vec![1]);
    // Compared with the state as last included (24.1 m), not with the first one.
    assert_eq!(
        decide(&mut p, 3, &[object(1, 28.0, 0.0, 0.0)]),
        None,
        "3.9 m since last included"
    );
}

#[test]
fn speed_change_threshold_is_half_a_metre_per_second() {
    let mut p = etsi();
    decide(&mut p, 0, &[object(1, 20.0, 5.0, 0.0)]).unwrap();
    assert_eq!(
        decide(&mut p, 1, &[object(1, 20.0, 5.4, 0.0)]),
        None,
        "0.4 m/s faster"
    );
    assert_eq!(
        decide(&mut p, 2, &[object(1, 20.0, 4.6, 0.0)]),
        None,
        "0.4 m/s slower"
    );
    assert_eq!(
        ids(&decide(&mut p, 3, &[object(1, 20.0, 5.6, 0.0)]).unwrap()),
        vec![1]
    );
}

#[test]
fn heading_change_threshold_is_4_degrees() {
    let mut p = etsi();
    decide(&mut p, 0, &[object(1, 20.0, 0.0, 0.0)]).unwrap();
    assert_eq!(
        decide(&mut p, 1, &[object(1, 20.0, 0.0, 3.9)]),
        None,
        "turned 3.9°"
    );
    assert_eq!(
        decide(&mut p, 2, &[object(1, 20.0, 0.0, -3.9)]),
        None,
        "turned −3.9°"
    );
    assert_eq!(
        ids(&decide(&mut p, 3, &[object(1, 20.0, 0.0, 4.1)]).unwrap()),
        vec![1]
    );
}

#[test]
fn heading_change_wraps_around_pi() {
    let mut p = etsi();
    decide(&mut p, 0, &[object(1, 20.0, 0.0, 179.0)]).unwrap();
    // 179° → −179° is a 2° turn, not 358°.
    assert_eq!(decide(&mut p, 1, &[object(1, 20.0, 0.0, -179.0)]), None);
}

#[test]
fn an_object_is_repeated_after_more_than_one_second() {
    let mut p = etsi();
    decide(&mut p, 0, &[object(1, 20.0, 0.0, 0.0)]).unwrap();
    for t in 1..10 {
        assert_eq!(
            decide(&mut p, t, &[object(1, 20.0, 0.0, 0.0)]),
            None,
            "tick {t}"
        );
    }
    // 1.0 s since the object was included: not "more than 1 s", but T_GenCpmMax = 1000 ms
    // since the last CPM forces a CPM without objects.
    let forced = decide(&mut p, 10, &[object(1, 20.0, 0.0, 0.0)]).expect("1000 ms since last CPM");
    assert!(forced.objects.is_empty());
    assert!(
        forced.sensor_info,
        "1 s since the sensor information was sent"
    );
    // 1.1 s since the object was included: it goes in.
    assert_eq!(
        ids(&decide(&mut p, 11, &[object(1, 20.0, 0.0, 0.0)]).unwrap()),
        vec![1]
    );
}

#[test]
fn generation_period_bounds() {
    // Without objects: one CPM every T_GenCpmMax = 1000 ms, starting with the first check.
    let mut p = etsi();
    let ticks: Vec<u32> = (0..35)
        .filter(|&t| decide(&mut p, t, &[]).is_some())
        .collect();
    assert_eq!(ticks, vec![0, 10, 20, 30]);

    // An object that moves 5 m every tick qualifies every tick; with T_GenCpm = 300 ms the
    // checks, and so the CPMs, come every third tick.
    let config = EtsiConfig {
        generation_period_ms: 300,
        ..raw()
    };
    let mut p = Etsi::new(config, false, 1).unwrap();
    let ticks: Vec<u32> = (0..10)
        .filter(|&t| decide(&mut p, t, &[object(1, 5.0 * t as f32, 0.0, 0.0)]).is_some())
        .collect();
    assert_eq!(ticks, vec![0, 3, 6, 9]);

    // With the default 100 ms, every tick.
    let mut p = etsi();
    let n = (0..10)
        .filter(|&t| decide(&mut p, t, &[object(1, 5.0 * t as f32, 0.0, 0.0)]).is_some())
        .count();
    assert_eq!(n, 10);
}

#[test]
fn out_of_range_periods_are_refused_naming_the_key() {
    for (config, key) in [
        (
            EtsiConfig {
                generation_period_ms: 50,
                ..EtsiConfig::default()
            },
            "generation_period_ms",
        ),
        (
            EtsiConfig {
                generation_period_ms: 1100,
                ..EtsiConfig::default()
            },
            "generation_period_ms",
        ),
        (
            EtsiConfig {
                generation_period_ms: 150,
                ..EtsiConfig::default()
            },
            "generation_period_ms",
        ),
        (
            EtsiConfig {
                generation_period_ms: 500,
                max_period_ms: 400,
                ..EtsiConfig::default()
            },
            "max_period_ms",
        ),
    ] {
        let message = Etsi::new(config, false, 1).unwrap_err().to_string();
        assert!(message.contains(key), "{message}");
        assert!(message.contains("allowed"), "{message}");
    }
}

/// Object A drives 15 m/s (1.5 m per tick), object B 12 m/s (1.2 m per tick), both east.
fn two_tracks(t: u32) -> [PerceivedObject; 2] {
    [
        object(1, 10.0 + 1.5 * t as f32, 15.0, 0.0),
        object(2, 40.0 + 1.2 * t as f32, 12.0, 0.0),
    ]
}

fn run(mut p: Etsi) -> Vec<(u32, Vec<u16>)> {
    (0..10)
        .filter_map(|t| decide(&mut p, t, &two_tracks(t)).map(|c| (t, ids(&c))))
        .collect()
}

#[test]
fn plain_etsi_on_two_constant_velocity_tracks() {
    // A moves > 4 m every 3 ticks (4.5 m); B every 4 ticks (4.8 m; 3.6 m after 3).
    assert_eq!(
        run(etsi()),
        vec![
            (0, vec![1, 2]),
            (3, vec![1]),
            (4, vec![2]),
            (6, vec![1]),
            (8, vec![2]),
            (9, vec![1])
        ]
    );
}

#[test]
fn lookahead_includes_what_would_trigger_at_the_next_check() {
    // At tick 3 A triggers; B has moved 3.6 m and is predicted at 4.8 m by tick 4, so it rides
    // along. At tick 6 B has moved 3.6 m since tick 3, predicted 4.8 m: rides along again.
    let lookahead = Etsi::new(raw(), true, 1).unwrap();
    assert_eq!(
        run(lookahead),
        vec![
            (0, vec![1, 2]),
            (3, vec![1, 2]),
            (6, vec![1, 2]),
            (9, vec![1, 2])
        ]
    );
}

#[test]
fn periodic_sends_every_object_every_tick_it_perceives_any() {
    let mut p = Periodic::new();
    let objects = [
        object(1, 10.0, 0.0, 0.0),
        object(2, 20.0, 0.0, 0.0),
        object(3, 30.0, 0.0, 0.0),
    ];
    let first = decide(&mut p, 0, &objects).unwrap();
    assert_eq!(ids(&first), vec![1, 2, 3]);
    assert!(first.sensor_info);
    assert_eq!(first.tick, 0);
    assert!(!decide(&mut p, 1, &objects).unwrap().sensor_info);
    assert_eq!(
        decide(&mut p, 2, &[]),
        None,
        "nothing perceived: nothing sent"
    );
    assert!(
        decide(&mut p, 10, &objects[..1]).unwrap().sensor_info,
        "again after 1 s"
    );
}
