//! The OBU firmware on a Cortex-M4F (QEMU `mps2-an386`).
//!
//! Built and run by `cargo xtask qemu`. Prints over semihosting and exits through semihosting:
//! status 0 when every scripted state ran, non-zero on any error or panic.
#![no_std]
#![no_main]

mod meter;
mod stack;

use core::fmt::Write;

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hio};

#[entry]
fn main() -> ! {
    stack::paint();
    let status = match run() {
        Ok(()) => debug::EXIT_SUCCESS,
        Err(()) => debug::EXIT_FAILURE,
    };
    debug::exit(status);
    loop {
        cortex_m::asm::bkpt();
    }
}

fn run() -> Result<(), ()> {
    let mut out = hio::hstdout()?;
    let peripherals = cortex_m::Peripherals::take().ok_or(())?;
    let mut meter = meter::Meter::start(peripherals.SYST);
    let cal = meter.calibrate();
    writeln!(
        out,
        "calibration: {} instructions in {} SysTick ticks, {} instructions per tick",
        cal.instructions, cal.ticks, cal.instructions_per_tick
    )
    .map_err(|_| ())?;
    match meter.check_wraps() {
        Ok((instructions, ticks)) => {
            writeln!(out, "wrap check: {instructions} instructions in {ticks} ticks")
        }
        Err((instructions, ticks)) => {
            let _ = writeln!(out, "error: wrap check: {instructions} instructions in {ticks} ticks");
            return Err(());
        }
    }
    .map_err(|_| ())?;
    let t0 = meter.ticks();
    let crc = civs_firmware::crc::crc32(core::hint::black_box(b"123456789"));
    let t1 = meter.ticks();
    writeln!(out, "crc {crc:08x} in {} instructions", meter.instructions(t0, t1)).map_err(|_| ())?;
    writeln!(
        out,
        "stack: {} of {} bytes",
        stack::high_water(),
        stack::capacity()
    )
    .map_err(|_| ())?;
    let _ = meter.stop();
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
