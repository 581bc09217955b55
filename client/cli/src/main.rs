//! `spade`: the one binary SPADE users run. Errors are printed once, on one line, with exit
//! code 2.

use std::process::ExitCode;

/// sled allocates and frees a node copy on most writes; glibc's allocator made that a third
/// of ingest time. mimalloc ingests 1.66x faster (BENCHMARKS.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use clap::Parser;

fn main() -> ExitCode {
    let cli = match spade_cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(error) => {
            let code = if error.use_stderr() { 2 } else { 0 };
            // clap's own rendering: usage errors name the argument and suggest a fix.
            let _ = error.print();
            return ExitCode::from(code);
        }
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("SPADE_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,sled=off")),
        )
        .with_writer(std::io::stderr)
        .init();
    match spade_cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("spade: error: {error:#}");
            ExitCode::from(2)
        }
    }
}
