//! Every way a model blob can be wrong gives its own error: truncation at every length, flipped
//! bits (every header bit, a seeded sample of payload bits), wrong magic / version / shape, and
//! out-of-range quantisation parameters in a blob whose CRC was recomputed.

use std::sync::OnceLock;

use civs_firmware::crc::crc32;
use civs_firmware::qnet::arch::LAYERS;
use civs_firmware::qnet::format::{self, BLOB_LEN_INT8, BLOB_LEN_WITH_FLOAT, HEADER_LEN};
use civs_firmware::qnet::{BlobError, Plan, QuantIssue};
use civs_model::blob::seal_crc;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn int8_blob() -> &'static [u8] {
    static BLOB: OnceLock<Vec<u8>> = OnceLock::new();
    BLOB.get_or_init(|| civs_model::random_blob(3, 32, false).unwrap())
}

fn float_blob() -> &'static [u8] {
    static BLOB: OnceLock<Vec<u8>> = OnceLock::new();
    BLOB.get_or_init(|| civs_model::random_blob(3, 32, true).unwrap())
}

fn err(blob: &[u8]) -> BlobError {
    Plan::from_blob(blob).expect_err("blob should be refused")
}

fn put(blob: &mut [u8], at: usize, bytes: &[u8]) {
    blob[at..at + bytes.len()].copy_from_slice(bytes);
}

#[test]
fn valid_blobs_load_with_their_header() {
    let plan = Plan::from_blob(int8_blob()).unwrap();
    assert!(!plan.has_float());
    assert_eq!(plan.header().len, 306_888);
    assert_eq!(plan.header().version, 1);
    assert_eq!(plan.header().activations[0].zero_point, -126);
    assert_eq!(plan.header().activations[0].scale, 1.0 / 252.0);
    let plan = Plan::from_blob(float_blob()).unwrap();
    assert!(plan.has_float());
    assert_eq!(plan.header().len, 1_493_328);
    assert_eq!(plan.header().flags, format::FLAG_FLOAT);
    // The same seed gives the same bytes.
    assert_eq!(civs_model::random_blob(3, 32, false).unwrap(), int8_blob());
}

#[test]
fn truncated_at_every_length() {
    for (blob, full) in [
        (int8_blob(), BLOB_LEN_INT8),
        (float_blob(), BLOB_LEN_WITH_FLOAT),
    ] {
        assert_eq!(blob.len(), full);
        for len in 0..full {
            let needed = if len < HEADER_LEN { HEADER_LEN } else { full };
            let e = err(&blob[..len]);
            assert_eq!(
                e,
                BlobError::Truncated { needed, found: len },
                "length {len}"
            );
        }
    }
}

#[test]
fn trailing_bytes() {
    let mut blob = int8_blob().to_vec();
    blob.push(0);
    let e = err(&blob);
    assert_eq!(
        e,
        BlobError::TrailingBytes {
            expected: 306_888,
            found: 306_889
        }
    );
}

/// The error that flipping bit `bit` of header byte `at` of the int8-only blob must give.
fn expected_header_error(blob: &[u8], at: usize, bit: u8) -> BlobError {
    let flipped = |i: usize| {
        if i == at {
            blob[i] ^ (1 << bit)
        } else {
            blob[i]
        }
    };
    let u16_at = |i: usize| u16::from_le_bytes([flipped(i), flipped(i + 1)]);
    match at {
        0..=3 => BlobError::BadMagic {
            found: [flipped(0), flipped(1), flipped(2), flipped(3)],
        },
        4..=5 => BlobError::UnsupportedVersion { found: u16_at(4) },
        6..=7 if at == 6 && bit == 0 => BlobError::LengthFieldMismatch {
            stored: BLOB_LEN_INT8 as u32,
            expected: BLOB_LEN_WITH_FLOAT as u32,
        },
        6..=7 => BlobError::UnknownFlags { found: u16_at(6) },
        8..=11 => BlobError::LengthFieldMismatch {
            stored: u32::from_le_bytes([flipped(8), flipped(9), flipped(10), flipped(11)]),
            expected: BLOB_LEN_INT8 as u32,
        },
        12..=19 => {
            let field = (at - 12) / 2;
            let (what, expected) = [
                ("planes", 14),
                ("window", 10),
                ("cells", 15),
                ("layer_count", 5),
            ][field];
            BlobError::ShapeMismatch {
                layer: "input",
                what,
                expected,
                found: u32::from(u16_at(12 + 2 * field)),
            }
        }
        20..=139 => {
            let layer = (at - 20) / format::DESCRIPTOR_LEN;
            let field = (at - 20) % format::DESCRIPTOR_LEN / 2;
            let start = 20 + layer * format::DESCRIPTOR_LEN + 2 * field;
            BlobError::ShapeMismatch {
                layer: LAYERS[layer].name,
                what: format::DESCRIPTOR_FIELDS[field],
                expected: u32::from(format::descriptor(&LAYERS[layer])[field]),
                found: u32::from(u16_at(start)),
            }
        }
        // Activation records are checked after the CRC, which the flip breaks.
        _ => {
            let body: Vec<u8> = (0..blob.len() - 4).map(flipped).collect();
            let stored = u32::from_le_bytes(blob[blob.len() - 4..].try_into().unwrap());
            BlobError::BadCrc {
                stored,
                computed: crc32(&body),
            }
        }
    }
}

#[test]
fn every_header_bit_flip_is_refused_with_its_error() {
    let blob = int8_blob();
    let mut copy = blob.to_vec();
    for at in 0..HEADER_LEN {
        for bit in 0..8u8 {
            copy[at] ^= 1 << bit;
            let e = err(&copy);
            copy[at] ^= 1 << bit;
            assert_eq!(
                e,
                expected_header_error(blob, at, bit),
                "byte {at} bit {bit}"
            );
        }
    }
}

#[test]
fn sampled_payload_bit_flips_fail_the_crc() {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for (blob, samples) in [(int8_blob(), 300), (float_blob(), 100)] {
        let mut copy = blob.to_vec();
        let body = copy.len() - 4;
        for _ in 0..samples {
            let at = rng.gen_range(HEADER_LEN..copy.len());
            let bit = rng.gen_range(0..8);
            copy[at] ^= 1 << bit;
            let stored = u32::from_le_bytes(copy[body..].try_into().unwrap());
            let expected = BlobError::BadCrc {
                stored,
                computed: crc32(&copy[..body]),
            };
            assert_ne!(stored, crc32(&copy[..body]));
            assert_eq!(err(&copy), expected, "byte {at} bit {bit}");
            copy[at] ^= 1 << bit;
        }
        assert_eq!(copy, blob);
    }
}

#[test]
fn wrong_magic_version_and_shape() {
    let mut blob = int8_blob().to_vec();
    put(&mut blob, 0, b"ONNX");
    assert_eq!(err(&blob), BlobError::BadMagic { found: *b"ONNX" });

    let mut blob = int8_blob().to_vec();
    put(&mut blob, format::OFF_VERSION, &2u16.to_le_bytes());
    assert_eq!(err(&blob), BlobError::UnsupportedVersion { found: 2 });

    let mut blob = int8_blob().to_vec();
    put(&mut blob, format::OFF_FLAGS, &0x8000u16.to_le_bytes());
    assert_eq!(err(&blob), BlobError::UnknownFlags { found: 0x8000 });

    // conv1 with 16 filters instead of 32: descriptor field 4 of layer 0.
    let mut blob = int8_blob().to_vec();
    put(&mut blob, format::OFF_LAYERS + 2 * 4, &16u16.to_le_bytes());
    let expected = BlobError::ShapeMismatch {
        layer: "conv1",
        what: "out_channels",
        expected: 32,
        found: 16,
    };
    assert_eq!(err(&blob), expected);

    // A window of 8 ticks instead of 10.
    let mut blob = int8_blob().to_vec();
    put(&mut blob, format::OFF_INPUT_DIMS + 2, &8u16.to_le_bytes());
    let expected = BlobError::ShapeMismatch {
        layer: "input",
        what: "window",
        expected: 10,
        found: 8,
    };
    assert_eq!(err(&blob), expected);

    // fc1 without its ReLU: descriptor field 11 of layer 3.
    let mut blob = int8_blob().to_vec();
    put(
        &mut blob,
        format::OFF_LAYERS + 3 * format::DESCRIPTOR_LEN + 2 * 11,
        &0u16.to_le_bytes(),
    );
    let expected = BlobError::ShapeMismatch {
        layer: "fc1",
        what: "relu",
        expected: 1,
        found: 0,
    };
    assert_eq!(err(&blob), expected);
}

fn with_crc(mut blob: Vec<u8>) -> Vec<u8> {
    seal_crc(&mut blob);
    blob
}

#[test]
fn out_of_range_quantisation_is_named() {
    let base = int8_blob();
    let bad = |layer, channel, issue| BlobError::BadQuantisation {
        layer,
        channel,
        issue,
    };
    let act = |i: usize| format::OFF_ACTIVATIONS + i * format::ACTIVATION_RECORD_LEN;

    let mut blob = base.to_vec();
    put(&mut blob, act(0), &0.0f32.to_le_bytes());
    assert_eq!(
        err(&with_crc(blob)),
        bad("input", None, QuantIssue::Scale { bits: 0 })
    );

    let mut blob = base.to_vec();
    put(&mut blob, act(1) + 4, &200i32.to_le_bytes());
    assert_eq!(
        err(&with_crc(blob)),
        bad("conv1", None, QuantIssue::ZeroPoint { found: 200 })
    );

    let mut blob = base.to_vec();
    let at = format::INT8[1].bias.offset + 4 * 3;
    put(&mut blob, at, &((1 << 30) + 1i32).to_le_bytes());
    let issue = QuantIssue::Bias {
        found: (1 << 30) + 1,
    };
    assert_eq!(err(&with_crc(blob)), bad("conv2", Some(3), issue));

    let mut blob = base.to_vec();
    put(
        &mut blob,
        format::INT8[2].weight_scale.offset + 4 * 5,
        &f32::NAN.to_le_bytes(),
    );
    let issue = QuantIssue::Scale {
        bits: f32::NAN.to_bits(),
    };
    assert_eq!(err(&with_crc(blob)), bad("conv3", Some(5), issue));

    let mut blob = base.to_vec();
    put(
        &mut blob,
        format::INT8[0].multiplier.offset,
        &0i32.to_le_bytes(),
    );
    assert_eq!(
        err(&with_crc(blob)),
        bad("conv1", Some(0), QuantIssue::Multiplier { found: 0 })
    );

    let mut blob = base.to_vec();
    put(
        &mut blob,
        format::INT8[3].shift.offset + 4 * 511,
        &63i32.to_le_bytes(),
    );
    assert_eq!(
        err(&with_crc(blob)),
        bad("fc1", Some(511), QuantIssue::Shift { found: 63 })
    );

    // fc2's two Q-values must share one weight scale.
    let mut blob = base.to_vec();
    let at = format::INT8[4].weight_scale.offset;
    let first = f32::from_le_bytes(blob[at..at + 4].try_into().unwrap());
    put(&mut blob, at + 4, &(2.0 * first).to_le_bytes());
    let issue = QuantIssue::OutputScalesDiffer {
        first_bits: first.to_bits(),
        bits: (2.0 * first).to_bits(),
    };
    assert_eq!(err(&with_crc(blob)), bad("fc2", Some(1), issue));

    // One shift more halves the multiplier: it disagrees with the scales it was derived from.
    let mut blob = base.to_vec();
    let at = format::INT8[0].multiplier.offset + 4 * 7;
    let m = i32::from_le_bytes(blob[at..at + 4].try_into().unwrap());
    let shift_at = format::INT8[0].shift.offset + 4 * 7;
    let n = i32::from_le_bytes(blob[shift_at..shift_at + 4].try_into().unwrap());
    assert!(
        m >= 1 << 30,
        "the quantiser writes Q31-normalised multipliers, got {m}"
    );
    put(&mut blob, shift_at, &(n - 1).to_le_bytes());
    let issue = QuantIssue::MultiplierDisagrees {
        multiplier: m,
        shift: n - 1,
    };
    assert_eq!(err(&with_crc(blob)), bad("conv1", Some(7), issue));
}

#[test]
fn non_finite_float_weights_are_named() {
    let mut blob = float_blob().to_vec();
    put(
        &mut blob,
        format::FLOAT[3].weights.offset + 4 * 7,
        &f32::INFINITY.to_le_bytes(),
    );
    let expected = BlobError::NonFiniteFloat {
        layer: "fc1",
        part: "weights",
        index: 7,
    };
    assert_eq!(err(&with_crc(blob)), expected);

    let mut blob = float_blob().to_vec();
    put(
        &mut blob,
        format::FLOAT[4].bias.offset + 4,
        &f32::NAN.to_le_bytes(),
    );
    let expected = BlobError::NonFiniteFloat {
        layer: "fc2",
        part: "bias",
        index: 1,
    };
    assert_eq!(err(&with_crc(blob)), expected);
}

#[test]
fn messages_say_what_and_where() {
    let e = BlobError::Truncated {
        needed: 306_888,
        found: 1000,
    };
    assert!(
        e.to_string()
            .contains("1000 bytes, the header implies 306888"),
        "{e}"
    );
    let e = BlobError::ShapeMismatch {
        layer: "conv1",
        what: "out_channels",
        expected: 32,
        found: 16,
    };
    assert!(
        e.to_string()
            .contains("conv1.out_channels is 16, the firmware is built for 32"),
        "{e}"
    );
    let e = BlobError::UnsupportedVersion { found: 2 };
    assert!(
        e.to_string()
            .contains("version 2, this firmware reads version 1"),
        "{e}"
    );
    let e = BlobError::BadCrc {
        stored: 1,
        computed: 2,
    };
    assert!(
        e.to_string()
            .contains("stored 0x00000001, computed 0x00000002"),
        "{e}"
    );
    let issue = QuantIssue::Shift { found: 63 };
    let e = BlobError::BadQuantisation {
        layer: "fc1",
        channel: Some(511),
        issue,
    };
    assert!(
        e.to_string()
            .contains("fc1 channel 511: requantisation shift 63 is outside 0..=62"),
        "{e}"
    );
}
