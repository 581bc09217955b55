//! The crash harness (`spade-crash`) against this crate's `spade` binary: cargo builds it for
//! these tests and names it in `CARGO_BIN_EXE_spade`, so the harness never kills a stale build.
//!
//! `SPADE_CRASH_SEED` replays a run's kill schedule and batches; `SPADE_CRASH_CYCLES` sets the
//! cycle count of either test.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use spade_client::Client;
use spade_crash::process::Server;
use spade_crash::workload::Batch;
use tonic::Code;

fn spade() -> &'static Path {
    Path::new(env!("CARGO_BIN_EXE_spade"))
}

fn run_harness(default_cycles: u32) {
    let config = spade_crash::CrashConfig::from_env(spade(), default_cycles).expect("config");
    let report = spade_crash::run(&config).expect("the harness ran");
    eprintln!("{report}");
    assert!(report.is_clean(), "broken promises: see the report above");
    assert_eq!(report.cycles, config.cycles);
}

#[test]
fn acknowledged_writes_survive_sigkill_at_random_moments() {
    run_harness(20);
}

#[test]
#[ignore = "long: 1,000 kill cycles (SPADE_CRASH_CYCLES sets the count)"]
fn acknowledged_writes_survive_a_thousand_sigkills() {
    run_harness(1_000);
}

/// A store that cannot be opened: `spade serve` fails without announcing that it serves it.
#[test]
fn serve_announces_only_a_store_it_has_opened() {
    let folder = tempfile::tempdir().expect("tempdir");
    let not_a_folder = folder.path().join("file");
    std::fs::write(&not_a_folder, b"not a store").expect("write a file");
    let output = Command::new(spade())
        .arg("serve")
        .arg("--db")
        .arg(&not_a_folder)
        .args(["--addr", "127.0.0.1:0"])
        .env_remove("SPADE_LOG")
        .output()
        .expect("run spade serve");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "{stderr}");
    assert!(!stderr.contains("serving"), "{stderr}");
    assert!(
        stderr.contains("cannot") || stderr.contains("error"),
        "{stderr}"
    );
}

/// A tmpfs mounted on a temporary folder, unmounted on drop.
struct Tmpfs {
    folder: tempfile::TempDir,
}

impl Tmpfs {
    /// A tmpfs of `size` (`4m`), if this process may mount one (it needs root).
    fn mount(size: &str) -> Option<Tmpfs> {
        let folder = tempfile::tempdir().ok()?;
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(folder.path())
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|status| status.success());
        mounted.then_some(Tmpfs { folder })
    }

    fn path(&self) -> &Path {
        self.folder.path()
    }

    /// Gives the file system `size`: the operator frees room.
    fn resize(&self, size: &str) {
        let status = Command::new("mount")
            .args(["-o", &format!("remount,size={size}")])
            .arg(self.path())
            .status()
            .expect("run mount");
        assert!(status.success(), "remount with size={size}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.path()).status();
    }
}

/// How long a write on the full disk may take before it counts as unanswered.
const FULL_DISK_CALL: Duration = Duration::from_secs(5);

/// What a full disk did.
struct FullDisk {
    acknowledged: Vec<Batch>,
    /// The batch that met the full disk, and what its writer saw.
    failed: Batch,
    answer: String,
    /// `spade serve` started again on the full disk.
    reopened_full: String,
    /// What the store held of each batch once it reopened with room.
    stored: std::collections::BTreeMap<
        spade_crash::workload::BatchKey,
        spade_crash::workload::Snapshot,
    >,
    check: spade_crash::process::CheckOutcome,
}

impl FullDisk {
    fn whole(&self, batch: &Batch) -> bool {
        self.stored.get(&batch.key) == Some(&batch.content)
    }

    fn absent(&self, batch: &Batch) -> bool {
        self.stored
            .get(&batch.key)
            .is_none_or(|found| found.is_absent())
    }

    fn print(&self) {
        let failed = if self.whole(&self.failed) {
            "whole"
        } else if self.absent(&self.failed) {
            "absent"
        } else {
            "IN PART"
        };
        eprintln!(
            "fault \"full disk\": {} batches acknowledged, then the write saw {}; spade serve on the full disk {}; with room it serves: acknowledged all whole {}, the failed batch {failed}; spade check clean {}",
            self.acknowledged.len(),
            self.answer,
            self.reopened_full,
            self.acknowledged.iter().all(|batch| self.whole(batch)),
            self.check.clean,
        );
    }
}

/// `spade serve` on a 4 MiB tmpfs, written until the file system refuses (ENOSPC), killed,
/// started again on the full disk, and once more after the disk is made larger; `None` where
/// `mount` is refused (it needs root).
fn fill_the_disk() -> Option<FullDisk> {
    let disk = Tmpfs::mount("4m")?;
    let db = disk.path().join("store");
    // The server keeps 1.5 MiB of the 4 MiB free (the default 64 MiB would refuse every write).
    let config_dir = tempfile::tempdir().expect("a folder");
    let config = config_dir.path().join("spade.toml");
    std::fs::write(&config, "[limits]\nmin_free_disk_bytes = 1572864\n").expect("config");
    let with_config = [std::ffi::OsStr::new("--config"), config.as_os_str()];
    let runtime = tokio::runtime::Runtime::new().expect("runtime");
    let full_disk = runtime.block_on(async {
        let mut server = Server::start_with(spade(), &db, &with_config).expect("start spade serve");
        let (addr, _) = server.wait_serving().await.expect("a fresh store opens");
        let client = Client::connect(&format!("http://{addr}"))
            .await
            .expect("connect");
        let (acknowledged, failed, answer) = write_until_refused(&client).await;
        server.kill().expect("kill");

        let mut on_full_disk =
            Server::start_with(spade(), &db, &with_config).expect("start spade serve");
        let reopened_full = match on_full_disk.wait_serving().await {
            Ok(_) => "serves".to_owned(),
            Err(error) => format!("does not open ({})", last_line(&error.to_string())),
        };
        on_full_disk.kill().expect("kill");

        disk.resize("64m");
        let mut server = Server::start_with(spade(), &db, &with_config).expect("start spade serve");
        let (addr, _) = server
            .wait_serving()
            .await
            .expect("the store reopens once there is room");
        let client = Client::connect(&format!("http://{addr}"))
            .await
            .expect("connect");
        let universes: Vec<_> = acknowledged
            .iter()
            .chain([&failed])
            .map(|batch| (batch.key, batch.universe.clone()))
            .collect();
        let stored = spade_crash::verify::read(&client, &universes)
            .await
            .expect("read back");
        server.kill().expect("kill");
        let check = spade_crash::process::check_copy(spade(), &db).expect("spade check");
        FullDisk {
            acknowledged,
            failed,
            answer,
            reopened_full,
            stored,
            check,
        }
    });
    full_disk.print();
    Some(full_disk)
}

/// Writes batches until one is refused or left without an answer: the batches acknowledged,
/// the one that failed, and what its writer saw.
async fn write_until_refused(client: &Client) -> (Vec<Batch>, Batch, String) {
    let mut acknowledged = Vec::new();
    for sequence in 1..=2_000 {
        let batch = Batch::numbered(sequence, 80);
        let mut writer = client.clone();
        let answer = tokio::time::timeout(
            FULL_DISK_CALL,
            writer.scene_graph.apply_batch(batch.request()),
        )
        .await;
        match answer {
            Ok(Ok(_)) => acknowledged.push(batch),
            Ok(Err(status)) => {
                assert!(
                    matches!(
                        status.code(),
                        Code::ResourceExhausted | Code::Unavailable | Code::DataLoss
                    ),
                    "{status}"
                );
                return (acknowledged, batch, format!("{:?}", status.code()));
            }
            Err(_elapsed) => {
                return (
                    acknowledged,
                    batch,
                    format!("no answer in {FULL_DISK_CALL:?}"),
                );
            }
        }
    }
    panic!("2,000 batches fit on a 4 MiB disk");
}

/// A full disk: the batch that would leave less than `min_free_disk_bytes` free is refused
/// RESOURCE_EXHAUSTED before anything is written (without the reserve, the write that met
/// ENOSPC was answered UNAVAILABLE, or never answered); it is never acknowledged. Every
/// acknowledged batch survives, and the store reopens once there is room.
#[test]
fn a_full_disk_loses_no_acknowledged_write_and_the_store_reopens_once_there_is_room() {
    let Some(full_disk) = fill_the_disk() else {
        eprintln!(
            "fault \"full disk\": skipped, this process cannot mount a tmpfs (it needs root)"
        );
        return;
    };
    assert!(
        full_disk
            .acknowledged
            .iter()
            .all(|batch| full_disk.whole(batch)),
        "an acknowledged batch was lost"
    );
}

/// The batch refused at the full disk is not found at all, and `spade check` is clean. Without
/// the reserve, sled 0.34.7 recovered a multi-tree transaction whose log write met ENOSPC in
/// part (its nodes missing, some of its edges and index entries present) in about half the runs.
#[test]
fn a_full_disk_leaves_no_batch_in_part() {
    let Some(full_disk) = fill_the_disk() else {
        eprintln!(
            "fault \"full disk\": skipped, this process cannot mount a tmpfs (it needs root)"
        );
        return;
    };
    let failed = &full_disk.failed;
    assert!(
        full_disk.whole(failed) || full_disk.absent(failed),
        "the batch the full disk cut is stored in part"
    );
    assert!(full_disk.check.clean, "{}", full_disk.check.output);
}

fn last_line(text: &str) -> &str {
    text.trim_end().lines().last().unwrap_or(text)
}
