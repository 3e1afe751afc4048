//! ISO-TP against byte sequences worked out by hand from the ISO 15765-2 frame layout (normal
//! addressing, padding 0xCC), so that it can talk to another implementation: single frames,
//! first + consecutive frames with the sequence number wrapping after 15, flow control with
//! block size and STmin, and CAN FD's escaped lengths.

use civs_firmware::config::MAX_FRAME;
use civs_firmware::wire::isotp::{
    segment_for, CanFormat, FlowControl, FlowStatus, IsoTpError, Reassembler, SendStep, Transfer,
};

const P: u8 = 0xCC;

fn frames(format: CanFormat, payload: &[u8]) -> Vec<Vec<u8>> {
    segment_for(format, payload)
        .unwrap()
        .map(|f| f.bytes().to_vec())
        .collect()
}

fn counting(n: usize) -> Vec<u8> {
    (0..n).map(|i| i as u8).collect()
}

#[test]
fn classic_single_frame_is_length_nibble_data_and_padding_to_eight() {
    assert_eq!(
        frames(CanFormat::Classic, b"ABC"),
        vec![vec![0x03, 0x41, 0x42, 0x43, P, P, P, P]]
    );
}

#[test]
fn classic_twenty_bytes_are_a_first_frame_of_six_and_two_consecutive_frames_of_seven() {
    // FF_DL = 20 = 0x014: PCI 0x10 0x14; 6 + 7 + 7 = 20.
    assert_eq!(
        frames(CanFormat::Classic, &counting(20)),
        vec![
            vec![0x10, 0x14, 0, 1, 2, 3, 4, 5],
            vec![0x21, 6, 7, 8, 9, 10, 11, 12],
            vec![0x22, 13, 14, 15, 16, 17, 18, 19],
        ]
    );
}

#[test]
fn the_sequence_number_wraps_from_fifteen_to_zero() {
    // 125 = 6 + 17 × 7: seventeen consecutive frames numbered 1..=15, 0, 1.
    let f = frames(CanFormat::Classic, &counting(125));
    assert_eq!(f.len(), 18);
    assert_eq!(&f[0][..2], &[0x10, 0x7D]);
    let pcis: Vec<u8> = f[1..].iter().map(|c| c[0]).collect();
    let mut expected: Vec<u8> = (0x21..=0x2F).collect();
    expected.extend([0x20, 0x21]);
    assert_eq!(pcis, expected);
    // The 16th consecutive frame (SN 0) carries bytes 6 + 15 × 7 = 111..=117.
    assert_eq!(f[16], vec![0x20, 111, 112, 113, 114, 115, 116, 117]);
    let mut r = Reassembler::new();
    let mut got = None;
    for c in &f {
        got = r.push(c).unwrap().map(<[u8]>::to_vec);
    }
    assert_eq!(got, Some(counting(125)));
}

#[test]
fn flow_control_frames_carry_status_block_size_and_st_min() {
    let cts = FlowControl {
        status: FlowStatus::ContinueToSend,
        block_size: 8,
        st_min: 0x14,
    };
    assert_eq!(cts.to_frame().bytes(), &[0x30, 0x08, 0x14, P, P, P, P, P]);
    assert_eq!(cts.st_min_us(), 20_000);
    assert_eq!(
        FlowControl::parse(&[0x31, 0, 0]).unwrap().status,
        FlowStatus::Wait
    );
    assert_eq!(
        FlowControl::parse(&[0x32, 0, 0]).unwrap().status,
        FlowStatus::Overflow
    );
    assert_eq!(
        FlowControl::parse(&[0x33, 0, 0]),
        Err(IsoTpError::BadFlowControl { pci: 0x33 })
    );
    let st = |b: u8| FlowControl { st_min: b, ..cts }.st_min_us();
    // 0xF1..=0xF9: 100..=900 µs; 0x80..=0xF0 and 0xFA..=0xFF are reserved: read as 127 ms.
    assert_eq!(
        (st(0x00), st(0x7F), st(0xF1), st(0xF5), st(0xF9)),
        (0, 127_000, 100, 500, 900)
    );
    assert_eq!((st(0x80), st(0xF0), st(0xFA)), (127_000, 127_000, 127_000));
}

#[test]
fn a_sender_waits_for_flow_control_after_the_first_frame_and_after_each_block() {
    let payload = counting(34); // 6 + 4 × 7: FF and four consecutive frames.
    let mut t = Transfer::new(CanFormat::Classic, &payload).unwrap();
    let mut log = Vec::new();
    // BS = 2, STmin = 5 ms: two frames per block, 5000 µs between the two.
    let fc = [0x30, 0x02, 0x05, P, P, P, P, P];
    loop {
        match t.next_step() {
            SendStep::Frame { frame, gap_us } => {
                log.push(format!("{:02x}+{gap_us}", frame.bytes()[0]))
            }
            SendStep::AwaitFlowControl => {
                log.push("FC".into());
                t.on_flow_control(&fc).unwrap();
            }
            SendStep::Done => break,
        }
    }
    assert_eq!(
        log,
        ["10+0", "FC", "21+0", "22+5000", "FC", "23+0", "24+5000"]
    );
    assert_eq!(
        t.on_flow_control(&fc),
        Err(IsoTpError::UnexpectedFlowControl)
    );
}

#[test]
fn a_sender_keeps_waiting_on_wait_and_stops_on_overflow() {
    let payload = counting(20);
    let mut t = Transfer::new(CanFormat::Classic, &payload).unwrap();
    assert!(matches!(t.next_step(), SendStep::Frame { .. }));
    assert_eq!(t.next_step(), SendStep::AwaitFlowControl);
    t.on_flow_control(&[0x31, 0, 0]).unwrap();
    assert_eq!(t.next_step(), SendStep::AwaitFlowControl);
    assert_eq!(
        t.on_flow_control(&[0x32, 0, 0]),
        Err(IsoTpError::ReceiverOverflow)
    );
    assert_eq!(t.next_step(), SendStep::Done);
}

#[test]
fn a_receiver_answers_the_first_frame_and_every_block_with_its_flow_control() {
    // BS = 2, STmin = 0xF3 (300 µs).
    let mut r = Reassembler::with_flow_control(2, 0xF3);
    let f = frames(CanFormat::Classic, &counting(34));
    let mut answers = Vec::new();
    for c in &f {
        r.push(c).unwrap();
        answers.push(
            r.flow_control_due()
                .map(|fc| fc.to_frame().bytes().to_vec()),
        );
    }
    let fc = Some(vec![0x30, 0x02, 0xF3, P, P, P, P, P]);
    // After the FF, after CF 2; CF 4 completes the message (no flow control after the last).
    assert_eq!(answers, vec![fc.clone(), None, fc, None, None]);
}

#[test]
fn a_first_frame_too_long_for_the_receiver_is_answered_with_overflow() {
    // 12-bit FF_DL 0xFA0 = 4000 > MAX_FRAME (2312).
    let mut ff = vec![0x1F, 0xA0];
    ff.extend(counting(62));
    let mut r = Reassembler::new();
    assert_eq!(
        r.push(&ff),
        Err(IsoTpError::TooLong {
            len: 4000,
            max: MAX_FRAME
        })
    );
    let fc = r.flow_control_due().unwrap();
    assert_eq!(fc.to_frame().bytes(), &[0x32, 0x00, 0x00, P, P, P, P, P]);
}

#[test]
fn can_fd_short_single_frame_keeps_the_classic_form() {
    // ≤ 7 bytes: 0x0L, CAN_DL 1 + L (here 8: no padding).
    assert_eq!(
        frames(CanFormat::Fd, &counting(7)),
        vec![vec![0x07, 0, 1, 2, 3, 4, 5, 6]]
    );
}

#[test]
fn can_fd_single_frames_above_seven_bytes_escape_the_length() {
    // 10 bytes: 0x00 0x0A + 10 = 12 bytes, a valid CAN FD length.
    let mut ten = vec![0x00, 0x0A];
    ten.extend(counting(10));
    assert_eq!(frames(CanFormat::Fd, &counting(10)), vec![ten]);
    // 20 bytes: 22 bytes padded to the next CAN FD length, 24.
    let mut twenty = vec![0x00, 0x14];
    twenty.extend(counting(20));
    twenty.extend([P, P]);
    assert_eq!(frames(CanFormat::Fd, &counting(20)), vec![twenty]);
    // 62 bytes: 64, the largest single frame.
    assert_eq!(frames(CanFormat::Fd, &counting(62))[0].len(), 64);
}

#[test]
fn can_fd_first_frame_carries_sixty_two_bytes_and_pads_the_last_consecutive_frame() {
    // 100 = 0x064: FF 0x10 0x64 + 62 bytes; CF 0x21 + 38 bytes = 39, padded to 48.
    let f = frames(CanFormat::Fd, &counting(100));
    assert_eq!(f.len(), 2);
    let mut ff = vec![0x10, 0x64];
    ff.extend(0..62u8);
    assert_eq!(f[0], ff);
    let mut cf = vec![0x21];
    cf.extend(62..100u8);
    cf.extend([P; 9]);
    assert_eq!(f[1], cf);
    assert_eq!(f[1].len(), 48);
}

#[test]
fn an_escaped_first_frame_length_is_read_as_thirty_two_bits() {
    // FF_DL 0 escapes: bytes 2..6 = 0x00001000 = 4096.
    let mut ff = vec![0x10, 0x00, 0x00, 0x00, 0x10, 0x00];
    ff.extend(counting(58));
    let mut r = Reassembler::new();
    assert_eq!(
        r.push(&ff),
        Err(IsoTpError::TooLong {
            len: 4096,
            max: MAX_FRAME
        })
    );
}

#[test]
fn first_frames_a_single_frame_could_carry_are_refused() {
    let mut r = Reassembler::new();
    // Classic FF announcing 7 bytes; FD FF (CAN_DL 64) announcing 62.
    assert_eq!(
        r.push(&[0x10, 0x07, 0, 1, 2, 3, 4, 5]),
        Err(IsoTpError::BadFirstFrame { len: 7 })
    );
    let mut ff = vec![0x10, 62];
    ff.extend(counting(62));
    assert_eq!(r.push(&ff), Err(IsoTpError::BadFirstFrame { len: 62 }));
    // A consecutive frame shorter than RX_DL before the end.
    let f = frames(CanFormat::Classic, &counting(34));
    r.push(&f[0]).unwrap();
    assert_eq!(
        r.push(&f[1][..5]),
        Err(IsoTpError::ShortConsecutive { len: 5, rx_dl: 8 })
    );
}

proptest::proptest! {
    /// A sender and a receiver of either format, the receiver asking for any block size: the
    /// payload arrives whole, and a flow control follows the first frame and each full block.
    #[test]
    fn sender_and_receiver_agree_for_any_payload_format_and_block_size(
        payload in proptest::collection::vec(proptest::prelude::any::<u8>(), 1..=MAX_FRAME),
        fd in proptest::prelude::any::<bool>(),
        block_size in 0u8..=20,
    ) {
        let format = if fd { CanFormat::Fd } else { CanFormat::Classic };
        let mut t = Transfer::new(format, &payload).unwrap();
        let mut r = Reassembler::with_flow_control(block_size, 0);
        let (mut got, mut fc, mut consecutive) = (None, None, 0usize);
        let mut flow_controls = 0usize;
        loop {
            match t.next_step() {
                SendStep::Frame { frame, .. } => {
                    proptest::prop_assert!(got.is_none(), "a frame after completion");
                    consecutive += usize::from(frame.bytes()[0] >> 4 == 2);
                    got = r.push(frame.bytes()).unwrap().map(<[u8]>::to_vec);
                    fc = r.flow_control_due();
                }
                SendStep::AwaitFlowControl => {
                    let due = fc.take().expect("the receiver owes a flow control");
                    flow_controls += 1;
                    t.on_flow_control(due.to_frame().bytes()).unwrap();
                }
                SendStep::Done => break,
            }
        }
        proptest::prop_assert_eq!(got, Some(payload));
        let expected = match (consecutive, usize::from(block_size)) {
            (0, _) => 0,
            (_, 0) => 1,
            (n, bs) => 1 + (n - 1) / bs,
        };
        proptest::prop_assert_eq!(flow_controls, expected);
    }
}
