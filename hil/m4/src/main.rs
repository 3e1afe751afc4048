//! The OBU firmware on a Cortex-M4F (QEMU `mps2-an386`).
//!
//! Built and run by `cargo xtask qemu`, which generates the two assets included below: a model
//! blob from seeded **random** weights (with its f32 section; bring-up only, never results) and a
//! script of wire frames. The image replays the script through `civs-replay` — the same code the
//! host side of the check runs — and prints over semihosting one record per decision (decision,
//! int8 raw and dequantised Q, f32 Q, instructions per stage), then the stack high-water mark.
//! It exits through semihosting: 0 when every state ran, 1 on any error or panic.
#![no_std]
#![no_main]

mod meter;
mod stack;

use core::fmt::Write;

use civs_firmware::config::ObuConfig;
use civs_firmware::policy::Decision;
use civs_firmware::qnet::Plan;
use civs_firmware::tracker::{Tracker, TrackerConfig, TrackerError};
use civs_replay::replay::{self, ReplayInbox};
use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hio};

/// Model blob from seeded random weights, with the f32 section.
static BLOB: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/random-blob.bin"));
/// The scripted ticks, as wire frames.
static SCRIPT: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/script.bin"));

#[entry]
fn main() -> ! {
    stack::paint();
    let status = match hio::hstdout() {
        Ok(mut out) => match run(&mut out) {
            Ok(()) => debug::EXIT_SUCCESS,
            Err(what) => {
                let _ = writeln!(out, "error: {what}");
                debug::EXIT_FAILURE
            }
        },
        Err(()) => debug::EXIT_FAILURE,
    };
    debug::exit(status);
    loop {
        cortex_m::asm::bkpt();
    }
}

/// Adapts the SysTick meter to the replay.
struct Instructions<'m>(&'m meter::Meter);

impl civs_replay::Meter for Instructions<'_> {
    fn now(&mut self) -> u64 {
        self.0.ticks()
    }
    fn elapsed(&self, start: u64, end: u64) -> u64 {
        self.0.instructions(start, end)
    }
}

/// A failure, described for the log.
#[derive(Debug)]
enum Failure {
    Peripherals,
    WrapCheck { instructions: u64, ticks: u64 },
    Blob(civs_firmware::qnet::BlobError),
    NoFloatSection,
    Singleton(&'static str),
    Replay(replay::ReplayError),
    Tracker(TrackerError),
    Output,
}

impl core::fmt::Display for Failure {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Failure::Peripherals => write!(f, "the core peripherals were already taken"),
            Failure::WrapCheck {
                instructions,
                ticks,
            } => write!(
                f,
                "SysTick wrap check: {instructions} instructions read as {ticks} ticks"
            ),
            Failure::Blob(e) => write!(f, "the model blob was refused: {e:?}"),
            Failure::NoFloatSection => write!(f, "the model blob has no f32 section"),
            Failure::Singleton(what) => write!(f, "the static {what} was already taken"),
            Failure::Replay(e) => write!(f, "replay: {e}"),
            Failure::Tracker(e) => write!(f, "tracker: {e}"),
            Failure::Output => write!(f, "semihosting output failed"),
        }
    }
}

impl From<core::fmt::Error> for Failure {
    fn from(_: core::fmt::Error) -> Self {
        Failure::Output
    }
}

fn run(out: &mut hio::HostStream) -> Result<(), Failure> {
    let peripherals = cortex_m::Peripherals::take().ok_or(Failure::Peripherals)?;
    let mut meter = meter::Meter::start(peripherals.SYST);
    let cal = meter.calibrate();
    writeln!(
        out,
        "calibration: {} instructions in {} SysTick ticks, {} instructions per tick",
        cal.instructions, cal.ticks, cal.instructions_per_tick
    )?;
    let (instructions, ticks) =
        meter
            .check_wraps()
            .map_err(|(instructions, ticks)| Failure::WrapCheck {
                instructions,
                ticks,
            })?;
    writeln!(
        out,
        "wrap check: {instructions} instructions in {ticks} ticks"
    )?;

    let t0 = meter.ticks();
    let plan = Plan::from_blob(BLOB).map_err(Failure::Blob)?;
    let load_instructions = meter.instructions(t0, meter.ticks());
    if !plan.has_float() {
        return Err(Failure::NoFloatSection);
    }
    let mut decision = Decision::new(ObuConfig::PAPER, plan);
    decision.set_float_check(true);
    let decision = cortex_m::singleton!(: Decision<'static> = decision)
        .ok_or(Failure::Singleton("Decision"))?;
    let inbox = cortex_m::singleton!(: ReplayInbox = ReplayInbox::new())
        .ok_or(Failure::Singleton("inbox"))?;
    writeln!(
        out,
        "blob: {} bytes validated in {load_instructions} instructions; script: {} bytes",
        BLOB.len(),
        SCRIPT.len()
    )?;
    let init_stack = stack::high_water();

    // Measure the replay's own stack from here on.
    stack::paint();
    let mut instructions = Instructions(&meter);
    let summary =
        replay::run(SCRIPT, decision, inbox, &mut instructions, out).map_err(Failure::Replay)?;
    let replay_stack = stack::high_water();
    writeln!(
        out,
        "stack high_water {} init {init_stack} replay {replay_stack} capacity {}",
        init_stack.max(replay_stack),
        stack::capacity()
    )?;
    writeln!(
        out,
        "end states {} transmits {}",
        summary.states, summary.transmits
    )?;

    run_tracker(out, &mut instructions)?;
    let _ = meter.stop();
    Ok(())
}

/// The tracker (the local environment model) over the script's sensor frames, one line per
/// tick, then its summary with the stack high-water of this part. Kept out of line so that its
/// frame (and the tracker's construction) does not enlarge the replay's.
#[inline(never)]
fn run_tracker(
    out: &mut hio::HostStream,
    instructions: &mut Instructions<'_>,
) -> Result<(), Failure> {
    TrackerConfig::DEFAULT
        .validate()
        .map_err(Failure::Tracker)?;
    let tracker = cortex_m::singleton!(: Tracker = Tracker::with_defaults())
        .ok_or(Failure::Singleton("Tracker"))?;
    stack::paint();
    let tracked =
        civs_replay::tracker::run(SCRIPT, tracker, instructions, out).map_err(Failure::Replay)?;
    writeln!(
        out,
        "tracker summary ticks {} detections {} max_tracks {} instructions {} max {} stack {}",
        tracked.ticks,
        tracked.detections,
        tracked.max_tracks,
        tracked.instructions,
        tracked.max_instructions,
        stack::high_water()
    )?;
    tracker.reset();
    stack::paint();
    let dense =
        civs_replay::tracker::run_dense(tracker, instructions, out).map_err(Failure::Replay)?;
    writeln!(
        out,
        "tracker-dense summary ticks {} detections {} max_tracks {} instructions {} max {} stack {}",
        dense.ticks,
        dense.detections,
        dense.max_tracks,
        dense.instructions,
        dense.max_instructions,
        stack::high_water()
    )?;
    Ok(())
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    if let Ok(mut out) = hio::hstderr() {
        let _ = writeln!(out, "panic: {info}");
    }
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::bkpt();
    }
}
