//! The tracker on scenes worked out by hand. The ego stands at the origin facing east, so an
//! object `ahead` metres ahead and `left` to the left is at world (ahead, left). Detections are
//! noise-free unless said otherwise, so a constant-velocity object is predicted exactly
//! (10 m/s × 0.1 s = 1 m per tick is exact in f32) and every innovation is zero.

use civs_firmware::config::{MAX_OBJECTS, MAX_TRACKS};
use civs_firmware::messages::{ObjectClass, PerceivedObject, Pose};
use civs_firmware::tracker::{Tracker, TrackerConfig, TrackerError};

const EGO: Pose = Pose {
    x: 0.0,
    y: 0.0,
    heading: 0.0,
};

fn object(
    id: u16,
    class: ObjectClass,
    ahead: f32,
    left: f32,
    heading: f32,
    speed: f32,
) -> PerceivedObject {
    PerceivedObject {
        id,
        class,
        ahead,
        left,
        heading,
        speed,
        length: 4.54,
        width: 1.76,
        confidence: 90,
    }
}

fn car(id: u16, ahead: f32, left: f32, heading: f32, speed: f32) -> PerceivedObject {
    object(id, ObjectClass::Car, ahead, left, heading, speed)
}

fn tracker() -> Tracker {
    Tracker::new(TrackerConfig::DEFAULT).unwrap()
}

#[test]
fn a_car_at_constant_speed_keeps_one_id_and_an_exact_estimate() {
    let mut t = tracker();
    for tick in 0..20u32 {
        let x = 20.0 + tick as f32; // 10 m/s east
        let summary = t.step(tick, &EGO, &[car(7, x, 0.0, 0.0, 10.0)]).unwrap();
        assert_eq!(summary.started, u16::from(tick == 0));
        assert_eq!(summary.assigned, u16::from(tick > 0));
    }
    let [track] = t.tracks() else {
        panic!("one track expected, got {:?}", t.tracks())
    };
    assert_eq!(track.id, 0);
    assert_eq!(track.tag, 7);
    assert_eq!(track.position(), (39.0, 0.0));
    assert_eq!(track.speed(), 10.0);
    assert_eq!(track.heading(), 0.0);
    assert_eq!(track.hits, 20);
}

#[test]
fn detection_ids_play_no_part_in_association() {
    // The camera renumbers the car every tick; the tracker still sees one object.
    let mut t = tracker();
    for tick in 0..5u32 {
        let x = 20.0 + tick as f32;
        t.step(tick, &EGO, &[car(100 + tick as u16, x, 0.0, 0.0, 10.0)])
            .unwrap();
    }
    assert_eq!(t.tracks().len(), 1);
    assert_eq!(t.tracks()[0].id, 0);
    assert_eq!(t.tracks()[0].tag, 104);
}

#[test]
fn a_car_that_leaves_view_for_half_a_second_comes_back_on_its_own_track() {
    let mut t = tracker();
    for tick in 0..3u32 {
        t.step(tick, &EGO, &[car(1, 20.0 + tick as f32, 0.0, 0.0, 10.0)])
            .unwrap();
    }
    // Hidden for ticks 3..=7: the track coasts at 10 m/s.
    for tick in 3..8u32 {
        let s = t.step(tick, &EGO, &[]).unwrap();
        assert_eq!(s.ended, 0);
        assert_eq!(t.tracks()[0].position(), (20.0 + tick as f32, 0.0));
    }
    // Back at tick 8 exactly where the prediction put it: the same id.
    let s = t.step(8, &EGO, &[car(1, 28.0, 0.0, 0.0, 10.0)]).unwrap();
    assert_eq!((s.assigned, s.started), (1, 0));
    assert_eq!(t.tracks()[0].id, 0);
    assert_eq!(t.tracks()[0].last_seen, 8);
}

#[test]
fn a_car_unseen_for_more_than_a_second_ends_and_returns_as_a_new_track() {
    let mut t = tracker();
    t.step(0, &EGO, &[car(1, 20.0, 0.0, 0.0, 10.0)]).unwrap();
    // max_coast_ticks = 10: still coasting at tick 10 (10 ticks unseen), ended at tick 11.
    t.step(10, &EGO, &[]).unwrap();
    assert_eq!(t.tracks().len(), 1);
    let s = t.step(11, &EGO, &[]).unwrap();
    assert_eq!(s.ended, 1);
    assert!(t.tracks().is_empty());
    let s = t.step(12, &EGO, &[car(1, 32.0, 0.0, 0.0, 10.0)]).unwrap();
    assert_eq!(s.started, 1);
    assert_eq!(t.tracks()[0].id, 1);
}

#[test]
fn two_cars_passing_each_other_keep_their_ids_whatever_the_detection_order() {
    // A drives east at left = +1.5 from x = 10, B drives west at left = −1.5 from x = 30; they
    // pass at tick 10 (x = 20). The camera lists them nearest first, so the order flips.
    let mut t = tracker();
    let pi = core::f32::consts::PI;
    for tick in 0..21u32 {
        let a = car(1, 10.0 + tick as f32, 1.5, 0.0, 10.0);
        let b = car(2, 30.0 - tick as f32, -1.5, pi, 10.0);
        let detections = if tick % 2 == 0 { [a, b] } else { [b, a] };
        t.step(tick, &EGO, &detections).unwrap();
    }
    let [first, second] = t.tracks() else {
        panic!("two tracks expected, got {:?}", t.tracks())
    };
    assert_eq!((first.id, first.tag), (0, 1));
    assert_eq!(first.position(), (30.0, 1.5));
    assert_eq!((second.id, second.tag), (1, 2));
    assert_eq!(second.position(), (10.0, -1.5));
}

#[test]
fn a_pedestrian_never_joins_a_car_track_at_the_same_spot() {
    let mut t = tracker();
    t.step(0, &EGO, &[car(1, 15.0, 0.0, 0.0, 0.0)]).unwrap();
    let walker = object(2, ObjectClass::Pedestrian, 15.0, 0.0, 0.0, 0.0);
    let s = t
        .step(1, &EGO, &[car(1, 15.0, 0.0, 0.0, 0.0), walker])
        .unwrap();
    assert_eq!((s.assigned, s.started), (1, 1));
    assert_eq!(t.tracks()[1].class, ObjectClass::Pedestrian);
}

#[test]
fn a_jump_beyond_the_gate_starts_a_new_track() {
    // Fresh track: position variance σp² = (0.1 + 0.01·20)² = 0.09 m²; one tick later it is
    // 0.09 + 0.01·σv² + Q ≈ 0.09 m² (σv = 0.2 m/s), and S adds the new report's
    // (0.1 + 0.01·25)² = 0.1225 m²: S ≈ 0.21 m². A car reported 5 m off its prediction has
    // d² ≈ 25 / 0.21 ≈ 117, far outside the gate of 25; 2 m off (the report at 22 m has
    // σ = 0.32 m, so S ≈ 0.19 m² and d² ≈ 21) is inside.
    let mut t = tracker();
    t.step(0, &EGO, &[car(1, 20.0, 0.0, 0.0, 0.0)]).unwrap();
    let s = t.step(1, &EGO, &[car(1, 25.0, 0.0, 0.0, 0.0)]).unwrap();
    assert_eq!((s.assigned, s.started), (0, 1));
    assert_eq!(t.tracks().len(), 2);
    let mut t = tracker();
    t.step(0, &EGO, &[car(1, 20.0, 0.0, 0.0, 0.0)]).unwrap();
    let s = t.step(1, &EGO, &[car(1, 22.0, 0.0, 0.0, 0.0)]).unwrap();
    assert_eq!((s.assigned, s.started), (1, 0));
}

#[test]
fn a_parked_car_seen_with_noise_settles_and_keeps_its_heading() {
    // Heading noise ±3° around 90° (north), speed noise up to 0.2 m/s: the estimated speed
    // stays under 1 m/s, so the reported heading is the measured one, never a wild course.
    let mut t = tracker();
    let half_pi = core::f32::consts::FRAC_PI_2;
    let jitter = [
        0.03f32, -0.05, 0.01, 0.04, -0.02, 0.0, -0.04, 0.05, 0.02, -0.01,
    ];
    for (tick, j) in jitter.iter().enumerate() {
        let speed = (j * 4.0).max(0.0);
        let c = car(1, 30.0 + j, 5.0 - j, half_pi + j, speed);
        t.step(tick as u32, &EGO, &[c]).unwrap();
    }
    let track = &t.tracks()[0];
    assert_eq!(t.tracks().len(), 1);
    assert!(track.speed() < 0.2, "speed {}", track.speed());
    assert!(!track.has_course());
    assert!((track.heading() - (half_pi - 0.01)).abs() < 1e-6);
    let (x, y) = track.position();
    assert!(
        (x - 30.0).abs() < 0.05 && (y - 5.0).abs() < 0.05,
        "({x}, {y})"
    );
}

#[test]
fn the_sixty_fifth_object_is_left_untracked() {
    let mut t = tracker();
    let near: Vec<_> = (0..MAX_OBJECTS as u16)
        .map(|i| {
            object(
                i,
                ObjectClass::StaticObstacle,
                10.0 + 3.0 * f32::from(i),
                0.0,
                0.0,
                0.0,
            )
        })
        .collect();
    let s = t.step(0, &EGO, &near).unwrap();
    assert_eq!(s.started as usize, MAX_TRACKS);
    // 64 other objects elsewhere while the first 64 coast: no room for any of them.
    let far: Vec<_> = (0..MAX_OBJECTS as u16)
        .map(|i| {
            object(
                i,
                ObjectClass::StaticObstacle,
                10.0 + 3.0 * f32::from(i),
                50.0,
                0.0,
                0.0,
            )
        })
        .collect();
    let s = t.step(1, &EGO, &far).unwrap();
    assert_eq!((s.started, s.untracked), (0, MAX_OBJECTS as u16));
}

#[test]
fn the_const_tracker_is_the_validated_default_one() {
    let t = Tracker::with_defaults();
    assert_eq!(*t.config(), TrackerConfig::DEFAULT);
    assert!(t.tracks().is_empty());
    assert!(TrackerConfig::DEFAULT.validate().is_ok());
}

#[test]
fn time_only_moves_forward_and_bad_numbers_are_refused() {
    let mut t = tracker();
    t.step(5, &EGO, &[]).unwrap();
    assert_eq!(
        t.step(5, &EGO, &[]),
        Err(TrackerError::TickNotAfterLast { tick: 5, last: 5 })
    );
    let nan_pose = Pose { x: f32::NAN, ..EGO };
    assert_eq!(
        t.step(6, &nan_pose, &[]),
        Err(TrackerError::NonFiniteEgoPose { tick: 6 })
    );
    let s = t
        .step(
            7,
            &EGO,
            &[car(1, f32::NAN, 0.0, 0.0, 0.0), car(2, 10.0, 0.0, 0.0, 0.0)],
        )
        .unwrap();
    assert_eq!((s.rejected, s.started), (1, 1));
    assert_eq!(
        TrackerError::TickNotAfterLast { tick: 5, last: 5 }.to_string(),
        "tracker handed tick 5, not after the last tick 5: reset it first"
    );
}

mod arbitrary_input {
    use super::*;
    use proptest::prelude::*;

    fn any_object() -> impl Strategy<Value = PerceivedObject> {
        let f = proptest::num::f32::ANY;
        (any::<u16>(), 0usize..6, f, f, f, f, f, f).prop_map(|(id, c, a, l, h, s, len, w)| {
            let classes = [
                ObjectClass::Car,
                ObjectClass::Bus,
                ObjectClass::Truck,
                ObjectClass::Bicycle,
                ObjectClass::Pedestrian,
                ObjectClass::StaticObstacle,
            ];
            PerceivedObject {
                id,
                class: classes[c],
                ahead: a,
                left: l,
                heading: h,
                speed: s,
                length: len,
                width: w,
                confidence: 50,
            }
        })
    }

    proptest! {
        // Any floats at all (NaN, infinities, 1e38) over several ticks: no panic, never more
        // than MAX_TRACKS tracks, ids unique among live tracks.
        #[test]
        fn never_panics_and_keeps_its_bounds(
            frames in proptest::collection::vec(proptest::collection::vec(any_object(), 0..80), 1..8),
            pose in (proptest::num::f32::ANY, proptest::num::f32::ANY, proptest::num::f32::ANY),
        ) {
            let mut t = Tracker::new(TrackerConfig::DEFAULT).unwrap();
            let ego = Pose { x: pose.0, y: pose.1, heading: pose.2 };
            for (tick, detections) in frames.iter().enumerate() {
                let _ = t.step(tick as u32, &ego, detections);
                prop_assert!(t.tracks().len() <= MAX_TRACKS);
                let mut ids: Vec<u16> = t.tracks().iter().map(|tr| tr.id).collect();
                ids.sort_unstable();
                ids.dedup();
                prop_assert_eq!(ids.len(), t.tracks().len());
                let _ = t.fingerprint();
                for tr in t.tracks() {
                    let _ = (tr.speed(), tr.heading(), tr.to_object(&ego, tr.tag));
                }
            }
        }
    }
}
