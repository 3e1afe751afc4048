//! Unit tests of the loop's helpers.

use super::*;
use civs_firmware::messages::{ObjectClass, ObjectList, PerceivedObject, Pose};

#[test]
fn psi_from_received_bits_matches_the_firmware_estimate() {
    let obu = ObuConfig::PAPER;
    let bsm = |station| Bsm {
        station,
        tick: 0,
        pose: Pose::default(),
        speed: 0.0,
        acceleration: 0.0,
    };
    // The firmware's own figures: 75 BSMs of 300 B reach ψ = 2, 100 reach 3, 125 reach 4.
    for (count, level) in [(0u32, 1u8), (74, 1), (75, 2), (100, 3), (125, 4)] {
        let bsms: Vec<Bsm> = (1..=count).map(bsm).collect();
        let firmware = congestion::estimate(&obu, 0, &bsms, &[]).level();
        assert_eq!(firmware, level, "{count} BSMs");
        assert_eq!(
            psi_level(&obu, u64::from(count) * 300 * 8),
            firmware,
            "{count} BSMs"
        );
    }
}

fn detection(id: u16, truth: Truth) -> Detection {
    let object = PerceivedObject {
        id,
        class: ObjectClass::Car,
        ahead: 10.0,
        left: 0.0,
        heading: 0.0,
        speed: 0.0,
        length: 4.5,
        width: 1.8,
        confidence: 90,
    };
    Detection {
        truth,
        object,
        visible_share: 1.0,
        probability: 0.9,
        distance_m: 10.0,
    }
}

#[test]
fn cpm_objects_map_back_to_the_senders_ground_truth_in_any_order() {
    let detections = [
        detection(1, Truth::Agent(11)),
        detection(2, Truth::Obstacle(4)),
        detection(3, Truth::Agent(13)),
    ];
    let cpm = |ids: &[u16]| {
        let mut objects = ObjectList::new();
        for &i in ids {
            objects.push(detections[usize::from(i) - 1].object).unwrap();
        }
        Cpm {
            station: 1,
            tick: 0,
            pose: Pose::default(),
            speed: 0.0,
            sensor_info: false,
            objects,
        }
    };
    // In detection order, the street furniture left out.
    assert_eq!(truth_of(&cpm(&[1, 2, 3]), &detections), vec![11, 13]);
    // Re-sorted (the firmware sorts by its own noisy ranges).
    assert_eq!(truth_of(&cpm(&[3, 1]), &detections), vec![13, 11]);
    assert_eq!(truth_of(&cpm(&[]), &detections), Vec::<u32>::new());
}
