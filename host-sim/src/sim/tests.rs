//! Unit tests of the loop's helpers.

use super::back::truth_of;
use super::obu::psi_level;
use super::*;
use crate::channel::{Delivery, MessageKind, StationIndex, TickOutcome};
use crate::sensors::{Detection, Truth};
use crate::tick::{Aired, Message, PerStation, SentCpm, StationTick, TickRecord};
use civs_firmware::config::ObuConfig;
use civs_firmware::congestion;
use civs_firmware::messages::{Bsm, Cpm, ObjectClass, ObjectList, PerceivedObject, Pose};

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

/// A tick of three connected vehicles (stations 0, 1, 2 = ids 10, 11, 12): vehicle 10 sends a
/// CPM reporting road users 100 and 101, vehicle 12 one reporting 101. Vehicle 10's CPM reaches
/// 11 (delivered) and 12 (lost); 12's reaches 10 and 11 (both delivered).
fn reward_tick(tick: u32) -> (TickRecord, TickOutcome) {
    let cpm = |agents: &[u32]| SentCpm {
        bytes: 1,
        objects: agents.len() as u32,
        agents: agents.to_vec(),
    };
    let station = |id, detected: &[u32], psi, sent: Option<SentCpm>| StationTick {
        id,
        position: (0.0, 0.0),
        detected: detected.to_vec(),
        psi,
        cpm: sent,
    };
    // 11 sees 100 now; 10 and 12 see nothing of interest.
    let stations = [
        station(10, &[], 3, Some(cpm(&[100, 101]))),
        station(11, &[100], 2, None),
        station(12, &[], 5, Some(cpm(&[101]))),
    ];
    let message = |from, kind| Message {
        from: StationIndex::new(from),
        kind,
        bits: 8,
    };
    let messages = vec![
        message(0, MessageKind::Cpm),
        message(1, MessageKind::Bsm),
        message(2, MessageKind::Cpm),
    ];
    let record = TickRecord::with_messages(tick, stations.into_iter().collect(), messages)
        .expect("every message is from a station");
    let d = |station, delivered| Delivery::new(StationIndex::new(station), 10.0, delivered);
    let outcome = TickOutcome {
        deliveries: vec![
            d(1, true),
            d(2, false),
            d(0, true),
            d(2, true),
            d(0, true),
            d(1, true),
        ],
        starts: vec![0, 2, 4, 6],
        ..TickOutcome::default()
    };
    (record, outcome)
}

#[test]
fn the_reward_is_eq_6_summed_over_objects_and_receivers_that_got_the_cpm() {
    let t = 20;
    let (record, outcome) = reward_tick(t);
    let cfg = RewardConfig {
        mu_cpm: -0.1,
        mu_hist: -0.5,
        mu_netcong: -0.01,
        window_ticks: 10,
        scale: 1.0,
    };
    let mut memories = vec![reward::LastDetected::default(); 3];
    // Vehicle 12 saw 101 four ticks ago; vehicle 10 saw 101 eleven ticks ago (beyond W).
    memories[2].insert(101, 16);
    memories[0].insert(101, 9);
    {
        let mut refs: PerStation<&mut reward::LastDetected> = memories.iter_mut().collect();
        reward::note_detections(&cfg, &record, &mut refs);
    }
    assert!(
        !memories[0].contains_key(&101),
        "a sighting older than W is forgotten"
    );
    let refs: PerStation<&reward::LastDetected> = memories.iter().collect();
    let aired = Aired {
        record: &record,
        outcome: &outcome,
    };
    let r = reward::rewards(&cfg, aired, &refs).into_vec();
    // Θ(100) = 1, Θ(101) = 2 (both CPMs report it).
    // Vehicle 10's CPM reaches only 11 (ψ 2): object 100 is seen by 11 now → λ 0, φ 1:
    //   0 − 0.1·1 − 0.5·1 − 0.01·2 = −0.62; object 101 unseen → λ 1, φ 0: 1 − 0.2 − 0.02 = 0.78.
    let r10 = -0.62 + 0.78;
    // Vehicle 12's CPM (object 101) reaches 10 (ψ 3, never saw it within W): 1 − 0.2 − 0.03 = 0.77,
    // and 11 (ψ 2, never saw it): 1 − 0.2 − 0.02 = 0.78.
    let r12 = 0.77 + 0.78;
    assert!((r[0] - r10).abs() < 1e-6, "{r:?}");
    assert_eq!(r[1], 0.0, "a vehicle that sent no CPM earns 0");
    assert!((r[2] - r12).abs() < 1e-6, "{r:?}");
}

#[test]
fn phi_is_one_over_the_ticks_since_the_receiver_last_saw_the_object() {
    let (record, outcome) = reward_tick(20);
    let cfg = RewardConfig {
        mu_cpm: 0.0,
        mu_hist: -1.0,
        mu_netcong: 0.0,
        window_ticks: 10,
        scale: 1.0,
    };
    let mut memories = vec![reward::LastDetected::default(); 3];
    // Receiver 10 saw 101 at tick 16: at t = 20, φ = 1/4 for vehicle 12's CPM.
    memories[0].insert(101, 16);
    let refs: PerStation<&reward::LastDetected> = memories.iter().collect();
    let aired = Aired {
        record: &record,
        outcome: &outcome,
    };
    let r = reward::rewards(&cfg, aired, &refs).into_vec();
    // 12's CPM: at 10, λ 1 − φ 1/4 = 0.75; at 11, λ 1 (11 never saw 101) = 1.
    assert!((r[2] - 1.75).abs() < 1e-6, "{r:?}");
}

#[test]
fn a_hand_built_record_refuses_a_message_from_no_station() {
    let (record, _) = reward_tick(0);
    let stations = record.stations().clone();
    let stray = Message {
        from: StationIndex::new(3),
        kind: MessageKind::Bsm,
        bits: 8,
    };
    let err = TickRecord::with_messages(0, stations, vec![stray]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "message 0 is from station #3, but the tick has 3 stations"
    );
}
