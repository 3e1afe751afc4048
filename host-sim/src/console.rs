//! What every `civs` command prints besides its results: the machine it ran on, its output on a
//! pipe that may close, and an error with its causes on one line. Below the commands (`cli`,
//! `bench_cmd`, `train_cmd`, `hil`, `reproduce`), which all use it.

use anyhow::Context;

/// The CPU model and core count, from `/proc/cpuinfo` and the OS.
pub fn machine_description() -> String {
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    format!("{cores} cores available, {model}")
}

/// The build a benchmark ran in, for its report: a debug build's figures mean little.
pub fn build_description() -> &'static str {
    if cfg!(debug_assertions) {
        "debug build (use --release)"
    } else {
        "release build"
    }
}

/// Writes `text` to standard output; a closed pipe (`civs bench sim | head -1`) ends the output
/// quietly instead of failing.
pub fn print_out(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        written => written.context("cannot write to standard output"),
    }
}

/// `e` and its causes on one line, as `civs` prints an error: each cause after a `: `, left out
/// where the text before it already ends with it (most of the errors here name their source in
/// their own message, as `cannot read model blob PATH: No such file or directory` does).
pub fn error_report(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        // A cause the text already ends with, after a `: ` (or as all of it).
        let named = out == text || out.ends_with(&format!(": {text}"));
        if !named {
            out.push_str(": ");
            out.push_str(&text);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::error_report;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read model blob m.blob: {source}")]
    struct Named {
        #[source]
        source: std::io::Error,
    }

    #[test]
    fn a_cause_the_message_already_names_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(Named { source: io });
        assert_eq!(
            error_report(&e),
            "cannot read model blob m.blob: No such file"
        );
    }

    #[test]
    fn a_cause_that_only_ends_a_word_of_the_message_is_still_printed() {
        let io = std::io::Error::new(std::io::ErrorKind::TimedOut, "timed out");
        let e = anyhow::Error::new(io).context("SUMO connection timed out");
        assert_eq!(error_report(&e), "SUMO connection timed out: timed out");
    }

    #[test]
    fn a_context_and_a_cause_it_does_not_name_are_joined() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "No such file");
        let e = anyhow::Error::new(Named { source: io }).context("run drl-101");
        assert_eq!(
            error_report(&e),
            "run drl-101: cannot read model blob m.blob: No such file"
        );
    }
}
