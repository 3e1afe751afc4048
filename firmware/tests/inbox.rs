//! The OBU inbox: one tick's exchange as in FORMAT.md, and its faults.

mod common;

use civs_firmware::messages::ObjectList;
use civs_firmware::obu::{Inbox, InboxEvent};
use civs_firmware::wire::{Fault, FaultKind, WireMessage};
use common::*;

fn sensor_frame(tick: u32) -> WireMessage {
    let mut detections = ObjectList::new();
    detections.push(car(12.0, 1.0)).unwrap();
    WireMessage::SensorFrame {
        tick,
        ego: bsm(1, 5.0, 6.0, 0.0),
        detections,
    }
}

#[test]
fn a_tick_is_collected_until_end_of_tick() {
    let mut inbox: Inbox = Inbox::new();
    assert_eq!(
        inbox.accept(WireMessage::V2xBsm(bsm(2, 0.0, 0.0, 0.0))),
        InboxEvent::Stored
    );
    assert_eq!(inbox.accept(sensor_frame(4)), InboxEvent::Stored);
    assert_eq!(
        inbox.accept(WireMessage::V2xBsm(bsm(3, 0.0, 0.0, 0.0))),
        InboxEvent::Stored
    );
    let c = cpm(9, 0.0, 0.0, 0.0, &[car(1.0, 1.0)]);
    assert_eq!(inbox.accept(WireMessage::V2xCpm(c)), InboxEvent::Stored);
    assert!(inbox.inputs().is_none(), "not ready before EndOfTick");
    assert_eq!(
        inbox.accept(WireMessage::EndOfTick { tick: 4 }),
        InboxEvent::TickReady { tick: 4 }
    );
    let i = inbox.inputs().unwrap();
    assert_eq!((i.tick, i.ego.station, i.detections.len()), (4, 1, 1));
    // The BSM sent before the sensor frame belongs to the tick.
    assert_eq!(i.bsms.iter().map(|b| b.station).collect::<Vec<_>>(), [2, 3]);
    assert_eq!(i.cpms.len(), 1);
    assert_eq!(inbox.faults().count(), 0);
    // The next message starts a fresh tick.
    assert_eq!(inbox.accept(sensor_frame(5)), InboxEvent::Stored);
    assert_eq!(
        inbox.accept(WireMessage::EndOfTick { tick: 5 }),
        InboxEvent::TickReady { tick: 5 }
    );
    assert!(inbox.inputs().unwrap().bsms.is_empty());
}

#[test]
fn overflow_is_counted_and_reported() {
    let mut inbox: Inbox<2, 1> = Inbox::new();
    inbox.accept(sensor_frame(8));
    for s in 0..5 {
        inbox.accept(WireMessage::V2xBsm(bsm(10 + s, 0.0, 0.0, 0.0)));
    }
    for s in 0..3 {
        inbox.accept(WireMessage::V2xCpm(cpm(20 + s, 0.0, 0.0, 0.0, &[])));
    }
    inbox.accept(WireMessage::EndOfTick { tick: 8 });
    assert_eq!(inbox.inputs().unwrap().bsms.len(), 2);
    let faults: Vec<Fault> = inbox.faults().collect();
    assert_eq!(
        faults,
        [
            Fault {
                tick: 8,
                kind: FaultKind::TooManyBsms { dropped: 3 }
            },
            Fault {
                tick: 8,
                kind: FaultKind::TooManyCpms { dropped: 2 }
            },
        ]
    );
}

#[test]
fn end_of_tick_without_or_for_another_sensor_frame_is_a_fault() {
    let mut inbox: Inbox = Inbox::new();
    assert_eq!(
        inbox.accept(WireMessage::EndOfTick { tick: 3 }),
        InboxEvent::Fault(Fault {
            tick: 3,
            kind: FaultKind::NoSensorFrame
        })
    );
    inbox.accept(sensor_frame(3));
    assert_eq!(
        inbox.accept(WireMessage::EndOfTick { tick: 4 }),
        InboxEvent::Fault(Fault {
            tick: 4,
            kind: FaultKind::TickMismatch { sensor_frame: 3 }
        })
    );
    assert!(inbox.inputs().is_none());
    assert_eq!(
        inbox.accept(WireMessage::Pong { nonce: 1 }),
        InboxEvent::Fault(Fault {
            tick: 3,
            kind: FaultKind::UnexpectedMessage
        })
    );
    assert_eq!(
        inbox.accept(WireMessage::Ping { nonce: 77 }),
        InboxEvent::Ping { nonce: 77 }
    );
    assert_eq!(inbox.accept(WireMessage::Reset), InboxEvent::Reset);
    assert_eq!(
        inbox.accept(WireMessage::EndOfTick { tick: 3 }),
        InboxEvent::Fault(Fault {
            tick: 3,
            kind: FaultKind::NoSensorFrame
        })
    );
}
