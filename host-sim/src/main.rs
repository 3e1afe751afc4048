//! `civs` — the CIVS simulator's command line (see `civs --help`).

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = civs_sim::cli::Cli::parse();
    match civs_sim::cli::main(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("civs: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
