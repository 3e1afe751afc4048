//! Network load ψ at and around each threshold, with byte counts worked out here.
//!
//! γ·τ = 6 Mbit/s × 0.1 s = 600 000 bit. A BSM is 300 B = 2 400 bit; a CPM is 121 B + 35 B per
//! object (+ 35 B with sensor information). Thresholds 0.30 / 0.40 / 0.50 / 0.65 of 600 000 bit
//! are 180 000 / 240 000 / 300 000 / 390 000 bit = 75 / 100 / 125 / 162.5 BSMs.

mod common;

use civs_firmware::config::ObuConfig;
use civs_firmware::congestion::{estimate, received_bits, NetworkLoad};
use civs_firmware::messages::{Bsm, Cpm};
use common::*;

const C: ObuConfig = ObuConfig::PAPER;
const EGO: u32 = 1;

fn bsms(n: usize) -> Vec<Bsm> {
    (0..n).map(|i| bsm(100 + i as u32, 0.0, 0.0, 0.0)).collect()
}

fn psi(bsms: &[Bsm], cpms: &[Cpm]) -> u8 {
    estimate(&C, EGO, bsms, cpms).level()
}

#[test]
fn nothing_heard_is_level_one() {
    assert_eq!(psi(&[], &[]), 1);
    assert_eq!(received_bits(&C, EGO, &[], &[]), 0);
}

#[test]
fn one_bsm_is_2400_bits_and_level_one() {
    assert_eq!(received_bits(&C, EGO, &bsms(1), &[]), 2400);
    assert_eq!(psi(&bsms(1), &[]), 1);
}

#[test]
fn bsm_counts_at_and_below_the_first_three_thresholds() {
    // 74 BSMs = 177 600 bit = 0.296; 75 = 180 000 bit = 0.30 exactly.
    assert_eq!(received_bits(&C, EGO, &bsms(75), &[]), 180_000);
    assert_eq!(psi(&bsms(74), &[]), 1);
    assert_eq!(psi(&bsms(75), &[]), 2);
    // 99 = 0.396, 100 = 0.40.
    assert_eq!(psi(&bsms(99), &[]), 2);
    assert_eq!(psi(&bsms(100), &[]), 3);
    // 124 = 0.496, 125 = 0.50.
    assert_eq!(psi(&bsms(124), &[]), 3);
    assert_eq!(psi(&bsms(125), &[]), 4);
}

#[test]
fn mixed_traffic_at_and_below_the_last_threshold() {
    // 0.65 × 600 000 bit = 390 000 bit = 48 750 B, not a multiple of 300: use
    // 155 BSMs (46 500 B) + 5 CPMs (5 × 121 = 605 B) carrying 47 objects (1 645 B) = 48 750 B.
    let objects: Vec<_> = (0..10).map(|i| car(i as f32, 0.0)).collect();
    let mut cpms: Vec<Cpm> = (0..4)
        .map(|i| cpm(10 + i, 0.0, 0.0, 0.0, &objects))
        .collect();
    cpms.push(cpm(20, 0.0, 0.0, 0.0, &objects[..7]));
    assert_eq!(received_bits(&C, EGO, &bsms(155), &cpms), 390_000);
    assert_eq!(psi(&bsms(155), &cpms), 5);
    // One object fewer: 48 715 B = 389 720 bit = 0.6495.
    cpms[4] = cpm(20, 0.0, 0.0, 0.0, &objects[..6]);
    assert_eq!(received_bits(&C, EGO, &bsms(155), &cpms), 389_720);
    assert_eq!(psi(&bsms(155), &cpms), 4);
}

#[test]
fn sensor_information_adds_35_bytes_per_camera() {
    let mut c = cpm(2, 0.0, 0.0, 0.0, &[car(1.0, 0.0)]);
    assert_eq!(received_bits(&C, EGO, &[], &[c.clone()]), (121 + 35) * 8);
    c.sensor_info = true;
    // Three roof cameras, 35 bytes each.
    assert_eq!(
        received_bits(&C, EGO, &[], &[c.clone()]),
        (121 + 35 + 3 * 35) * 8
    );
    assert_eq!(c.size_bytes(&C), 121 + 35 + 3 * 35);
}

#[test]
fn the_egos_own_messages_are_not_counted() {
    let own: Vec<Bsm> = (0..500).map(|_| bsm(EGO, 0.0, 0.0, 0.0)).collect();
    assert_eq!(
        received_bits(&C, EGO, &own, &[cpm(EGO, 0.0, 0.0, 0.0, &[])]),
        0
    );
    assert_eq!(psi(&own, &[]), 1);
}

#[test]
fn absurd_sizes_saturate_to_level_five_without_overflow() {
    let huge = ObuConfig {
        bsm_bytes: u32::MAX,
        cpm_header_bytes: u32::MAX,
        ..C
    };
    let bits = received_bits(&huge, EGO, &bsms(1000), &[cpm(2, 0.0, 0.0, 0.0, &[])]);
    assert_eq!(bits, 1001 * u64::from(u32::MAX) * 8);
    assert_eq!(estimate(&huge, EGO, &bsms(1000), &[]).level(), 5);
    // A zero capacity with traffic heard is a saturated channel.
    let no_capacity = ObuConfig {
        gamma_bps: 0.0,
        ..C
    };
    assert_eq!(estimate(&no_capacity, EGO, &bsms(1), &[]).level(), 5);
}

#[test]
fn levels_outside_one_to_five_are_refused() {
    assert!(NetworkLoad::new(0).is_err());
    assert!(NetworkLoad::new(6).is_err());
    assert_eq!(NetworkLoad::new(3).unwrap().plane_value(), 0.5);
}
