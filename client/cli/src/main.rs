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
        Err(error) if error.use_stderr() => {
            // clap's message up to its usage hint names the argument and what is wrong with
            // it; it is folded onto one line, like every other error of this binary.
            let rendered = error.to_string();
            let message = rendered
                .split("\n\n")
                .next()
                .unwrap_or("invalid arguments")
                .trim_start_matches("error: ");
            let first = message.split_whitespace().collect::<Vec<_>>().join(" ");
            eprintln!("spade: error: {first} (see `spade --help`)");
            return ExitCode::from(2);
        }
        Err(help_or_version) => {
            let _ = help_or_version.print();
            return ExitCode::SUCCESS;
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
