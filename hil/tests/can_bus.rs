//! The OBU session over ISO-TP on an in-memory CAN bus (classic 8-byte CAN and 64-byte CAN FD,
//! both through the `embedded-can` traits): a clean bus decides exactly as `Decision::tick`
//! does; a bus that drops, duplicates and reorders frames never stops the OBU, which counts each
//! refused frame and goes on deciding.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use civs_firmware::config::ObuConfig;
use civs_firmware::messages::{Bsm, ObjectClass, ObjectList, PerceivedObject, Pose};
use civs_firmware::policy::{Decision, TickInputs};
use civs_firmware::wire::isotp::CanFormat;
use civs_firmware::wire::{DecisionReport, ObuCounters, WireMessage};
use civs_hil::bus::{bus, BusEnd, BusError, BusFaults};
use civs_hil::can::IsoTpHost;
use embedded_can::{Id, StandardId};

fn ids() -> (Id, Id) {
    (
        Id::Standard(StandardId::new(0x7A0).unwrap()),
        Id::Standard(StandardId::new(0x7A8).unwrap()),
    )
}

fn ego() -> Bsm {
    Bsm {
        station: 1,
        tick: 0,
        pose: Pose::default(),
        speed: 8.0,
        acceleration: 0.0,
    }
}

fn detections(tick: u32) -> ObjectList {
    let mut list = ObjectList::new();
    for k in 0..3 {
        list.push(PerceivedObject {
            id: k,
            class: ObjectClass::Car,
            ahead: 10.0 + 15.0 * f32::from(k) + tick as f32 * 0.5,
            left: -2.0 + f32::from(k),
            heading: 0.0,
            speed: 5.0,
            length: 4.54,
            width: 1.76,
            confidence: 90,
        })
        .unwrap();
    }
    list
}

fn tick_messages(tick: u32) -> [WireMessage; 2] {
    [
        WireMessage::SensorFrame {
            tick,
            ego: ego(),
            detections: detections(tick),
        },
        WireMessage::EndOfTick { tick },
    ]
}

fn spawn_obu(
    blob: Vec<u8>,
    format: CanFormat,
    obu_end: BusEnd,
    block_size: u8,
    done: Arc<AtomicBool>,
) -> std::thread::JoinHandle<Result<ObuCounters, String>> {
    civs_hil::bus::spawn_obu(
        Arc::new(blob),
        format,
        obu_end,
        ids(),
        block_size,
        false,
        done,
    )
    .expect("the OBU thread starts")
}

fn direct(blob: &[u8], ticks: u32) -> Vec<DecisionReport> {
    let mut d = Decision::from_blob(ObuConfig::PAPER, blob).unwrap();
    (0..ticks)
        .map(|t| {
            let det = detections(t);
            DecisionReport::from(&d.tick(&TickInputs {
                tick: t,
                ego: ego(),
                detections: &det,
                bsms: &[],
                cpms: Default::default(),
            }))
        })
        .collect()
}

fn clean_run(format: CanFormat, block_size: u8) {
    let blob = civs_model::random_blob(5, 16, false).unwrap();
    let (mut host_end, obu_end) = bus(BusFaults::default(), 1, Duration::from_millis(500));
    let done = Arc::new(AtomicBool::new(false));
    let obu = spawn_obu(blob.clone(), format, obu_end, block_size, Arc::clone(&done));
    let (host_to_obu, obu_to_host) = ids();
    let mut host = IsoTpHost::new(format, obu_to_host, host_to_obu);
    let mut got = Vec::new();
    for t in 0..4 {
        for m in tick_messages(t) {
            host.send(&mut host_end, &m).unwrap();
        }
        match host.receive(&mut host_end).unwrap() {
            WireMessage::Decision(d) => got.push(d),
            other => panic!("{other:?}"),
        }
        // A Transmit is followed by its CPM when the tick has an object to report.
        if got.last().unwrap().action == civs_firmware::messages::Action::Transmit
            && !detections(t).is_empty()
        {
            assert!(matches!(
                host.receive(&mut host_end).unwrap(),
                WireMessage::TransmitCpm(_)
            ));
        }
    }
    done.store(true, Ordering::SeqCst);
    let counters = obu.join().unwrap().unwrap();
    assert_eq!(got, direct(&blob, 4));
    assert_eq!((counters.decisions, counters.rejected()), (4, 0));
}

#[test]
fn four_ticks_over_classic_can_decide_as_decision_tick_does() {
    // A sensor frame of 3 objects is ~100 bytes: a first frame and ~14 consecutive frames, in
    // blocks of 4 (the OBU's flow control after each).
    clean_run(CanFormat::Classic, 4);
}

#[test]
fn four_ticks_over_can_fd_decide_as_decision_tick_does() {
    clean_run(CanFormat::Fd, 0);
}

#[test]
fn a_bus_that_drops_duplicates_and_reorders_frames_never_stops_the_obu() {
    let blob = civs_model::random_blob(5, 16, false).unwrap();
    let faults = BusFaults {
        drop: 0.05,
        dup: 0.05,
        reorder: 0.05,
    };
    let (mut host_end, obu_end) = bus(faults, 7, Duration::from_millis(200));
    let done = Arc::new(AtomicBool::new(false));
    let obu = spawn_obu(blob, CanFormat::Classic, obu_end, 0, Arc::clone(&done));
    let (host_to_obu, obu_to_host) = ids();
    let mut host = IsoTpHost::new(CanFormat::Classic, obu_to_host, host_to_obu);
    let mut decisions = 0;
    for t in 0..40 {
        for m in tick_messages(t) {
            // A lost flow control times the host's send out: the message is lost, go on.
            let _ = host.send(&mut host_end, &m);
        }
        // Collect what comes back until the bus is quiet.
        loop {
            match host.receive(&mut host_end) {
                Ok(WireMessage::Decision(_)) => decisions += 1,
                Ok(_) => {}
                Err(civs_hil::can::CanHostError::Bus(BusError::Timeout)) => break,
                Err(_) => {}
            }
        }
    }
    done.store(true, Ordering::SeqCst);
    let counts = host_end.counts();
    let counters = obu.join().expect("the OBU thread never panics").unwrap();
    assert!(
        counts.dropped > 0 && counts.duplicated > 0 && counts.reordered > 0,
        "{counts:?}"
    );
    // Broken sequences are refused frame by frame and counted; whole messages still decide.
    assert!(counters.isotp_refused > 0, "{counters:?}");
    assert!(
        counters.decisions > 0 && counters.decisions <= 40,
        "{counters:?}"
    );
    assert!(decisions <= counters.decisions);
}
