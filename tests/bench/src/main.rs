//! `spade-bench`: SPADE's benchmark suites (see the library's documentation). Errors are
//! printed once, on one line, with exit code 2.

use std::process::ExitCode;

use clap::Parser;

/// The `spade` binary's allocator, so that the suites time what users run (BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    let args = spade_bench::Args::parse();
    spade_cli::init_logging();
    match spade_bench::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("spade-bench: error: {error:#}");
            ExitCode::from(2)
        }
    }
}
