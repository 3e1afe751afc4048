//! The decision's model-free stages: the action rule and the CPM it sends.
//!
//! `Decision::tick` itself needs a validated model blob (qnet); its tests live with the blob
//! tooling (see the report). Here: `decide`, `assemble_cpm`, `nearest_objects`.

mod common;

use civs_firmware::config::{ObuConfig, MAX_OBJECTS};
use civs_firmware::messages::PerceivedObject;
use civs_firmware::policy::{assemble_cpm, cpm_of, decide, nearest_objects, Action, TickInputs};
use civs_firmware::qnet::QValuesI8;
use common::*;

fn q(transmit: i32, discard: i32) -> QValuesI8 {
    // The dequantised values disagree on purpose: the decision reads only `raw`.
    QValuesI8 {
        raw: [transmit, discard],
        q: [discard as f32, transmit as f32],
    }
}

#[test]
fn argmax_of_raw_q_with_ties_to_discard() {
    assert_eq!(decide(&q(5, 3)), Action::Transmit);
    assert_eq!(decide(&q(3, 5)), Action::Discard);
    assert_eq!(decide(&q(4, 4)), Action::Discard);
    assert_eq!(decide(&q(i32::MIN, i32::MAX)), Action::Discard);
    assert_eq!(decide(&q(i32::MAX, i32::MIN)), Action::Transmit);
    assert_eq!(decide(&q(-1, -2)), Action::Transmit);
}

fn inputs(tick: u32, detections: &[PerceivedObject]) -> TickInputs<'_> {
    TickInputs {
        tick,
        ego: bsm(42, 10.0, 20.0, 0.5),
        detections,
        bsms: &[],
        cpms: Default::default(),
    }
}

#[test]
fn cpm_carries_the_egos_station_data_and_its_objects_nearest_first() {
    // Ranges: 30 m, 10 m, 5 m (√(3² + 4²)), 20 m; a NaN position is left out.
    let d = [
        car(30.0, 0.0),
        car(0.0, 10.0),
        car(3.0, -4.0),
        car(f32::NAN, 1.0),
        car(20.0, 0.0),
    ];
    let cpm = assemble_cpm(&inputs(21, &d));
    assert_eq!(cpm.station, 42);
    assert_eq!(cpm.tick, 21);
    assert_eq!(
        (cpm.pose.x, cpm.pose.y, cpm.pose.heading),
        (10.0, 20.0, 0.5)
    );
    assert_eq!(cpm.speed, 10.0);
    assert!(!cpm.sensor_info);
    let aheads: Vec<f32> = cpm.objects.iter().map(|o| o.ahead).collect();
    assert_eq!(aheads, [3.0, 0.0, 20.0, 30.0]);
    // 121 B header + 4 × 35 B.
    assert_eq!(cpm.size_bytes(&ObuConfig::PAPER), 261);
}

#[test]
fn sensor_information_once_a_second() {
    let with: Vec<u32> = (0..35)
        .filter(|&t| assemble_cpm(&inputs(t, &[])).sensor_info)
        .collect();
    assert_eq!(with, [0, 10, 20, 30]);
    // Header + sensor information (3 cameras × 35 B), no objects: 121 + 105.
    assert_eq!(
        assemble_cpm(&inputs(10, &[])).size_bytes(&ObuConfig::PAPER),
        226
    );
}

#[test]
fn a_transmit_sends_a_cpm_only_with_an_object_to_report() {
    let one = [car(12.0, 0.0)];
    let sent = cpm_of(Action::Transmit, &inputs(3, &one)).expect("one object: a CPM");
    assert_eq!(sent.objects.len(), 1);
    assert_eq!(cpm_of(Action::Discard, &inputs(3, &one)), None);
    // Nothing perceived, and on a sensor-information tick too: nothing to tell a receiver.
    assert_eq!(cpm_of(Action::Transmit, &inputs(3, &[])), None);
    assert_eq!(cpm_of(Action::Transmit, &inputs(10, &[])), None);
    // A detection without a finite position is no object of a CPM.
    let lost = [car(f32::NAN, 0.0)];
    assert_eq!(cpm_of(Action::Transmit, &inputs(3, &lost)), None);
}

#[test]
fn more_detections_than_a_cpm_holds_keeps_the_nearest() {
    // 100 detections at 100 m, 99 m, …, 1 m: the CPM keeps 1..=64 m, in that order.
    let d: Vec<PerceivedObject> = (0..100).map(|i| car(100.0 - i as f32, 0.0)).collect();
    let list = nearest_objects(&d);
    assert_eq!(list.len(), MAX_OBJECTS);
    let aheads: Vec<f32> = list.iter().map(|o| o.ahead).collect();
    let expected: Vec<f32> = (1..=64).map(|r| r as f32).collect();
    assert_eq!(aheads, expected);
}

#[test]
fn equal_ranges_keep_input_order() {
    let mut d: Vec<PerceivedObject> = (0..3).map(|_| car(10.0, 0.0)).collect();
    for (i, o) in d.iter_mut().enumerate() {
        o.id = i as u16;
    }
    let ids: Vec<u16> = nearest_objects(&d).iter().map(|o| o.id).collect();
    assert_eq!(ids, [0, 1, 2]);
}
