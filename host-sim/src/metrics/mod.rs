//! The run's metrics, with their definitions.
//!
//! Every definition counts over *connected vehicle × tick* pairs (micro-averaged: a ratio is the
//! sum of its numerators over the sum of its denominators, so busy ticks weigh more):
//!
//! - **Detection ratio** (the paper's Fig. 8, `DESIGN.md` §1: per tick, no memory): the share of
//!   ground-truth road users — agents of any kind other than the ego, never buildings or street
//!   furniture — whose centre lies within `eval_radius_m` (75 m) of the ego's centre, that the
//!   ego *knows of* at tick t: its own cameras detect the agent at t, or a CPM delivered to it at
//!   t reports an object that *matches* the agent. Matching: a CPM object matches the agent the
//!   sender's camera detection behind that object belongs to (the simulator maps the sender's
//!   track id back to its ground truth when the CPM is generated).
//!   `detection_ratio_tracked` is the same with 1 s of memory: a CPM received within the last
//!   `window_ticks` (W = 10, ticks t − W + 1 … t) counts (what a receiver keeping tracks for W
//!   knows; the fair reading for ETSI's rules, which resend an unchanged object once a second).
//!   `detection_ratio_local` is the same with the ego's own cameras only.
//! - **Environmental Awareness Ratio** (Günther, Riebl, Wolf, Fernandes, "Collective perception
//!   and decentralized congestion control in vehicular ad-hoc networks", IEEE VNC 2016: the share
//!   of vehicles within a radius known through V2X): the share of road users within 75 m that the
//!   ego knows of *through V2X* within the window — a BSM or CPM received from it, or a matching
//!   object in a received CPM. Its own cameras do not count.
//! - **Packet reception ratio** (Fig. 9): over every CPM sent and every connected receiver whose
//!   distance to the sender is at most `prr_range_m` (300 m), delivered / attempted; the same in
//!   bins of `prr_bin_m` (50 m): `[0, 50)`, `[50, 100)`, …, the last bin closed at 300 m.
//! - **Objects / CPMs per vehicle per second** (Fig. 7): object records (CPMs) sent, over the
//!   connected vehicle-seconds simulated (Σ over ticks of connected vehicles × 0.1 s).
//! - **Mean CPM size**: bytes on air per CPM (`Cpm::size_bytes`), over all CPMs sent.
//! - **Channel load**: the channel model's λ·s/(γ·τ) of the tick (as the channel reports it),
//!   averaged over ticks with at least one connected vehicle.
//! - **ψ distribution**: the share of vehicle-ticks at each network-load level 1–5, ψ computed by
//!   the firmware's congestion function from the bits each vehicle received in the previous tick
//!   (what its OBU sees when it decides).
//! - **Age of information** of objects known from CPMs: for every road user within 75 m that the
//!   ego knows from a CPM received within the window, the age (t − generation tick of the newest
//!   CPM reporting it) × 100 ms; mean, median and 95th percentile over all such samples.
//!
//! Timing: a message sent in tick t is delivered within that 100 ms tick, so it counts for the
//! receiver's knowledge from tick t on (age 0); the protocols see it when they decide in t + 1.

mod history;
mod summary;

use std::collections::VecDeque;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use summary::{AgeOfInformation, DistanceBin, MetricsSummary};

use crate::ids::IdIndex;
use history::{or_into, set_bit, Slots, TickHistory};

use crate::channel::{Delivery, MessageKind};
use crate::tick::{Aired, Message, PerStation};
use crate::world::{Agent, AgentKind};

/// Network-load levels ψ (`DESIGN.md` §1: 1 = no neighbours … 5 = congested).
pub const PSI_LEVELS: usize = 5;

/// Parameters of the metric definitions (`[metrics]` in the run configuration).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MetricsConfig {
    /// Radius around the ego within which road users count, metres (paper: 75).
    pub eval_radius_m: f32,
    /// How long a received CPM (or BSM) keeps an object known, ticks (W = 10, 1 s).
    pub window_ticks: u32,
    /// Sender–receiver distance up to which CPM receptions count for the PRR, metres (300).
    pub prr_range_m: f32,
    /// Width of the PRR distance bins, metres (50).
    pub prr_bin_m: f32,
}

impl Default for MetricsConfig {
    fn default() -> Self {
        MetricsConfig {
            eval_radius_m: 75.0,
            window_ticks: 10,
            prr_range_m: 300.0,
            prr_bin_m: 50.0,
        }
    }
}

/// Everything the metrics need from one tick.
#[derive(Clone, Copy, Debug)]
pub struct TickInput<'a> {
    /// Every road user's ground truth at this tick.
    pub agents: &'a [Agent],
    /// The tick's stations (the connected vehicles present) and messages, with the channel's
    /// outcome: its deliveries and the tick's channel load λ·s/(γ·τ). A station that is no agent
    /// of the tick counts for the PRR only.
    pub aired: Aired<'a>,
}

/// One row of `ticks.csv`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TickRow {
    /// Tick number.
    pub tick: u32,
    /// Simulated time at the end of the tick, seconds.
    pub time_s: f64,
    /// Road users present.
    pub agents: usize,
    /// Connected vehicles present.
    pub connected: usize,
    /// CPMs sent.
    pub cpms: usize,
    /// Object records sent.
    pub objects: u64,
    /// CPM bytes sent.
    pub cpm_bytes: u64,
    /// CPM receptions attempted within the PRR range.
    pub cpm_receptions: u64,
    /// Of those, delivered.
    pub cpm_delivered: u64,
    /// Channel load of the tick.
    pub channel_load: f64,
    /// Detection ratio of this tick alone, the paper's reading (empty when no road user was
    /// within range).
    pub detection_ratio: Option<f64>,
    /// EAR of this tick alone.
    pub ear: Option<f64>,
    /// Mean ψ over connected vehicles.
    pub mean_psi: Option<f64>,
}

/// One road user's counts at one tick, summed over the egos within the radius of it.
#[derive(Clone, Debug, Default)]
struct PairCounts {
    truth: u64,
    known: u64,
    known_now: u64,
    known_local: u64,
    ear_known: u64,
    /// Samples per age in ticks (0 … W − 1).
    aoi: Vec<u64>,
}

/// The accumulator: fed tick by tick, summarised at the end.
#[derive(Clone, Debug)]
pub struct Metrics {
    config: MetricsConfig,
    /// The receptions of the last `window_ticks` ticks, oldest first.
    history: VecDeque<TickHistory>,
    /// The agents' bit columns in `history`.
    slots: Slots,
    ticks: u64,
    ticks_with_vehicles: u64,
    vehicle_ticks: u64,
    truth: u64,
    known: u64,
    known_now: u64,
    known_local: u64,
    ear_known: u64,
    cpms: u64,
    objects: u64,
    cpm_bytes: u64,
    bins_attempted: Vec<u64>,
    bins_delivered: Vec<u64>,
    bsm_attempted: u64,
    bsm_delivered: u64,
    channel_load_sum: f64,
    channel_load_max: f64,
    psi: [u64; PSI_LEVELS],
    /// Per ψ level: vehicle-ticks that sent a CPM.
    psi_sent: [u64; PSI_LEVELS],
    aoi: Vec<u64>,
}

impl Metrics {
    /// An empty accumulator.
    pub fn new(config: MetricsConfig) -> Self {
        let bins = (config.prr_range_m / config.prr_bin_m).ceil().max(1.0) as usize;
        let window = config.window_ticks.max(1) as usize;
        Metrics {
            config,
            history: VecDeque::new(),
            slots: Slots::default(),
            ticks: 0,
            ticks_with_vehicles: 0,
            vehicle_ticks: 0,
            truth: 0,
            known: 0,
            known_now: 0,
            known_local: 0,
            ear_known: 0,
            cpms: 0,
            objects: 0,
            cpm_bytes: 0,
            bins_attempted: vec![0; bins],
            bins_delivered: vec![0; bins],
            bsm_attempted: 0,
            bsm_delivered: 0,
            channel_load_sum: 0.0,
            channel_load_max: 0.0,
            psi: [0; PSI_LEVELS],
            psi_sent: [0; PSI_LEVELS],
            aoi: vec![0; window],
        }
    }

    /// The definitions' parameters.
    pub fn config(&self) -> &MetricsConfig {
        &self.config
    }

    /// Account one tick: first this tick's deliveries update what each receiver knows, then every
    /// connected vehicle is evaluated against the ground truth.
    pub fn record_tick(&mut self, input: &TickInput<'_>) -> TickRow {
        let (record, outcome) = (input.aired.record, input.aired.outcome);
        let t = record.tick();
        let channel_load = outcome.mean_load;
        let cpms = record.cpms().count();
        // Knowledge older than the window goes; a vehicle that left the traffic is simply no
        // longer evaluated.
        let w = self.config.window_ticks;
        while self
            .history
            .front()
            .is_some_and(|h| t.saturating_sub(h.tick) >= w)
        {
            self.history.pop_front();
        }
        let ids: Vec<u32> = input.agents.iter().map(|a| a.id).collect();
        let agent_slots = self.slots.update(t, &ids, w);
        let slot_by_id = IdIndex::from_pairs(ids.iter().copied().zip(agent_slots.iter().copied()));
        let (history, tally) = self.deliveries(input, &slot_by_id);
        self.history.push_back(history);

        let counts = self.evaluate(input, &agent_slots, &slot_by_id);
        let mut row = TickRow {
            tick: t,
            time_s: summary::round6(f64::from(t + 1) * crate::TICK_S),
            agents: input.agents.len(),
            connected: record.stations().len(),
            cpms,
            objects: 0,
            cpm_bytes: 0,
            cpm_receptions: tally.bins.iter().map(|b| b.0).sum(),
            cpm_delivered: tally.bins.iter().map(|b| b.1).sum(),
            channel_load: summary::round6(channel_load),
            detection_ratio: None,
            ear: None,
            mean_psi: None,
        };
        for (_, cpm) in record.cpms() {
            row.objects += u64::from(cpm.objects);
            row.cpm_bytes += u64::from(cpm.bytes);
        }
        for (i, &(attempted, delivered)) in tally.bins.iter().enumerate() {
            self.bins_attempted[i] += attempted;
            self.bins_delivered[i] += delivered;
        }
        self.bsm_attempted += tally.bsm_attempted;
        self.bsm_delivered += tally.bsm_delivered;
        let (mut truth, mut known_now, mut ear_known) = (0, 0, 0);
        for c in &counts {
            truth += c.truth;
            known_now += c.known_now;
            self.known += c.known;
            ear_known += c.ear_known;
            self.known_local += c.known_local;
            for (total, add) in self.aoi.iter_mut().zip(&c.aoi) {
                *total += add;
            }
        }
        self.truth += truth;
        self.known_now += known_now;
        self.ear_known += ear_known;
        let mut psi_sum = 0u64;
        for v in record.stations() {
            let level = usize::from(v.psi.clamp(1, PSI_LEVELS as u8)) - 1;
            self.psi[level] += 1;
            self.psi_sent[level] += u64::from(v.cpm.is_some());
            psi_sum += u64::from(v.psi);
        }
        self.ticks += 1;
        self.vehicle_ticks += record.stations().len() as u64;
        if !record.stations().is_empty() {
            self.ticks_with_vehicles += 1;
            self.channel_load_sum += channel_load;
            self.channel_load_max = self.channel_load_max.max(channel_load);
            row.mean_psi = Some(summary::round6(
                psi_sum as f64 / record.stations().len() as f64,
            ));
        }
        self.cpms += cpms as u64;
        self.objects += row.objects;
        self.cpm_bytes += row.cpm_bytes;
        row.detection_ratio = ratio(known_now, truth).map(summary::round6);
        row.ear = ratio(ear_known, truth).map(summary::round6);
        row
    }

    /// The PRR bin of a distance, `None` beyond the PRR range; `last` is the last bin's index
    /// (`bins_attempted.len() - 1`).
    #[inline]
    fn bin(&self, distance_m: f32, last: usize) -> Option<usize> {
        if !(0.0..=self.config.prr_range_m).contains(&distance_m) {
            return None;
        }
        // Through u32, whose saturating conversion is cheaper than usize's: the same bin (there
        // are far fewer than 2³² bins).
        Some(((distance_m / self.config.prr_bin_m) as u32 as usize).min(last))
    }

    /// This tick's deliveries: who learnt of what (the tick's [`TickHistory`]) and the PRR
    /// tallies. Receptions at receivers that are not connected vehicles of the tick count for the
    /// PRR only; knowledge is kept for connected vehicles that are agents of the tick, about
    /// agents of the tick (CPM objects that are none are ignored), heard from senders that are
    /// connected vehicles and agents of the tick.
    fn deliveries(&self, input: &TickInput<'_>, slot_by_id: &IdIndex) -> (TickHistory, Tally) {
        let record = input.aired.record;
        let mut history = TickHistory::new(record.tick(), self.slots.len());
        let words = history.words();
        // The stations' slots (`NONE`, a slot past every row, for those whose knowledge is not
        // kept: no agent of the tick): one id lookup per station, not per reception.
        const NONE: u32 = u32::MAX;
        let station_slot: PerStation<u32> =
            (record.stations()).map(|v| slot_by_id.get(v.id).map_or(NONE, |s| s as u32));
        let messages: Vec<(&Message, &[Delivery])> = input.aired.messages().collect();
        // Per message, the receivers (as slots) it reached; in parallel over messages, each
        // filling its own row, the tallies summed (integers: the split does not matter). One
        // pass over each message's receptions.
        let bins = self.bins_attempted.len();
        let mut reached = vec![0u64; messages.len() * words];
        let tally = reached
            .par_chunks_mut(words)
            .zip(messages.par_iter())
            .fold(
                || Tally::new(bins),
                |mut tally, (row, &(m, receptions))| {
                    // No branch on the (coin-flip) outcome.
                    let mut reach = |d: &Delivery| {
                        let slot = station_slot.get(d.station()).copied();
                        let slot = slot.unwrap_or(NONE) as usize;
                        if let Some(word) = row.get_mut(slot / 64) {
                            *word |= u64::from(d.delivered()) << (slot % 64);
                        }
                    };
                    if m.kind == MessageKind::Cpm {
                        let last = tally.bins.len().saturating_sub(1);
                        for d in receptions {
                            reach(d);
                            if let Some(bin) = self.bin(d.distance_m, last) {
                                if let Some((attempted, delivered)) = tally.bins.get_mut(bin) {
                                    *attempted += 1;
                                    *delivered += u64::from(d.delivered());
                                }
                            }
                        }
                    } else {
                        let range = self.config.prr_range_m;
                        for d in receptions {
                            reach(d);
                            let within = d.distance_m <= range;
                            tally.bsm_attempted += u64::from(within);
                            tally.bsm_delivered += u64::from(within & d.delivered());
                        }
                    }
                    tally
                },
            )
            .reduce(|| Tally::new(bins), Tally::merge);
        for (&(m, _), receivers) in messages.iter().zip(reached.chunks_exact(words)) {
            if let Some(&sender) = station_slot.get(m.from).filter(|&&s| s != NONE) {
                history.add_heard(sender as usize, receivers);
            }
            if let Some(cpm) = record.cpm_of(m) {
                for &a in &cpm.agents {
                    if let Some(slot) = slot_by_id.get(a) {
                        history.add_known(slot, receivers);
                    }
                }
            }
        }
        (history, tally)
    }

    /// Every road user of the tick against the connected vehicles within the evaluation radius
    /// of it (the ego's own road user left out): counted per (ego, road user) pair, so the sums
    /// are those of the definitions. `agent_slots` are the agents' slots (input order),
    /// `slot_by_id` the same by id.
    fn evaluate(
        &self,
        input: &TickInput<'_>,
        agent_slots: &[u32],
        slot_by_id: &IdIndex,
    ) -> Vec<PairCounts> {
        let r2 = self.config.eval_radius_m * self.config.eval_radius_m;
        let record = input.aired.record;
        let t = record.tick();
        let window = self.aoi.len();
        let words = self.slots.len().div_ceil(64).max(1);
        // Newest first, with their age at this tick.
        let past: Vec<(usize, &TickHistory)> = self
            .history
            .iter()
            .rev()
            .map(|h| (t.saturating_sub(h.tick) as usize, h))
            .collect();
        // The egos: connected vehicles that are agents of the tick (others are not evaluated),
        // with their position and slot; and per agent slot, the egos whose own cameras detect
        // it this tick (ids that are no agent of the tick match none).
        let current = IdIndex::new(input.agents.iter().map(|a| a.id));
        let mut egos: Vec<(f32, f32, u32, usize)> = Vec::with_capacity(record.stations().len());
        let mut own = vec![0u64; self.slots.len() * words];
        for v in record.stations() {
            let (Some(i), Some(ego_slot)) = (current.get(v.id), slot_by_id.get(v.id)) else {
                continue;
            };
            let ego = &input.agents[i];
            egos.push((ego.pose.x, ego.pose.y, v.id, ego_slot));
            for &id in &v.detected {
                if let Some(slot) = slot_by_id.get(id) {
                    set_bit(own.get_mut(slot * words..).unwrap_or(&mut []), ego_slot);
                }
            }
        }
        input
            .agents
            .par_iter()
            .zip(agent_slots.par_iter())
            .map_init(
                || Bits::new(words),
                |b: &mut Bits, (a, &slot)| {
                    let slot = slot as usize;
                    let mut c = PairCounts::default();
                    b.clear();
                    let (x, y) = (a.pose.x, a.pose.y);
                    for &(ex, ey, id, ego_slot) in &egos {
                        // Without a branch: about half the egos are within the radius.
                        let (dx, dy) = (x - ex, y - ey);
                        let far = dx * dx + dy * dy > r2;
                        let near = id != a.id && !far;
                        c.truth += u64::from(near);
                        if let Some(word) = b.near.get_mut(ego_slot / 64) {
                            *word |= u64::from(near) << (ego_slot % 64);
                        }
                    }
                    if c.truth == 0 {
                        return c;
                    }
                    c.aoi = vec![0; window];
                    // Newest first: an ego that first appears at age `age` had its newest CPM
                    // report of this road user `age` ticks ago.
                    for &(age, h) in &past {
                        if age == 0 {
                            // Delivered this tick: the per-tick reading's knowledge.
                            for (w, &k) in h.known_of(slot).iter().enumerate() {
                                b.now[w] = k;
                            }
                        }
                        let mut fresh = 0;
                        for (w, &k) in h.known_of(slot).iter().enumerate() {
                            fresh += u64::from((k & !b.cpm[w] & b.near[w]).count_ones());
                            b.cpm[w] |= k;
                        }
                        or_into(&mut b.heard, h.heard_of(slot));
                        if let Some(n) = c.aoi.get_mut(age) {
                            *n += fresh;
                        }
                    }
                    // Only connected cars send BSMs and CPMs: only they count as heard from.
                    let heard_counts = u64::from(a.kind == AgentKind::ConnectedCar).wrapping_neg();
                    let own = own.get(slot * words..(slot + 1) * words).unwrap_or(&[]);
                    for (w, &near) in b.near.iter().enumerate() {
                        let (mine, cpm) = (own.get(w).copied().unwrap_or(0), b.cpm[w]);
                        c.known_local += u64::from((mine & near).count_ones());
                        c.known += u64::from(((mine | cpm) & near).count_ones());
                        c.known_now += u64::from(((mine | b.now[w]) & near).count_ones());
                        c.ear_known +=
                            u64::from((((b.heard[w] & heard_counts) | cpm) & near).count_ones());
                    }
                    c
                },
            )
            .collect()
    }

    /// The run's figures.
    pub fn summary(&self) -> MetricsSummary {
        summary::summarise(self)
    }
}

/// One road user's bit rows over ego slots in [`Metrics::evaluate`].
struct Bits {
    /// Egos within the radius.
    near: Vec<u64>,
    /// Egos that received a CPM reporting it within the window.
    cpm: Vec<u64>,
    /// Egos that heard from it (BSM or CPM) within the window.
    heard: Vec<u64>,
    /// Egos that received a CPM reporting it this tick.
    now: Vec<u64>,
}

impl Bits {
    fn new(words: usize) -> Self {
        Bits {
            near: vec![0; words],
            cpm: vec![0; words],
            heard: vec![0; words],
            now: vec![0; words],
        }
    }

    fn clear(&mut self) {
        for row in [
            &mut self.near,
            &mut self.cpm,
            &mut self.heard,
            &mut self.now,
        ] {
            row.fill(0);
        }
    }
}

/// One tick's PRR tallies.
#[derive(Clone, Debug)]
struct Tally {
    /// Per distance bin: CPM receptions attempted, delivered.
    bins: Vec<(u64, u64)>,
    bsm_attempted: u64,
    bsm_delivered: u64,
}

impl Tally {
    fn new(bins: usize) -> Self {
        Tally {
            bins: vec![(0, 0); bins],
            bsm_attempted: 0,
            bsm_delivered: 0,
        }
    }

    fn merge(mut self, other: Tally) -> Tally {
        for (a, b) in self.bins.iter_mut().zip(&other.bins) {
            a.0 += b.0;
            a.1 += b.1;
        }
        self.bsm_attempted += other.bsm_attempted;
        self.bsm_delivered += other.bsm_delivered;
        self
    }
}

/// `num / den`, `None` when `den` is 0.
fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}
