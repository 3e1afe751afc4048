//! Reactive decentralised congestion control (DCC) on the CPM generation interval.
//!
//! ETSI TS 102 687 (V1.2.1, Annex A, the reactive approach, table for packets of at most
//! 500 µs on air) maps the channel busy ratio (CBR) to a state, and each state to the shortest
//! time between two packets of a station (`T_off`):
//!
//! | state | CBR | `T_off` |
//! | --- | --- | --- |
//! | Relaxed | < 30 % | 50 ms |
//! | Active 1 | 30 – 40 % | 100 ms |
//! | Active 2 | 40 – 50 % | 200 ms |
//! | Active 3 | 50 – 65 % | 250 ms |
//! | Restrictive | ≥ 65 % | 1000 ms |
//!
//! The CP service then generates a CPM only when at least `T_GenCpmDcc = clamp(T_off,
//! T_GenCpmMin, T_GenCpmMax)` has passed since the last one (TS 103 324 §6.1.2.1, as Artery's
//! `CpService::genCpmDcc` does), rounded up to whole 100 ms ticks.
//!
//! The CBR is what the vehicle itself hears: the bits of the BSMs and CPMs it received in a
//! tick as a share of γ·τ (the firmware's `congestion::received_bits` / `channel_share`, the same
//! busy-ratio estimate that drives ψ), averaged over the last [`DccConfig::cbr_window_ticks`]
//! ticks. A station does not hear its own transmissions.

use civs_firmware::config::ObuConfig;
use civs_firmware::congestion;
use serde::{Deserialize, Serialize};

use super::{ObuView, ProtocolError, TICK_MS};

/// The reactive DCC parameters (`[etsi.dcc]`), TS 102 687 defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DccConfig {
    /// CBR thresholds between the five states, ascending (0.30, 0.40, 0.50, 0.65).
    pub cbr_thresholds: [f32; 4],
    /// `T_off` of each state, Relaxed … Restrictive, ms (50, 100, 200, 250, 1000).
    pub t_off_ms: [u32; 5],
    /// Ticks over which the measured busy ratio is averaged (2: the current and the previous
    /// 100 ms measurement; our reading).
    pub cbr_window_ticks: u32,
}

impl Default for DccConfig {
    fn default() -> Self {
        DccConfig {
            cbr_thresholds: [0.30, 0.40, 0.50, 0.65],
            t_off_ms: [50, 100, 200, 250, 1000],
            cbr_window_ticks: 2,
        }
    }
}

/// Most ticks the CBR can be averaged over.
pub const MAX_CBR_WINDOW_TICKS: u32 = 100;

impl DccConfig {
    /// Check the parameters.
    pub fn validate(&self) -> Result<(), ProtocolError> {
        let bad = |key, value: String, allowed| ProtocolError::EtsiParameter {
            key,
            value,
            allowed,
        };
        let t = self.cbr_thresholds;
        let ascending = t.windows(2).all(|w| w[0] < w[1]);
        if !(t.iter().all(|v| v.is_finite() && *v >= 0.0) && ascending) {
            return Err(bad(
                "dcc.cbr_thresholds",
                format!("{t:?}"),
                "four finite shares >= 0, strictly ascending",
            ));
        }
        if self.t_off_ms.windows(2).any(|w| w[0] > w[1]) {
            return Err(bad(
                "dcc.t_off_ms",
                format!("{:?}", self.t_off_ms),
                "five intervals in ms, not decreasing",
            ));
        }
        let w = self.cbr_window_ticks;
        if !(1..=MAX_CBR_WINDOW_TICKS).contains(&w) {
            return Err(bad("dcc.cbr_window_ticks", w.to_string(), "1..=100 ticks"));
        }
        Ok(())
    }

    /// The state (0 = Relaxed … 4 = Restrictive) of a busy ratio.
    pub fn state_of(&self, cbr: f32) -> usize {
        self.cbr_thresholds.iter().filter(|&&t| cbr >= t).count()
    }
}

/// One vehicle's DCC: its recent busy ratios and the generation interval they give.
#[derive(Clone, Debug)]
pub struct Dcc {
    config: DccConfig,
    obu: ObuConfig,
    /// Busy ratio of the last ticks, oldest first.
    history: std::collections::VecDeque<f32>,
}

impl Dcc {
    /// A DCC with an empty history (Relaxed until something is heard).
    pub fn new(config: DccConfig, obu: ObuConfig) -> Self {
        Dcc {
            config,
            obu,
            history: std::collections::VecDeque::new(),
        }
    }

    /// Record the busy ratio heard during the previous tick (from `view`'s received messages).
    pub fn observe(&mut self, view: &ObuView<'_>) {
        let bits = congestion::received_bits(
            &self.obu,
            view.own.station,
            view.received_bsms,
            view.received_cpms,
        );
        self.observe_share(congestion::channel_share(&self.obu, bits));
    }

    /// Record one tick's busy ratio.
    pub fn observe_share(&mut self, share: f32) {
        if self.history.len() >= self.config.cbr_window_ticks as usize {
            self.history.pop_front();
        }
        self.history.push_back(share);
    }

    /// The averaged busy ratio (0 before anything was observed).
    pub fn cbr(&self) -> f32 {
        if self.history.is_empty() {
            return 0.0;
        }
        self.history.iter().sum::<f32>() / self.history.len() as f32
    }

    /// The current state, 0 = Relaxed … 4 = Restrictive.
    pub fn state(&self) -> usize {
        self.config.state_of(self.cbr())
    }

    /// `T_GenCpmDcc` in ticks: `T_off` of the state, clamped to `[min_ms, max_ms]`, rounded up
    /// to whole ticks.
    pub fn interval_ticks(&self, min_ms: u32, max_ms: u32) -> u32 {
        let t_off = self
            .config
            .t_off_ms
            .get(self.state())
            .copied()
            .unwrap_or(max_ms);
        t_off.clamp(min_ms, max_ms.max(min_ms)).div_ceil(TICK_MS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_follow_the_thresholds_inclusively() {
        let c = DccConfig::default();
        let states: Vec<usize> = [0.0, 0.29, 0.30, 0.45, 0.5, 0.649, 0.65, 1.2]
            .iter()
            .map(|&s| c.state_of(s))
            .collect();
        assert_eq!(states, [0, 0, 1, 2, 3, 3, 4, 4]);
    }

    #[test]
    fn the_interval_is_clamped_to_the_generation_bounds_and_rounded_up() {
        let mut d = Dcc::new(DccConfig::default(), ObuConfig::PAPER);
        // Relaxed: T_off 50 ms, clamped up to T_GenCpmMin = 100 ms = 1 tick.
        assert_eq!(d.interval_ticks(100, 1000), 1);
        // Active 3 (250 ms) rounds up to 3 ticks.
        d.observe_share(0.55);
        d.observe_share(0.55);
        assert_eq!(d.interval_ticks(100, 1000), 3);
        // Restrictive: 1000 ms, and a smaller T_GenCpmMax wins.
        d.observe_share(0.9);
        d.observe_share(0.9);
        assert_eq!(d.interval_ticks(100, 1000), 10);
        assert_eq!(d.interval_ticks(100, 500), 5);
    }

    #[test]
    fn the_busy_ratio_is_averaged_over_the_window() {
        let mut d = Dcc::new(DccConfig::default(), ObuConfig::PAPER);
        d.observe_share(0.2);
        d.observe_share(0.6);
        assert!((d.cbr() - 0.4).abs() < 1e-6);
        d.observe_share(0.6); // the 0.2 leaves the 2-tick window
        assert!((d.cbr() - 0.6).abs() < 1e-6);
    }

    #[test]
    fn bad_parameters_are_named() {
        let c = DccConfig {
            cbr_thresholds: [0.3, 0.3, 0.5, 0.65],
            ..DccConfig::default()
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.starts_with("etsi.dcc.cbr_thresholds = [0.3, 0.3, 0.5, 0.65]"),
            "{e}"
        );
        let c = DccConfig {
            cbr_window_ticks: 0,
            ..DccConfig::default()
        };
        assert!(c.validate().is_err());
    }
}
