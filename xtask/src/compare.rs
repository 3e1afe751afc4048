//! The host twin of the image's replay, and the bit-for-bit comparison of the two.

use anyhow::{bail, Context, Result};

use civs_firmware::config::ObuConfig;
use civs_firmware::policy::Decision;
use civs_replay::record::Record;
use civs_replay::replay::{self, ReplayInbox};
use civs_replay::NoMeter;

/// Replay the script on the host build of the firmware; its record lines.
pub fn host_records(blob: &[u8], script: &[u8]) -> Result<Vec<Record>> {
    let mut decision = Decision::from_blob(ObuConfig::PAPER, blob)
        .map_err(|e| anyhow::anyhow!("the host refuses the random blob: {e:?}"))?;
    decision.set_float_check(true);
    let mut inbox = Box::new(ReplayInbox::new());
    let mut out = String::new();
    replay::run(script, &mut decision, &mut inbox, &mut NoMeter, &mut out)
        .map_err(|e| anyhow::anyhow!("host replay: {e}"))?;
    parse_records(&out, "host replay")
}

/// Every `record` line of `text`, parsed.
pub fn parse_records(text: &str, source: &str) -> Result<Vec<Record>> {
    text.lines()
        .enumerate()
        .filter(|(_, line)| line.starts_with("record "))
        .map(|(n, line)| {
            Record::parse(line)
                .map_err(|e| anyhow::anyhow!("{source}, line {}: {e}: {line}", n + 1))
        })
        .collect()
}

/// How the image's records compare with the host's.
#[derive(Debug, PartialEq)]
pub struct Agreement {
    /// States compared.
    pub states: usize,
    /// States whose f32 Q-values are bit-identical too.
    pub f32_identical: usize,
    /// Largest |f32 Q(image) − f32 Q(host)|.
    pub f32_max_abs_diff: f32,
}

/// `Ok` when both sides decided the same states with bit-identical int8 results.
pub fn compare(image: &[Record], host: &[Record]) -> Result<Agreement> {
    if image.len() != host.len() {
        bail!(
            "the image printed {} records, the host replay {}",
            image.len(),
            host.len()
        );
    }
    if image.is_empty() {
        bail!("no records to compare: the script decided no state");
    }
    let mut agreement = Agreement {
        states: image.len(),
        f32_identical: 0,
        f32_max_abs_diff: 0.0,
    };
    for (i, h) in image.iter().zip(host) {
        if !i.same_int8_decision(h) {
            bail!(
                "state {} differs between image and host:\n  image: {i}\n  host:  {h}",
                h.state
            );
        }
        if i.same_f32(h) {
            agreement.f32_identical += 1;
        }
        if let (Some(a), Some(b)) = (i.q_f32, h.q_f32) {
            for (x, y) in a.iter().zip(&b) {
                agreement.f32_max_abs_diff = agreement.f32_max_abs_diff.max((x - y).abs());
            }
        }
    }
    Ok(agreement)
}

/// The value after `key` on the first line starting with `prefix`.
pub fn field(text: &str, prefix: &str, key: &str) -> Result<u64> {
    let line = text
        .lines()
        .find(|l| l.starts_with(prefix))
        .with_context(|| format!("the image printed no `{prefix}` line"))?;
    let mut words = line.split_whitespace();
    words
        .by_ref()
        .find(|w| *w == key)
        .and_then(|_| words.next())
        .and_then(|v| v.parse().ok())
        .with_context(|| format!("no number after `{key}` in the image's line: {line}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use civs_replay::record::{Cost, Verdict};

    fn record(state: u32, raw: [i32; 2]) -> Record {
        Record {
            state,
            tick: 100 + state,
            psi: 1,
            verdict: if raw[0] > raw[1] {
                Verdict::Transmit
            } else {
                Verdict::Discard
            },
            objects: 0,
            raw,
            q_i8: [raw[0] as f32 * 0.5, raw[1] as f32 * 0.5],
            q_f32: Some([1.0, 2.0]),
            cost: Cost::default(),
        }
    }

    #[test]
    fn identical_records_agree_whatever_the_costs() {
        let host = vec![record(0, [1, 2]), record(1, [5, -3])];
        let mut image = host.clone();
        image[1].cost.forward_i8 = 123_456;
        image[0].q_f32 = Some([1.0, 2.5]);
        let a = compare(&image, &host).unwrap();
        assert_eq!(
            a,
            Agreement {
                states: 2,
                f32_identical: 1,
                f32_max_abs_diff: 0.5
            }
        );
    }

    #[test]
    fn one_accumulator_off_by_one_fails_naming_the_state() {
        let host = vec![record(0, [1, 2]), record(1, [5, -3])];
        let mut image = host.clone();
        image[1].raw[1] = -2;
        let err = compare(&image, &host).unwrap_err().to_string();
        assert!(err.starts_with("state 1 differs"), "{err}");
    }

    #[test]
    fn a_missing_record_or_none_at_all_fails() {
        let host = vec![record(0, [1, 2])];
        assert!(compare(&[], &host).is_err());
        assert!(compare(&[], &[]).is_err());
    }

    #[test]
    fn fields_are_read_from_the_named_line() {
        let text = "blob: 3\nstack high_water 2048 init 1024 replay 2048 capacity 4194296\n";
        assert_eq!(field(text, "stack ", "high_water").unwrap(), 2048);
        assert_eq!(field(text, "stack ", "replay").unwrap(), 2048);
        let calibration =
            "calibration: 200000 instructions in 40001 SysTick ticks, 5 instructions per tick";
        assert_eq!(field(calibration, "calibration:", "ticks,").unwrap(), 5);
        assert!(field(text, "end ", "states").is_err());
        assert!(field(text, "stack ", "missing").is_err());
    }
}
