//! The run's figures as they go into `metrics.json`: fixed key order, numbers rounded to six
//! decimals so the file is stable, `null` where a figure has no samples.

use serde::Serialize;

use super::{ratio, Metrics, PSI_LEVELS};

/// Round to six decimals (the file's fixed precision).
pub(crate) fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

fn round6_opt(x: Option<f64>) -> Option<f64> {
    x.map(round6)
}

/// The packet reception ratio in one distance bin.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DistanceBin {
    /// Lower edge, metres (inclusive).
    pub from_m: f64,
    /// Upper edge, metres (exclusive, except the last bin).
    pub to_m: f64,
    /// CPM receptions attempted.
    pub attempted: u64,
    /// CPM receptions delivered.
    pub delivered: u64,
    /// delivered / attempted.
    pub prr: Option<f64>,
}

/// Age of information of the objects known from CPMs, milliseconds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AgeOfInformation {
    /// Samples (ego × tick × object known from a CPM within the window).
    pub samples: u64,
    /// Mean age, ms.
    pub mean_ms: Option<f64>,
    /// Median age, ms.
    pub p50_ms: Option<f64>,
    /// 95th percentile, ms.
    pub p95_ms: Option<f64>,
}

/// Every metric of a run (definitions: the [`super`] module docs).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricsSummary {
    /// Ticks simulated.
    pub ticks: u64,
    /// Connected vehicle-seconds simulated.
    pub vehicle_seconds: f64,
    /// Mean connected vehicles present per tick.
    pub mean_connected: f64,
    /// Detection ratio, the paper's reading (own cameras or a CPM delivered this tick; no
    /// memory).
    pub detection_ratio: Option<f64>,
    /// Detection ratio with memory: own cameras this tick or a CPM received within the last
    /// `window_ticks` (W = 10: what a receiver that keeps tracks for 1 s knows).
    pub detection_ratio_tracked: Option<f64>,
    /// Detection ratio from the own cameras alone.
    pub detection_ratio_local: Option<f64>,
    /// CPM packet reception ratio within the PRR range.
    pub packet_reception_ratio: Option<f64>,
    /// The same per distance bin.
    pub prr_by_distance: Vec<DistanceBin>,
    /// BSM packet reception ratio within the PRR range.
    pub bsm_reception_ratio: Option<f64>,
    /// Object records sent per connected vehicle per second.
    pub objects_per_vehicle_per_s: Option<f64>,
    /// CPMs sent per connected vehicle per second.
    pub cpms_per_vehicle_per_s: Option<f64>,
    /// Mean CPM size on air, bytes.
    pub mean_cpm_bytes: Option<f64>,
    /// CPMs sent in total.
    pub cpms_sent: u64,
    /// Object records sent in total.
    pub objects_sent: u64,
    /// Mean channel load λ·s/(γ·τ) over ticks with vehicles.
    pub channel_load: Option<f64>,
    /// Highest channel load of a tick.
    pub channel_load_max: f64,
    /// Environmental Awareness Ratio.
    pub ear: Option<f64>,
    /// Share of vehicle-ticks at ψ = 1 … 5.
    pub psi_distribution: [f64; PSI_LEVELS],
    /// Share of vehicle-ticks that sent a CPM (for `drl`: the Transmit decisions that had an object
    /// to report, `policy::cpm_of`).
    pub transmit_share: Option<f64>,
    /// The same per network-load level ψ 1–5 (`null` for a level never seen).
    pub transmit_share_by_psi: [Option<f64>; PSI_LEVELS],
    /// Age of information of objects known from CPMs.
    pub aoi: AgeOfInformation,
}

/// The smallest age (ticks) whose cumulative count reaches `q` of the samples.
fn quantile_ticks(hist: &[u64], q: f64) -> Option<usize> {
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return None;
    }
    let need = (q * total as f64).ceil().max(1.0) as u64;
    let mut cumulative = 0;
    hist.iter().position(|&n| {
        cumulative += n;
        cumulative >= need
    })
}

pub(super) fn summarise(m: &Metrics) -> MetricsSummary {
    let vehicle_seconds = m.vehicle_ticks as f64 * crate::TICK_S;
    let per_vehicle_s =
        |n: u64| (vehicle_seconds > 0.0).then(|| round6(n as f64 / vehicle_seconds));
    let bin_m = f64::from(m.config.prr_bin_m);
    let range_m = f64::from(m.config.prr_range_m);
    let prr_by_distance = m
        .bins_attempted
        .iter()
        .zip(&m.bins_delivered)
        .enumerate()
        .map(|(i, (&attempted, &delivered))| DistanceBin {
            from_m: round6(i as f64 * bin_m),
            to_m: round6(((i + 1) as f64 * bin_m).min(range_m)),
            attempted,
            delivered,
            prr: round6_opt(ratio(delivered, attempted)),
        })
        .collect();
    let attempted: u64 = m.bins_attempted.iter().sum();
    let delivered: u64 = m.bins_delivered.iter().sum();
    let samples: u64 = m.aoi.iter().sum();
    let age_sum: u64 = m
        .aoi
        .iter()
        .enumerate()
        .map(|(age, &n)| age as u64 * n)
        .sum();
    let psi_total: u64 = m.psi.iter().sum();
    let mut psi_distribution = [0.0; PSI_LEVELS];
    for (share, &n) in psi_distribution.iter_mut().zip(&m.psi) {
        *share = ratio(n, psi_total).map_or(0.0, round6);
    }
    let mut transmit_share_by_psi = [None; PSI_LEVELS];
    for ((share, &sent), &n) in transmit_share_by_psi
        .iter_mut()
        .zip(&m.psi_sent)
        .zip(&m.psi)
    {
        *share = round6_opt(ratio(sent, n));
    }
    MetricsSummary {
        ticks: m.ticks,
        vehicle_seconds: round6(vehicle_seconds),
        mean_connected: ratio(m.vehicle_ticks, m.ticks).map_or(0.0, round6),
        detection_ratio: round6_opt(ratio(m.known_now, m.truth)),
        detection_ratio_tracked: round6_opt(ratio(m.known, m.truth)),
        detection_ratio_local: round6_opt(ratio(m.known_local, m.truth)),
        packet_reception_ratio: round6_opt(ratio(delivered, attempted)),
        prr_by_distance,
        bsm_reception_ratio: round6_opt(ratio(m.bsm_delivered, m.bsm_attempted)),
        objects_per_vehicle_per_s: per_vehicle_s(m.objects),
        cpms_per_vehicle_per_s: per_vehicle_s(m.cpms),
        mean_cpm_bytes: round6_opt(ratio(m.cpm_bytes, m.cpms)),
        cpms_sent: m.cpms,
        objects_sent: m.objects,
        channel_load: (m.ticks_with_vehicles > 0)
            .then(|| round6(m.channel_load_sum / m.ticks_with_vehicles as f64)),
        channel_load_max: round6(m.channel_load_max),
        ear: round6_opt(ratio(m.ear_known, m.truth)),
        psi_distribution,
        transmit_share: round6_opt(ratio(m.psi_sent.iter().sum(), psi_total)),
        transmit_share_by_psi,
        aoi: AgeOfInformation {
            samples,
            mean_ms: ratio(age_sum * 100, samples).map(round6),
            p50_ms: quantile_ticks(&m.aoi, 0.5).map(|a| a as f64 * 100.0),
            p95_ms: quantile_ticks(&m.aoi, 0.95).map(|a| a as f64 * 100.0),
        },
    }
}
