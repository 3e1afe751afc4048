//! The OBU session (`civs_firmware::obu::Session`): a tick over datagrams and over an
//! `embedded-io` stream decides exactly as `Decision::tick` does, and every kind of bad frame is
//! counted on its own and reported as `FramesRejected` with the next decision.

use civs_firmware::config::{ObuConfig, MAX_FRAME};
use civs_firmware::messages::{Bsm, Cpm, Cpms, ObjectClass, ObjectList, PerceivedObject, Pose};
use civs_firmware::obu::stream::StreamLink;
use civs_firmware::obu::Session;
use civs_firmware::policy::{Decision, TickInputs};
use civs_firmware::wire::{
    self, DecisionReport, Fault, FaultKind, ObuCounters, WireMessage, MAGIC, WIRE_VERSION,
};

fn blob() -> Vec<u8> {
    civs_model::random_blob(9, 16, false).unwrap()
}

fn bsm(station: u32, x: f32, y: f32) -> Bsm {
    Bsm {
        station,
        tick: 0,
        pose: Pose { x, y, heading: 0.0 },
        speed: 8.0,
        acceleration: 0.0,
    }
}

fn car(ahead: f32, left: f32) -> PerceivedObject {
    PerceivedObject {
        id: 3,
        class: ObjectClass::Car,
        ahead,
        left,
        heading: 0.0,
        speed: 5.0,
        length: 4.54,
        width: 1.76,
        confidence: 90,
    }
}

/// Tick `tick`: the ego at the origin with two detections, one BSM and one CPM received.
fn tick_messages(tick: u32) -> Vec<WireMessage> {
    let mut detections = ObjectList::new();
    detections.push(car(12.0, 1.0)).unwrap();
    detections.push(car(40.0, -6.0)).unwrap();
    let mut objects = ObjectList::new();
    objects.push(car(5.0, 0.0)).unwrap();
    vec![
        WireMessage::SensorFrame {
            tick,
            ego: bsm(1, 0.0, 0.0),
            detections,
        },
        WireMessage::V2xBsm(bsm(2, 30.0, 3.0)),
        WireMessage::V2xCpm(Cpm {
            station: 2,
            tick,
            pose: Pose {
                x: 30.0,
                y: 3.0,
                heading: 0.0,
            },
            speed: 8.0,
            sensor_info: false,
            objects,
        }),
        WireMessage::EndOfTick { tick },
    ]
}

fn frame(m: &WireMessage) -> Vec<u8> {
    let mut out = vec![0u8; MAX_FRAME];
    let n = wire::encode(m, &mut out).unwrap();
    out.truncate(n);
    out
}

/// A decision on `blob`, boxed where it is built: a host `Decision` is about 410 kB (the `Wide`
/// kernels' prepared weights), and a test thread's 2 MiB stack cannot hold several of it with
/// the temporaries of its constructors.
#[inline(never)]
fn boxed_decision(blob: &[u8]) -> Box<Decision<'_>> {
    Box::new(Decision::from_blob(ObuConfig::PAPER, blob).unwrap())
}

/// The decision `Decision::tick` takes on the same inputs, ticks 0..n in order.
fn direct_reports(blob: &[u8], ticks: u32) -> Vec<DecisionReport> {
    let mut d = boxed_decision(blob);
    (0..ticks)
        .map(|t| {
            let m = tick_messages(t);
            let WireMessage::SensorFrame {
                ego, detections, ..
            } = &m[0]
            else {
                unreachable!()
            };
            let WireMessage::V2xBsm(b) = &m[1] else {
                unreachable!()
            };
            let WireMessage::V2xCpm(c) = &m[2] else {
                unreachable!()
            };
            let outcome = d.tick(&TickInputs {
                tick: t,
                ego: *ego,
                detections,
                bsms: std::slice::from_ref(b),
                cpms: Cpms::Slice(std::slice::from_ref(c)),
            });
            DecisionReport::from(&outcome)
        })
        .collect()
}

#[inline(never)]
fn session(blob: &[u8]) -> Box<Session<'_>> {
    Box::new(Session::new(*boxed_decision(blob)))
}

fn feed(session: &mut Session<'_>, datagram: &[u8]) -> Vec<WireMessage> {
    let mut replies = Vec::new();
    session
        .on_datagram(datagram, &mut |m: &WireMessage| -> Result<(), ()> {
            replies.push(m.clone());
            Ok(())
        })
        .unwrap();
    replies
}

fn decisions(replies: &[WireMessage]) -> Vec<DecisionReport> {
    replies
        .iter()
        .filter_map(|m| match m {
            WireMessage::Decision(d) => Some(*d),
            _ => None,
        })
        .collect()
}

#[test]
fn three_ticks_over_datagrams_decide_as_decision_tick_does() {
    let blob = blob();
    let mut s = session(&blob);
    let mut replies = Vec::new();
    for t in 0..3 {
        for m in tick_messages(t) {
            replies.extend(feed(&mut s, &frame(&m)));
        }
    }
    assert_eq!(decisions(&replies), direct_reports(&blob, 3));
    let c = s.counters();
    // 4 frames a tick, 3 decisions, nothing refused.
    assert_eq!((c.frames_ok, c.decisions, c.rejected()), (12, 3, 0));
}

#[test]
fn each_kind_of_bad_frame_has_its_own_counter_and_is_reported_with_the_next_decision() {
    let blob = blob();
    let mut s = session(&blob);
    let good = frame(&WireMessage::Ping { nonce: 1 });
    // Ping is variant 8, nonce 1: payload [8, 1], header C5 01 02 00.
    assert_eq!(&good[..6], &[MAGIC, WIRE_VERSION, 2, 0, 8, 1]);
    let mut bad_crc = good.clone();
    bad_crc[5] ^= 0x01;
    let mut bad_magic = good.clone();
    bad_magic[0] = 0x00;
    let mut bad_version = good.clone();
    bad_version[1] = 2;
    let too_long = [MAGIC, WIRE_VERSION, 0xFF, 0xFF];
    let truncated = &good[..good.len() - 1];
    // A payload of one byte 0x63 = variant 99: no such message, under a correct CRC.
    let mut bad_payload = vec![MAGIC, WIRE_VERSION, 1, 0, 0x63];
    let crc = civs_firmware::crc::crc32(&bad_payload);
    bad_payload.extend_from_slice(&crc.to_le_bytes());
    let mut two_frames = good.clone();
    two_frames.extend_from_slice(&good);
    for d in [
        &bad_crc[..],
        &bad_magic,
        &bad_version,
        &too_long,
        truncated,
        &bad_payload,
        &two_frames,
    ] {
        assert!(feed(&mut s, d).is_empty(), "a bad frame is never answered");
    }
    let c = *s.counters();
    assert_eq!(
        c,
        ObuCounters {
            bad_crc: 1,
            bad_magic: 1,
            unsupported_version: 1,
            too_long: 1,
            truncated: 1,
            bad_payload: 2,
            ..ObuCounters::default()
        }
    );
    assert_eq!(c.rejected(), 7);
    let mut replies = Vec::new();
    for m in tick_messages(5) {
        replies.extend(feed(&mut s, &frame(&m)));
    }
    assert_eq!(
        replies.last(),
        Some(&WireMessage::Fault(Fault {
            tick: 5,
            kind: FaultKind::FramesRejected { count: 7 },
        }))
    );
    // Reported once: the next tick's decision comes without it.
    let mut next = Vec::new();
    for m in tick_messages(6) {
        next.extend(feed(&mut s, &frame(&m)));
    }
    assert!(!next.iter().any(|m| matches!(m, WireMessage::Fault(_))));
}

#[test]
fn a_lost_sensor_frame_a_duplicate_one_and_an_obu_only_message_are_counted() {
    let blob = blob();
    let mut s = session(&blob);
    let m = tick_messages(7);
    // Sensor frame lost: EndOfTick finds none.
    assert_eq!(
        feed(&mut s, &frame(&m[3])),
        vec![WireMessage::Fault(Fault {
            tick: 7,
            kind: FaultKind::NoSensorFrame,
        })]
    );
    // The sensor frame twice: the second replaces the first's (empty) collection.
    feed(&mut s, &frame(&m[0]));
    feed(&mut s, &frame(&m[0]));
    let replies = feed(&mut s, &frame(&m[3]));
    assert_eq!(decisions(&replies).len(), 1);
    feed(&mut s, &frame(&WireMessage::Pong { nonce: 3 }));
    let replies = feed(&mut s, &frame(&WireMessage::GetCounters));
    let [WireMessage::Counters(c)] = replies.as_slice() else {
        panic!("{replies:?}")
    };
    assert_eq!(
        (
            c.no_sensor_frame,
            c.sensor_frames_replaced,
            c.unexpected_messages,
            c.decisions
        ),
        (1, 1, 1, 1)
    );
}

/// An in-memory byte pipe: reads hand out at most 5 bytes at a time, so frames straddle reads.
struct Pipe {
    input: Vec<u8>,
    at: usize,
    output: Vec<u8>,
}

impl embedded_io::ErrorType for Pipe {
    type Error = core::convert::Infallible;
}

impl embedded_io::Read for Pipe {
    fn read(&mut self, buf: &mut [u8]) -> Result<usize, Self::Error> {
        let n = buf.len().min(5).min(self.input.len() - self.at);
        buf[..n].copy_from_slice(&self.input[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

impl embedded_io::Write for Pipe {
    fn write(&mut self, buf: &[u8]) -> Result<usize, Self::Error> {
        self.output.extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

#[test]
fn a_stream_with_garbage_between_frames_decides_as_decision_tick_does() {
    let blob = blob();
    let mut s = session(&blob);
    let mut input = b"noise".to_vec();
    for t in 0..2 {
        for m in tick_messages(t) {
            input.extend_from_slice(&frame(&m));
        }
        // One byte, so that no read boundary can split it into two runs.
        input.push(0x00);
    }
    let mut reader = Pipe {
        input,
        at: 0,
        output: Vec::new(),
    };
    let mut pipe = Pipe {
        input: Vec::new(),
        at: 0,
        output: Vec::new(),
    };
    let mut link = StreamLink::new();
    loop {
        match link.poll(&mut s, &mut reader, &mut pipe) {
            Ok(_) => {}
            Err(civs_firmware::obu::stream::StreamError::Closed) => break,
            Err(e) => panic!("{e}"),
        }
    }
    let mut decoder = wire::StreamDecoder::new();
    assert_eq!(decoder.feed(&pipe.output), pipe.output.len());
    let mut replies = Vec::new();
    while let Some(m) = decoder.poll() {
        replies.push(m.unwrap());
    }
    assert_eq!(decisions(&replies), direct_reports(&blob, 2));
    // "noise" (exactly the first read) and two 1-byte tails: each is one bad-magic error.
    assert_eq!(s.counters().bad_magic, 3);
}
