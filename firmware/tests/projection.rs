//! The circular projection on scenes whose answer is worked out by hand here.
//!
//! Geometry (module docs of `projection`): slices of 36° from −90° (slice 0, right) to +90°
//! (slice 4, left); the middle slice 2 is [−18°, 18°]. Rings of 25 m; cell = ring·5 + slice.
//! Mid-radii 12.5 / 37.5 / 62.5 m. Occluded needs ≥ 50 % of the cell's 36° in shadow.

mod common;

use std::collections::HashSet;

use civs_firmware::config::{ObuConfig, CELLS};
use civs_firmware::messages::{Bsm, Cpm, PerceivedObject};
use civs_firmware::projection::{project, project_states, Category, CellState, Local};
use common::*;
use proptest::prelude::*;

const C: ObuConfig = ObuConfig::PAPER;

fn only(pairs: &[(usize, Category)]) -> [Category; CELLS] {
    let mut cells = [Category::Empty; CELLS];
    for &(i, c) in pairs {
        cells[i] = c;
    }
    cells
}

fn scene(detections: &[PerceivedObject], bsms: &[Bsm], cpms: &[Cpm]) -> [Category; CELLS] {
    project(&C, &ego_at_origin(), detections, bsms, cpms)
}

#[test]
fn table_numbering_round_trips_and_is_one_to_thirteen() {
    for (i, c) in Category::ALL.iter().enumerate() {
        assert_eq!(c.table_id() as usize, i + 1);
        assert_eq!(Category::from_table_id(c.table_id()), Some(*c));
        assert_eq!(c.meaning().category(), *c);
    }
    assert_eq!(Category::from_table_id(0), None);
    assert_eq!(Category::from_table_id(14), None);
    // Spot checks against the printed table: 5 = Occupied, BSM ✓, CPM x, Object ✓.
    assert_eq!(Category::OccupiedBsmCpmObject.table_id(), 5);
    assert_eq!(Category::Occluded.table_id(), 8);
    assert_eq!(Category::OccludedBsmCpmCpmObject.table_id(), 13);
}

#[test]
fn every_cell_state_maps_onto_table_one_and_excluded_rows_cannot_appear() {
    let mut seen = HashSet::new();
    for local in [Local::Empty, Local::Occupied, Local::Occluded] {
        for bits in 0..8u8 {
            let (bsm, cpm, cpm_object) = (bits & 1 != 0, bits & 2 != 0, bits & 4 != 0);
            let state = CellState {
                local,
                bsm,
                cpm,
                cpm_object,
            };
            let c = state.category();
            let m = c.meaning();
            if local == Local::Empty {
                assert_eq!(c, Category::Empty, "{state:?}");
            } else {
                // A CPM sender is a BSM sender: the flags come back with bsm |= cpm.
                let expect = CellState {
                    local,
                    bsm: bsm || cpm,
                    cpm,
                    cpm_object,
                };
                assert_eq!(m, expect, "{state:?}");
            }
            // No category means "CPM without BSM".
            assert!(!m.cpm || m.bsm, "CPM implies BSM");
            seen.insert(c);
        }
    }
    // 24 states reach exactly the 13 rows.
    assert_eq!(seen.len(), 13);
}

/// Build, for each category, a scene that gives it to cell 7 (ring 1, middle slice, whose
/// centre is 37.5 m straight ahead), and check the whole projection.
#[test]
fn all_thirteen_categories_come_out_of_hand_built_scenes() {
    for target in Category::ALL {
        let m = target.meaning();
        let mut detections = Vec::new();
        let mut bsms = Vec::new();
        let mut cpms = Vec::new();
        let mut expected = [Category::Empty; CELLS];
        match m.local {
            Local::Empty => {}
            // A car centred in the cell; its shadow (±1.4°) is too thin to occlude anything.
            Local::Occupied => detections.push(car(37.5, 0.0)),
            // A car 5 m ahead: near corners (2.73, ±0.88) at ±17.9°, i.e. 99 % of the middle
            // slice, beyond 2.87 m: rings 1 and 2 of slice 2 are Occluded, ring 0 Occupied.
            Local::Occluded => {
                detections.push(car(5.0, 0.0));
                expected[2] = Category::Occupied;
                expected[12] = Category::Occluded;
            }
        }
        if m.cpm {
            // A CPM sender at (40, 1), reporting nothing.
            cpms.push(cpm(2, 40.0, 1.0, 0.0, &[]));
        } else if m.bsm {
            bsms.push(bsm(2, 40.0, 1.0, 0.0));
        }
        if m.cpm_object {
            // A sender at (60, 30) (cell 13, ring 2 slice 3, bearing 26.6°) reports an object
            // 20 m behind and 30 m to the right of it: world (40, 0), in cell 7.
            cpms.push(cpm(3, 60.0, 30.0, 0.0, &[car(-20.0, -30.0)]));
            // Its own position flags cell 13, which is locally Empty so stays Empty.
        }
        expected[7] = target;
        assert_eq!(
            scene(&detections, &bsms, &cpms),
            expected,
            "target {target:?}"
        );
    }
}

#[test]
fn car_five_metres_ahead_shadows_the_middle_slice_of_rings_one_and_two() {
    let expected = only(&[
        (2, Category::Occupied),
        (7, Category::Occluded),
        (12, Category::Occluded),
    ]);
    assert_eq!(scene(&[car(5.0, 0.0)], &[], &[]), expected);
}

#[test]
fn two_metre_car_ten_metres_ahead_shadows_41_percent_of_the_middle_slice() {
    // Near corners (10 − 2.27, ±1) = (7.73, ±1): ±atan(1/7.73) = ±7.37°, 14.74° of 36° = 41 %.
    let d = [object(10.0, 0.0, CAR_LENGTH, 2.0)];
    // Below the default ½: only its own cell is marked.
    assert_eq!(scene(&d, &[], &[]), only(&[(2, Category::Occupied)]));
    // With a ¼ share the middle slice of rings 1 and 2 is Occluded.
    let quarter = ObuConfig {
        occlusion_min_share: 0.25,
        ..C
    };
    let expected = only(&[
        (2, Category::Occupied),
        (7, Category::Occluded),
        (12, Category::Occluded),
    ]);
    assert_eq!(project(&quarter, &ego_at_origin(), &d, &[], &[]), expected);
}

#[test]
fn shadows_of_neighbouring_cars_are_united() {
    // A: 2 m wide at (10, 0) shadows [−7.37°, 7.37°].
    // B: 2 m wide at (10, 2.5): corners left 1.5..3.5 at ahead 7.73 and 12.27, bearings
    //    atan(1.5/12.27) = 6.97° to atan(3.5/7.73) = 24.36°.
    // Middle slice [−18°, 18°]: union [−7.37°, 18°] = 25.37° = 70 % ≥ 50 %: Occluded.
    // Slice 3 [18°, 54°]: [18°, 24.36°] = 18 %: not. Either car alone: 41 % and 31 %: not.
    let a = object(10.0, 0.0, CAR_LENGTH, 2.0);
    let b = object(10.0, 2.5, CAR_LENGTH, 2.0);
    let occupied = only(&[(2, Category::Occupied)]);
    assert_eq!(scene(&[a], &[], &[]), occupied);
    assert_eq!(scene(&[b], &[], &[]), occupied);
    let expected = only(&[
        (2, Category::Occupied),
        (7, Category::Occluded),
        (12, Category::Occluded),
    ]);
    assert_eq!(scene(&[a, b], &[], &[]), expected);
}

#[test]
fn car_alongside_on_the_left_shadows_the_leftmost_slice() {
    // Centre (0, 3): bearing exactly +90°, so cell 4 (ring 0, slice 4) is Occupied.
    // 2 m wide: corners (±2.27, 2) and (±2.27, 4): bearings 41.4°, 138.6°, 60.4°, 119.6° →
    // shadow [41.4°, 138.6°] beyond 3.02 m. Slice 4 [54°, 90°] fully covered → cells 9, 14
    // Occluded. Slice 3 [18°, 54°]: 12.6° = 35 % → not.
    let d = [object(0.0, 3.0, CAR_LENGTH, 2.0)];
    let expected = only(&[
        (4, Category::Occupied),
        (9, Category::Occluded),
        (14, Category::Occluded),
    ]);
    assert_eq!(scene(&d, &[], &[]), expected);
}

#[test]
fn car_behind_straddling_180_degrees_shadows_nothing_ahead() {
    // Its bearings are 180° ± 7°; a min/max over raw bearings would give [−173°, 173°] and
    // occlude the whole view. It must not.
    let d = [object(-10.0, 0.0, CAR_LENGTH, 2.0)];
    assert_eq!(scene(&d, &[], &[]), [Category::Empty; CELLS]);
}

#[test]
fn outline_around_the_ego_shadows_the_whole_view() {
    // Centre (0.5, 0) lies in cell 2; the outline contains the ego, so every other cell is
    // Occluded from range 0.
    let mut expected = [Category::Occluded; CELLS];
    expected[2] = Category::Occupied;
    assert_eq!(scene(&[car(0.5, 0.0)], &[], &[]), expected);
}

#[test]
fn v2x_positions_go_through_the_sender_and_ego_poses() {
    // Ego station 7 at (100, 50) heading north (π/2): ego ahead = world +y, ego left = world −x.
    let ego = bsm(7, 100.0, 50.0, core::f32::consts::FRAC_PI_2);
    // BSM from (100, 80): ego (30, 0) → ring 1, slice 2 → cell 7.
    // The ego's own BSM (station 7) is ignored (it would flag cell 2).
    let bsms = [bsm(8, 100.0, 80.0, 0.0), bsm(7, 100.0, 50.0, 0.0)];
    // CPM sender at (80, 90) facing west: ego (40, 20) → 44.7 m, 26.6° → cell 8.
    // It reports an object 30 m ahead and 10 m to its right (north): world (50, 100) → ego
    // (50, 50) → 70.7 m, 45° → cell 13.
    let cpms = [cpm(
        9,
        80.0,
        90.0,
        core::f32::consts::PI,
        &[car(30.0, -10.0)],
    )];
    // Detections (ego frame) in those cells, so the flags show in the categories.
    let detections = [car(30.0, 0.0), car(40.0, 20.0), car(50.0, 50.0)];
    let cells = project(&C, &ego, &detections, &bsms, &cpms);
    let expected = only(&[
        (7, Category::OccupiedBsm),
        (8, Category::OccupiedBsmCpm),
        (13, Category::OccupiedCpmObject),
    ]);
    assert_eq!(cells, expected);
    // Without detections the flags are still in the states, but the categories are Empty.
    let states = project_states(&C, &ego, &[], &bsms, &cpms);
    assert!(states[7].bsm && !states[7].cpm && !states[7].cpm_object);
    assert!(states[8].bsm && states[8].cpm);
    assert!(states[13].cpm_object && !states[13].bsm);
    assert!(!states[2].bsm, "own BSM must be ignored");
    assert_eq!(
        project(&C, &ego, &[], &bsms, &cpms),
        [Category::Empty; CELLS]
    );
}

#[test]
fn several_objects_in_one_cell_are_one_occupied_cell() {
    let d = [car(30.0, -3.0), car(35.0, 3.0), car(45.0, 0.0)];
    // All three centres in cell 7 (ring 1, within ±18°); each shadow is under 7°: no union
    // reaches 18° of slice 2 (they overlap around 0°).
    assert_eq!(scene(&d, &[], &[]), only(&[(7, Category::Occupied)]));
}

fn wild_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        Just(f32::NAN),
        Just(f32::INFINITY),
        Just(f32::NEG_INFINITY),
        Just(f32::MAX),
        Just(f32::MIN_POSITIVE),
        Just(0.0f32),
        Just(-0.0f32),
        -100.0f32..100.0,
        any::<f32>(),
    ]
}

fn wild_object() -> impl Strategy<Value = PerceivedObject> {
    (wild_f32(), wild_f32(), wild_f32(), wild_f32(), wild_f32()).prop_map(|(a, l, h, len, w)| {
        PerceivedObject {
            heading: h,
            ..object(a, l, len, w)
        }
    })
}

proptest! {
    #[test]
    fn arbitrary_floats_never_panic(
        ego in (wild_f32(), wild_f32(), wild_f32()),
        detections in proptest::collection::vec(wild_object(), 0..80),
        senders in proptest::collection::vec((wild_f32(), wild_f32(), wild_f32()), 0..8),
        reported in proptest::collection::vec(wild_object(), 0..8),
        share in wild_f32(),
        ring in wild_f32(),
        half in wild_f32(),
    ) {
        let ego = bsm(1, ego.0, ego.1, ego.2);
        let bsms: Vec<Bsm> = senders.iter().map(|s| bsm(2, s.0, s.1, s.2)).collect();
        let cpms: Vec<Cpm> = senders.iter().map(|s| cpm(3, s.0, s.1, s.2, &reported)).collect();
        let config = ObuConfig {
            occlusion_min_share: share, ring_width_m: ring, fov_half_angle_rad: half, ..C
        };
        let _ = project(&config, &ego, &detections, &bsms, &cpms);
        let cells = project(&C, &ego, &detections, &bsms, &cpms);
        for c in cells {
            prop_assert!((1..=13).contains(&c.table_id()));
        }
    }
}

#[test]
fn a_cpm_reporting_the_ego_itself_marks_no_object_but_one_three_metres_ahead_does() {
    // Ego station 7 at (100, 50) heading north; CPM sender 9 at (80, 90) facing west. In the
    // sender's frame the ego is 20 m behind it and 40 m to its left: car(-20, 40) is the ego.
    let ego = bsm(7, 100.0, 50.0, core::f32::consts::FRAC_PI_2);
    let me = [cpm(
        9,
        80.0,
        90.0,
        core::f32::consts::PI,
        &[car(-20.0, 40.0)],
    )];
    let states = project_states(&C, &ego, &[], &[], &me);
    assert!(
        states.iter().all(|s| !s.cpm_object),
        "the ego reported back is no object"
    );
    // 3 m ahead of the ego, world (100, 53): sender frame (-20, 37); ego frame (3, 0) → cell 2.
    let ahead = [cpm(
        9,
        80.0,
        90.0,
        core::f32::consts::PI,
        &[car(-20.0, 37.0)],
    )];
    let states = project_states(&C, &ego, &[], &[], &ahead);
    assert!(states[2].cpm_object);
    assert_eq!(states.iter().filter(|s| s.cpm_object).count(), 1);
}
