//! `civs` — the CIVS simulator's command line (see `civs --help`).

use std::process::ExitCode;

use clap::Parser;

/// mimalloc: per-thread free lists, so the two cores' per-observer and per-tick vectors do not
/// contend for one heap (about 2% off `civs bench sim`; results are unaffected).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let cli = civs_sim::cli::Cli::parse();
    match civs_sim::cli::main(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("civs: error: {}", civs_sim::console::error_report(&e));
            ExitCode::FAILURE
        }
    }
}
