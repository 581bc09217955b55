//! Times the pieces of opening a store: `cargo run --release -p spade-storage --example
//! open_timing -- <store>`. Prints one line: sled open, migrations check, typed wrap, first
//! revision read, and the total, in milliseconds.

use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let Some(path) = std::env::args_os().nth(1) else {
        return Err("usage: open_timing <store>".into());
    };
    let path = std::path::PathBuf::from(path);
    let started = Instant::now();
    let raw = spade_storage::RawStore::open(&path)?;
    let opened = started.elapsed();
    let applied = spade_migrations::migrate_to(&raw, spade_migrations::latest_version())?;
    let migrated = started.elapsed();
    let store = spade_storage::Store::from_raw(raw)?;
    let wrapped = started.elapsed();
    let revision = store.revision()?;
    let read = started.elapsed();
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    println!(
        "sled_open_ms {:.1} migrations_ms {:.1} from_raw_ms {:.1} revision_ms {:.1} total_ms {:.1} (revision {revision}, steps applied {applied:?})",
        ms(opened),
        ms(migrated - opened),
        ms(wrapped - migrated),
        ms(read - wrapped),
        ms(read)
    );
    Ok(())
}
