//! The paper's V2X channel (`DESIGN.md` §1): BSMs and CPMs at 10 Hz, received by the connected
//! vehicles within the communication range, each reception an independent Bernoulli draw with
//!
//! `p = exp(−λ·s / (γ·τ))`                                                    (paper, Eq. 1)
//!
//! * `λ` — the number of distinct stations transmitting this tick within the interference distance
//!   of the receiver (the receiver itself not counted: it does not interfere with itself): those
//!   sending a CPM, or those sending anything, as [`ChannelConfig::lambda`] says;
//! * `s` — the mean CPM size over all CPMs sent this tick, bits; in a tick without any CPM, the
//!   mean size of all messages sent (the BSMs), which matters only with `lambda = "all-senders"`
//!   (with the default `"cpm-senders"`, a tick without CPMs has λ = 0 and delivers every BSM
//!   in range); 0 in a silent tick;
//!
//! The default counts CPM senders: `λ·s` is then the CPM bits on air around the receiver, the
//! reading under which sending fewer CPMs can raise the packet reception ratio, as the paper
//! reports for its DQN. `"all-senders"` (every station, BSM-only ones included) is kept for
//! comparison: under it λ is the same for every protocol and only `s` differs.
//! * `γ` — channel capacity, bits/s; `τ` — the tick, s.
//!
//! The term `λ·s/(γ·τ)` is the receiver's *channel load*; a BSM and a CPM arriving at the same
//! receiver in the same tick see the same `p` but are drawn independently. Draws are counter-based
//! ([`draw::reception_uniform`]): a hash of (run seed, tick, sender, receiver, message kind), so
//! outcomes do not depend on the order of transmissions or receivers, nor on threads. Range queries
//! use a uniform grid (or a scan when the range covers the whole map); neighbourhoods are found in
//! parallel, and deliveries returned in a fixed order.

pub mod draw;
mod neighbours;

use std::hint::select_unpredictable;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ids::{IdMap, IdSet};
use crate::world::Point;
use neighbours::Neighbourhood;

/// Parameters of the channel, with the paper's values as defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChannelConfig {
    /// Communication range: receivers within this distance of the sender (inclusive), metres.
    pub range_m: f64,
    /// Interference distance: transmitters within this distance of a receiver count in λ, metres.
    pub interference_m: f64,
    /// Channel capacity γ, bits per second (paper: 6 Mbit/s).
    pub gamma_bps: f64,
    /// Tick τ, seconds (paper: 100 ms).
    pub tau_s: f64,
    /// Who counts in λ: `"cpm-senders"` (the stations sending a CPM this tick: `λ·s` is then the
    /// CPM bits on air around the receiver) or `"all-senders"` (every station sending anything,
    /// BSM-only ones included).
    pub lambda: LambdaCount,
}

/// Which transmitters Eq. 1's λ counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LambdaCount {
    /// Stations that send a CPM this tick.
    CpmSenders,
    /// Stations that send any message this tick.
    AllSenders,
}

impl Default for ChannelConfig {
    fn default() -> Self {
        ChannelConfig {
            range_m: 300.0,
            interference_m: 500.0,
            gamma_bps: 6.0e6,
            tau_s: crate::TICK_S,
            lambda: LambdaCount::CpmSenders,
        }
    }
}

/// Why a [`ChannelConfig`] cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChannelConfigError {
    /// A parameter is outside its allowed range.
    #[error("channel.{key} = {value} is invalid: allowed {allowed}")]
    InvalidParameter {
        /// The key (`range_m`, `interference_m`, `gamma_bps`, `tau_s`).
        key: &'static str,
        /// The value given.
        value: f64,
        /// The allowed values.
        allowed: &'static str,
    },
}

impl ChannelConfig {
    /// Checks every parameter; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ChannelConfigError> {
        let fields = [
            ("range_m", self.range_m),
            ("interference_m", self.interference_m),
            ("gamma_bps", self.gamma_bps),
            ("tau_s", self.tau_s),
        ];
        for (key, value) in fields {
            if !(value.is_finite() && value > 0.0) {
                return Err(ChannelConfigError::InvalidParameter {
                    key,
                    value,
                    allowed: "finite and > 0",
                });
            }
        }
        Ok(())
    }
}

/// The two message types on the channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum MessageKind {
    /// Basic Safety Message.
    Bsm,
    /// Cooperative Perception Message.
    Cpm,
}

/// One message broadcast in the current tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transmission {
    /// Sender's station id. All transmissions of one sender in a tick should share one position;
    /// for λ the sender counts once, at the position of its first transmission in the slice.
    pub sender: u32,
    /// Sender's position, world frame, metres.
    pub position: Point,
    /// What it is.
    pub kind: MessageKind,
    /// Size on air, bits.
    pub bits: u32,
}

/// A potential receiver: a connected vehicle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Station {
    /// Station id.
    pub id: u32,
    /// Position, world frame, metres.
    pub position: Point,
}

/// A station's index in the stations slice given to [`Channel::tick`]: the receiver a
/// [`Delivery`] names, and the index of the tick's per-station values ([`crate::tick`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct StationIndex(u32);

impl StationIndex {
    /// The station at position `i` of the tick's stations.
    #[inline]
    pub const fn new(i: u32) -> Self {
        StationIndex(i)
    }

    /// The position, for indexing a slice in station order.
    #[inline]
    pub const fn get(self) -> usize {
        self.0 as usize
    }
}

impl std::fmt::Display for StationIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "station #{}", self.0)
    }
}

/// One (transmission, receiver in range) pair and its outcome, in 8 bytes: the transmission is
/// the group the record sits in ([`TickOutcome::starts`]), the receiver its index in the stations
/// slice given to [`Channel::tick`] (its id is that station's [`Station::id`]).
#[derive(Clone, Copy, PartialEq)]
pub struct Delivery {
    /// The receiver's index in the stations slice, times 2, plus 1 if received.
    packed: u32,
    /// Sender–receiver distance, metres.
    pub distance_m: f32,
}

const _: () = assert!(std::mem::size_of::<Delivery>() == 8);

impl Delivery {
    /// An attempt at `station` (an index below 2³¹), `distance_m` from the sender.
    ///
    /// # Panics
    ///
    /// If the station's index is 2³¹ or more.
    #[inline]
    pub fn new(station: StationIndex, distance_m: f32, delivered: bool) -> Self {
        let StationIndex(station) = station;
        assert!(station < 1 << 31, "station index {station} out of range");
        Delivery {
            packed: (station << 1) | u32::from(delivered),
            distance_m,
        }
    }

    /// This attempt (undrawn) with its outcome.
    #[inline]
    fn drawn(self, delivered: bool) -> Self {
        Delivery {
            packed: self.packed | u32::from(delivered),
            ..self
        }
    }

    /// The receiver: its index in the stations slice given to [`Channel::tick`].
    #[inline]
    pub fn station(self) -> StationIndex {
        StationIndex(self.packed >> 1)
    }

    /// Whether it was received.
    #[inline]
    pub fn delivered(self) -> bool {
        self.packed & 1 != 0
    }
}

impl std::fmt::Debug for Delivery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Delivery")
            .field("station", &self.station())
            .field("distance_m", &self.distance_m)
            .field("delivered", &self.delivered())
            .finish()
    }
}

/// The channel as one receiver sees it in this tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReceiverLoad {
    /// Station id.
    pub receiver: u32,
    /// λ: distinct transmitters within the interference distance, the receiver excluded.
    pub transmitters: u32,
    /// The channel load `λ·s/(γ·τ)`.
    pub load: f64,
    /// `p = exp(−load)`, the reception probability of any message at this receiver this tick.
    pub reception_probability: f64,
}

/// Everything the channel did in one tick.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TickOutcome {
    /// Every (transmission, receiver within range) pair, ordered by transmission index, then by
    /// the receiver's position in the stations slice; grouped by transmission (`starts`).
    pub deliveries: Vec<Delivery>,
    /// Per transmission, where its deliveries start in `deliveries`, and finally their total:
    /// transmission `k`'s are `deliveries[starts[k]..starts[k + 1]]`.
    pub starts: Vec<usize>,
    /// Per station, in the order of the stations slice.
    pub loads: Vec<ReceiverLoad>,
    /// Per station, in the order of the stations slice: the bits of the messages delivered to it
    /// (never its own: a sender is not among its receivers).
    pub received_bits: Vec<u64>,
    /// `s`, bits: the mean CPM size this tick (or the mean message size without CPMs; 0 if silent).
    pub mean_message_bits: f64,
    /// Mean of [`ReceiverLoad::load`] over the stations (0 without stations).
    pub mean_load: f64,
}

impl TickOutcome {
    /// Transmission `k`'s deliveries, `deliveries[starts[k]..starts[k + 1]]` (empty for a `k`
    /// beyond the transmissions).
    pub fn of(&self, k: usize) -> &[Delivery] {
        match (self.starts.get(k), self.starts.get(k + 1)) {
            (Some(&start), Some(&end)) => self.deliveries.get(start..end).unwrap_or(&[]),
            _ => &[],
        }
    }

    /// Every delivery with the index of its transmission, in the order of `deliveries`.
    pub fn with_tx_index(&self) -> impl Iterator<Item = (usize, Delivery)> + '_ {
        (0..self.starts.len().saturating_sub(1))
            .flat_map(move |k| self.of(k).iter().map(move |&d| (k, d)))
    }
}

/// Eq. 1: the reception probability with `transmitters` (λ) within the interference distance and a
/// mean message size of `mean_bits` (s).
pub fn reception_probability(transmitters: u32, mean_bits: f64, cfg: &ChannelConfig) -> f64 {
    (-load_term(transmitters, mean_bits, cfg)).exp()
}

/// The channel load `λ·s/(γ·τ)`.
pub fn load_term(transmitters: u32, mean_bits: f64, cfg: &ChannelConfig) -> f64 {
    transmitters as f64 * mean_bits / (cfg.gamma_bps * cfg.tau_s)
}

/// `s` of Eq. 1 for this tick's transmissions, bits.
pub fn mean_message_bits(transmissions: &[Transmission]) -> f64 {
    let mean = |kind: Option<MessageKind>| {
        let (n, sum) = transmissions
            .iter()
            .filter(|t| kind.is_none_or(|k| t.kind == k))
            .fold((0u64, 0u64), |(n, s), t| (n + 1, s + t.bits as u64));
        (n > 0).then(|| sum as f64 / n as f64)
    };
    mean(Some(MessageKind::Cpm))
        .or_else(|| mean(None))
        .unwrap_or(0.0)
}

/// The channel of one run: its parameters and seed.
#[derive(Clone, Debug)]
pub struct Channel {
    cfg: ChannelConfig,
    seed: u64,
}

impl Channel {
    /// A channel with validated parameters, drawing from the run's `seed`.
    pub fn new(cfg: ChannelConfig, seed: u64) -> Result<Self, ChannelConfigError> {
        cfg.validate()?;
        Ok(Channel { cfg, seed })
    }

    /// The parameters.
    pub fn config(&self) -> &ChannelConfig {
        &self.cfg
    }

    /// Delivers the transmissions of tick `tick` to the `stations` (all connected vehicles; a
    /// sender never receives its own message).
    pub fn tick(
        &self,
        tick: u32,
        transmissions: &[Transmission],
        stations: &[Station],
    ) -> TickOutcome {
        let mut out = TickOutcome::default();
        self.tick_into(tick, transmissions, stations, &mut out);
        out
    }

    /// [`tick`](Self::tick) into a reused outcome (its buffers keep their capacity, so a run
    /// does not allocate per tick).
    pub fn tick_into(
        &self,
        tick: u32,
        transmissions: &[Transmission],
        stations: &[Station],
        out: &mut TickOutcome,
    ) {
        let cfg = &self.cfg;
        let s = mean_message_bits(transmissions);

        // Distinct senders, in order of first transmission, and each transmission's sender slot.
        let mut slot_of: IdMap<u32, u32> = IdMap::default();
        slot_of.reserve(transmissions.len());
        let mut sender_points: Vec<Point> = Vec::with_capacity(transmissions.len());
        let mut sender_ids: Vec<u32> = Vec::with_capacity(transmissions.len());
        let tx_slot: Vec<u32> = transmissions
            .iter()
            .map(|t| {
                *slot_of.entry(t.sender).or_insert_with(|| {
                    sender_points.push(t.position);
                    sender_ids.push(t.sender);
                    sender_ids.len() as u32 - 1
                })
            })
            .collect();

        // λ per station: distinct senders (of a CPM, or of anything: `cfg.lambda`) within the
        // interference distance, itself excluded.
        let (mut cpm_points, mut cpm_ids) = (Vec::new(), Vec::new());
        let (lambda_points, lambda_ids): (&[Point], &[u32]) = match cfg.lambda {
            LambdaCount::AllSenders => (&sender_points, &sender_ids),
            LambdaCount::CpmSenders => {
                let mut seen = vec![false; sender_ids.len()];
                for (t, &slot) in transmissions.iter().zip(&tx_slot) {
                    if t.kind == MessageKind::Cpm && !seen[slot as usize] {
                        seen[slot as usize] = true;
                        cpm_points.push(sender_points[slot as usize]);
                        cpm_ids.push(sender_ids[slot as usize]);
                    }
                }
                (&cpm_points, &cpm_ids)
            }
        };
        let senders = Neighbourhood::new(lambda_points);
        let counted: IdSet<u32> = lambda_ids.iter().copied().collect();
        out.loads.clear();
        out.loads
            .par_extend(stations.par_iter().map_init(Vec::new, |scratch, st| {
                let transmitters = if senders.all_within(st.position, cfg.interference_m) {
                    // Every one of them (distinct ids) is within reach: no distances needed.
                    lambda_ids.len() as u32 - u32::from(counted.contains(&st.id))
                } else {
                    let mut n = 0u32;
                    senders.for_each_within(st.position, cfg.interference_m, scratch, |i, _| {
                        n += u32::from(lambda_ids[i as usize] != st.id);
                    });
                    n
                };
                let load = load_term(transmitters, s, cfg);
                ReceiverLoad {
                    receiver: st.id,
                    transmitters,
                    load,
                    reception_probability: (-load).exp(),
                }
            }));

        // Receivers per sender (shared by its BSM and CPM), in stations-slice order, the sender
        // itself left out: each an undrawn record (its station index and distance).
        assert!(stations.len() <= 1 << 31, "too many stations");
        let station_points: Vec<Point> = stations.iter().map(|s| s.position).collect();
        let receivers = Neighbourhood::new(&station_points);
        let in_range: Vec<Vec<Delivery>> = sender_points
            .par_iter()
            .zip(sender_ids.par_iter())
            .map_init(
                || (Vec::new(), Vec::new()),
                |(scratch, distances), (&p, &id)| {
                    let mut near = Vec::with_capacity(stations.len());
                    if receivers.all_within(p, cfg.range_m) {
                        // Every station in range (a small town): no test, and the distances in
                        // one straight loop (vector instructions), computed as
                        // `for_each_within` computes them.
                        let (cx, cy) = (f64::from(p.0), f64::from(p.1));
                        distances.clear();
                        distances.extend(station_points.iter().map(|q| {
                            let (dx, dy) = (f64::from(q.0) - cx, f64::from(q.1) - cy);
                            (dx * dx + dy * dy).sqrt() as f32
                        }));
                        for (i, (st, &distance_m)) in stations.iter().zip(&*distances).enumerate() {
                            if st.id != id {
                                near.push(Delivery::new(StationIndex(i as u32), distance_m, false));
                            }
                        }
                    } else {
                        receivers.for_each_within(p, cfg.range_m, scratch, |i, d2| {
                            if stations[i as usize].id != id {
                                near.push(Delivery::new(StationIndex(i), d2.sqrt() as f32, false));
                            }
                        });
                    }
                    near
                },
            )
            .collect();

        // One Bernoulli draw per (transmission, receiver in range), counter-based; each
        // transmission fills its own slice of the output, in parallel.
        out.starts.clear();
        out.starts.reserve(transmissions.len() + 1);
        let mut total = 0;
        for &k in &tx_slot {
            out.starts.push(total);
            total += in_range[k as usize].len();
        }
        out.starts.push(total);
        // Every element is overwritten below: last tick's stay in place of a fresh fill.
        let blank = Delivery::new(StationIndex(0), 0.0, false);
        out.deliveries.truncate(total);
        out.deliveries.resize(total, blank);
        let mut slices: Vec<&mut [Delivery]> = Vec::with_capacity(transmissions.len());
        let mut rest = out.deliveries.as_mut_slice();
        for &k in &tx_slot {
            let (head, tail) = rest.split_at_mut(in_range[k as usize].len());
            slices.push(head);
            rest = tail;
        }
        // Per station: its id (for the draws) and its reception probability as a threshold on
        // the draws' integers (the same outcomes as comparing the uniforms with it).
        let receiving: Vec<(u32, u64)> = stations
            .iter()
            .zip(&out.loads)
            .map(|(st, l)| (st.id, draw::threshold(l.reception_probability)))
            .collect();
        let streams = [
            draw::TickDraws::new(self.seed, tick, MessageKind::Bsm),
            draw::TickDraws::new(self.seed, tick, MessageKind::Cpm),
        ];
        // Each split also sums the bits it delivered per station; merged by integer addition,
        // so the result does not depend on the split.
        let n = stations.len();
        out.received_bits = slices
            .into_par_iter()
            .enumerate()
            .with_min_len(8)
            .fold(
                || vec![0u64; n],
                |mut bits, (tx_index, slice)| {
                    let t = &transmissions[tx_index];
                    let stream = streams[usize::from(t.kind == MessageKind::Cpm)];
                    let near = &in_range[tx_slot[tx_index] as usize];
                    let size = u64::from(t.bits);
                    for (d, &undrawn) in slice.iter_mut().zip(near) {
                        let i = undrawn.station().get();
                        let (receiver, threshold) = receiving[i];
                        let delivered = stream.bits(t.sender, receiver) < threshold;
                        *d = undrawn.drawn(delivered);
                        // No branch on the (coin-flip) outcome: a mispredicted branch per
                        // delivery would cost more than the rest of the loop.
                        bits[i] += select_unpredictable(delivered, size, 0);
                    }
                    bits
                },
            )
            .reduce(
                || vec![0u64; n],
                |mut a, b| {
                    for (x, y) in a.iter_mut().zip(&b) {
                        *x += y;
                    }
                    a
                },
            );
        let loads = &out.loads;
        out.mean_message_bits = s;
        out.mean_load = if loads.is_empty() {
            0.0
        } else {
            loads.iter().map(|l| l.load).sum::<f64>() / loads.len() as f64
        };
    }
}
