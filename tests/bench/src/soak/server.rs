//! The soak's server: `spade serve` as a process of its own (this binary's `--soak-server`,
//! which runs exactly what `spade serve --addr 127.0.0.1:0 --metrics-addr 127.0.0.1:0` runs),
//! its resident memory and open file descriptors read from `/proc`, and its metrics endpoint.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use serde::Serialize;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

use crate::meta::proc_kib;

/// How long the server may take to open the store and announce itself.
const START_TIMEOUT: Duration = Duration::from_secs(300);

/// The child's last lines of stderr kept for an error message.
const KEPT_LINES: usize = 20;

/// `--soak-server DIR`: serves the store at `dir` as `spade serve` does, on loopback ports the
/// system picks, until SIGTERM.
///
/// # Errors
/// As `spade serve`.
pub fn serve_child(dir: &Path) -> Result<()> {
    let sources = spade_cli::serve::Sources {
        db: Some(dir),
        addr: Some("127.0.0.1:0"),
        config_file: None,
        metrics_addr: Some(SocketAddr::from(([127, 0, 0, 1], 0))),
    };
    spade_cli::serve::serve(&sources, &spade_cli::args::ServeSecurity::default())
}

/// The server process, and where it answers.
pub(super) struct ServerProcess {
    child: Child,
    /// The gRPC address.
    pub(super) addr: SocketAddr,
    /// The metrics address.
    pub(super) metrics: SocketAddr,
    /// The last lines of its stderr.
    stderr: Arc<Mutex<Vec<String>>>,
}

/// One reading of the server's resources.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Resources {
    /// Seconds since the load started.
    pub at_s: f64,
    /// Resident memory, MiB.
    pub rss_mib: f64,
    /// Open file descriptors.
    pub fds: usize,
}

impl ServerProcess {
    /// Starts the server over the store at `dir` and waits for its serving and metrics lines.
    ///
    /// # Errors
    /// If the process cannot start or ends before it announces both addresses.
    pub(super) fn start(dir: &Path) -> Result<ServerProcess> {
        let exe = std::env::current_exe().context("cannot find the spade-bench binary")?;
        let mut child = Command::new(exe)
            .arg("--soak-server")
            .arg(dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .context("cannot start the soak's server")?;
        let stderr = child.stderr.take().context("the server's stderr")?;
        let kept = Arc::new(Mutex::new(Vec::new()));
        let (found, announced) = std::sync::mpsc::channel();
        let lines = kept.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr)
                .lines()
                .map_while(std::io::Result::ok)
            {
                if let Some(addr) = announced_addr(&line) {
                    let _ = found.send(addr);
                }
                let mut kept = lines
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                if kept.len() == KEPT_LINES {
                    kept.remove(0);
                }
                kept.push(line);
            }
        });
        let deadline = Instant::now() + START_TIMEOUT;
        let mut addrs = Vec::new();
        while addrs.len() < 2 {
            let left = deadline.saturating_duration_since(Instant::now());
            match announced.recv_timeout(left) {
                Ok(addr) => addrs.push(addr),
                Err(_) => {
                    let _ = child.kill();
                    bail!("the soak's server did not start: {}", tail(&kept));
                }
            }
        }
        let (addr, metrics) = match (addrs[0], addrs[1]) {
            (Announced::Grpc(addr), Announced::Metrics(metrics))
            | (Announced::Metrics(metrics), Announced::Grpc(addr)) => (addr, metrics),
            (Announced::Grpc(_), Announced::Grpc(_))
            | (Announced::Metrics(_), Announced::Metrics(_)) => {
                bail!(
                    "the soak's server announced one address twice: {}",
                    tail(&kept)
                )
            }
        };
        Ok(ServerProcess {
            child,
            addr,
            metrics,
            stderr: kept,
        })
    }

    /// The server's resident memory and open descriptors now.
    pub(super) fn resources(&self, at: Duration) -> Resources {
        let pid = self.child.id();
        let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
        let fds = std::fs::read_dir(format!("/proc/{pid}/fd")).map_or(0, Iterator::count);
        Resources {
            at_s: at.as_secs_f64(),
            rss_mib: proc_kib(&status, "VmRSS:").map_or(f64::NAN, |kib| kib / 1024.0),
            fds,
        }
    }

    /// Stops the server with SIGTERM (its graceful shutdown: calls finished, store flushed) and
    /// waits for it; SIGKILL after a minute.
    ///
    /// # Errors
    /// If it does not stop, or stops with a failure.
    pub(super) fn stop(mut self) -> Result<()> {
        let pid = self.child.id().to_string();
        let sent = Command::new("kill").args(["-TERM", &pid]).status();
        if !sent.is_ok_and(|status| status.success()) {
            self.child.kill().context("cannot stop the soak's server")?;
        }
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(status) = self.child.try_wait()? {
                if status.success() {
                    return Ok(());
                }
                bail!(
                    "the soak's server ended with {status}: {}",
                    tail(&self.stderr)
                );
            }
            if Instant::now() > deadline {
                self.child.kill()?;
                bail!("the soak's server did not stop within a minute of SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.child.kill();
        }
    }
}

/// An address the server announced on stderr.
#[derive(Clone, Copy, Debug)]
enum Announced {
    Grpc(SocketAddr),
    Metrics(SocketAddr),
}

/// The address of `spade serve`'s serving line (`spade: serving DB on ADDR (...`) or metrics
/// line (`spade: metrics at http://ADDR/metrics`).
fn announced_addr(line: &str) -> Option<Announced> {
    if let Some(rest) = line.strip_prefix("spade: metrics at http://") {
        return rest
            .trim_end_matches("/metrics")
            .parse()
            .ok()
            .map(Announced::Metrics);
    }
    let rest = line.strip_prefix("spade: serving ")?;
    let (_, after) = rest.rsplit_once(" on ")?;
    let addr = after.split_whitespace().next()?;
    addr.parse().ok().map(Announced::Grpc)
}

fn tail(lines: &Mutex<Vec<String>>) -> String {
    lines
        .lock()
        .map(|lines| lines.join(" | "))
        .unwrap_or_default()
}

/// `spade_rpc_requests_total` by (method, code), and `spade_rpc_duration_seconds`'s sum by
/// (method, code), from the metrics endpoint at `addr`.
#[derive(Clone, Debug, Default)]
pub(crate) struct Scrape {
    pub(super) calls: BTreeMap<(String, String), f64>,
    pub(super) seconds: BTreeMap<(String, String), f64>,
    /// Every other sample without labels (gauges), by name.
    pub(super) plain: BTreeMap<String, f64>,
    /// Every sample, by its series as the text spells it (`name{label="value",...}`).
    pub(crate) samples: BTreeMap<String, f64>,
}

/// Reads the metrics endpoint at `addr`.
///
/// # Errors
/// If it cannot be reached or does not answer 200.
pub(crate) async fn scrape(addr: SocketAddr) -> Result<Scrape> {
    let mut stream = tokio::net::TcpStream::connect(addr)
        .await
        .with_context(|| format!("cannot reach the metrics endpoint at {addr}"))?;
    stream
        .write_all(b"GET /metrics HTTP/1.1\r\nHost: spade\r\nConnection: close\r\n\r\n")
        .await?;
    let mut answer = String::new();
    stream.read_to_string(&mut answer).await?;
    let Some((head, body)) = answer.split_once("\r\n\r\n") else {
        bail!("the metrics endpoint's answer has no body");
    };
    if !head.starts_with("HTTP/1.1 200") {
        bail!(
            "the metrics endpoint answered {}",
            head.lines().next().unwrap_or("")
        );
    }
    Ok(parse(body))
}

/// The samples of Prometheus text that the soak reads.
fn parse(body: &str) -> Scrape {
    let mut scrape = Scrape::default();
    for line in body.lines().filter(|line| !line.starts_with('#')) {
        let Some((series, value)) = line.rsplit_once(' ') else {
            continue;
        };
        let Ok(value) = value.parse::<f64>() else {
            continue;
        };
        scrape.samples.insert(series.to_owned(), value);
        let (name, labels) = series.split_once('{').unwrap_or((series, ""));
        let label = |key: &str| {
            let start = labels.find(&format!("{key}=\""))? + key.len() + 2;
            let end = labels[start..].find('"')? + start;
            Some(labels[start..end].to_owned())
        };
        let key = || Some((label("method")?, label("code")?));
        match name {
            "spade_rpc_requests_total" => {
                if let Some(key) = key() {
                    scrape.calls.insert(key, value);
                }
            }
            "spade_rpc_duration_seconds_sum" => {
                if let Some(key) = key() {
                    scrape.seconds.insert(key, value);
                }
            }
            _ if labels.is_empty() => {
                scrape.plain.insert(name.to_owned(), value);
            }
            _ => {}
        }
    }
    scrape
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_announced_addresses_and_the_metrics_text_are_read() {
        let grpc = announced_addr(
            "spade: serving /tmp/x on 127.0.0.1:4321 (plaintext, no authentication; SIGINT or SIGTERM stops it)",
        );
        assert!(matches!(grpc, Some(Announced::Grpc(addr)) if addr.port() == 4321));
        let metrics = announced_addr("spade: metrics at http://127.0.0.1:9464/metrics");
        assert!(matches!(metrics, Some(Announced::Metrics(addr)) if addr.port() == 9464));
        assert!(announced_addr("spade: stopped; the store is flushed").is_none());

        let scrape = parse(
            "# TYPE spade_rpc_requests_total counter\n\
             spade_rpc_requests_total{method=\"spade.v1.Planner/Plan\",code=\"OK\"} 12\n\
             spade_rpc_duration_seconds_sum{method=\"spade.v1.Planner/Plan\",code=\"OK\"} 0.5\n\
             spade_store_size_bytes 1024\n",
        );
        let key = ("spade.v1.Planner/Plan".to_owned(), "OK".to_owned());
        assert_eq!(scrape.calls.get(&key), Some(&12.0));
        assert_eq!(scrape.seconds.get(&key), Some(&0.5));
        assert_eq!(scrape.plain.get("spade_store_size_bytes"), Some(&1024.0));
    }
}
