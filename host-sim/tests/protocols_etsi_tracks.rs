//! The ETSI protocols as configured by default: rules on the tracker's estimates, pedestrians
//! and cyclists as a group, staggered starts, the sensor-information container once a second,
//! and reactive DCC. Scenes worked out by hand.
//!
//! The ego (station 7) stands at the origin facing east, so a report `ahead` metres ahead and
//! `left` to the left is at world (ahead, left). Unless a test says otherwise the starts are not
//! staggered, so the CP service starts at the first tick it sees.

use civs_firmware::messages::{Bsm, Cpm, ObjectClass, PerceivedObject, Pose};
use civs_sim::protocols::etsi::{Etsi, EtsiConfig};
use civs_sim::protocols::{ObuView, Protocol};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

fn report(
    id: u16,
    class: ObjectClass,
    ahead: f32,
    left: f32,
    heading_deg: f32,
    speed: f32,
) -> PerceivedObject {
    PerceivedObject {
        id,
        class,
        ahead,
        left,
        heading: heading_deg.to_radians(),
        speed,
        length: 4.54,
        width: 1.76,
        confidence: 90,
    }
}

fn car(id: u16, ahead: f32, speed: f32) -> PerceivedObject {
    report(id, ObjectClass::Car, ahead, 0.0, 0.0, speed)
}

fn bsm(station: u32, tick: u32) -> Bsm {
    Bsm {
        station,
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

fn decide_heard(
    p: &mut Etsi,
    tick: u32,
    detections: &[PerceivedObject],
    heard: &[Bsm],
) -> Option<Cpm> {
    let view = ObuView {
        tick,
        own: bsm(7, tick),
        detections,
        received_bsms: heard,
        received_cpms: Default::default(),
    };
    p.decide(&view)
}

fn decide(p: &mut Etsi, tick: u32, detections: &[PerceivedObject]) -> Option<Cpm> {
    decide_heard(p, tick, detections, &[])
}

/// The defaults without the staggered start.
fn unstaggered() -> EtsiConfig {
    EtsiConfig {
        stagger: false,
        ..EtsiConfig::default()
    }
}

fn etsi() -> Etsi {
    Etsi::new(unstaggered(), false, 1).unwrap()
}

/// The ticks at which a CPM carried object `id`.
fn inclusions(cpms: &[(u32, Cpm)], id: u16) -> Vec<u32> {
    cpms.iter()
        .filter(|(_, c)| c.objects.iter().any(|o| o.id == id))
        .map(|(t, _)| *t)
        .collect()
}

#[test]
fn a_car_at_constant_speed_is_included_every_4_m() {
    // 15 m/s = 1.5 m per tick, noise-free: the estimate is exact, so the 4 m rule fires every
    // third tick (4.5 m) — and the CPM carries the tracked state, 1.5 m further each tick.
    let mut p = etsi();
    let cpms: Vec<(u32, Cpm)> = (0..12)
        .filter_map(|t| decide(&mut p, t, &[car(3, 10.0 + 1.5 * t as f32, 15.0)]).map(|c| (t, c)))
        .collect();
    assert_eq!(inclusions(&cpms, 3), vec![0, 3, 6, 9]);
    let (_, at_9) = &cpms[3];
    assert_eq!(at_9.objects[0].ahead, 23.5);
    assert_eq!(at_9.objects[0].speed, 15.0);
}

/// A parked car 30 m ahead, 5 m to the left, facing north, reported for 10 s with the
/// simulator's default camera noise at 30 m (σ: position 0.4 m, heading 2.5°, speed 0.25 m/s).
fn noisy_parked_car(seed: u64) -> Vec<PerceivedObject> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = Normal::new(0.0f32, 1.0).unwrap();
    (0..100)
        .map(|_| {
            let mut r = report(
                4,
                ObjectClass::Car,
                30.0 + 0.4 * n.sample(&mut rng),
                5.0 + 0.4 * n.sample(&mut rng),
                90.0 + 2.5 * n.sample(&mut rng),
                0.0,
            );
            r.speed = (0.25 * n.sample(&mut rng)).max(0.0);
            r
        })
        .collect()
}

fn inclusion_ticks(config: EtsiConfig, reports: &[PerceivedObject]) -> Vec<u32> {
    let mut p = Etsi::new(config, false, 1).unwrap();
    (0..reports.len() as u32)
        .filter_map(|t| decide(&mut p, t, &reports[t as usize..=t as usize]).map(|c| (t, c)))
        .filter(|(_, c)| !c.objects.is_empty())
        .map(|(t, _)| t)
        .collect()
}

#[test]
fn a_parked_car_seen_with_noise_is_sent_once_a_second_not_every_tick() {
    let reports = noisy_parked_car(11);
    // On the tracks: the estimate stands still, so only the 1 s rule fires.
    let on_tracks = inclusion_ticks(unstaggered(), &reports);
    assert_eq!(on_tracks, (0..10).map(|s| 10 * s).collect::<Vec<_>>());
    // On the raw reports the heading noise alone (the difference of two draws has σ = 3.5°)
    // exceeds 4° about one tick in four: more than twice as many inclusions.
    let raw = EtsiConfig {
        stagger: false,
        objects: civs_sim::protocols::etsi::RuleObjects::Detections,
        ..EtsiConfig::default()
    };
    let on_reports = inclusion_ticks(raw, &reports);
    assert!(on_reports.len() > 2 * on_tracks.len(), "{on_reports:?}");
}

#[test]
fn a_crossing_group_of_pedestrians_goes_together_every_half_second() {
    // Three pedestrians cross 20 m ahead, walking north at 1.4 m/s (0.14 m per tick, too
    // little for any 4 m rule); a fourth steps off the kerb at tick 7. A parked car stands by.
    let walker = |id: u16, offset: f32, t: u32| {
        report(
            id,
            ObjectClass::Pedestrian,
            20.0 + offset,
            -6.0 + 0.14 * t as f32,
            90.0,
            1.4,
        )
    };
    let mut p = etsi();
    let mut cpms = Vec::new();
    for t in 0..16u32 {
        let mut seen = vec![
            car(1, 10.0, 0.0),
            walker(20, 0.0, t),
            walker(21, 1.5, t),
            walker(22, 3.0, t),
        ];
        if t >= 7 {
            seen.push(walker(23, 4.5, t - 7));
        }
        if let Some(c) = decide(&mut p, t, &seen) {
            cpms.push((t, c));
        }
    }
    // New at 0; waited 500 ms at 5; the newcomer at 7 takes the whole group along; then 500 ms
    // after 7 is 12.
    for id in [20, 21, 22] {
        assert_eq!(inclusions(&cpms, id), vec![0, 5, 7, 12], "pedestrian {id}");
    }
    assert_eq!(inclusions(&cpms, 23), vec![7, 12]);
    // The parked car keeps its own rule: new at 0, then after 1 s.
    assert_eq!(inclusions(&cpms, 1), vec![0, 10]);
}

#[test]
fn a_car_that_leaves_view_briefly_is_not_new_when_it_returns() {
    // Parked 25 m ahead, hidden from tick 2 to 6: its track coasts, and on return at tick 7 it
    // is the same object, not a new one — next included by the 1 s rule at tick 10.
    let mut p = etsi();
    let mut cpms = Vec::new();
    for t in 0..12u32 {
        let seen = if (2..=6).contains(&t) {
            vec![]
        } else {
            vec![car(5, 25.0, 0.0)]
        };
        if let Some(c) = decide(&mut p, t, &seen) {
            cpms.push((t, c));
        }
    }
    assert_eq!(inclusions(&cpms, 5), vec![0, 10]);
}

#[test]
fn a_car_gone_longer_than_the_tracker_coasts_is_new_when_it_returns() {
    // Hidden from tick 1 to 12 (more than the tracker's 10 coasting ticks): its track ended,
    // so on return at tick 13 it is a new track and goes in at once.
    let mut p = etsi();
    let mut cpms = Vec::new();
    for t in 0..15u32 {
        let seen = if (1..=12).contains(&t) {
            vec![]
        } else {
            vec![car(5, 25.0, 0.0)]
        };
        if let Some(c) = decide(&mut p, t, &seen) {
            cpms.push((t, c));
        }
    }
    assert_eq!(inclusions(&cpms, 5), vec![0, 13]);
}

#[test]
fn the_sensor_information_container_goes_exactly_once_a_second() {
    // A car appears at tick 3 and moves 5 m a tick (a CPM every tick from then on); before it,
    // nothing is perceived. The container rides at 0, 10, 20 and never in between.
    let mut p = etsi();
    let mut with_container = Vec::new();
    for t in 0..25u32 {
        let seen = if t >= 3 {
            vec![car(2, 5.0 * t as f32, 50.0)]
        } else {
            vec![]
        };
        if let Some(c) = decide(&mut p, t, &seen) {
            if c.sensor_info {
                with_container.push(t);
            }
        }
    }
    assert_eq!(with_container, vec![0, 10, 20]);

    // With nothing perceived at all, still one CPM a second, each with the container.
    let mut p = etsi();
    let sent: Vec<(u32, bool)> = (0..30)
        .filter_map(|t| decide(&mut p, t, &[]).map(|c| (t, c.sensor_info)))
        .collect();
    assert_eq!(sent, vec![(0, true), (10, true), (20, true)]);
}

#[test]
fn starts_are_staggered_by_seed_and_station() {
    // With nothing perceived, a vehicle's first CPM comes at its start offset.
    let first_cpm = |seed: u64, station: u32| -> u32 {
        let mut p = Etsi::new(EtsiConfig::default(), false, seed).unwrap();
        (0..20u32)
            .find(|&t| {
                let view = ObuView {
                    tick: t,
                    own: bsm(station, t),
                    detections: &[],
                    received_bsms: &[],
                    received_cpms: Default::default(),
                };
                p.decide(&view).is_some()
            })
            .unwrap()
    };
    let offsets: Vec<u32> = (1..=40).map(|s| first_cpm(3, s)).collect();
    assert!(offsets.iter().all(|&o| o < 10), "{offsets:?}");
    // Spread over the second: every one of the ten offsets is taken by some of 40 stations.
    for o in 0..10 {
        assert!(offsets.contains(&o), "offset {o} unused in {offsets:?}");
    }
    // A function of the seed: the same again, another seed another spread.
    assert_eq!(
        offsets,
        (1..=40).map(|s| first_cpm(3, s)).collect::<Vec<_>>()
    );
    assert_ne!(
        offsets,
        (1..=40).map(|s| first_cpm(4, s)).collect::<Vec<_>>()
    );
}

#[test]
fn dcc_stretches_the_interval_as_the_heard_load_rises() {
    // A car moving 5 m a tick is selected at every check; what spaces the CPMs is DCC. Each
    // heard BSM is 300 B = 2400 bit of γ·τ = 600 000 bit: 0.4 % of the channel.
    //   ticks 0–9:   no one heard           → CBR 0    Relaxed     50 ms → every tick
    //   ticks 10–29: 110 BSMs (CBR 0.44)    → Active 2 200 ms → every 2nd tick
    //   ticks 30–59: 180 BSMs (CBR 0.72)    → Restrictive 1000 ms → every 10th tick
    // The CBR is the mean of the last two ticks, so each step takes hold one tick late: at 10
    // it is (0 + 0.44)/2 = 0.22 (Relaxed), at 30 (0.44 + 0.72)/2 = 0.58 (Active 3, 3 ticks
    // after the CPM at 28: not yet), from 31 on Restrictive: 10 ticks after 28.
    let obu = civs_firmware::config::ObuConfig::PAPER;
    let mut p = Etsi::with_dcc(unstaggered(), 1, obu).unwrap();
    let heard = |n: usize, t: u32| (100..100 + n as u32).map(|s| bsm(s, t)).collect::<Vec<_>>();
    let mut sent = Vec::new();
    for t in 0..60u32 {
        let n = match t {
            0..=9 => 0,
            10..=29 => 110,
            _ => 180,
        };
        if decide_heard(&mut p, t, &[car(2, 5.0 * t as f32, 50.0)], &heard(n, t)).is_some() {
            sent.push(t);
        }
    }
    let mut expected: Vec<u32> = (0..=10).collect();
    expected.extend([12, 14, 16, 18, 20, 22, 24, 26, 28]);
    expected.extend([38, 48, 58]);
    assert_eq!(sent, expected);
}
