//! Stack high-water mark by painting.
//!
//! [`paint`] fills the free stack — from cortex-m-rt's `_stack_end` (the end of `.uninit`, the
//! lowest address the stack may reach) up to a guard below the current stack pointer — with
//! [`PAINT`]. [`high_water`] later scans upwards from `_stack_end` for the first word that is no
//! longer the pattern: everything above it was touched at some point, so `_stack_start` minus that
//! address is the deepest the stack has been (a word that happens to be written with the pattern
//! itself would be missed; with this pattern that needs a store of exactly 0xDEAD_C0DE).

use core::ptr::{addr_of, read_volatile, write_volatile};

/// The paint pattern.
pub const PAINT: u32 = 0xDEAD_C0DE;

/// Bytes left unpainted below the stack pointer, so painting never touches the frame of
/// [`paint`] itself (it calls nothing and keeps its few locals in registers or above SP).
const GUARD_BYTES: usize = 256;

extern "C" {
    /// Top of the stack (initial SP), from cortex-m-rt's `link.x`.
    static _stack_start: u32;
    /// Lowest stack address (end of `.bss` / `.uninit`), from cortex-m-rt's `link.x`.
    static _stack_end: u32;
}

fn stack_top() -> usize {
    // Only the address of the linker symbol is taken, never its value.
    addr_of!(_stack_start) as usize
}

fn stack_bottom() -> usize {
    addr_of!(_stack_end) as usize
}

/// Size of the stack region in bytes (top minus bottom).
pub fn capacity() -> usize {
    stack_top() - stack_bottom()
}

/// Paint the unused stack below the current stack pointer.
#[inline(never)]
pub fn paint() {
    let sp = cortex_m::register::msp::read() as usize;
    let end = (sp - GUARD_BYTES) & !3;
    let mut addr = stack_bottom();
    while addr < end {
        // SAFETY: `addr` lies between the end of the statics and a guard below the live stack,
        // memory that no object occupies (cortex-m-rt places nothing there: there is no heap).
        unsafe { write_volatile(addr as *mut u32, PAINT) };
        addr += 4;
    }
}

/// Deepest stack use since [`paint`], in bytes below `_stack_start`.
pub fn high_water() -> usize {
    let mut addr = stack_bottom();
    let top = stack_top();
    while addr < top {
        // SAFETY: `addr` is a word-aligned address inside the stack region.
        if unsafe { read_volatile(addr as *const u32) } != PAINT {
            break;
        }
        addr += 4;
    }
    top - addr
}
