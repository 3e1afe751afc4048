//! The replay against the firmware's own `Decision::tick`, and its errors on bad scripts.

use civs_firmware::config::{ObuConfig, MAX_FRAME};
use civs_firmware::messages::{Bsm, Cpm, ObjectClass, ObjectList, PerceivedObject, Pose};
use civs_firmware::policy::{Action, Decision};
use civs_firmware::wire::{self, FaultKind, WireMessage};
use civs_replay::record::{Record, Verdict};
use civs_replay::replay::{self, ReplayError, ReplayInbox, REPLAY_MAX_CPMS};
use civs_replay::NoMeter;

fn bsm(station: u32, tick: u32, x: f32, y: f32) -> Bsm {
    Bsm {
        station,
        tick,
        pose: Pose { x, y, heading: 0.0 },
        speed: 10.0,
        acceleration: 0.0,
    }
}

fn car(id: u16, ahead: f32, left: f32) -> PerceivedObject {
    PerceivedObject {
        id,
        class: ObjectClass::Car,
        ahead,
        left,
        heading: 0.0,
        speed: 0.0,
        length: 4.54,
        width: 1.76,
        confidence: 90,
    }
}

fn cpm(station: u32, tick: u32, x: f32) -> Cpm {
    let mut objects = ObjectList::new();
    objects.push(car(1, 5.0, 0.0)).unwrap();
    Cpm {
        station,
        tick,
        pose: bsm(station, tick, x, 0.0).pose,
        speed: 10.0,
        sensor_info: false,
        objects,
    }
}

/// Tick `t` of a small scene: `t + 1` detections, `10 t` BSMs and one CPM.
fn tick_messages(t: u32) -> Vec<WireMessage> {
    let ego = bsm(1, t, t as f32, 0.0);
    let detections = (0..=t)
        .map(|k| car(k as u16, 10.0 + 10.0 * k as f32, 2.0))
        .collect();
    let mut m = vec![WireMessage::SensorFrame {
        tick: t,
        ego,
        detections,
    }];
    m.extend((0..10 * t).map(|k| WireMessage::V2xBsm(bsm(10 + k, t, 30.0, k as f32))));
    m.push(WireMessage::V2xCpm(cpm(2, t, 40.0)));
    m.push(WireMessage::EndOfTick { tick: t });
    m
}

fn frame_all(messages: &[WireMessage]) -> Vec<u8> {
    let mut bytes = Vec::new();
    let mut frame = vec![0u8; MAX_FRAME];
    for m in messages {
        let n = wire::encode(m, &mut frame).unwrap();
        bytes.extend_from_slice(&frame[..n]);
    }
    bytes
}

fn blob() -> Vec<u8> {
    civs_model::random_blob(4, 16, true).unwrap()
}

/// A decision on `blob`, boxed where it is built: a host `Decision` is about 410 kB (the `Wide`
/// kernels' prepared weights), and a test thread's 2 MiB stack cannot hold several of it with
/// the temporaries of its constructors.
#[inline(never)]
fn boxed_decision(blob: &[u8]) -> Box<Decision<'_>> {
    Box::new(Decision::from_blob(ObuConfig::PAPER, blob).unwrap())
}

#[inline(never)]
fn replay_text(blob: &[u8], script: &[u8]) -> Result<String, ReplayError> {
    let mut decision = boxed_decision(blob);
    decision.set_float_check(true);
    let mut inbox = Box::new(ReplayInbox::new());
    let mut out = String::new();
    replay::run(script, &mut decision, &mut inbox, &mut NoMeter, &mut out)?;
    Ok(out)
}

#[test]
fn stage_by_stage_replay_equals_decision_tick() {
    let blob = blob();
    let messages: Vec<WireMessage> = (0..4).flat_map(tick_messages).collect();
    let text = replay_text(&blob, &frame_all(&messages)).unwrap();
    let records: Vec<Record> = text.lines().map(|l| Record::parse(l).unwrap()).collect();
    assert_eq!(records.len(), 4);

    let mut reference = boxed_decision(&blob);
    reference.set_float_check(true);
    let mut inbox = Box::new(ReplayInbox::new());
    let mut outcomes = Vec::new();
    for m in messages {
        if let civs_firmware::obu::InboxEvent::TickReady { .. } = inbox.accept(m) {
            outcomes.push(reference.tick(&inbox.inputs().unwrap()));
        }
    }
    for (state, (r, o)) in records.iter().zip(&outcomes).enumerate() {
        assert_eq!(r.state, state as u32);
        assert_eq!(r.tick, state as u32, "ticks 0, 1, 2, 3");
        assert_eq!(r.raw, o.q.raw);
        assert_eq!(r.q_i8.map(f32::to_bits), o.q.q.map(f32::to_bits));
        assert_eq!(
            r.q_f32.map(|q| q.map(f32::to_bits)),
            o.q_f32.map(|q| q.map(f32::to_bits))
        );
        assert_eq!(r.psi, o.psi.level());
        let want = if o.action == Action::Transmit {
            Verdict::Transmit
        } else {
            Verdict::Discard
        };
        assert_eq!(r.verdict, want);
        // Transmitting, the CPM carries the t + 1 local detections of tick t.
        let objects = o.cpm.as_ref().map_or(0, |c| c.objects.len() as u16);
        assert_eq!(r.objects, objects);
        if r.verdict == Verdict::Transmit {
            assert_eq!(r.objects, state as u16 + 1);
        }
        assert!(r.q_f32.is_some(), "the random blob carries its f32 section");
        assert_eq!(r.cost, Default::default(), "the host measures nothing");
    }
}

#[test]
fn a_truncated_script_names_the_frame_offset() {
    let one_tick = frame_all(&tick_messages(1));
    let cut = &one_tick[..one_tick.len() - 1];
    // The last frame (EndOfTick, 4 + 2 + 4 bytes: variant, varint tick, CRC) starts 10 bytes
    // before the end of the uncut script.
    let offset = one_tick.len() - 10;
    match replay_text(&blob(), cut) {
        Err(ReplayError::Frame { offset: at, .. }) => assert_eq!(at, offset),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_tick_left_open_or_never_opened_is_an_error() {
    let blob = blob();
    let mut open = tick_messages(1);
    open.pop();
    assert_eq!(
        replay_text(&blob, &frame_all(&open)),
        Err(ReplayError::UnfinishedTick)
    );
    let orphan = frame_all(&[WireMessage::EndOfTick { tick: 7 }]);
    match replay_text(&blob, &orphan) {
        Err(ReplayError::Fault { offset: 0, fault }) => {
            assert_eq!((fault.tick, fault.kind), (7, FaultKind::NoSensorFrame))
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn more_cpms_than_the_replay_inbox_holds_is_an_error() {
    let mut m = tick_messages(0);
    let end = m.pop().unwrap();
    m.extend((0..REPLAY_MAX_CPMS as u32).map(|k| WireMessage::V2xCpm(cpm(20 + k, 0, 50.0))));
    m.push(end);
    // One CPM was already in the tick, so exactly one is dropped.
    match replay_text(&blob(), &frame_all(&m)) {
        Err(ReplayError::Fault { fault, .. }) => {
            assert_eq!(fault.kind, FaultKind::TooManyCpms { dropped: 1 })
        }
        other => panic!("{other:?}"),
    }
}
