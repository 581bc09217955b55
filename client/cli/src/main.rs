//! `spade`: the one binary SPADE users run. Errors are printed once, on one line, with exit
//! code 2.

use std::process::ExitCode;

/// sled allocates and frees a node copy on most writes, which glibc's allocator makes a good
/// part of ingest time; mimalloc ingests faster (the storage suite's history,
/// results/2026-12-15-storage/README.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use clap::Parser;

fn main() -> ExitCode {
    quiet_on_closed_stdout();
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
    spade_cli::init_logging();
    match spade_cli::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("spade: error: {error:#}");
            ExitCode::from(2)
        }
    }
}

/// Ends the process quietly, with success, when a print finds stdout closed: the reader of a
/// pipe stopped reading (`spade navigate ... | head -1`), as `yes | head -1` ends `yes`.
/// `println!` panics on that error, and the default hook would print a panic and a backtrace.
/// Stopping here is as safe as a kill: every write this binary has acknowledged or printed is
/// durable already, and sled recovers the rest at the next open.
fn quiet_on_closed_stdout() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied());
        let closed_stdout = message.is_some_and(|message| {
            message.starts_with("failed printing to stdout") && message.contains("os error 32")
        });
        if closed_stdout {
            std::process::exit(0);
        }
        default_hook(info);
    }));
}
