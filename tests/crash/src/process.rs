//! The `spade` processes of a run: `spade serve` started on the store, told from its serving line
//! where it listens, and killed with SIGKILL; `spade check` on a copy of what a kill left.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};

use spade_client::Client;
use tokio::sync::oneshot;

use crate::HarnessError;

/// Lines of a server's stderr kept for the report of a server that does not come up.
const STDERR_LINES: usize = 40;

/// How long a restarted server may take to answer.
const SERVING_TIMEOUT: Duration = Duration::from_secs(60);

/// A running `spade serve`.
pub struct Server {
    child: Child,
    started: Instant,
    serving_line: Option<oneshot::Receiver<SocketAddr>>,
    stderr: Arc<Mutex<VecDeque<String>>>,
}

impl Server {
    /// Starts `spade serve` on `db`, listening on a free loopback port.
    ///
    /// # Errors
    /// [`HarnessError::Io`] if the process does not start.
    pub fn start(spade: &Path, db: &Path) -> Result<Server, HarnessError> {
        Server::start_with(spade, db, &[])
    }

    /// Starts `spade serve` on `db` as [`Server::start`], with `extra` arguments after the
    /// harness's own (`--config FILE`).
    ///
    /// # Errors
    /// [`HarnessError::Io`] if the process does not start.
    pub fn start_with(
        spade: &Path,
        db: &Path,
        extra: &[&std::ffi::OsStr],
    ) -> Result<Server, HarnessError> {
        let started = Instant::now();
        let mut child = Command::new(spade)
            .arg("serve")
            .arg("--db")
            .arg(db)
            .args(["--addr", "127.0.0.1:0"])
            .args(extra)
            .env_remove("SPADE_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| HarnessError::io(format!("start {}", spade.display()), source))?;
        let stderr = Arc::new(Mutex::new(VecDeque::new()));
        let (serving, serving_line) = oneshot::channel();
        if let Some(pipe) = child.stderr.take() {
            let lines = stderr.clone();
            std::thread::spawn(move || read_stderr(pipe, &lines, serving));
        }
        Ok(Server {
            child,
            started,
            serving_line: Some(serving_line),
            stderr,
        })
    }

    /// Waits until the server answers a call: its address, and the time from its start.
    ///
    /// # Errors
    /// [`HarnessError::NotServing`] with the server's last lines if it exits or does not answer
    /// within [`SERVING_TIMEOUT`].
    pub async fn wait_serving(&mut self) -> Result<(SocketAddr, Duration), HarnessError> {
        let deadline = self.started + SERVING_TIMEOUT;
        let not_serving = |server: &Server, why: &str| HarnessError::NotServing {
            why: why.to_owned(),
            stderr: server.stderr_tail(),
        };
        let Some(serving_line) = self.serving_line.take() else {
            return Err(not_serving(self, "waited for twice"));
        };
        let addr =
            match tokio::time::timeout_at(tokio::time::Instant::from_std(deadline), serving_line)
                .await
            {
                Ok(Ok(addr)) => addr,
                Ok(Err(_closed)) => return Err(not_serving(self, "exited before serving")),
                Err(_elapsed) => return Err(not_serving(self, "no serving line in time")),
            };
        loop {
            if let Ok(mut client) = Client::connect(&format!("http://{addr}")).await
                && client
                    .store
                    .get_revision(spade_client::v1::GetRevisionRequest {})
                    .await
                    .is_ok()
            {
                return Ok((addr, self.started.elapsed()));
            }
            if Instant::now() >= deadline {
                return Err(not_serving(self, "serving line, but no answer in time"));
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    }

    /// Kills the server with SIGKILL and waits for it to be gone.
    ///
    /// # Errors
    /// [`HarnessError::Io`] if it cannot be killed or waited for.
    pub fn kill(mut self) -> Result<(), HarnessError> {
        // Child::kill is SIGKILL on Unix: no handler runs, nothing is flushed.
        self.child
            .kill()
            .map_err(|source| HarnessError::io("kill the server", source))?;
        self.child
            .wait()
            .map_err(|source| HarnessError::io("wait for the killed server", source))?;
        Ok(())
    }

    fn stderr_tail(&self) -> String {
        let lines = self.stderr.lock().unwrap_or_else(PoisonError::into_inner);
        lines.iter().cloned().collect::<Vec<_>>().join("\n")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        // A run that fails midway leaves no server behind.
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Keeps the last lines of the server's stderr; sends the address of its serving line
/// (`spade: serving DIR on ADDR (...)`).
fn read_stderr(
    pipe: std::process::ChildStderr,
    lines: &Mutex<VecDeque<String>>,
    serving: oneshot::Sender<SocketAddr>,
) {
    let mut serving = Some(serving);
    for line in BufReader::new(pipe).lines() {
        let Ok(line) = line else {
            return;
        };
        if line.starts_with("spade: serving ")
            && let Some(addr) = serving_addr(&line)
            && let Some(sender) = serving.take()
        {
            let _ = sender.send(addr);
        }
        let mut kept = lines.lock().unwrap_or_else(PoisonError::into_inner);
        if kept.len() == STDERR_LINES {
            kept.pop_front();
        }
        kept.push_back(line);
    }
}

fn serving_addr(line: &str) -> Option<SocketAddr> {
    let (_, tail) = line.rsplit_once(" on ")?;
    let (addr, _) = tail.split_once(' ')?;
    addr.parse().ok()
}

/// What `spade check` said of a store.
pub struct CheckOutcome {
    pub clean: bool,
    pub output: String,
}

/// Runs `spade check` on a copy of the store at `db` (the store as a kill left it: the next
/// server recovers the original), and removes the copy.
///
/// # Errors
/// [`HarnessError::Io`] if the copy or the process fails to run.
pub fn check_copy(spade: &Path, db: &Path) -> Result<CheckOutcome, HarnessError> {
    let copy = db.with_extension("check");
    let _ = std::fs::remove_dir_all(&copy);
    copy_dir(db, &copy).map_err(|source| HarnessError::io("copy the store", source))?;
    let output = Command::new(spade)
        .arg("check")
        .arg("--db")
        .arg(&copy)
        .env_remove("SPADE_LOG")
        .output()
        .map_err(|source| HarnessError::io("run spade check", source))?;
    let _ = std::fs::remove_dir_all(&copy);
    Ok(CheckOutcome {
        clean: output.status.success(),
        output: format!(
            "{}{}",
            String::from_utf8_lossy(&output.stdout),
            String::from_utf8_lossy(&output.stderr)
        ),
    })
}

/// Copies the folder `from` to `to`, recursively.
///
/// # Errors
/// The first file that cannot be read or written.
pub fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from)? {
        let entry = entry?;
        let target: PathBuf = to.join(entry.file_name());
        if entry.file_type()?.is_dir() {
            copy_dir(&entry.path(), &target)?;
        } else {
            std::fs::copy(entry.path(), target)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::serving_addr;

    #[test]
    fn the_serving_line_gives_the_address() {
        let line = "spade: serving /tmp/a on b on 127.0.0.1:4321 (SIGINT or SIGTERM stops it)";
        assert_eq!(
            serving_addr(line).map(|addr| addr.port()),
            Some(4321),
            "{line}"
        );
    }
}
