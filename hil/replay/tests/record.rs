//! The record line: written by `Display`, read back by `Record::parse`, bit for bit.

use civs_replay::record::{Cost, ParseError, Record, Verdict};

const LINE: &str = "record state 3 tick 103 psi 2 decision Transmit objects 4 raw -1234 5678 \
q_i8 -0.0123 0.045 q_f32 none none instr projection 1234 psi 56 forward_i8 123456 forward_f32 0";

fn example() -> Record {
    Record {
        state: 3,
        tick: 103,
        psi: 2,
        verdict: Verdict::Transmit,
        objects: 4,
        raw: [-1234, 5678],
        q_i8: [-0.0123, 0.045],
        q_f32: None,
        cost: Cost {
            projection: 1234,
            psi: 56,
            forward_i8: 123_456,
            forward_f32: 0,
        },
    }
}

#[test]
fn the_documented_line_parses_to_its_numbers() {
    assert_eq!(Record::parse(LINE), Ok(example()));
    assert_eq!(example().to_string(), LINE);
}

#[test]
fn floats_survive_the_round_trip_bit_for_bit() {
    // 0.1 + 0.2 has no short decimal; -0.0 and a subnormal keep their exact bits too.
    let awkward = [
        0.1f32 + 0.2,
        -0.0,
        f32::from_bits(1),
        3.402_823_5e38,
        -1.0e-7,
    ];
    for &t in &awkward {
        for &d in &awkward {
            let mut r = example();
            r.verdict = Verdict::Discard;
            r.q_i8 = [t, d];
            r.q_f32 = Some([d, t]);
            let back = Record::parse(&r.to_string()).unwrap();
            assert!(back.same_int8_decision(&r) && back.same_f32(&r), "{r}");
        }
    }
}

#[test]
fn a_different_accumulator_or_sign_of_zero_is_not_the_same_decision() {
    let a = example();
    let mut b = a;
    b.raw[1] += 1;
    assert!(!a.same_int8_decision(&b));
    let mut c = a;
    c.q_i8[0] = 0.0;
    let mut d = a;
    d.q_i8[0] = -0.0;
    assert!(!c.same_int8_decision(&d));
    let mut e = a;
    e.cost.forward_i8 = 1;
    assert!(
        a.same_int8_decision(&e),
        "costs are not part of the comparison"
    );
}

#[test]
fn malformed_lines_say_what_is_wrong() {
    assert_eq!(Record::parse("calibration: 5"), Err(ParseError::NotARecord));
    assert_eq!(
        Record::parse(&LINE.replace("tick 103", "tick x")),
        Err(ParseError::BadValue("tick"))
    );
    assert_eq!(
        Record::parse(&LINE.replace("Transmit", "Maybe")),
        Err(ParseError::BadVerdict)
    );
    assert_eq!(
        Record::parse(&LINE.replace(" psi 2 ", " load 2 ")),
        Err(ParseError::ExpectedKeyword("psi"))
    );
    assert_eq!(
        Record::parse(&format!("{LINE} extra")),
        Err(ParseError::TrailingWords)
    );
    assert_eq!(
        Record::parse(LINE.trim_end_matches(" forward_f32 0")),
        Err(ParseError::ExpectedKeyword("forward_f32"))
    );
}
