//! The run's metrics, with their definitions.
//!
//! Every definition counts over *connected vehicle × tick* pairs (micro-averaged: a ratio is the
//! sum of its numerators over the sum of its denominators, so busy ticks weigh more):
//!
//! - **Detection ratio** (the paper's Fig. 8): the share of ground-truth road users — agents of
//!   any kind other than the ego, never buildings or street furniture — whose centre lies within
//!   `eval_radius_m` (75 m) of the ego's centre, that the ego *knows of*: its own cameras detect
//!   the agent this tick, or a CPM it received within the last `window_ticks` (W = 10, ticks
//!   t − W + 1 … t) reports an object that *matches* the agent. Matching: a CPM object matches the
//!   agent the sender's camera detection behind that object belongs to (the simulator maps the
//!   sender's track id back to its ground truth when the CPM is generated). `detection_ratio_local`
//!   is the same with the ego's own cameras only.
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
pub mod ids;
mod summary;

use std::collections::VecDeque;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use summary::{AgeOfInformation, DistanceBin, MetricsSummary};

use history::TickHistory;
use ids::IdIndex;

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

/// One connected vehicle at one tick, as the metrics see it.
#[derive(Clone, Debug, PartialEq)]
pub struct VehicleTick {
    /// Station id (= agent id).
    pub id: u32,
    /// Ids of the agents its own cameras detect this tick (ground truth behind the detections).
    pub detected: Vec<u32>,
    /// Its network-load level ψ this tick, 1–5.
    pub psi: u8,
}

/// A CPM sent this tick.
#[derive(Clone, Debug, PartialEq)]
pub struct SentCpm {
    /// Sender station id.
    pub sender: u32,
    /// Size on air, bytes.
    pub bytes: u32,
    /// Number of object records (obstacles included).
    pub objects: u32,
    /// Ground-truth agent ids behind its objects (street furniture left out).
    pub agents: Vec<u32>,
}

/// One attempted reception of a message at one receiver within range.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reception {
    /// Index of the message: into the tick's `cpms` for CPMs; for BSMs, unused.
    pub index: usize,
    /// Sender station id.
    pub sender: u32,
    /// Receiver station id.
    pub receiver: u32,
    /// Sender–receiver distance, metres.
    pub distance_m: f32,
    /// Whether it was received.
    pub delivered: bool,
}

/// Everything the metrics need from one tick.
#[derive(Clone, Copy, Debug)]
pub struct TickInput<'a> {
    /// The tick.
    pub tick: u32,
    /// Every road user's ground truth at this tick.
    pub agents: &'a [Agent],
    /// The connected vehicles present this tick.
    pub vehicles: &'a [VehicleTick],
    /// The CPMs sent this tick.
    pub cpms: &'a [SentCpm],
    /// Attempted CPM receptions (index into `cpms`).
    pub cpm_receptions: &'a [Reception],
    /// Attempted BSM receptions.
    pub bsm_receptions: &'a [Reception],
    /// The channel load λ·s/(γ·τ) of this tick.
    pub channel_load: f64,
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
    /// Detection ratio of this tick alone (empty when no road user was within range).
    pub detection_ratio: Option<f64>,
    /// EAR of this tick alone.
    pub ear: Option<f64>,
    /// Mean ψ over connected vehicles.
    pub mean_psi: Option<f64>,
}

/// One vehicle's counts at one tick.
#[derive(Clone, Debug, Default)]
struct VehicleCounts {
    truth: u64,
    known: u64,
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
    ticks: u64,
    ticks_with_vehicles: u64,
    vehicle_ticks: u64,
    truth: u64,
    known: u64,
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
            ticks: 0,
            ticks_with_vehicles: 0,
            vehicle_ticks: 0,
            truth: 0,
            known: 0,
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
        let t = input.tick;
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
        self.history.push_back(TickHistory::new(input));

        let counts = self.evaluate(input);
        let mut row = TickRow {
            tick: t,
            time_s: summary::round6(f64::from(t + 1) * 0.1),
            agents: input.agents.len(),
            connected: input.vehicles.len(),
            cpms: input.cpms.len(),
            objects: 0,
            cpm_bytes: 0,
            cpm_receptions: 0,
            cpm_delivered: 0,
            channel_load: summary::round6(input.channel_load),
            detection_ratio: None,
            ear: None,
            mean_psi: None,
        };
        for cpm in input.cpms {
            row.objects += u64::from(cpm.objects);
            row.cpm_bytes += u64::from(cpm.bytes);
        }
        for r in input.cpm_receptions {
            if let Some(bin) = self.bin(r.distance_m) {
                row.cpm_receptions += 1;
                self.bins_attempted[bin] += 1;
                row.cpm_delivered += u64::from(r.delivered);
                self.bins_delivered[bin] += u64::from(r.delivered);
            }
        }
        for r in input.bsm_receptions {
            if r.distance_m <= self.config.prr_range_m {
                self.bsm_attempted += 1;
                self.bsm_delivered += u64::from(r.delivered);
            }
        }
        let (mut truth, mut known, mut ear_known) = (0, 0, 0);
        for c in &counts {
            truth += c.truth;
            known += c.known;
            ear_known += c.ear_known;
            self.known_local += c.known_local;
            for (total, add) in self.aoi.iter_mut().zip(&c.aoi) {
                *total += add;
            }
        }
        self.truth += truth;
        self.known += known;
        self.ear_known += ear_known;
        let mut psi_sum = 0u64;
        for v in input.vehicles {
            let level = usize::from(v.psi.clamp(1, PSI_LEVELS as u8)) - 1;
            self.psi[level] += 1;
            psi_sum += u64::from(v.psi);
        }
        self.ticks += 1;
        self.vehicle_ticks += input.vehicles.len() as u64;
        if !input.vehicles.is_empty() {
            self.ticks_with_vehicles += 1;
            self.channel_load_sum += input.channel_load;
            self.channel_load_max = self.channel_load_max.max(input.channel_load);
            row.mean_psi = Some(summary::round6(
                psi_sum as f64 / input.vehicles.len() as f64,
            ));
        }
        self.cpms += input.cpms.len() as u64;
        self.objects += row.objects;
        self.cpm_bytes += row.cpm_bytes;
        row.detection_ratio = ratio(known, truth).map(summary::round6);
        row.ear = ratio(ear_known, truth).map(summary::round6);
        row
    }

    /// The PRR bin of a distance, `None` beyond the PRR range.
    fn bin(&self, distance_m: f32) -> Option<usize> {
        if !(0.0..=self.config.prr_range_m).contains(&distance_m) {
            return None;
        }
        let last = self.bins_attempted.len() - 1;
        Some(((distance_m / self.config.prr_bin_m) as usize).min(last))
    }

    /// Every connected vehicle against the ground truth within the evaluation radius.
    fn evaluate(&self, input: &TickInput<'_>) -> Vec<VehicleCounts> {
        let r2 = self.config.eval_radius_m * self.config.eval_radius_m;
        let t = input.tick;
        let window = self.aoi.len();
        // Per window tick, newest first: each of this tick's agents' column in that tick's
        // matrices (`NONE` when absent), looked up once for all egos. `heard` only for connected
        // cars: only they send BSMs and CPMs.
        const NONE: u32 = u32::MAX;
        let column = |i: Option<usize>| i.map_or(NONE, |i| i as u32);
        let columns: Vec<WindowTick<'_>> = self
            .history
            .iter()
            .rev()
            .map(|h| WindowTick {
                age: t.saturating_sub(h.tick),
                history: h,
                known: input
                    .agents
                    .iter()
                    .map(|a| column(h.agent_column(a.id)))
                    .collect(),
                heard: input
                    .agents
                    .iter()
                    .map(|a| match a.kind {
                        AgentKind::ConnectedCar => column(h.index_of(a.id)),
                        _ => NONE,
                    })
                    .collect(),
            })
            .collect();
        // This tick's agents: positions and ids in one compact array, and each agent's column
        // in an id-indexed bit set of the ego's own detections.
        let current = IdIndex::new(input.agents.iter().map(|a| a.id));
        let own_column: Vec<u32> = input
            .agents
            .iter()
            .map(|a| column(current.get(a.id)))
            .collect();
        let spots: Vec<(f32, f32, u32)> = input
            .agents
            .iter()
            .map(|a| (a.pose.x, a.pose.y, a.id))
            .collect();
        let words = input.agents.len().div_ceil(64);
        input
            .vehicles
            .par_iter()
            .map_init(
                || (Vec::new(), Vec::new()),
                |(past, detected): &mut (Vec<_>, Vec<u64>), v| {
                    let mut c = VehicleCounts {
                        aoi: vec![0; window],
                        ..VehicleCounts::default()
                    };
                    let Some(ego) = current.get(v.id).map(|i| &input.agents[i]) else {
                        return c;
                    };
                    // The window ticks the ego was present in, with its row, newest first.
                    past.clear();
                    past.extend(
                        columns
                            .iter()
                            .filter_map(|w| w.history.index_of(v.id).map(|row| (w, row))),
                    );
                    // Its own detections as a bit set by agent column (ids not among the agents
                    // match none, as `contains` would).
                    detected.clear();
                    detected.resize(words, 0);
                    for &id in &v.detected {
                        if let Some(i) = current.get(id) {
                            detected[i / 64] |= 1 << (i % 64);
                        }
                    }
                    let (ex, ey) = (ego.pose.x, ego.pose.y);
                    for (ai, &(x, y, id)) in spots.iter().enumerate() {
                        let (dx, dy) = (x - ex, y - ey);
                        if id == v.id || dx * dx + dy * dy > r2 {
                            continue;
                        }
                        c.truth += 1;
                        let own = own_column[ai] as usize;
                        let local = detected[own / 64] & (1 << (own % 64)) != 0;
                        // The newest CPM within the window reporting the agent.
                        let cpm_age = past
                            .iter()
                            .find(|(w, row)| {
                                let col = w.known[ai];
                                col != NONE && w.history.cpm_reported_at(*row, col as usize)
                            })
                            .map(|(w, _)| w.age);
                        let heard = past.iter().any(|(w, row)| {
                            let col = w.heard[ai];
                            col != NONE && w.history.heard_from_at(*row, col as usize)
                        });
                        c.known_local += u64::from(local);
                        c.known += u64::from(local || cpm_age.is_some());
                        c.ear_known += u64::from(heard || cpm_age.is_some());
                        if let Some(slot) = cpm_age.and_then(|age| c.aoi.get_mut(age as usize)) {
                            *slot += 1;
                        }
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

/// One window tick as [`Metrics::evaluate`] reads it.
struct WindowTick<'h> {
    /// Its age at the evaluated tick, ticks.
    age: u32,
    history: &'h TickHistory,
    /// Per agent of the evaluated tick: its column in `history`'s CPM-knowledge matrix.
    known: Vec<u32>,
    /// Per agent of the evaluated tick: its station index in `history` (connected cars only).
    heard: Vec<u32>,
}

/// `num / den`, `None` when `den` is 0.
fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}
