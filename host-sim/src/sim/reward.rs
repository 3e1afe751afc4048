//! The paper's reward (Aoki et al. 2020, Eq. 6–7), term by term as `DESIGN.md` §1 reads it.
//!
//! For a Transmit of vehicle α at tick t, the reward is the sum over the objects ω of its CPM
//! and the receivers β that the CPM reached at t of
//!
//! `r = λ_local + μ_CPM · Θ_t,ω + μ_hist · φ + μ_netcong · C_t,β`,
//!
//! - `λ_local` = 1 when β's own cameras do not detect ω at t (β itself counts as detected: a
//!   vehicle knows where it is), else 0;
//! - `Θ_t,ω` = the number of CPMs sent at t that report ω (α's included);
//! - `φ` = 1 / (t − τ_ω) when t − τ_ω ≤ W, else 0, with τ_ω the last tick at which β's cameras
//!   detected ω (Eq. 7). Our reading where Eq. 7 divides by zero (β detects ω at t itself): the
//!   divisor is at least one tick, φ = 1, as for a sighting one tick ago;
//! - `C_t,β` = β's network-load level ψ (1–5) at t, as its OBU estimates it;
//!
//! times a scale (the sums run over hundreds of object-receiver pairs at 200 vehicles). The μ
//! are negative (penalties) and, with the scale, live in the training configuration
//! (`model/train.toml`, `[reward]`). A Discard earns 0. Everything here is ground truth the
//! simulator has at training time; the OBU never needs it.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::ids::IdMap;
use crate::tick::{Aired, PerStation, StationIndex, TickRecord};

/// The reward's weights (`[reward]` of the training configuration).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    /// μ_CPM, the penalty per CPM of the tick that reports the same object (≤ 0).
    pub mu_cpm: f32,
    /// μ_hist, the penalty for telling a receiver what its cameras saw a moment ago (≤ 0).
    pub mu_hist: f32,
    /// μ_netcong, the penalty per network-load level of the receiver (≤ 0).
    pub mu_netcong: f32,
    /// W of Eq. 7, ticks (10: the state window).
    pub window_ticks: u32,
    /// Factor on each Transmit's sum.
    pub scale: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            mu_cpm: -0.05,
            mu_hist: -0.5,
            mu_netcong: -0.1,
            window_ticks: 10,
            scale: 0.01,
        }
    }
}

impl RewardConfig {
    /// Each μ finite and ≤ 0 (they are penalties), W in 1..=100, the scale finite and > 0.
    pub fn validate(&self) -> Result<(), String> {
        for (key, mu) in [
            ("mu_cpm", self.mu_cpm),
            ("mu_hist", self.mu_hist),
            ("mu_netcong", self.mu_netcong),
        ] {
            if !(mu.is_finite() && mu <= 0.0) {
                return Err(format!(
                    "reward.{key} = {mu}: the paper's μ are penalties, give a finite value ≤ 0"
                ));
            }
        }
        if !(1..=100).contains(&self.window_ticks) {
            return Err(format!(
                "reward.window_ticks = {}: allowed 1..=100 ticks",
                self.window_ticks
            ));
        }
        if !(self.scale.is_finite() && self.scale > 0.0) {
            return Err(format!(
                "reward.scale = {}: give a finite factor > 0",
                self.scale
            ));
        }
        Ok(())
    }
}

/// Per connected vehicle: the last tick its cameras detected each road user (τ_ω of Eq. 7).
pub type LastDetected = IdMap<u32, u32>;

/// Record the tick's detections into every station's `last`, forgetting sightings older than W.
pub fn note_detections(
    cfg: &RewardConfig,
    record: &TickRecord,
    last: &mut PerStation<&mut LastDetected>,
) {
    let t = record.tick();
    for (v, memory) in record.stations().iter().zip(last.iter_mut()) {
        memory.retain(|_, &mut tau| t.saturating_sub(tau) <= cfg.window_ticks);
        for &id in &v.detected {
            memory.insert(id, t);
        }
    }
}

/// Every station's reward of the tick (0 for those that sent no CPM), from its CPM's deliveries.
/// `last[β]` must already hold the tick's detections ([`note_detections`]).
pub(super) fn rewards(
    cfg: &RewardConfig,
    aired: Aired<'_>,
    last: &PerStation<&LastDetected>,
) -> PerStation<f32> {
    let record = aired.record;
    let t = record.tick();
    // Θ_t,ω: CPMs of the tick reporting each road user.
    let mut theta: IdMap<u32, u32> = IdMap::default();
    for (_, cpm) in record.cpms() {
        for &a in &cpm.agents {
            *theta.entry(a).or_insert(0) += 1;
        }
    }
    let per_tx: Vec<(StationIndex, f32)> = (0..record.messages().len())
        .into_par_iter()
        .filter_map(|k| {
            let (message, receptions) = aired.message(k)?;
            let cpm = record.cpm_of(message)?;
            let alpha = message.from;
            let mut sum = 0.0f64;
            for d in receptions {
                let beta = d.station();
                if !d.delivered() || beta == alpha {
                    continue;
                }
                let (Some(receiver), Some(memory)) = (record.stations().get(beta), last.get(beta))
                else {
                    continue;
                };
                let c = f64::from(receiver.psi);
                for &omega in &cpm.agents {
                    let tau = if omega == receiver.id {
                        Some(t)
                    } else {
                        memory.get(&omega).copied()
                    };
                    let lambda = if tau == Some(t) { 0.0 } else { 1.0 };
                    let phi = match tau {
                        Some(tau) if t - tau <= cfg.window_ticks => {
                            1.0 / f64::from((t - tau).max(1))
                        }
                        _ => 0.0,
                    };
                    let theta = f64::from(theta.get(&omega).copied().unwrap_or(1));
                    sum += lambda
                        + f64::from(cfg.mu_cpm) * theta
                        + f64::from(cfg.mu_hist) * phi
                        + f64::from(cfg.mu_netcong) * c;
                }
            }
            Some((alpha, (sum * f64::from(cfg.scale)) as f32))
        })
        .collect();
    let mut out = record.stations().map(|_| 0.0f32);
    for (alpha, r) in per_tx {
        if let Some(slot) = out.get_mut(alpha) {
            *slot += r;
        }
    }
    out
}
