//! The tracker's part of `cargo xtask qemu`: the image's `tracker tick` lines against the host
//! twin's, fingerprint by fingerprint, and the instructions per tick.

use anyhow::{bail, Result};
use civs_firmware::tracker::{Tracker, TrackerConfig};
use civs_replay::NoMeter;

/// One `tracker tick` line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackerLine {
    /// The tick.
    pub tick: u32,
    /// Live tracks after it.
    pub tracks: u32,
    /// The tracker's fingerprint after it.
    pub fingerprint: u32,
    /// Instructions of the step (0 on the host).
    pub instructions: u64,
}

/// Parse `LABEL tick T tracks N fingerprint 0xF instr I` (LABEL `tracker` or `tracker-dense`).
pub fn parse_line(line: &str) -> Result<TrackerLine> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let [_label, "tick", tick, "tracks", tracks, "fingerprint", fp, "instr", instr] =
        words.as_slice()
    else {
        bail!("not a tracker tick line: {line}");
    };
    let fp = fp
        .strip_prefix("0x")
        .ok_or_else(|| anyhow::anyhow!("fingerprint without 0x in: {line}"))?;
    Ok(TrackerLine {
        tick: tick.parse()?,
        tracks: tracks.parse()?,
        fingerprint: u32::from_str_radix(fp, 16)?,
        instructions: instr.parse()?,
    })
}

/// Every `LABEL tick` line of `text`.
pub fn parse_lines(text: &str, label: &str) -> Result<Vec<TrackerLine>> {
    let prefix = format!("{label} tick ");
    text.lines()
        .filter(|l| l.starts_with(&prefix))
        .map(parse_line)
        .collect()
}

/// The host twin: the same script, then the dense scene, through the same tracker, as the
/// image runs them; `(script lines, dense lines)`.
pub fn host_lines(script: &[u8]) -> Result<(Vec<TrackerLine>, Vec<TrackerLine>)> {
    let mut tracker = Tracker::new(TrackerConfig::DEFAULT)?;
    let mut out = String::new();
    civs_replay::tracker::run(script, &mut tracker, &mut NoMeter, &mut out)
        .map_err(|e| anyhow::anyhow!("host tracker replay: {e}"))?;
    tracker.reset();
    civs_replay::tracker::run_dense(&mut tracker, &mut NoMeter, &mut out)
        .map_err(|e| anyhow::anyhow!("host dense tracker scene: {e}"))?;
    Ok((
        parse_lines(&out, "tracker")?,
        parse_lines(&out, "tracker-dense")?,
    ))
}

/// What the comparison found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackerAgreement {
    /// Ticks compared, all bit-identical.
    pub ticks: usize,
    /// Mean instructions per tick on the image.
    pub mean_instructions: u64,
    /// Most instructions of one tick.
    pub max_instructions: u64,
    /// Most live tracks.
    pub max_tracks: u32,
}

/// Require the image's lines to equal the host's (all but the instruction counts).
pub fn compare(image: &[TrackerLine], host: &[TrackerLine]) -> Result<TrackerAgreement> {
    if image.is_empty() {
        bail!("the image printed no tracker lines");
    }
    if image.len() != host.len() {
        bail!(
            "the image tracked {} ticks, the host {}",
            image.len(),
            host.len()
        );
    }
    for (i, h) in image.iter().zip(host) {
        if (i.tick, i.tracks, i.fingerprint) != (h.tick, h.tracks, h.fingerprint) {
            bail!(
                "tracker differs at tick {}: image {} tracks fingerprint {:#010x}, host {} tracks \
                 fingerprint {:#010x}",
                i.tick,
                i.tracks,
                i.fingerprint,
                h.tracks,
                h.fingerprint
            );
        }
    }
    let total: u64 = image.iter().map(|l| l.instructions).sum();
    let max_instructions = image.iter().map(|l| l.instructions).max().unwrap_or(0);
    if max_instructions == 0 {
        bail!("the image measured 0 instructions for every tracker step: SysTick is not counting");
    }
    Ok(TrackerAgreement {
        ticks: image.len(),
        mean_instructions: total / image.len() as u64,
        max_instructions,
        max_tracks: image.iter().map(|l| l.tracks).max().unwrap_or(0),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(tick: u32, fp: u32, instr: u64) -> TrackerLine {
        TrackerLine {
            tick,
            tracks: 3,
            fingerprint: fp,
            instructions: instr,
        }
    }

    #[test]
    fn a_line_parses_back() {
        assert_eq!(
            parse_line("tracker tick 103 tracks 3 fingerprint 0x00ab12cd instr 4567").unwrap(),
            TrackerLine {
                tick: 103,
                tracks: 3,
                fingerprint: 0x00ab_12cd,
                instructions: 4567
            }
        );
        assert!(parse_line("tracker tick 103 tracks 3").is_err());
    }

    #[test]
    fn equal_fingerprints_agree_and_give_the_mean_and_max() {
        let image = [line(1, 7, 100), line(2, 8, 121)];
        let host = [line(1, 7, 0), line(2, 8, 0)];
        let a = compare(&image, &host).unwrap();
        assert_eq!(
            (a.ticks, a.mean_instructions, a.max_instructions),
            (2, 110, 121)
        );
    }

    #[test]
    fn one_differing_bit_is_an_error_naming_the_tick() {
        let image = [line(1, 7, 100), line(2, 8, 100)];
        let host = [line(1, 7, 0), line(2, 9, 0)];
        let e = compare(&image, &host).unwrap_err().to_string();
        assert!(e.contains("tick 2"), "{e}");
    }

    #[test]
    fn the_host_twin_tracks_the_scripted_scene_and_every_dense_car() {
        let script = crate::scene::script().unwrap();
        let (lines, dense) = host_lines(&script).unwrap();
        assert_eq!(lines.len(), crate::scene::TICKS as usize);
        assert!(lines.iter().all(|l| l.tracks > 0));
        // 60 cars at constant velocity, jittered by 0.1 m at most: one track each, throughout.
        assert_eq!(dense.len(), civs_replay::tracker::DENSE_TICKS as usize);
        assert!(dense.iter().all(|l| l.tracks == 60), "{dense:?}");
    }
}
