//! Instructions executed on the emulated core, counted with SysTick.
//!
//! QEMU is not cycle-accurate and does not emulate the DWT cycle counter. Run with
//! `-icount shift=N`, every guest instruction advances virtual time by 2^N ns, and SysTick (core
//! clock source) counts at 25 MHz of that virtual time: one SysTick tick is 40 / 2^N instructions
//! (5 at shift = 3, the resolution of every count). Rather than trusting N, [`Meter::calibrate`]
//! times a loop whose instruction count is known from its machine code.
//!
//! The 24-bit counter wraps every 2^24 ticks; the SysTick exception counts wraps, and
//! [`Meter::ticks`] combines wraps and the current value consistently.
//!
//! These are instructions executed on the emulated core — never cycles or milliseconds.

use core::sync::atomic::{AtomicU32, Ordering};

use cortex_m::peripheral::{syst::SystClkSource, SCB, SYST};
use cortex_m_rt::exception;

/// SysTick reload value: the full 24-bit range.
const RELOAD: u32 = 0x00FF_FFFF;

/// Wraps of the SysTick counter since [`Meter::start`].
static WRAPS: AtomicU32 = AtomicU32::new(0);

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// Iterations of the calibration loop; it executes `2 * CALIBRATION_LOOPS` instructions.
const CALIBRATION_LOOPS: u32 = 100_000;

/// Most ticks one SysTick exception (entry, handler, return: about ten instructions) may add.
const WRAP_COST_TICKS: u64 = 4;

/// Iterations of the wrap check: 2 × 50 M instructions are 20 M ticks at 5 per tick, more than
/// the counter's 2^24.
const WRAP_CHECK_LOOPS: u32 = 50_000_000;

/// A running SysTick and its calibration.
pub struct Meter {
    syst: SYST,
    /// Instructions per SysTick tick, from the calibration loop.
    instructions_per_tick: u64,
    /// Ticks one empty measurement reads (back-to-back [`Meter::ticks`] calls).
    overhead_ticks: u64,
}

impl Meter {
    /// Start SysTick on the core clock, full range, with the wrap-counting exception.
    pub fn start(mut syst: SYST) -> Self {
        syst.disable_counter();
        syst.set_clock_source(SystClkSource::Core);
        syst.set_reload(RELOAD);
        syst.clear_current();
        WRAPS.store(0, Ordering::Relaxed);
        syst.enable_interrupt();
        syst.enable_counter();
        // A cleared counter reads 0 until its first clock reloads it (without a wrap or an
        // exception); counting starts from that reload.
        while SYST::get_current() == 0 {}
        Meter {
            syst,
            instructions_per_tick: 0,
            overhead_ticks: 0,
        }
    }

    /// SysTick ticks since [`Meter::start`], wraps included.
    pub fn ticks(&self) -> u64 {
        loop {
            let before = WRAPS.load(Ordering::Relaxed);
            let current = SYST::get_current();
            let pending = SCB::is_pendst_pending();
            let after = WRAPS.load(Ordering::Relaxed);
            // A wrap between the loads, or one not yet counted, makes the pair inconsistent.
            if before == after && !pending {
                return u64::from(before) * (u64::from(RELOAD) + 1) + u64::from(RELOAD - current);
            }
        }
    }

    /// Time the calibration loop; keep the instructions-per-tick ratio it gives.
    pub fn calibrate(&mut self) -> Calibration {
        let start = self.ticks();
        let end = self.ticks();
        self.overhead_ticks = end - start;
        let (instructions, ticks) = self.time_loop(CALIBRATION_LOOPS);
        self.instructions_per_tick = if ticks == 0 {
            0
        } else {
            (instructions + ticks / 2) / ticks
        };
        Calibration {
            instructions,
            ticks,
            instructions_per_tick: self.instructions_per_tick,
        }
    }

    /// Time a loop long enough for the 24-bit counter to wrap at least once; `Ok` with its
    /// `(instructions, ticks)` when the ticks agree with the calibration to one tick plus
    /// [`WRAP_COST_TICKS`] per wrap (a lost or doubled wrap would be 2^24 ticks off).
    pub fn check_wraps(&self) -> Result<(u64, u64), (u64, u64)> {
        let (instructions, ticks) = self.time_loop(WRAP_CHECK_LOOPS);
        let expected = instructions / self.instructions_per_tick.max(1);
        let wraps = ticks / (u64::from(RELOAD) + 1);
        if wraps >= 1 && ticks.abs_diff(expected) <= 1 + WRAP_COST_TICKS * wraps {
            Ok((instructions, ticks))
        } else {
            Err((instructions, ticks))
        }
    }

    /// `(instructions, ticks)` of `iterations` turns of `subs r0, #1; bne 1b` (two instructions
    /// each), less the cost of reading the counter.
    fn time_loop(&self, iterations: u32) -> (u64, u64) {
        let start = self.ticks();
        // SAFETY: a register-only countdown loop; it touches no memory and clobbers only the
        // counter register and the flags.
        unsafe {
            core::arch::asm!(
                "1:",
                "subs {n}, #1",
                "bne 1b",
                n = inout(reg) iterations => _,
                options(nomem, nostack),
            );
        }
        let end = self.ticks();
        (
            2 * u64::from(iterations),
            (end - start).saturating_sub(self.overhead_ticks),
        )
    }

    /// Instructions between two [`Meter::ticks`] readings, less the cost of reading.
    pub fn instructions(&self, start_ticks: u64, end_ticks: u64) -> u64 {
        (end_ticks - start_ticks).saturating_sub(self.overhead_ticks) * self.instructions_per_tick
    }

    /// Give SysTick back (stopped).
    pub fn stop(mut self) -> SYST {
        self.syst.disable_interrupt();
        self.syst.disable_counter();
        self.syst
    }
}

/// Result of [`Meter::calibrate`].
#[derive(Clone, Copy, Debug)]
pub struct Calibration {
    /// Instructions the loop executes.
    pub instructions: u64,
    /// SysTick ticks it took.
    pub ticks: u64,
    /// Their ratio, rounded.
    pub instructions_per_tick: u64,
}
