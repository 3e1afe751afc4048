//! Fault injection on the host → OBU path: `--faults loss=0.2,dup=0.05,reorder=0.05,corrupt=0.01`.
//!
//! Each datagram of a tick is, in this order and with one draw each from a seeded ChaCha8
//! stream: lost (probability `loss`); else corrupted (`corrupt`: one bit flipped, at a drawn
//! byte and bit); and then duplicated (`dup`: sent twice in a row). Afterwards each adjacent pair
//! of what is to be sent is swapped with probability `reorder` (a swapped pair is not swapped
//! again). The draws per datagram are fixed (three, then one per pair), so a run is a function
//! of its seed.

use std::fmt;

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Probabilities of each fault, per datagram (reorder: per adjacent pair).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FaultSpec {
    /// A datagram is not sent.
    pub loss: f64,
    /// A datagram is sent twice.
    pub dup: f64,
    /// Two adjacent datagrams swap places.
    pub reorder: f64,
    /// One bit of a datagram is flipped.
    pub corrupt: f64,
}

/// Why a `--faults` value was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FaultSpecError {
    /// An item is not `key=value`.
    #[error(
        "--faults: `{item}` is not key=value (e.g. loss=0.2,dup=0.05,reorder=0.05,corrupt=0.01)"
    )]
    NotKeyValue {
        /// The item.
        item: String,
    },
    /// An unknown key.
    #[error("--faults: unknown fault `{key}`; the faults are loss, dup, reorder, corrupt")]
    UnknownKey {
        /// The key.
        key: String,
    },
    /// A value that is not a probability.
    #[error("--faults: {key}={value} is not a probability between 0 and 1")]
    NotProbability {
        /// The key.
        key: String,
        /// The value as given.
        value: String,
    },
}

impl FaultSpec {
    /// Whether any fault can happen.
    pub fn any(&self) -> bool {
        self.loss > 0.0 || self.dup > 0.0 || self.reorder > 0.0 || self.corrupt > 0.0
    }

    /// Parse `loss=0.2,dup=0.05,…` (any subset, any order; empty means no faults).
    pub fn parse(text: &str) -> Result<FaultSpec, FaultSpecError> {
        let mut spec = FaultSpec::default();
        for item in text.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let Some((key, value)) = item.split_once('=') else {
                return Err(FaultSpecError::NotKeyValue { item: item.into() });
            };
            let (key, value) = (key.trim(), value.trim());
            let slot = match key {
                "loss" => &mut spec.loss,
                "dup" => &mut spec.dup,
                "reorder" => &mut spec.reorder,
                "corrupt" => &mut spec.corrupt,
                _ => return Err(FaultSpecError::UnknownKey { key: key.into() }),
            };
            *slot = value
                .parse::<f64>()
                .ok()
                .filter(|p| (0.0..=1.0).contains(p))
                .ok_or_else(|| FaultSpecError::NotProbability {
                    key: key.into(),
                    value: value.into(),
                })?;
        }
        Ok(spec)
    }
}

impl std::str::FromStr for FaultSpec {
    type Err = FaultSpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        FaultSpec::parse(s)
    }
}

impl fmt::Display for FaultSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "loss={},dup={},reorder={},corrupt={}",
            self.loss, self.dup, self.reorder, self.corrupt
        )
    }
}

/// How many datagrams each fault touched.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InjectedCounts {
    /// Datagrams handed in.
    pub offered: u64,
    /// Not sent.
    pub lost: u64,
    /// Sent twice.
    pub duplicated: u64,
    /// Pairs swapped.
    pub reordered: u64,
    /// One bit flipped.
    pub corrupted: u64,
}

impl std::ops::AddAssign for InjectedCounts {
    fn add_assign(&mut self, o: InjectedCounts) {
        self.offered += o.offered;
        self.lost += o.lost;
        self.duplicated += o.duplicated;
        self.reordered += o.reordered;
        self.corrupted += o.corrupted;
    }
}

/// A seeded fault injector for one link.
#[derive(Clone, Debug)]
pub struct FaultInjector {
    spec: FaultSpec,
    rng: ChaCha8Rng,
    counts: InjectedCounts,
}

impl FaultInjector {
    /// An injector with its own stream, a function of `seed` and `stream` (e.g. the OBU's index).
    pub fn new(spec: FaultSpec, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xFA17_0B5E_55ED_0000);
        rng.set_stream(stream);
        FaultInjector {
            spec,
            rng,
            counts: InjectedCounts::default(),
        }
    }

    /// What each fault has touched so far.
    pub fn counts(&self) -> InjectedCounts {
        self.counts
    }

    /// The datagrams as they go on the wire after the faults.
    pub fn apply(&mut self, datagrams: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        if !self.spec.any() {
            self.counts.offered += datagrams.len() as u64;
            return datagrams;
        }
        let mut out = Vec::with_capacity(datagrams.len() + 4);
        for mut d in datagrams {
            self.counts.offered += 1;
            let (lose, corrupt, dup) = (
                self.rng.gen::<f64>(),
                self.rng.gen::<f64>(),
                self.rng.gen::<f64>(),
            );
            if lose < self.spec.loss {
                self.counts.lost += 1;
                continue;
            }
            if corrupt < self.spec.corrupt && !d.is_empty() {
                let byte = self.rng.gen_range(0..d.len());
                let bit = self.rng.gen_range(0..8u8);
                if let Some(b) = d.get_mut(byte) {
                    *b ^= 1 << bit;
                }
                self.counts.corrupted += 1;
            }
            if dup < self.spec.dup {
                self.counts.duplicated += 1;
                out.push(d.clone());
            }
            out.push(d);
        }
        let mut i = 0;
        while i + 1 < out.len() {
            if self.rng.gen::<f64>() < self.spec.reorder {
                out.swap(i, i + 1);
                self.counts.reordered += 1;
                i += 2;
            } else {
                i += 1;
            }
        }
        out
    }
}
