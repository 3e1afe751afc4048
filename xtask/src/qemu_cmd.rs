//! `cargo xtask qemu`: assets → image → QEMU → host twin → comparison → budget → one summary line.

use std::path::Path;
use std::time::Duration;

use anyhow::{bail, Result};
use civs_replay::record::{Record, Verdict};

use crate::{assets, budget, compare, elf_size, image, qemu, scene, tools, tracker_check};

/// How long the image may run on QEMU (it needs about a second).
const QEMU_TIMEOUT: Duration = Duration::from_secs(120);

/// Everything the closing line reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Summary {
    /// States compared, all bit-identical (the line is printed only then).
    pub states: usize,
    /// Mean instructions of one int8 forward pass on the emulated core.
    pub instructions_per_pass: u64,
    /// Flash bytes (text + rodata, vector table included).
    pub flash: u64,
    /// Static RAM bytes (data + bss).
    pub ram: u64,
    /// Stack high-water mark, bytes, by painting.
    pub stack: u64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "qemu summary: {} states checked, decisions and int8 Q bit-identical: match; {} \
             instructions (emulated core) per int8 forward pass; flash {} B (text+rodata), \
             static RAM {} B (data+bss), stack high-water {} B (painted); within budget",
            self.states, self.instructions_per_pass, self.flash, self.ram, self.stack
        )
    }
}

/// `(mean, min, max)` instructions of the int8 forward pass over the records.
pub fn forward_i8_instructions(records: &[Record]) -> Result<(u64, u64, u64)> {
    let counts: Vec<u64> = records.iter().map(|r| r.cost.forward_i8).collect();
    let (Some(&lo), Some(&hi)) = (counts.iter().min(), counts.iter().max()) else {
        bail!("no records, so no int8 forward pass was measured");
    };
    if lo == 0 {
        bail!(
            "the image measured 0 instructions for an int8 forward pass: SysTick is not counting"
        );
    }
    Ok((counts.iter().sum::<u64>() / counts.len() as u64, lo, hi))
}

/// Run the whole check from the workspace root.
pub fn run(root: &Path) -> Result<()> {
    let tools = tools::cross_tools()?;
    let target_dir = root.join("target/cortex-m");
    let assets_dir = target_dir.join("assets");
    let assets = assets::generate(&assets_dir)?;
    println!(
        "xtask qemu: {} ({} B, with f32 section), script of {} ticks ({} B)",
        assets.origin,
        assets.blob.len(),
        scene::TICKS,
        assets.script.len()
    );
    let elf = image::build(root, &tools, &assets_dir, &target_dir)?;
    let run = qemu::run(&tools.qemu, &elf, QEMU_TIMEOUT)?;
    print!("{}", run.stdout);
    eprint!("{}", run.stderr);

    // SysTick runs at 25 MHz of virtual time and an instruction takes 2^shift ns.
    let per_tick = compare::field(&run.stdout, "calibration:", "ticks,")?;
    let expected = 40 >> qemu::ICOUNT_SHIFT;
    if per_tick != expected {
        bail!(
            "the image calibrated {per_tick} instructions per SysTick tick, not the {expected} \
             that -icount shift={} gives",
            qemu::ICOUNT_SHIFT
        );
    }
    let image_records = compare::parse_records(&run.stdout, "image output")?;
    let host_records = compare::host_records(&assets.blob, &assets.script)?;
    let agreement = compare::compare(&image_records, &host_records)?;
    let (host_script, host_dense) = tracker_check::host_lines(&assets.script)?;
    let tracker = tracker_check::compare(
        &tracker_check::parse_lines(&run.stdout, "tracker")?,
        &host_script,
    )?;
    let dense = tracker_check::compare(
        &tracker_check::parse_lines(&run.stdout, "tracker-dense")?,
        &host_dense,
    )?;
    let tracker_stack = compare::field(&run.stdout, "tracker summary", "stack")?.max(
        compare::field(&run.stdout, "tracker-dense summary", "stack")?,
    );
    println!(
        "xtask qemu: tracker bit-identical on the script's {} ticks and the dense scene's {} \
         (state and covariance fingerprints); instructions (emulated core) per tick: script \
         mean {} max {} (up to {} tracks), dense scene of {} cars mean {} max {} ({} tracks); \
         stack {tracker_stack} B",
        tracker.ticks,
        dense.ticks,
        tracker.mean_instructions,
        tracker.max_instructions,
        tracker.max_tracks,
        civs_replay::tracker::DENSE_CARS,
        dense.mean_instructions,
        dense.max_instructions,
        dense.max_tracks,
    );
    let states = compare::field(&run.stdout, "end ", "states")?;
    if states != image_records.len() as u64 {
        bail!(
            "the image says it decided {states} states but printed {}",
            image_records.len()
        );
    }
    let transmits = image_records
        .iter()
        .filter(|r| r.verdict == Verdict::Transmit)
        .count();
    let (per_pass, lo, hi) = forward_i8_instructions(&image_records)?;
    // The deepest of the replay's and the tracker's runs (each painted afresh).
    let stack = compare::field(&run.stdout, "stack ", "high_water")?.max(tracker_stack);
    let footprint = elf_size::footprint(&elf)?;
    let budget_path = root.join("hil/m4/budget.toml");
    let measured = budget::Measured {
        flash: footprint.flash,
        ram: footprint.ram,
        stack,
    };
    budget::check(&budget::load(&budget_path)?, &measured, &budget_path)?;
    println!(
        "xtask qemu: int8 forward pass {lo}..{hi} instructions over the states; f32 Q \
         bit-identical on {}/{} states (max |diff| {:e}); {transmits} Transmit, {} Discard",
        agreement.f32_identical,
        agreement.states,
        agreement.f32_max_abs_diff,
        agreement.states - transmits,
    );
    let mean = |f: fn(&Record) -> u64| {
        image_records.iter().map(f).sum::<u64>() / image_records.len() as u64
    };
    println!(
        "xtask qemu: mean instructions per stage: projection {}, ψ {}, forward int8 {per_pass}, \
         forward f32 {}",
        mean(|r| r.cost.projection),
        mean(|r| r.cost.psi),
        mean(|r| r.cost.forward_f32),
    );
    let summary = Summary {
        states: agreement.states,
        instructions_per_pass: per_pass,
        flash: footprint.flash,
        ram: footprint.ram,
        stack,
    };
    println!("{summary}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use civs_replay::record::Cost;

    fn with_forward(n: u64) -> Record {
        Record {
            state: 0,
            tick: 0,
            psi: 1,
            verdict: Verdict::Discard,
            objects: 0,
            raw: [0, 1],
            q_i8: [0.0, 1.0],
            q_f32: None,
            cost: Cost {
                forward_i8: n,
                ..Cost::default()
            },
        }
    }

    #[test]
    fn mean_min_max_of_the_forward_pass() {
        let records = [with_forward(100), with_forward(110), with_forward(121)];
        assert_eq!(forward_i8_instructions(&records).unwrap(), (110, 100, 121));
    }

    #[test]
    fn an_unmeasured_pass_or_no_record_is_an_error() {
        assert!(forward_i8_instructions(&[with_forward(5), with_forward(0)]).is_err());
        assert!(forward_i8_instructions(&[]).is_err());
    }

    #[test]
    fn the_summary_line_reads_as_documented() {
        let s = Summary {
            states: 32,
            instructions_per_pass: 7_956_805,
            flash: 1,
            ram: 2,
            stack: 3,
        };
        assert_eq!(
            s.to_string(),
            "qemu summary: 32 states checked, decisions and int8 Q bit-identical: match; 7956805 \
             instructions (emulated core) per int8 forward pass; flash 1 B (text+rodata), static \
             RAM 2 B (data+bss), stack high-water 3 B (painted); within budget"
        );
    }
}
