//! Wire frames: round trips of every message, each error, the stream decoder and ISO-TP.

mod common;

use civs_firmware::config::{CELLS, MAX_FRAME, MAX_OBJECTS, MAX_PAYLOAD};
use civs_firmware::congestion::NetworkLoad;
use civs_firmware::messages::{ObjectList, PerceivedObject};
use civs_firmware::policy::Action;
use civs_firmware::projection::Category;
use civs_firmware::window::Continuity;
use civs_firmware::wire::isotp::{segment, IsoTpError, Reassembler, SegmentError, VALID_LENGTHS};
use civs_firmware::wire::{
    decode, encode, DecisionReport, EncodeError, Fault, FaultKind, FrameError, StreamDecoder,
    WireMessage,
};
use common::*;
use proptest::prelude::*;

fn full_list() -> ObjectList {
    let mut list = ObjectList::new();
    for i in 0..MAX_OBJECTS {
        // Largest varints: u16::MAX ids.
        let o = PerceivedObject {
            id: u16::MAX - i as u16,
            ..car(i as f32, -(i as f32))
        };
        list.push(o).unwrap();
    }
    list
}

fn every_message() -> Vec<WireMessage> {
    let mut big_cpm = cpm(u32::MAX, 1.0, 2.0, 3.0, &[]);
    big_cpm.objects = full_list();
    big_cpm.tick = u32::MAX;
    big_cpm.sensor_info = true;
    let mut cells = [Category::Empty; CELLS];
    for (i, c) in cells.iter_mut().enumerate() {
        *c = Category::ALL[i % 13];
    }
    vec![
        WireMessage::SensorFrame {
            tick: u32::MAX,
            ego: bsm(u32::MAX, 1.5, -2.5, 0.25),
            detections: full_list(),
        },
        WireMessage::SensorFrame {
            tick: 0,
            ego: bsm(1, 0.0, 0.0, 0.0),
            detections: ObjectList::new(),
        },
        WireMessage::V2xBsm(bsm(7, f32::MAX, f32::MIN, f32::INFINITY)),
        WireMessage::V2xCpm(big_cpm.clone()),
        WireMessage::EndOfTick { tick: 12345 },
        WireMessage::Decision(DecisionReport {
            tick: 99,
            action: Action::Transmit,
            q_raw: [i32::MIN, i32::MAX],
            q: [-1.5, 2.25],
            q_f32: Some([-1.4, 2.3]),
            psi: NetworkLoad::new(4).unwrap(),
            cells,
            continuity: Continuity::Skipped(3),
        }),
        WireMessage::TransmitCpm(big_cpm),
        WireMessage::Reset,
        WireMessage::Fault(Fault {
            tick: 5,
            kind: FaultKind::TooManyBsms { dropped: 17 },
        }),
        WireMessage::Fault(Fault {
            tick: 6,
            kind: FaultKind::TickMismatch { sensor_frame: 5 },
        }),
        WireMessage::Ping { nonce: 300 },
        WireMessage::Pong { nonce: u32::MAX },
    ]
}

fn frame(m: &WireMessage) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    let n = encode(m, &mut buf).unwrap();
    buf[..n].to_vec()
}

#[test]
fn every_message_round_trips_and_fits_max_payload() {
    for m in every_message() {
        let f = frame(&m);
        assert!(f.len() <= MAX_FRAME);
        assert_eq!(usize::from(u16::from_le_bytes([f[2], f[3]])), f.len() - 8);
        let (back, used) = decode(&f).unwrap();
        assert_eq!(used, f.len());
        // NaN-free messages compare equal.
        assert_eq!(back, m);
    }
    // The largest message today (a 64-object sensor frame) and its margin to MAX_PAYLOAD.
    let largest = every_message()
        .iter()
        .map(|m| frame(m).len() - 8)
        .max()
        .unwrap();
    // Variant 1 + tick 5 + BSM (station 5, tick 1, pose 12, speed and acceleration 8) + length 1
    // + 64 objects × (id 3 + class 1 + six f32 24 + confidence 1 = 29) = 1 889.
    assert_eq!(largest, 1889);
    const { assert!(1889 < MAX_PAYLOAD) };
}

#[test]
fn reset_and_ping_frames_byte_by_byte() {
    // Reset is variant 6: payload [0x06]. CRC-32 of C5 01 01 00 06 = 0xB7CA38D1 (zlib).
    assert_eq!(
        frame(&WireMessage::Reset),
        [0xC5, 0x01, 0x01, 0x00, 0x06, 0xD1, 0x38, 0xCA, 0xB7]
    );
    // Ping is variant 8; nonce 300 = varint AC 02. CRC-32 of C5 01 03 00 08 AC 02 = 0x6D1A0556.
    assert_eq!(
        frame(&WireMessage::Ping { nonce: 300 }),
        [0xC5, 0x01, 0x03, 0x00, 0x08, 0xAC, 0x02, 0x56, 0x05, 0x1A, 0x6D]
    );
}

#[test]
fn decode_leaves_the_next_frame_alone() {
    let mut two = frame(&WireMessage::Reset);
    two.extend(frame(&WireMessage::Ping { nonce: 1 }));
    let (m, used) = decode(&two).unwrap();
    assert_eq!((m, used), (WireMessage::Reset, 9));
    assert_eq!(
        decode(&two[used..]).unwrap().0,
        WireMessage::Ping { nonce: 1 }
    );
}

#[test]
fn every_truncation_is_truncated() {
    let f = frame(&WireMessage::EndOfTick { tick: 7 });
    for cut in 0..f.len() {
        match decode(&f[..cut]) {
            Err(FrameError::Truncated { have, need }) => {
                assert_eq!(have, cut);
                assert_eq!(need, if cut < 4 { 4 } else { f.len() });
            }
            other => panic!("cut at {cut}: {other:?}"),
        }
    }
}

#[test]
fn every_single_bit_flip_is_an_error() {
    let f = frame(&WireMessage::V2xBsm(bsm(3, 10.0, 20.0, 1.0)));
    for byte in 0..f.len() {
        for bit in 0..8 {
            let mut g = f.clone();
            g[byte] ^= 1 << bit;
            let e = decode(&g).expect_err("a flipped bit must not decode");
            match byte {
                0 => assert_eq!(e, FrameError::BadMagic { found: g[0] }),
                1 => assert_eq!(e, FrameError::UnsupportedVersion { found: g[1] }),
                2 | 3 => assert!(matches!(
                    e,
                    FrameError::Truncated { .. }
                        | FrameError::TooLong { .. }
                        | FrameError::BadCrc { .. }
                )),
                _ => assert!(
                    matches!(e, FrameError::BadCrc { .. }),
                    "{byte}.{bit}: {e:?}"
                ),
            }
        }
    }
}

/// A frame with a correct CRC around an arbitrary payload.
fn raw_frame(payload: &[u8]) -> Vec<u8> {
    let mut f = vec![0xC5, 0x01];
    f.extend((payload.len() as u16).to_le_bytes());
    f.extend(payload);
    let crc = civs_firmware::crc::crc32(&f);
    f.extend(crc.to_le_bytes());
    f
}

#[test]
fn header_and_payload_errors_name_what_is_wrong() {
    let mut f = frame(&WireMessage::Reset);
    f[0] = 0x7E;
    assert_eq!(decode(&f), Err(FrameError::BadMagic { found: 0x7E }));
    let mut f = frame(&WireMessage::Reset);
    f[1] = 2;
    assert_eq!(decode(&f), Err(FrameError::UnsupportedVersion { found: 2 }));
    // Length 5000 > 2304.
    let f = [0xC5, 0x01, 0x88, 0x13];
    assert_eq!(
        decode(&f),
        Err(FrameError::TooLong {
            len: 5000,
            max: MAX_PAYLOAD
        })
    );
    // Good CRC, variant 200 does not exist.
    assert!(matches!(
        decode(&raw_frame(&[200])),
        Err(FrameError::Postcard(_))
    ));
    // Good CRC, empty payload.
    assert!(matches!(
        decode(&raw_frame(&[])),
        Err(FrameError::Postcard(_))
    ));
    // Good CRC, Reset followed by a stray byte.
    assert_eq!(
        decode(&raw_frame(&[6, 0])),
        Err(FrameError::TrailingBytes { unused: 1 })
    );
    // A ψ of 9 in a Decision is refused by the checked constructor.
    let m = &every_message()[5];
    let mut f = frame(m);
    let payload_len = f.len() - 8;
    let mut payload = f[4..4 + payload_len].to_vec();
    // Decision layout: variant 4, tick 99, action 0, q_raw (2 × 5-byte zig-zag varints),
    // q (8 B), Some (1) + q_f32 (8 B), then ψ.
    let psi_at = 1 + 1 + 1 + 10 + 8 + 1 + 8;
    assert_eq!(payload[psi_at], 4);
    payload[psi_at] = 9;
    f = raw_frame(&payload);
    assert!(matches!(decode(&f), Err(FrameError::Postcard(_))));
}

#[test]
fn encode_reports_a_small_buffer() {
    let mut buf = [0u8; 8];
    let e = encode(&WireMessage::Ping { nonce: 300 }, &mut buf);
    assert_eq!(e, Err(EncodeError::BufferTooSmall { need: 11, have: 8 }));
}

#[test]
fn stream_decoder_resynchronises_after_garbage_and_damage() {
    let good1 = frame(&WireMessage::EndOfTick { tick: 1 });
    let mut damaged = frame(&WireMessage::EndOfTick { tick: 2 });
    let last = damaged.len() - 1;
    damaged[last] ^= 0xFF;
    let good2 = frame(&WireMessage::EndOfTick { tick: 3 });
    let mut bytes = vec![0x00, 0x11, 0x22];
    bytes.extend(&good1);
    bytes.extend(&damaged);
    bytes.extend([0xC5, 0x09]); // a magic byte with a bad version
    bytes.extend(&good2);
    for chunk in [1, 7, bytes.len()] {
        let mut d = StreamDecoder::new();
        let mut out = Vec::new();
        for piece in bytes.chunks(chunk) {
            let mut rest = piece;
            while !rest.is_empty() {
                let n = d.feed(rest);
                rest = &rest[n..];
                while let Some(r) = d.poll() {
                    out.push(r);
                }
            }
        }
        let ticks: Vec<u32> = out
            .iter()
            .filter_map(|r| match r {
                Ok(WireMessage::EndOfTick { tick }) => Some(*tick),
                _ => None,
            })
            .collect();
        assert_eq!(ticks, [1, 3], "chunk {chunk}");
        assert!(matches!(out[0], Err(FrameError::BadMagic { found: 0x00 })));
        assert!(out
            .iter()
            .any(|r| matches!(r, Err(FrameError::BadCrc { .. }))));
        assert!(out
            .iter()
            .any(|r| matches!(r, Err(FrameError::UnsupportedVersion { found: 9 }))));
        assert_eq!(d.buffered(), 0);
    }
}

#[test]
fn isotp_round_trips_at_every_boundary() {
    assert!(matches!(segment(&[]), Err(SegmentError::Empty)));
    let too_long = [0u8; 4096];
    assert!(matches!(
        segment(&too_long),
        Err(SegmentError::TooLong {
            len: 4096,
            max: 4095
        })
    ));
    for n in [1usize, 7, 8, 62, 63, 64, 125, 126, 1000, MAX_FRAME] {
        let payload: Vec<u8> = (0..n).map(|i| (i * 7 + 3) as u8).collect();
        let frames: Vec<_> = segment(&payload).unwrap().collect();
        // One single frame up to 62 bytes; else a first frame (62) and ⌈(n − 62)/63⌉ more.
        let expected = if n <= 62 {
            1
        } else {
            1 + (n - 62).div_ceil(63)
        };
        assert_eq!(frames.len(), expected, "n = {n}");
        let mut r = Reassembler::new();
        let mut got = None;
        for (i, f) in frames.iter().enumerate() {
            assert!(VALID_LENGTHS.contains(&f.bytes().len()));
            let out = r.push(f.bytes()).unwrap();
            if i + 1 < frames.len() {
                assert_eq!(out, None);
            } else {
                got = out.map(<[u8]>::to_vec);
            }
        }
        assert_eq!(got.as_deref(), Some(&payload[..]), "n = {n}");
    }
}

#[test]
fn isotp_carries_a_whole_wire_frame() {
    let f = frame(&every_message()[0]);
    let mut r = Reassembler::new();
    let mut done = None;
    for c in segment(&f).unwrap() {
        if let Some(p) = r.push(c.bytes()).unwrap() {
            done = Some(p.to_vec());
        }
    }
    assert_eq!(decode(&done.unwrap()).unwrap().0, every_message()[0]);
}

#[test]
fn isotp_errors() {
    let mut r = Reassembler::new();
    assert_eq!(r.push(&[]), Err(IsoTpError::Empty));
    assert_eq!(
        r.push(&[0x21, 1, 2]),
        Err(IsoTpError::UnexpectedConsecutive)
    );
    assert_eq!(r.push(&[0x45]), Err(IsoTpError::UnknownPci { pci: 0x45 }));
    // Escape-form single frame claiming 5 bytes (must use the short form) or 70 (too long).
    assert_eq!(
        r.push(&[0x00, 5, 1, 2, 3, 4, 5]),
        Err(IsoTpError::BadSingleLength { len: 5 })
    );
    assert_eq!(
        r.push(&[0x00, 70]),
        Err(IsoTpError::BadSingleLength { len: 70 })
    );
    // Short-form single frame claiming more bytes than it has.
    assert_eq!(
        r.push(&[0x05, 1, 2]),
        Err(IsoTpError::BadSingleLength { len: 5 })
    );
    // A first frame announcing 4000 bytes: more than MAX_FRAME.
    let mut ff = [0u8; 64];
    ff[0] = 0x1F;
    ff[1] = 0xA0;
    assert_eq!(
        r.push(&ff),
        Err(IsoTpError::TooLong {
            len: 4000,
            max: MAX_FRAME
        })
    );
    // A sequence gap: frames 1 then 3.
    let payload = [9u8; 300];
    let frames: Vec<_> = segment(&payload).unwrap().collect();
    assert_eq!(r.push(frames[0].bytes()), Ok(None));
    assert_eq!(r.push(frames[1].bytes()), Ok(None));
    assert_eq!(
        r.push(frames[3].bytes()),
        Err(IsoTpError::WrongSequence {
            expected: 2,
            found: 3
        })
    );
    // A new first frame aborts an unfinished reception, and the new message completes.
    assert_eq!(r.push(frames[0].bytes()), Ok(None));
    assert_eq!(r.push(frames[0].bytes()), Ok(None));
    assert_eq!(r.aborted(), 1);
    for f in &frames[1..frames.len() - 1] {
        assert_eq!(r.push(f.bytes()), Ok(None));
    }
    assert_eq!(
        r.push(frames.last().unwrap().bytes()),
        Ok(Some(&payload[..]))
    );
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_the_decoders(bytes in proptest::collection::vec(any::<u8>(), 0..3000)) {
        let _ = decode(&bytes);
        let mut d = StreamDecoder::new();
        let mut rest = &bytes[..];
        let mut polls = 0;
        while !rest.is_empty() {
            let n = d.feed(rest);
            rest = &rest[n..];
            while d.poll().is_some() {
                polls += 1;
                prop_assert!(polls <= bytes.len(), "every poll result consumes at least one byte");
            }
        }
        let mut r = Reassembler::new();
        for chunk in bytes.chunks(64) {
            let _ = r.push(chunk);
        }
    }

    #[test]
    fn corrupted_frames_never_panic_and_never_decode_to_another_message(
        which in 0usize..12, at in any::<usize>(), xor in 1u8..=255,
    ) {
        let m = every_message()[which].clone();
        let mut f = frame(&m);
        let i = at % f.len();
        f[i] ^= xor;
        if let Ok((back, _)) = decode(&f) {
            prop_assert_eq!(back, m);
        }
    }
}

proptest! {
    #[test]
    fn stream_recovers_every_frame_between_arbitrary_garbage(
        picks in proptest::collection::vec((0usize..12, proptest::collection::vec(any::<u8>(), 0..40)), 1..8),
        chunk in 1usize..200,
    ) {
        let messages = every_message();
        let mut bytes = Vec::new();
        let mut sent = Vec::new();
        for (which, garbage) in &picks {
            bytes.extend(garbage);
            bytes.extend(frame(&messages[*which]));
            sent.push(messages[*which].clone());
        }
        let mut d = StreamDecoder::new();
        let mut got = Vec::new();
        for piece in bytes.chunks(chunk) {
            let mut rest = piece;
            while !rest.is_empty() {
                let n = d.feed(rest);
                rest = &rest[n..];
                while let Some(r) = d.poll() {
                    if let Ok(m) = r {
                        got.push(m);
                    }
                }
            }
        }
        // Garbage may hold a magic byte whose claimed frame swallows real frames for a while,
        // but the rescan after its bad CRC finds them again: nothing is lost, nothing invented.
        prop_assert_eq!(got, sent);
    }

    #[test]
    fn isotp_round_trips_any_payload(payload in proptest::collection::vec(any::<u8>(), 1..=MAX_FRAME)) {
        let mut r = Reassembler::new();
        let mut got = None;
        for f in segment(&payload).unwrap() {
            prop_assert!(got.is_none(), "frames after completion");
            got = r.push(f.bytes()).unwrap().map(<[u8]>::to_vec);
        }
        prop_assert_eq!(got, Some(payload));
    }
}
