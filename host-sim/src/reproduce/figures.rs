//! The campaign's figures, each as PNG and SVG: Figure 7 (object records versus density),
//! Figures 8 and 9 (detection and PRR versus training time, one panel per density), and the
//! extra figures (PRR versus distance, EAR, channel load, age of information and knowledge per
//! byte versus density). Every point is a mean over seeds with its 95 % interval as an error bar
//! (a band for the horizontal references).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::campaign::PROTOCOLS;
use super::results::Results;
use super::stats::Estimate;

/// A figure's protocol colours, fixed so that every figure reads the same.
fn colour(protocol: &str) -> RGBColor {
    match protocol {
        "periodic" => RGBColor(31, 119, 180),
        "etsi" => RGBColor(255, 127, 14),
        "etsi-lookahead" => RGBColor(44, 160, 44),
        "drl" => RGBColor(214, 39, 40),
        "novelty" => RGBColor(148, 103, 189),
        "random" => RGBColor(127, 127, 127),
        _ => RGBColor(0, 0, 0),
    }
}

/// A line of points with intervals.
struct Series {
    label: String,
    colour: RGBColor,
    points: Vec<(f64, Estimate)>,
}

/// A horizontal reference: a mean with its interval as a band.
struct Reference {
    label: String,
    colour: RGBColor,
    estimate: Estimate,
}

/// One chart panel.
struct Panel {
    caption: String,
    x_label: String,
    y_label: String,
    x_range: (f64, f64),
    series: Vec<Series>,
    references: Vec<Reference>,
}

/// A figure: panels on a grid.
pub struct Figure {
    /// File name without extension.
    pub stem: String,
    /// Its title, drawn above the panels.
    pub title: String,
    panels: Vec<Panel>,
    columns: usize,
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing failed: {e}")
}

impl Figure {
    fn size(&self) -> (u32, u32) {
        let rows = self.panels.len().div_ceil(self.columns).max(1) as u32;
        (560 * self.columns as u32, 40 + 400 * rows)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> anyhow::Result<()> {
        root.fill(&WHITE).map_err(err)?;
        let (top, rest) = root.split_vertically(40);
        top.titled(&self.title, ("sans-serif", 20)).map_err(err)?;
        let rows = self.panels.len().div_ceil(self.columns).max(1);
        let areas = rest.split_evenly((rows, self.columns));
        for (panel, area) in self.panels.iter().zip(areas.iter()) {
            draw_panel(area, panel)?;
        }
        Ok(())
    }

    /// Write `DIR/<stem>.svg` and `DIR/<stem>.png`; their paths.
    pub fn save(&self, dir: &Path) -> anyhow::Result<[PathBuf; 2]> {
        let size = self.size();
        let svg = dir.join(format!("{}.svg", self.stem));
        let png = dir.join(format!("{}.png", self.stem));
        {
            let root = SVGBackend::new(&svg, size).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(err)?;
        }
        {
            let root = BitMapBackend::new(&png, size).into_drawing_area();
            self.draw(&root)?;
            root.present().map_err(err)?;
        }
        Ok([svg, png])
    }
}

fn draw_panel<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, p: &Panel) -> anyhow::Result<()> {
    let mut lows = Vec::new();
    let mut highs = Vec::new();
    for s in &p.series {
        for (_, e) in &s.points {
            lows.push(e.low());
            highs.push(e.high());
        }
    }
    for r in &p.references {
        lows.push(r.estimate.low());
        highs.push(r.estimate.high());
    }
    if lows.is_empty() {
        area.titled(&format!("{}: no data", p.caption), ("sans-serif", 14))
            .map_err(err)?;
        return Ok(());
    }
    let lo = lows.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = highs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = ((hi - lo) * 0.08).max(hi.abs() * 0.02).max(1e-3);
    // Headroom above the data for the legend (upper right), so it hides no point.
    let (y0, y1) = (
        (lo - pad).max(if lo >= 0.0 { 0.0 } else { lo - pad }),
        hi + pad + (hi - lo + pad) * 0.45,
    );
    let (x0, x1) = p.x_range;
    let mut chart = ChartBuilder::on(area)
        .caption(&p.caption, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    for r in &p.references {
        let c = r.colour;
        if r.estimate.ci95.is_some() {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, r.estimate.low()), (x1, r.estimate.high())],
                    c.mix(0.15).filled(),
                )))
                .map_err(err)?;
        }
        chart
            .draw_series(DashedLineSeries::new(
                [(x0, r.estimate.mean), (x1, r.estimate.mean)],
                8,
                5,
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(&r.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    for s in &p.series {
        let c = s.colour;
        chart
            .draw_series(LineSeries::new(
                s.points.iter().map(|(x, e)| (*x, e.mean)),
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(&s.label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        chart
            .draw_series(
                s.points
                    .iter()
                    .map(|(x, e)| Circle::new((*x, e.mean), 3, c.filled())),
            )
            .map_err(err)?;
        // Error bars: the interval as a vertical segment with caps 1 % of the x range wide.
        let cap = (x1 - x0) * 0.01;
        for (x, e) in s.points.iter().filter(|(_, e)| e.ci95.is_some()) {
            let (x, lo, hi) = (*x, e.low(), e.high());
            chart
                .draw_series([
                    PathElement::new([(x, lo), (x, hi)], c.stroke_width(1)),
                    PathElement::new([(x - cap, lo), (x + cap, lo)], c.stroke_width(1)),
                    PathElement::new([(x - cap, hi), (x + cap, hi)], c.stroke_width(1)),
                ])
                .map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 11))
        .draw()
        .map_err(err)?;
    Ok(())
}

fn density_range(results: &Results) -> (f64, f64) {
    let d = &results.campaign.sizes.densities;
    let lo = d.iter().copied().min().unwrap_or(0) as f64;
    let hi = d.iter().copied().max().unwrap_or(1) as f64;
    let pad = ((hi - lo) * 0.08).max(5.0);
    (lo - pad, hi + pad)
}

/// One line per protocol that has a value at any of `at`: `(x, density, metric key)`, each
/// point the mean over seeds of that key at that density (points without a value left out).
fn protocol_lines(results: &Results, at: &[(f64, usize, &str)]) -> Vec<Series> {
    (PROTOCOLS.iter())
        .map(|p| Series {
            label: p.name().to_string(),
            colour: colour(p.name()),
            points: (at.iter())
                .filter_map(|&(x, n, key)| {
                    (results.get(p.name(), n, key)).map(|r| (x, r.estimate.clone()))
                })
                .collect(),
        })
        .filter(|s| !s.points.is_empty())
        .collect()
}

/// `metric` versus density, one line per protocol.
fn versus_density(
    results: &Results,
    stem: &str,
    title: &str,
    metric: &str,
    y_label: &str,
) -> Figure {
    let at: Vec<(f64, usize, &str)> = (results.campaign.sizes.densities.iter())
        .map(|&n| (n as f64, n, metric))
        .collect();
    let series = protocol_lines(results, &at);
    Figure {
        stem: stem.into(),
        title: title.into(),
        panels: vec![Panel {
            caption: format!("town02, mean over seeds, 95 % CI ({metric})"),
            x_label: "connected vehicles".into(),
            y_label: y_label.into(),
            x_range: density_range(results),
            series,
            references: Vec::new(),
        }],
        columns: 1,
    }
}

/// The checkpoint densities, the highest first (Figures 8–9 are "at 200 vehicles").
fn checkpoint_densities(results: &Results) -> Vec<usize> {
    let mut d = results.campaign.sizes.checkpoint_densities.clone();
    d.sort_unstable_by(|a, b| b.cmp(a));
    d
}

/// `metric` versus training time: drl's checkpoints, with periodic, etsi and the shipped drl as
/// horizontal references; one panel per checkpoint density.
fn versus_training(
    results: &Results,
    stem: &str,
    title: &str,
    metric: &str,
    y_label: &str,
) -> Figure {
    let minutes: Vec<(u32, f64)> = results
        .campaign
        .checkpoints
        .iter()
        .map(|c| (c.checkpoint, c.train_seconds / 60.0))
        .collect();
    let max_min = minutes.iter().map(|m| m.1).fold(0.0, f64::max);
    let pad = (max_min * 0.04).max(0.5);
    let panels = checkpoint_densities(results)
        .into_iter()
        .map(|n| {
            let points = minutes
                .iter()
                .filter_map(|&(c, x)| {
                    results
                        .get_at("drl", n, Some(c), metric)
                        .map(|r| (x, r.estimate.clone()))
                })
                .collect();
            let references = [
                ("periodic", "periodic"),
                ("etsi", "etsi"),
                ("drl", "drl (shipped)"),
            ]
            .iter()
            .filter_map(|&(p, label)| {
                results.get(p, n, metric).map(|r| Reference {
                    label: label.into(),
                    colour: if p == "drl" {
                        RGBColor(120, 20, 20)
                    } else {
                        colour(p)
                    },
                    estimate: r.estimate.clone(),
                })
            })
            .collect();
            Panel {
                caption: format!("{n} vehicles"),
                x_label: "training time, minutes (wall)".into(),
                y_label: y_label.into(),
                x_range: (-pad, max_min + pad),
                series: vec![Series {
                    label: "drl checkpoints".into(),
                    colour: colour("drl"),
                    points,
                }],
                references,
            }
        })
        .collect::<Vec<_>>();
    let columns = if panels.len() > 1 { 2 } else { 1 };
    Figure {
        stem: stem.into(),
        title: title.into(),
        panels,
        columns,
    }
}

/// PRR versus distance, one panel per density, one line per protocol.
fn prr_by_distance(results: &Results) -> Figure {
    let bins = results.prr_bins();
    let x1 = bins.iter().map(|b| b.1).fold(0.0, f64::max);
    let panels = results
        .campaign
        .sizes
        .densities
        .iter()
        .rev()
        .map(|&n| Panel {
            caption: format!("{n} vehicles"),
            x_label: "distance to sender, m (bin centre)".into(),
            y_label: "CPM packet reception ratio".into(),
            x_range: (0.0, x1.max(1.0)),
            series: protocol_lines(
                results,
                &(bins.iter())
                    .map(|(a, b, key)| ((a + b) / 2.0, n, key.as_str()))
                    .collect::<Vec<_>>(),
            ),
            references: Vec::new(),
        })
        .collect::<Vec<_>>();
    let columns = if panels.len() > 1 { 2 } else { 1 };
    Figure {
        stem: "prr_vs_distance".into(),
        title: "PRR versus distance (3GPP TR 36.885 bins), town02".into(),
        panels,
        columns,
    }
}

/// Every figure of the campaign.
pub fn all(results: &Results) -> Vec<Figure> {
    let mut figures = vec![
        versus_density(
            results,
            "fig7_objects_per_vehicle_per_s",
            "Figure 7: object records shared in CPMs per vehicle per second",
            "objects_per_vehicle_per_s",
            "object records / vehicle / s",
        ),
        versus_training(
            results,
            "fig8_detection_vs_training",
            "Figure 8: detection ratio within 75 m (per tick) versus training time",
            "detection_ratio",
            "detection ratio (share of objects)",
        ),
        versus_training(
            results,
            "fig8_detection_tracked_vs_training",
            "Figure 8 (1 s memory): detection_ratio_tracked versus training time",
            "detection_ratio_tracked",
            "detection ratio, 1 s memory",
        ),
        versus_training(
            results,
            "fig9_prr_vs_training",
            "Figure 9: packet reception ratio versus training time",
            "packet_reception_ratio",
            "CPM packet reception ratio",
        ),
        prr_by_distance(results),
    ];
    for (stem, title, metric, y) in [
        (
            "detection_vs_density",
            "Detection ratio within 75 m (per tick) versus density",
            "detection_ratio",
            "detection ratio",
        ),
        (
            "detection_tracked_vs_density",
            "Detection ratio with 1 s memory versus density",
            "detection_ratio_tracked",
            "detection ratio, 1 s memory",
        ),
        (
            "prr_vs_density",
            "CPM packet reception ratio versus density",
            "packet_reception_ratio",
            "packet reception ratio",
        ),
        (
            "ear_vs_density",
            "Environmental Awareness Ratio versus density",
            "ear",
            "EAR (share of objects)",
        ),
        (
            "channel_load_vs_density",
            "Channel load versus density",
            "channel_load",
            "mean channel load (busy share, 0–1)",
        ),
        (
            "aoi_vs_density",
            "Age of information of objects known from CPMs",
            "aoi_mean_ms",
            "mean age of information, ms",
        ),
        (
            "knowledge_per_kb_vs_density",
            "Knowledge per byte: detection gained from CPMs per kB/s sent per vehicle",
            "detection_gain_per_kb",
            "detection points per kB/s",
        ),
    ] {
        figures.push(versus_density(results, stem, title, metric, y));
    }
    figures
}
