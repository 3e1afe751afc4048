//! `REPORT.md`: the figures, the headline table, our numbers beside the paper's headline, the
//! machine and wall times, and where the two differ — every statement computed from
//! `results.json`, none written by hand.

use std::fmt::Write as _;

use super::campaign::PROTOCOLS;
use super::results::{ResultRow, Results};
use super::stats::Estimate;

/// How the campaign ran, for the report (kept out of `results.json`).
pub struct Timing {
    /// The machine.
    pub machine: String,
    /// What this invocation was.
    pub how: String,
    /// Wall seconds of this invocation.
    pub wall_seconds: f64,
    /// Each run's wall seconds: (protocol, vehicles, checkpoint run, seconds).
    pub run_walls: Vec<(String, usize, bool, f64)>,
}

fn fmt_est(e: &Estimate) -> String {
    match e.ci95 {
        Some(ci) => format!("{:.3} ± {:.3}", e.mean, ci),
        None => format!("{:.3}", e.mean),
    }
}

/// A difference, with enough decimals to show the small ones.
fn fmt_diff(e: &Estimate) -> String {
    match e.ci95 {
        Some(ci) => format!("{:+.5} ± {:.5}", e.mean, ci),
        None => format!("{:+.5}", e.mean),
    }
}

fn cell(r: Option<&ResultRow>) -> String {
    r.map_or("–".into(), |r| fmt_est(&r.estimate))
}

/// The paired difference a − b over the seeds both have (same seed = same traffic).
fn paired(a: &ResultRow, b: &ResultRow) -> Option<Estimate> {
    let diffs: Vec<f64> = a
        .seeds
        .iter()
        .zip(&a.values)
        .filter_map(|(s, va)| {
            b.seeds
                .iter()
                .position(|t| t == s)
                .and_then(|i| b.values.get(i))
                .map(|vb| va - vb)
        })
        .collect();
    Estimate::of(&diffs)
}

/// "higher", "lower" or "not distinguishable" from a paired difference's interval.
fn verdict(d: &Estimate) -> &'static str {
    match d.ci95 {
        Some(_) if d.low() > 0.0 => {
            "higher (the 95 % interval of the paired difference is above 0)"
        }
        Some(_) if d.high() < 0.0 => {
            "lower (the 95 % interval of the paired difference is below 0)"
        }
        Some(_) => "not distinguishable (the 95 % interval of the paired difference includes 0)",
        None => "one seed only: no interval",
    }
}

fn relative(a: f64, b: f64) -> Option<f64> {
    (b != 0.0).then(|| (a - b) / b * 100.0)
}

/// The ψ band a channel load falls in, by the DCC thresholds of `[obu] psi_thresholds`.
fn psi_band(load: f64) -> String {
    let t = crate::config::ObuSettings::default().psi_thresholds;
    let level = 1 + t.iter().filter(|&&x| load >= f64::from(x)).count();
    let lo = if level == 1 {
        0.0
    } else {
        f64::from(t[level - 2])
    };
    let hi = t
        .get(level - 1)
        .map_or("1".to_string(), |x| format!("{x:.2}"));
    format!("ψ level {level} band ({lo:.2}–{hi})")
}

/// The report's text.
pub fn render(results: &Results, figures: &[(String, String)], timing: &Timing) -> String {
    let c = &results.campaign;
    let s = &c.sizes;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Aoki, Higuchi, Altintas (IV 2020) reproduced on CIVS: `civs reproduce`\n"
    );
    let _ = writeln!(
        md,
        "Map `{}` (the paper's Map 2, never trained on); {:?} connected vehicles; seeds {:?}; {} s \
         per run; protocols {}. `random` transmits at `drl`'s measured Transmit share of the same \
         density and seed. Figures 8–9: each of {} training-time checkpoints run as `drl` at {:?} \
         vehicles, seeds {:?}, {} s per run. Shipped blob FNV-1a 64 `{}`. Every value is a mean \
         over seeds ± the half-width of its 95 % confidence interval (Student t); every number \
         plotted is in `results.json` / `results.csv`.\n",
        c.map,
        s.densities,
        s.seeds,
        s.duration_s,
        PROTOCOLS.iter().map(|p| format!("`{}`", p.name())).collect::<Vec<_>>().join(", "),
        c.checkpoints.len(),
        s.checkpoint_densities,
        s.checkpoint_seeds,
        s.checkpoint_duration_s,
        c.model_fnv,
    );
    let _ = writeln!(
        md,
        "Machine: {}. Run as {}: {:.0} s wall. Sum of the runs' own wall times: {:.0} s.\n",
        timing.machine,
        timing.how,
        timing.wall_seconds,
        timing.run_walls.iter().map(|r| r.3).sum::<f64>()
    );

    md.push_str("## Headline table\n\n| vehicles | protocol | detection (per tick) | detection (1 s memory) | PRR | objects / vehicle / s | Transmit share |\n|---|---|---|---|---|---|---|\n");
    for &n in &s.densities {
        for p in PROTOCOLS {
            let g = |m: &str| cell(results.get(p.name(), n, m));
            let _ = writeln!(
                md,
                "| {n} | {} | {} | {} | {} | {} | {} |",
                p.name(),
                g("detection_ratio"),
                g("detection_ratio_tracked"),
                g("packet_reception_ratio"),
                g("objects_per_vehicle_per_s"),
                g("transmit_share")
            );
        }
    }

    md.push_str("\n## Beside the paper's headline\n\nThe paper: detection ratio up to +12 % and PRR up to +27 % over the baseline (`periodic`), and Figure 7's object records \"hugely decrease\". Here, `drl` (shipped model) relative to `periodic` and to `etsi` at each density (relative change of the means):\n\n| vehicles | detection vs periodic | PRR vs periodic | objects vs periodic | detection vs etsi | PRR vs etsi | objects vs etsi |\n|---|---|---|---|---|---|---|\n");
    let rel =
        |n: usize, base: &str, m: &str| match (results.get("drl", n, m), results.get(base, n, m)) {
            (Some(a), Some(b)) => relative(a.estimate.mean, b.estimate.mean)
                .map_or("–".into(), |r| format!("{r:+.2} %")),
            _ => "–".into(),
        };
    for &n in &s.densities {
        let _ = writeln!(
            md,
            "| {n} | {} | {} | {} | {} | {} | {} |",
            rel(n, "periodic", "detection_ratio"),
            rel(n, "periodic", "packet_reception_ratio"),
            rel(n, "periodic", "objects_per_vehicle_per_s"),
            rel(n, "etsi", "detection_ratio"),
            rel(n, "etsi", "packet_reception_ratio"),
            rel(n, "etsi", "objects_per_vehicle_per_s"),
        );
    }
    let best = |m: &str| {
        s.densities
            .iter()
            .filter_map(|&n| {
                let a = results.get("drl", n, m)?;
                let b = results.get("periodic", n, m)?;
                relative(a.estimate.mean, b.estimate.mean).map(|r| (n, r))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
    };
    for (m, paper, what) in [
        ("detection_ratio", 12.0, "detection ratio"),
        ("packet_reception_ratio", 27.0, "PRR"),
    ] {
        if let Some((n, r)) = best(m) {
            let reached = if r >= paper {
                "reaches"
            } else {
                "does not reach"
            };
            let _ = writeln!(
                md,
                "\n- {what}: the largest gain over `periodic` here is {r:+.2} % (at {n} vehicles), which {reached} the paper's +{paper:.0} %."
            );
        }
    }

    md.push_str("\n## Figures\n\n");
    for (stem, title) in figures {
        let _ = writeln!(
            md,
            "### {title}\n\n![{title}]({stem}.png) ([SVG]({stem}.svg))\n"
        );
    }

    md.push_str("## Where this platform and the paper differ (computed from the numbers)\n\n");
    for &n in &s.densities {
        let _ = writeln!(md, "**{n} vehicles.**");
        for p in ["periodic", "drl"] {
            if let Some(load) = results.get(p, n, "channel_load") {
                let _ = writeln!(
                    md,
                    "- `{p}`'s mean channel load is {} — in the {} of the DCC thresholds.",
                    fmt_est(&load.estimate),
                    psi_band(load.estimate.mean)
                );
            }
        }
        if let Some(share) = results.get("drl", n, "transmit_share") {
            let _ = writeln!(
                md,
                "- `drl` transmits on {} of vehicle-ticks.",
                fmt_est(&share.estimate)
            );
        }
        for (base, m, what) in [
            ("periodic", "detection_ratio", "detection ratio"),
            ("periodic", "packet_reception_ratio", "PRR"),
            ("etsi", "detection_ratio", "detection ratio"),
            ("random", "detection_ratio", "detection ratio"),
        ] {
            if let (Some(a), Some(b)) = (results.get("drl", n, m), results.get(base, n, m)) {
                if let Some(d) = paired(a, b) {
                    let _ = writeln!(
                        md,
                        "- `drl` − `{base}`, {what}: {} over {} paired seeds: {}.",
                        fmt_diff(&d),
                        d.n,
                        verdict(&d)
                    );
                }
            }
        }
        md.push('\n');
    }
    let top = s.checkpoint_densities.iter().copied().max();
    if let Some(n) = top {
        let best = c
            .checkpoints
            .iter()
            .filter_map(|k| {
                results
                    .get_at("drl", n, Some(k.checkpoint), "detection_ratio")
                    .map(|r| (k, r.estimate.mean))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1));
        if let (Some((k, v)), Some(p)) = (best, results.get("periodic", n, "detection_ratio")) {
            let _ = writeln!(
                md,
                "Figure 8 at {n} vehicles: the best checkpoint is {} ({:.0} s of training) with detection {v:.3} ({} seeds × {} s), against `periodic`'s {:.3} ({} seeds × {} s; {}).\n",
                k.checkpoint,
                k.train_seconds,
                s.checkpoint_seeds.len(),
                s.checkpoint_duration_s,
                p.estimate.mean,
                s.seeds.len(),
                s.duration_s,
                if v > p.estimate.high() { "above periodic's interval" } else if v < p.estimate.low() { "below periodic's interval" } else { "within periodic's interval" }
            );
        }
    }

    md.push_str("## Run times\n\nMean wall seconds per run on this machine (runs in parallel share the cores):\n\n| protocol | ");
    let densities: Vec<usize> = s.densities.clone();
    for n in &densities {
        let _ = write!(md, "{n} | ");
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(densities.len()));
    md.push('\n');
    let mut kinds: Vec<(String, bool)> = PROTOCOLS
        .iter()
        .map(|p| (p.name().to_string(), false))
        .collect();
    kinds.push(("drl".into(), true));
    for (p, ckpt) in kinds {
        let _ = write!(md, "| {p}{} | ", if ckpt { " (checkpoints)" } else { "" });
        for &n in &densities {
            let w: Vec<f64> = timing
                .run_walls
                .iter()
                .filter(|r| r.0 == p && r.1 == n && r.2 == ckpt)
                .map(|r| r.3)
                .collect();
            if w.is_empty() {
                md.push_str("– | ");
            } else {
                let _ = write!(md, "{:.1} | ", w.iter().sum::<f64>() / w.len() as f64);
            }
        }
        md.push('\n');
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(seeds: &[u64], values: &[f64]) -> ResultRow {
        ResultRow {
            protocol: "x".into(),
            vehicles: 50,
            checkpoint: None,
            train_seconds: None,
            metric: "m".into(),
            estimate: Estimate::of(values).unwrap(),
            seeds: seeds.to_vec(),
            values: values.to_vec(),
        }
    }

    #[test]
    fn the_paired_difference_matches_seeds_not_positions() {
        // Seeds 101, 102, 103: a − b = 0.10, 0.11, 0.09 once matched by seed: mean 0.10,
        // s = 0.01, half-width 4.303 · 0.01 / √3 = 0.0248, so the interval is above 0.
        let a = row(&[101, 102, 103], &[0.6, 0.7, 0.8]);
        let b = row(&[103, 101, 102], &[0.71, 0.5, 0.59]);
        let d = paired(&a, &b).unwrap();
        assert_eq!(d.n, 3);
        assert!((d.mean - 0.1).abs() < 1e-9);
        assert!((d.ci95.unwrap() - 0.024_843).abs() < 1e-5, "{d:?}");
        assert!(verdict(&d).starts_with("higher"));
        // Matched by position instead, the differences would be −0.11, 0.2, 0.21: no sign.
        let e = paired(&a, &row(&[101, 102, 103], &[0.71, 0.5, 0.59])).unwrap();
        assert!(verdict(&e).starts_with("not distinguishable"));
    }

    #[test]
    fn channel_loads_fall_in_the_dcc_bands() {
        assert!(psi_band(0.10).starts_with("ψ level 1 band (0.00–0.30)"));
        assert!(psi_band(0.45).starts_with("ψ level 3 band (0.40–0.50)"));
        assert!(psi_band(0.80).starts_with("ψ level 5 band (0.65–1)"));
    }
}
