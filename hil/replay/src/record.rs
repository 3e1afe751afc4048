//! The printed record of one decision, and its parser.
//!
//! One line per scripted state, the same on the image and on the host except for the costs:
//!
//! ```text
//! record state 3 tick 103 psi 2 decision Transmit objects 4 raw -1234 5678 q_i8 -0.0123 0.045 q_f32 -0.0121 0.0449 instr projection 1234 psi 56 forward_i8 123456 forward_f32 234567
//! ```
//!
//! `q_f32` is `none none` when the blob has no f32 section. Floats are printed with `Display`,
//! which writes the shortest decimal that parses back to the same bits, so a parsed record
//! compares bit for bit. Instruction counts are executed instructions on the emulated core
//! (0 on the host).

use core::fmt;

/// Transmit or Discard, as printed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// The CPM is broadcast.
    Transmit,
    /// The CPM is dropped.
    Discard,
}

/// Instructions executed per stage of one decision.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Cost {
    /// Circular projection.
    pub projection: u64,
    /// Network load ψ.
    pub psi: u64,
    /// int8 forward pass.
    pub forward_i8: u64,
    /// f32 forward pass (0 when the blob has no f32 section).
    pub forward_f32: u64,
}

/// What one decision printed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Record {
    /// Index of the state in the script, from 0.
    pub state: u32,
    /// The tick number handed to the firmware.
    pub tick: u32,
    /// ψ level 1..=5 of this tick.
    pub psi: u8,
    /// The decision.
    pub verdict: Verdict,
    /// Objects in the CPM when transmitting, else 0.
    pub objects: u16,
    /// int8 path: `[Q(Transmit), Q(Discard)]` int32 accumulators.
    pub raw: [i32; 2],
    /// int8 path, dequantised.
    pub q_i8: [f32; 2],
    /// f32 path, when the blob has its f32 section.
    pub q_f32: Option<[f32; 2]>,
    /// Instructions per stage.
    pub cost: Cost,
}

impl Record {
    /// Whether everything but the costs and the f32 path is bit-identical: the state, tick, ψ,
    /// decision, CPM size, int8 accumulators and their dequantised values.
    pub fn same_int8_decision(&self, other: &Record) -> bool {
        self.state == other.state
            && self.tick == other.tick
            && self.psi == other.psi
            && self.verdict == other.verdict
            && self.objects == other.objects
            && self.raw == other.raw
            && self.q_i8.map(f32::to_bits) == other.q_i8.map(f32::to_bits)
    }

    /// Whether the f32 Q-values are bit-identical too.
    pub fn same_f32(&self, other: &Record) -> bool {
        self.q_f32.map(|q| q.map(f32::to_bits)) == other.q_f32.map(|q| q.map(f32::to_bits))
    }
}

impl fmt::Display for Record {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = match self.verdict {
            Verdict::Transmit => "Transmit",
            Verdict::Discard => "Discard",
        };
        write!(
            f,
            "record state {} tick {} psi {} decision {verdict} objects {} raw {} {} q_i8 {} {}",
            self.state,
            self.tick,
            self.psi,
            self.objects,
            self.raw[0],
            self.raw[1],
            self.q_i8[0],
            self.q_i8[1]
        )?;
        match self.q_f32 {
            Some([t, d]) => write!(f, " q_f32 {t} {d}")?,
            None => write!(f, " q_f32 none none")?,
        }
        let c = &self.cost;
        write!(
            f,
            " instr projection {} psi {} forward_i8 {} forward_f32 {}",
            c.projection, c.psi, c.forward_i8, c.forward_f32
        )
    }
}

/// Why a line is not a [`Record`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ParseError {
    /// The line does not start with `record`.
    NotARecord,
    /// The keyword `expected` was missing or another word stood in its place.
    ExpectedKeyword(&'static str),
    /// The value after `field` is missing or not a number of its type.
    BadValue(&'static str),
    /// The decision is neither `Transmit` nor `Discard`.
    BadVerdict,
    /// Words follow the last field.
    TrailingWords,
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParseError::NotARecord => write!(f, "the line does not start with `record`"),
            ParseError::ExpectedKeyword(k) => write!(f, "expected the keyword `{k}`"),
            ParseError::BadValue(k) => write!(f, "missing or malformed value for `{k}`"),
            ParseError::BadVerdict => write!(f, "the decision is neither Transmit nor Discard"),
            ParseError::TrailingWords => write!(f, "words after the last field"),
        }
    }
}

impl core::error::Error for ParseError {}

struct Words<'a>(core::str::SplitWhitespace<'a>);

impl<'a> Words<'a> {
    fn keyword(&mut self, k: &'static str) -> Result<(), ParseError> {
        match self.0.next() {
            Some(w) if w == k => Ok(()),
            _ => Err(ParseError::ExpectedKeyword(k)),
        }
    }

    fn value<T: core::str::FromStr>(&mut self, field: &'static str) -> Result<T, ParseError> {
        self.0
            .next()
            .and_then(|w| w.parse().ok())
            .ok_or(ParseError::BadValue(field))
    }

    fn field<T: core::str::FromStr>(&mut self, k: &'static str) -> Result<T, ParseError> {
        self.keyword(k)?;
        self.value(k)
    }

    fn pair<T: core::str::FromStr>(&mut self, k: &'static str) -> Result<[T; 2], ParseError> {
        self.keyword(k)?;
        Ok([self.value(k)?, self.value(k)?])
    }
}

impl Record {
    /// Parse a line written by [`Record`]'s `Display`.
    pub fn parse(line: &str) -> Result<Record, ParseError> {
        let mut w = Words(line.split_whitespace());
        w.keyword("record").map_err(|_| ParseError::NotARecord)?;
        let state = w.field("state")?;
        let tick = w.field("tick")?;
        let psi = w.field("psi")?;
        w.keyword("decision")?;
        let verdict = match w.0.next() {
            Some("Transmit") => Verdict::Transmit,
            Some("Discard") => Verdict::Discard,
            _ => return Err(ParseError::BadVerdict),
        };
        let objects = w.field("objects")?;
        let raw = w.pair("raw")?;
        let q_i8 = w.pair("q_i8")?;
        w.keyword("q_f32")?;
        let q_f32 = match (w.0.next(), w.0.next()) {
            (Some("none"), Some("none")) => None,
            (Some(t), Some(d)) => match (t.parse(), d.parse()) {
                (Ok(t), Ok(d)) => Some([t, d]),
                _ => return Err(ParseError::BadValue("q_f32")),
            },
            _ => return Err(ParseError::BadValue("q_f32")),
        };
        w.keyword("instr")?;
        let cost = Cost {
            projection: w.field("projection")?,
            psi: w.field("psi")?,
            forward_i8: w.field("forward_i8")?,
            forward_f32: w.field("forward_f32")?,
        };
        if w.0.next().is_some() {
            return Err(ParseError::TrailingWords);
        }
        Ok(Record {
            state,
            tick,
            psi,
            verdict,
            objects,
            raw,
            q_i8,
            q_f32,
            cost,
        })
    }
}
