//! `civs plot`: the main metrics of several runs side by side, and PRR versus distance.
//!
//! Reads each run directory's `metrics.json`; draws one bar panel per headline metric (a bar per
//! run) and a line chart of the packet reception ratio per 50 m distance bin (a line per run).
//! SVG or PNG by the output file's extension. A metric a run has no value for (`null` in its
//! `metrics.json`: nothing to measure it on) gets no bar but an "n/a" label, so it cannot pass for
//! a measured 0. The title names what the runs share and lists what differs.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Deserialize;

/// The parts of `metrics.json` the charts use.
#[derive(Clone, Debug, Deserialize)]
pub struct PlottedRun {
    /// Protocol name.
    pub protocol: String,
    /// Map name.
    pub map: String,
    /// Connected vehicles (simulated, in runs that also record `vehicles_configured`).
    pub vehicles: u64,
    /// Detection ratio.
    pub detection_ratio: Option<f64>,
    /// CPM packet reception ratio.
    pub packet_reception_ratio: Option<f64>,
    /// Environmental Awareness Ratio.
    pub ear: Option<f64>,
    /// Object records per vehicle per second.
    pub objects_per_vehicle_per_s: Option<f64>,
    /// CPMs per vehicle per second.
    pub cpms_per_vehicle_per_s: Option<f64>,
    /// Mean channel load.
    pub channel_load: Option<f64>,
    /// PRR per distance bin.
    pub prr_by_distance: Vec<PlottedBin>,
}

/// One PRR distance bin.
#[derive(Clone, Debug, Deserialize)]
pub struct PlottedBin {
    /// Lower edge, metres.
    pub from_m: f64,
    /// Upper edge, metres.
    pub to_m: f64,
    /// PRR in the bin.
    pub prr: Option<f64>,
}

/// Read a run directory's `metrics.json`.
pub fn read_run(dir: &Path) -> anyhow::Result<PlottedRun> {
    let path = dir.join("metrics.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("{} is not a civs metrics.json", path.display()))
}

/// Labels for the runs: the protocol when that tells them apart, else the directory name.
fn labels(runs: &[(PathBuf, PlottedRun)]) -> Vec<String> {
    let mut protocols: Vec<&str> = runs.iter().map(|(_, r)| r.protocol.as_str()).collect();
    protocols.sort_unstable();
    protocols.dedup();
    runs.iter()
        .map(|(dir, r)| {
            if protocols.len() == runs.len() {
                r.protocol.clone()
            } else {
                dir.file_name().map_or_else(
                    || dir.display().to_string(),
                    |n| n.to_string_lossy().into_owned(),
                )
            }
        })
        .collect()
}

/// The distinct values of `field` over the runs, in first-appearance order.
fn distinct<T: PartialEq + ToString>(
    runs: &[(PathBuf, PlottedRun)],
    field: fn(&PlottedRun) -> T,
) -> Vec<String> {
    let mut seen: Vec<T> = Vec::new();
    for (_, run) in runs {
        let value = field(run);
        if !seen.contains(&value) {
            seen.push(value);
        }
    }
    seen.iter().map(ToString::to_string).collect()
}

/// The chart's title: the map and the number of connected vehicles the runs share, or each
/// value when they differ (`town01 / town02`).
pub fn title(runs: &[(PathBuf, PlottedRun)]) -> String {
    let maps = distinct(runs, |r| r.map.clone()).join(" / ");
    let vehicles = distinct(runs, |r| r.vehicles).join(" / ");
    format!("CIVS — {maps}, {vehicles} connected vehicles")
}

/// The label above a bar: the value to three decimals, or "n/a" for a metric without a value.
pub fn bar_label(value: Option<f64>) -> String {
    value.map_or_else(|| "n/a".into(), |v| format!("{v:.3}"))
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Chart the runs in `dirs` into `out` (.svg or .png).
pub fn plot(dirs: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    let runs: Vec<(PathBuf, PlottedRun)> = dirs
        .iter()
        .map(|d| read_run(d).map(|r| (d.clone(), r)))
        .collect::<anyhow::Result<_>>()?;
    if runs.is_empty() {
        bail!("civs plot needs at least one run directory");
    }
    let size = (1200, 900);
    match out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("svg") => draw(&SVGBackend::new(out, size).into_drawing_area(), &runs),
        Some("png") => draw(&BitMapBackend::new(out, size).into_drawing_area(), &runs),
        _ => bail!(
            "--out {}: the chart file must end in .svg or .png",
            out.display()
        ),
    }
    .with_context(|| format!("cannot draw {}", out.display()))
}

type Panel<'a, DB> = DrawingArea<DB, Shift>;

fn draw<DB: DrawingBackend>(
    root: &Panel<'_, DB>,
    runs: &[(PathBuf, PlottedRun)],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let title = title(runs);
    let root = root
        .titled(&title, ("sans-serif", 24))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (top, bottom) = root.split_vertically(520);
    let panels = top.split_evenly((2, 3));
    let names = labels(runs);
    type Getter = fn(&PlottedRun) -> Option<f64>;
    let metrics: [(&str, Getter); 6] = [
        ("detection ratio", |r| r.detection_ratio),
        ("packet reception ratio", |r| r.packet_reception_ratio),
        ("EAR", |r| r.ear),
        ("objects / vehicle / s", |r| r.objects_per_vehicle_per_s),
        ("CPMs / vehicle / s", |r| r.cpms_per_vehicle_per_s),
        ("channel load λs/(γτ)", |r| r.channel_load),
    ];
    for (panel, (name, get)) in panels.iter().zip(metrics) {
        let values: Vec<Option<f64>> = runs.iter().map(|(_, r)| get(r)).collect();
        bars(panel, name, &names, &values).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    prr_lines(&bottom, &names, runs).map_err(|e| anyhow::anyhow!("{e}"))?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

fn bars<DB: DrawingBackend>(
    area: &Panel<'_, DB>,
    title: &str,
    names: &[String],
    values: &[Option<f64>],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let top = values.iter().flatten().copied().fold(0.0, f64::max);
    let y_max = if top > 0.0 { top * 1.15 } else { 1.0 };
    // A segmented range `0..last` has the segments 0, 1, …, last: one per run (a lone run gets
    // an empty neighbour; a range `0..0` would have no width).
    let last = (values.len() as u32).saturating_sub(1).max(1);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d((0..last).into_segmented(), 0.0..y_max)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_label_formatter(&|x| match x {
            SegmentValue::CenterOf(i) => names.get(*i as usize).cloned().unwrap_or_default(),
            _ => String::new(),
        })
        .draw()?;
    for (i, &value) in values.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let i = i as u32;
        if let Some(v) = value {
            chart.draw_series(std::iter::once(Rectangle::new(
                [
                    (SegmentValue::Exact(i), 0.0),
                    (SegmentValue::Exact(i + 1), v),
                ],
                color.filled(),
            )))?;
        }
        // No value: no bar, and the label on the axis says so.
        let v = value.unwrap_or(0.0);
        chart.draw_series(std::iter::once(Text::new(
            bar_label(value),
            (SegmentValue::CenterOf(i), v + y_max * 0.01),
            TextStyle::from(("sans-serif", 12).into_font())
                .pos(Pos::new(HPos::Center, VPos::Bottom)),
        )))?;
    }
    Ok(())
}

fn prr_lines<DB: DrawingBackend>(
    area: &Panel<'_, DB>,
    names: &[String],
    runs: &[(PathBuf, PlottedRun)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let x_max = runs
        .iter()
        .flat_map(|(_, r)| r.prr_by_distance.iter().map(|b| b.to_m))
        .fold(50.0, f64::max);
    let mut chart = ChartBuilder::on(area)
        .caption("CPM packet reception ratio vs distance", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..x_max, 0.0..1.05)?;
    chart
        .configure_mesh()
        .x_desc("sender–receiver distance, m (bin centre)")
        .y_desc("PRR")
        .draw()?;
    for (i, ((_, run), name)) in runs.iter().zip(names).enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let points: Vec<(f64, f64)> = run
            .prr_by_distance
            .iter()
            .filter_map(|b| b.prr.map(|p| (0.5 * (b.from_m + b.to_m), p)))
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(
            points
                .into_iter()
                .map(|p| Circle::new(p, 4, color.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(map: &str, vehicles: u64) -> (PathBuf, PlottedRun) {
        (
            PathBuf::from(format!("runs/{map}-{vehicles}")),
            PlottedRun {
                protocol: "periodic".into(),
                map: map.into(),
                vehicles,
                detection_ratio: None,
                packet_reception_ratio: None,
                ear: None,
                objects_per_vehicle_per_s: None,
                cpms_per_vehicle_per_s: None,
                channel_load: None,
                prr_by_distance: Vec::new(),
            },
        )
    }

    #[test]
    fn the_title_names_what_the_runs_share_and_lists_what_differs() {
        let same = [run("town02", 200), run("town02", 200)];
        assert_eq!(title(&same), "CIVS — town02, 200 connected vehicles");
        let mixed = [run("town02", 50), run("town01", 200), run("town02", 200)];
        assert_eq!(
            title(&mixed),
            "CIVS — town02 / town01, 50 / 200 connected vehicles"
        );
    }

    #[test]
    fn a_missing_value_is_labelled_n_a_and_a_real_zero_keeps_its_number() {
        assert_eq!(bar_label(None), "n/a");
        assert_eq!(bar_label(Some(0.0)), "0.000");
        assert_eq!(bar_label(Some(0.8125)), "0.812");
    }
}
