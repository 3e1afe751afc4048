//! From the runs' `metrics.json` to every number the figures plot: `results.json` and
//! `results.csv`, one row per protocol × density (× checkpoint) × metric, with the mean over
//! seeds, its 95 % interval and the per-seed values. No wall time goes in, so the same campaign
//! gives the same file whether it ran whole or in shards.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::artifacts::CheckpointInfo;
use super::campaign::Campaign;
use super::rundir::{CompleteRun, RunMetrics};
use super::stats::{round9, Estimate};

/// A metric of the results: its key, what it is, its unit.
pub struct MetricInfo {
    /// Key in results.json / results.csv.
    pub key: &'static str,
    /// Axis label.
    pub label: &'static str,
}

/// The metrics every run contributes, beside `prr_<from>_<to>m` per distance bin.
pub const METRICS: [MetricInfo; 12] = [
    MetricInfo {
        key: "detection_ratio",
        label: "detection ratio within 75 m, per tick",
    },
    MetricInfo {
        key: "detection_ratio_tracked",
        label: "detection ratio within 75 m, 1 s memory",
    },
    MetricInfo {
        key: "detection_ratio_local",
        label: "detection ratio, own cameras only",
    },
    MetricInfo {
        key: "packet_reception_ratio",
        label: "CPM packet reception ratio",
    },
    MetricInfo {
        key: "objects_per_vehicle_per_s",
        label: "object records in CPMs per vehicle per s",
    },
    MetricInfo {
        key: "cpms_per_vehicle_per_s",
        label: "CPMs per vehicle per s",
    },
    MetricInfo {
        key: "transmit_share",
        label: "share of vehicle-ticks sending a CPM",
    },
    MetricInfo {
        key: "ear",
        label: "Environmental Awareness Ratio",
    },
    MetricInfo {
        key: "channel_load",
        label: "mean channel load (busy share)",
    },
    MetricInfo {
        key: "aoi_mean_ms",
        label: "mean age of information of CPM objects, ms",
    },
    MetricInfo {
        key: "cpm_kbytes_per_vehicle_per_s",
        label: "CPM kB on air per vehicle per s",
    },
    MetricInfo {
        key: "detection_gain_per_kb",
        label: "detection gained from CPMs per kB/s sent, points",
    },
];

/// One run's values by metric key (`None` where the run had no samples).
pub fn run_values(m: &RunMetrics) -> Vec<(String, Option<f64>)> {
    let kb = match (m.cpms_per_vehicle_per_s, m.mean_cpm_bytes) {
        (Some(c), Some(b)) => Some(c * b / 1000.0),
        (Some(0.0), None) => Some(0.0),
        _ => None,
    };
    // Knowledge per byte: the detection-ratio points (× 100) a vehicle owes to CPMs rather than
    // its own cameras, per kB/s of CPM a vehicle puts on air.
    let gain = match (m.detection_ratio, m.detection_ratio_local, kb) {
        (Some(d), Some(l), Some(kb)) if kb > 0.0 => Some((d - l) * 100.0 / kb),
        _ => None,
    };
    let mut values = vec![
        ("detection_ratio".to_string(), m.detection_ratio),
        ("detection_ratio_tracked".into(), m.detection_ratio_tracked),
        ("detection_ratio_local".into(), m.detection_ratio_local),
        ("packet_reception_ratio".into(), m.packet_reception_ratio),
        (
            "objects_per_vehicle_per_s".into(),
            m.objects_per_vehicle_per_s,
        ),
        ("cpms_per_vehicle_per_s".into(), m.cpms_per_vehicle_per_s),
        ("transmit_share".into(), m.transmit_share),
        ("ear".into(), m.ear),
        ("channel_load".into(), m.channel_load),
        ("aoi_mean_ms".into(), m.aoi.mean_ms),
        ("cpm_kbytes_per_vehicle_per_s".into(), kb),
        ("detection_gain_per_kb".into(), gain),
    ];
    for b in &m.prr_by_distance {
        values.push((prr_bin_key(b.from_m, b.to_m), b.prr));
    }
    values
}

/// The key of a PRR distance bin.
pub fn prr_bin_key(from_m: f64, to_m: f64) -> String {
    format!("prr_{from_m:.0}_{to_m:.0}m")
}

/// One number plotted: a protocol at a density (and checkpoint), one metric, over seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResultRow {
    /// Protocol.
    pub protocol: String,
    /// Connected vehicles.
    pub vehicles: usize,
    /// The checkpoint (`drl` of Figures 8–9), or none for the shipped model and the others.
    pub checkpoint: Option<u32>,
    /// The checkpoint's training time, s.
    pub train_seconds: Option<f64>,
    /// Metric key.
    pub metric: String,
    /// Mean and 95 % interval over seeds.
    #[serde(flatten)]
    pub estimate: Estimate,
    /// The seeds, in order.
    pub seeds: Vec<u64>,
    /// Each seed's value, in the same order.
    pub values: Vec<f64>,
}

/// `results.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Results {
    /// The campaign (sizes, model and checkpoints by hash).
    pub campaign: Campaign,
    /// Every row.
    pub rows: Vec<ResultRow>,
}

type Key = (String, usize, Option<u32>, String);

impl Results {
    /// Aggregate the complete runs of `campaign`.
    pub fn aggregate(campaign: &Campaign, runs: &[CompleteRun]) -> Results {
        // (protocol, vehicles, checkpoint, metric) → [(seed, value)], in a fixed order.
        let mut cells: BTreeMap<Key, Vec<(u64, f64)>> = BTreeMap::new();
        for run in runs {
            let s = &run.record.spec;
            for (metric, value) in run_values(&run.metrics) {
                if let Some(v) = value {
                    cells
                        .entry((
                            s.protocol.name().to_string(),
                            s.vehicles,
                            s.checkpoint,
                            metric,
                        ))
                        .or_default()
                        .push((s.seed, v));
                }
            }
        }
        let train_seconds = |c: Option<u32>| {
            c.and_then(|c| campaign.checkpoints.iter().find(|i| i.checkpoint == c))
                .map(|i: &CheckpointInfo| i.train_seconds)
        };
        let rows = cells
            .into_iter()
            .filter_map(|((protocol, vehicles, checkpoint, metric), mut samples)| {
                samples.sort_by_key(|&(seed, _)| seed);
                let values: Vec<f64> = samples.iter().map(|&(_, v)| round9(v)).collect();
                Some(ResultRow {
                    protocol,
                    vehicles,
                    checkpoint,
                    train_seconds: train_seconds(checkpoint),
                    metric,
                    estimate: Estimate::of(&values)?,
                    seeds: samples.iter().map(|&(s, _)| s).collect(),
                    values,
                })
            })
            .collect();
        Results {
            campaign: campaign.clone(),
            rows,
        }
    }

    /// The row of `protocol` at `vehicles` (shipped model) for `metric`.
    pub fn get(&self, protocol: &str, vehicles: usize, metric: &str) -> Option<&ResultRow> {
        self.get_at(protocol, vehicles, None, metric)
    }

    /// The row of `protocol` at `vehicles` and `checkpoint` for `metric`.
    pub fn get_at(
        &self,
        protocol: &str,
        vehicles: usize,
        checkpoint: Option<u32>,
        metric: &str,
    ) -> Option<&ResultRow> {
        self.rows.iter().find(|r| {
            r.protocol == protocol
                && r.vehicles == vehicles
                && r.checkpoint == checkpoint
                && r.metric == metric
        })
    }

    /// The PRR distance-bin keys present, by distance.
    pub fn prr_bins(&self) -> Vec<(f64, f64, String)> {
        let mut bins: Vec<(f64, f64, String)> = Vec::new();
        for r in &self.rows {
            if let Some(rest) = r.metric.strip_prefix("prr_") {
                let parts: Vec<&str> = rest.trim_end_matches('m').split('_').collect();
                if let [a, b] = parts[..] {
                    if let (Ok(a), Ok(b)) = (a.parse::<f64>(), b.parse::<f64>()) {
                        if !bins.iter().any(|x| x.2 == r.metric) {
                            bins.push((a, b, r.metric.clone()));
                        }
                    }
                }
            }
        }
        bins.sort_by(|x, y| x.0.total_cmp(&y.0));
        bins
    }

    /// `results.json`'s text.
    pub fn to_json(&self) -> anyhow::Result<String> {
        let mut text = serde_json::to_string_pretty(self)?;
        text.push('\n');
        Ok(text)
    }

    /// `results.csv`'s text: one line per row, the per-seed values joined by `;`.
    pub fn to_csv(&self) -> String {
        let mut csv = String::from(
            "protocol,vehicles,checkpoint,train_seconds,metric,n,mean,ci95_half_width,ci95_low,ci95_high,seeds,values\n",
        );
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| v.to_string());
        for r in &self.rows {
            let e = &r.estimate;
            let join = |v: Vec<String>| v.join(";");
            let _ = writeln!(
                csv,
                "{},{},{},{},{},{},{},{},{},{},{},{}",
                r.protocol,
                r.vehicles,
                r.checkpoint.map_or(String::new(), |c| c.to_string()),
                opt(r.train_seconds),
                r.metric,
                e.n,
                e.mean,
                opt(e.ci95),
                opt(e.ci95.map(|_| round9(e.low()))),
                opt(e.ci95.map(|_| round9(e.high()))),
                join(r.seeds.iter().map(u64::to_string).collect()),
                join(r.values.iter().map(f64::to_string).collect()),
            );
        }
        csv
    }

    /// Write `results.json` and `results.csv` into `out`.
    pub fn write(&self, out: &Path) -> anyhow::Result<()> {
        for (name, text) in [
            ("results.json", self.to_json()?),
            ("results.csv", self.to_csv()),
        ] {
            let path = out.join(name);
            std::fs::write(&path, text)
                .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reproduce::rundir::{Aoi, Bin};

    fn metrics(detection: f64, local: f64, cpms: f64, bytes: f64) -> RunMetrics {
        RunMetrics {
            sim_seconds: 1.0,
            detection_ratio: Some(detection),
            detection_ratio_tracked: None,
            detection_ratio_local: Some(local),
            packet_reception_ratio: Some(0.5),
            prr_by_distance: vec![Bin {
                from_m: 0.0,
                to_m: 50.0,
                prr: Some(0.9),
            }],
            objects_per_vehicle_per_s: Some(10.0),
            cpms_per_vehicle_per_s: Some(cpms),
            mean_cpm_bytes: Some(bytes),
            channel_load: Some(0.2),
            ear: None,
            transmit_share: Some(1.0),
            aoi: Aoi {
                mean_ms: Some(100.0),
            },
            wall_seconds: 3.0,
        }
    }

    #[test]
    fn knowledge_per_byte_is_detection_points_from_cpms_per_kilobyte_per_second() {
        // 10 CPMs/s of 400 B = 4 kB/s; 0.8 − 0.6 = 20 points; 20 / 4 = 5 points per kB/s.
        let values = run_values(&metrics(0.8, 0.6, 10.0, 400.0));
        let get = |k: &str| values.iter().find(|(key, _)| key == k).unwrap().1;
        assert!((get("cpm_kbytes_per_vehicle_per_s").unwrap() - 4.0).abs() < 1e-12);
        assert!((get("detection_gain_per_kb").unwrap() - 5.0).abs() < 1e-12);
        assert_eq!(get("prr_0_50m"), Some(0.9));
        assert_eq!(get("ear"), None);
    }

    #[test]
    fn a_vehicle_that_sends_nothing_has_no_knowledge_per_byte() {
        let values = run_values(&metrics(0.6, 0.6, 0.0, 0.0));
        let get = |k: &str| values.iter().find(|(key, _)| key == k).unwrap().1;
        assert_eq!(get("cpm_kbytes_per_vehicle_per_s"), Some(0.0));
        assert_eq!(get("detection_gain_per_kb"), None);
    }
}
