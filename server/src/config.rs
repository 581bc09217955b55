//! The server's configuration: where the store is, where to listen, and the limits that keep one
//! client from starving the others. Read from a TOML file (`spade serve --config FILE`); every
//! field has a default, and unknown fields are refused so that a typo is not silently ignored.
//!
//! ```toml
//! addr = "127.0.0.1:50051"
//!
//! [limits]
//! max_batch_ops = 10000
//! max_navigations = 64
//! navigation_idle_timeout_ms = 60000
//! max_inflight_bytes = 268435456
//!
//! [security]
//! tls_cert = "/etc/spade/server.pem"
//! tls_key = "/etc/spade/server.key"
//! tokens_file = "/etc/spade/tokens"
//!
//! [operations]
//! metrics_addr = "127.0.0.1:9464"
//! scrub_every_s = 86400
//! ```

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::{Result, ServerError};

/// The address `spade serve` listens on by default: loopback only. Serving other hosts is a
/// deliberate choice (`--addr 0.0.0.0:50051`).
pub const DEFAULT_ADDR: &str = "127.0.0.1:50051";

/// Everything [`crate::serve`] needs.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// The store's folder.
    pub db: PathBuf,
    /// Where to listen (the CLI binds it; [`crate::serve`] takes a bound listener).
    pub addr: SocketAddr,
    /// Limits.
    pub limits: Limits,
    /// TLS, bearer tokens, and whether serving other hosts without them is allowed.
    pub security: Security,
    /// The metrics port and the background scrub.
    pub operations: Operations,
}

/// What operations run beside the service (`[operations]` in the config file).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Operations {
    /// Where to serve Prometheus metrics (`GET /metrics`, plain HTTP, no authentication: bind it
    /// where only the scraper reaches); none by default.
    #[serde(deserialize_with = "metrics_addr")]
    pub metrics_addr: Option<SocketAddr>,
    /// How often the background scrub reads every record of the store, seconds; 0 turns it off.
    pub scrub_every_s: u64,
    /// The background scrub's pace, bytes read per second, so that it never competes with the
    /// calls it runs beside.
    pub scrub_bytes_per_s: u64,
}

impl Default for Operations {
    fn default() -> Operations {
        Operations {
            metrics_addr: None,
            scrub_every_s: 24 * 60 * 60,
            scrub_bytes_per_s: 32 * 1024 * 1024,
        }
    }
}

/// `operations.metrics_addr`, with a message that names it and shows an address.
fn metrics_addr<'de, D: serde::Deserializer<'de>>(
    deserializer: D,
) -> std::result::Result<Option<SocketAddr>, D::Error> {
    let text = String::deserialize(deserializer)?;
    text.parse().map(Some).map_err(|_| {
        serde::de::Error::custom(format!(
            "operations.metrics_addr `{text}` is not an address such as 127.0.0.1:9464"
        ))
    })
}

impl Operations {
    /// Checks that the settings are usable.
    ///
    /// # Errors
    /// [`ServerError::Config`] for a scrub pace of 0.
    pub fn validate(&self) -> Result<()> {
        if self.scrub_bytes_per_s == 0 {
            return Err(ServerError::Config {
                reason: "operations.scrub_bytes_per_s must be > 0 (scrub_every_s = 0 turns the \
                         scrub off)"
                    .to_owned(),
            });
        }
        Ok(())
    }
}

/// Bounds on what one request or one client may ask of the server.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// The largest request or response message, bytes (gRPC's default is 4 MiB).
    pub max_message_bytes: usize,
    /// The most operations in one `ApplyBatch`: sled holds readers up while a transaction
    /// commits, the longer the larger the batch, so large imports go in several batches.
    pub max_batch_ops: usize,
    /// The most concurrent HTTP/2 streams per client connection.
    pub max_concurrent_streams: u32,
    /// The most navigation streams open at once, over all clients.
    pub max_navigations: usize,
    /// The most points in one obstruction report.
    pub max_points_per_report: usize,
    /// The largest obstacle box or region, metres along any axis.
    pub max_obstacle_extent_m: f64,
    /// The most voxels (0.2 m) an obstacle report or cleared region may touch: those of its
    /// bounds grown on every side by the robot's reach, which its collision checks may read.
    /// What an obstacle costs follows them (a large robot reaches far), not the box alone.
    pub max_obstacle_voxels: u64,
    /// The longest pose edge an obstacle report considers, metres: edges are found from the poses
    /// within this distance of the obstacle.
    pub max_pose_edge_m: f64,
    /// The time a plan or a write may take when the client set no deadline (`grpc-timeout`),
    /// milliseconds. A write whose deadline passed before its commit is not committed.
    pub default_timeout_ms: u64,
    /// The most work a plan's alternatives may ask for: Yen's k (`alternatives + 1`) times the
    /// targets of the map, each Yen iteration being about a search of the target graph per
    /// target of the route before it.
    pub max_yen_work: u64,
    /// The most nodes a radius query may find (`NodesWithinRadius` before its page is cut,
    /// the poses near an obstacle report): each is found, sorted, and for an obstacle its
    /// edges read.
    pub max_radius_results: usize,
    /// The most nodes a query may scan to fill one page (`FindByLayer`, `FindByClass`).
    pub max_nodes_scanned: usize,
    /// How long a navigation stream may go without a message from its client, milliseconds:
    /// then it is closed (RESOURCE_EXHAUSTED) and its slot freed for another robot.
    pub navigation_idle_timeout_ms: u64,
    /// The most bytes of request messages in flight at once over all clients (batches and
    /// obstacle reports, counted by their encoded size while they are converted and applied);
    /// a request waits for room until its deadline. At least `max_message_bytes`.
    pub max_inflight_bytes: usize,
    /// Bytes a batch must leave free on the store's disk (its encoded size three times over
    /// counted as used): a write that would leave less is refused `RESOURCE_EXHAUSTED` before
    /// anything is written. 0 keeps none.
    pub min_free_disk_bytes: u64,
    /// The largest file `Store.Import` takes, bytes (over it: RESOURCE_EXHAUSTED, nothing
    /// written). The parsed graph takes several times the file in memory while it is mapped.
    pub max_import_bytes: u64,
    /// The most spade plans that run at once on the async workers that took them rather than
    /// on the blocking pool (two thread hand-offs fewer per plan). Unset: one fewer than the
    /// workers, and never more than that, so one worker always stays free for I/O; 0 sends
    /// every plan to the blocking pool.
    pub plans_on_workers: Option<usize>,
}

/// Voxels an obstacle report may touch by default: a 30 m box (the largest by default) for a
/// robot of up to about 11.5 m radius. What its checks read grows with the cube of the robot's
/// reach: the handler test `obstacle_reports_cost_under_50_ms_of_cpu_at_every_radius` times it.
const DEFAULT_MAX_OBSTACLE_VOXELS: u64 = 20_000_000;

impl Default for Limits {
    fn default() -> Limits {
        Limits {
            max_message_bytes: 16 * 1024 * 1024,
            max_batch_ops: 10_000,
            max_concurrent_streams: 256,
            max_navigations: 64,
            max_points_per_report: 100_000,
            max_obstacle_extent_m: 30.0,
            max_obstacle_voxels: DEFAULT_MAX_OBSTACLE_VOXELS,
            max_pose_edge_m: 60.0,
            default_timeout_ms: 30_000,
            max_yen_work: 16_000,
            max_radius_results: 100_000,
            max_nodes_scanned: 1_000_000,
            navigation_idle_timeout_ms: 60_000,
            max_inflight_bytes: 256 * 1024 * 1024,
            min_free_disk_bytes: 64 * 1024 * 1024,
            max_import_bytes: 1024 * 1024 * 1024,
            plans_on_workers: None,
        }
    }
}

/// The file's shape: every field optional.
#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct ConfigFile {
    db: Option<PathBuf>,
    addr: Option<String>,
    limits: Limits,
    security: Security,
    operations: Operations,
}

impl Config {
    /// The defaults for a store at `db`.
    ///
    /// # Panics
    /// Never: [`DEFAULT_ADDR`] is a valid address (checked by a test).
    pub fn new(db: &Path) -> Config {
        Config {
            db: db.to_owned(),
            addr: DEFAULT_ADDR
                .parse()
                .unwrap_or_else(|_| SocketAddr::from(([127, 0, 0, 1], 50051))),
            limits: Limits::default(),
            security: Security::default(),
            operations: Operations::default(),
        }
    }

    /// Reads a TOML config file; `db` and `addr` given here win over the file's.
    ///
    /// # Errors
    /// [`ServerError::Config`] for a file that cannot be read or parsed (naming the line and the
    /// field), a bad address, no store folder at all, or a limit out of bounds.
    pub fn load(file: Option<&Path>, db: Option<&Path>, addr: Option<&str>) -> Result<Config> {
        let parsed = match file {
            None => ConfigFile::default(),
            Some(path) => {
                let text = std::fs::read_to_string(path).map_err(|error| ServerError::Config {
                    reason: format!("cannot read {}: {error}", path.display()),
                })?;
                toml::from_str(&text).map_err(|error| ServerError::Config {
                    reason: format!("{}: {}", path.display(), one_line(&text, &error)),
                })?
            }
        };
        let Some(db) = db.map(Path::to_owned).or(parsed.db) else {
            return Err(ServerError::Config {
                reason: "no store folder: give --db DIR or `db` in the config file".to_owned(),
            });
        };
        let addr_text = addr.map(str::to_owned).or(parsed.addr);
        let addr = match addr_text {
            None => Config::new(&db).addr,
            Some(text) => text.parse().map_err(|_| ServerError::Config {
                reason: format!("addr `{text}` is not an address such as 127.0.0.1:50051"),
            })?,
        };
        let config = Config {
            db,
            addr,
            limits: parsed.limits,
            security: parsed.security,
            operations: parsed.operations,
        };
        config.limits.validate()?;
        config.security.validate()?;
        config.operations.validate()?;
        Ok(config)
    }
}

/// A TOML error on one line: its message and where (`line 3, column 1`).
fn one_line(text: &str, error: &toml::de::Error) -> String {
    let message = error
        .message()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    match error.span() {
        Some(span) => {
            let before = text.get(..span.start).unwrap_or(text);
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |at| at + 1) + 1;
            format!("{message} (line {line}, column {column})")
        }
        None => message,
    }
}

impl Limits {
    /// Checks that every limit is usable.
    ///
    /// # Errors
    /// [`ServerError::Config`] naming the limit.
    pub fn validate(&self) -> Result<()> {
        let positive = |name: &str, value: u64| {
            if value == 0 {
                Err(ServerError::Config {
                    reason: format!("limits.{name} must be > 0"),
                })
            } else {
                Ok(())
            }
        };
        let as_u64 = |value: usize| u64::try_from(value).unwrap_or(u64::MAX);
        positive("max_message_bytes", as_u64(self.max_message_bytes))?;
        positive("max_batch_ops", as_u64(self.max_batch_ops))?;
        positive(
            "max_concurrent_streams",
            u64::from(self.max_concurrent_streams),
        )?;
        positive("max_navigations", as_u64(self.max_navigations))?;
        positive("max_points_per_report", as_u64(self.max_points_per_report))?;
        positive("default_timeout_ms", self.default_timeout_ms)?;
        positive("max_obstacle_voxels", self.max_obstacle_voxels)?;
        positive("max_yen_work", self.max_yen_work)?;
        positive("max_radius_results", as_u64(self.max_radius_results))?;
        positive("max_nodes_scanned", as_u64(self.max_nodes_scanned))?;
        positive("max_import_bytes", self.max_import_bytes)?;
        positive(
            "navigation_idle_timeout_ms",
            self.navigation_idle_timeout_ms,
        )?;
        if self.max_inflight_bytes < self.max_message_bytes {
            return Err(ServerError::Config {
                reason: format!(
                    "limits.max_inflight_bytes ({}) must be at least limits.max_message_bytes \
                     ({}): a message of the largest size must fit",
                    self.max_inflight_bytes, self.max_message_bytes
                ),
            });
        }
        for (name, value) in [
            ("max_obstacle_extent_m", self.max_obstacle_extent_m),
            ("max_pose_edge_m", self.max_pose_edge_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(ServerError::Config {
                    reason: format!("limits.{name} must be finite and > 0, got {value}"),
                });
            }
        }
        Ok(())
    }
}

// --- Security: TLS, tokens, exposure -------------------------------------------------------

/// How the server is secured (`[security]` in the config file, `spade serve --tls-cert ...` on
/// the command line). Nothing set is the zero-config default, and is only allowed on loopback:
/// [`crate::serve`] refuses another address without TLS and client authentication unless
/// `insecure` is set.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Security {
    /// The server's certificate chain, PEM. With `tls_key`, the server speaks TLS only.
    pub tls_cert: Option<PathBuf>,
    /// The server's private key, PEM (PKCS#8, PKCS#1 or SEC1).
    pub tls_key: Option<PathBuf>,
    /// A CA certificate, PEM: clients must present a certificate it signed (mutual TLS).
    pub tls_client_ca: Option<PathBuf>,
    /// The bearer tokens, one `ROLE TOKEN` per line ([`crate::auth`]); re-read when the file
    /// changes.
    pub tokens_file: Option<PathBuf>,
    /// The tokens themselves, in the file's format (the CLI takes them from `SPADE_TOKENS`);
    /// never read from the config file, never printed.
    #[serde(skip)]
    pub tokens: Option<crate::auth::Secret>,
    /// How often the tokens file is checked for a change, milliseconds.
    pub tokens_reload_ms: u64,
    /// Serve an address other than loopback without TLS or without client authentication.
    pub insecure: bool,
}

impl Default for Security {
    fn default() -> Security {
        Security {
            tls_cert: None,
            tls_key: None,
            tls_client_ca: None,
            tokens_file: None,
            tokens: None,
            tokens_reload_ms: 1_000,
            insecure: false,
        }
    }
}

impl Security {
    /// Whether the server speaks TLS.
    pub fn tls(&self) -> bool {
        self.tls_cert.is_some()
    }

    /// Whether clients must authenticate, by a token or a client certificate.
    pub fn authenticates(&self) -> bool {
        self.tokens_file.is_some() || self.tokens.is_some() || self.tls_client_ca.is_some()
    }

    /// Checks that the settings fit together.
    ///
    /// # Errors
    /// [`ServerError::Config`] naming the setting: a certificate without its key or a key
    /// without its certificate, a client CA without TLS, tokens both from a file and inline, a
    /// reload interval of 0.
    pub fn validate(&self) -> Result<()> {
        let refuse = |reason: &str| {
            Err(ServerError::Config {
                reason: reason.to_owned(),
            })
        };
        match (&self.tls_cert, &self.tls_key) {
            (Some(_), None) => return refuse("security.tls_cert is set without security.tls_key"),
            (None, Some(_)) => return refuse("security.tls_key is set without security.tls_cert"),
            (Some(_), Some(_)) | (None, None) => {}
        }
        if self.tls_client_ca.is_some() && !self.tls() {
            return refuse("security.tls_client_ca needs security.tls_cert and security.tls_key");
        }
        if self.tokens_file.is_some() && self.tokens.is_some() {
            return refuse("tokens come from security.tokens_file and SPADE_TOKENS: give one");
        }
        if self.tokens_reload_ms == 0 {
            return refuse("security.tokens_reload_ms must be > 0");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_address_is_loopback() {
        let config = Config::new(Path::new("db"));
        assert!(config.addr.ip().is_loopback());
        assert_eq!(config.addr.to_string(), DEFAULT_ADDR);
    }

    #[test]
    fn a_config_file_is_read_and_its_typos_are_refused_on_one_line() {
        let dir = std::env::temp_dir().join(format!("spade-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a folder");
        let good = dir.join("good.toml");
        std::fs::write(
            &good,
            "addr = \"127.0.0.1:6000\"\n[limits]\nmax_batch_ops = 5\n",
        )
        .expect("written");
        let config = Config::load(Some(&good), Some(Path::new("db")), None).expect("loads");
        assert_eq!(config.addr.port(), 6000);
        assert_eq!(config.limits.max_batch_ops, 5);
        assert_eq!(
            config.limits.max_navigations,
            Limits::default().max_navigations
        );

        let typo = dir.join("typo.toml");
        std::fs::write(&typo, "[limits]\nmax_batch_opz = 5\n").expect("written");
        let error = Config::load(Some(&typo), Some(Path::new("db")), None)
            .expect_err("a typo is refused")
            .to_string();
        assert!(
            error.contains("max_batch_opz") && error.contains("line 2"),
            "{error}"
        );
        assert!(!error.contains('\n'), "{error:?}");

        let zero = dir.join("zero.toml");
        std::fs::write(&zero, "[limits]\nmax_navigations = 0\n").expect("written");
        let error = Config::load(Some(&zero), Some(Path::new("db")), None)
            .expect_err("a zero limit is refused")
            .to_string();
        assert!(error.contains("limits.max_navigations"), "{error}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_operations_section_is_read_and_checked() {
        let dir = tempfile::tempdir().expect("a folder");
        let file = dir.path().join("operations.toml");
        std::fs::write(
            &file,
            "[operations]\nmetrics_addr = \"127.0.0.1:9464\"\nscrub_every_s = 0\n",
        )
        .expect("written");
        let operations = Config::load(Some(&file), Some(Path::new("db")), None)
            .expect("loads")
            .operations;
        assert_eq!(operations.metrics_addr, "127.0.0.1:9464".parse().ok());
        assert_eq!(operations.scrub_every_s, 0);
        std::fs::write(&file, "[operations]\nscrub_bytes_per_s = 0\n").expect("written");
        let refused = Config::load(Some(&file), Some(Path::new("db")), None)
            .expect_err("a pace of 0")
            .to_string();
        assert!(
            refused.contains("operations.scrub_bytes_per_s"),
            "{refused}"
        );
        std::fs::write(&file, "[operations]\nmetrics_addr = \"localhost\"\n").expect("written");
        let refused = Config::load(Some(&file), Some(Path::new("db")), None)
            .expect_err("not an address")
            .to_string();
        assert!(refused.contains("metrics_addr"), "{refused}");
    }

    #[test]
    fn every_cost_limit_is_read_from_the_file_and_checked() {
        let dir = std::env::temp_dir().join(format!("spade-config-cost-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("a folder");
        let file = dir.join("limits.toml");
        std::fs::write(
            &file,
            "[limits]\nmax_obstacle_voxels = 7\nmax_yen_work = 8\nmax_radius_results = 9\n\
             max_nodes_scanned = 10\nnavigation_idle_timeout_ms = 11\n\
             max_message_bytes = 12\nmax_inflight_bytes = 13\nmin_free_disk_bytes = 14\n\
             max_import_bytes = 15\n",
        )
        .expect("written");
        let limits = Config::load(Some(&file), Some(Path::new("db")), None)
            .expect("loads")
            .limits;
        assert_eq!(
            (
                limits.max_obstacle_voxels,
                limits.max_yen_work,
                limits.max_radius_results,
                limits.max_nodes_scanned,
                limits.navigation_idle_timeout_ms,
                limits.max_inflight_bytes,
                limits.min_free_disk_bytes,
                limits.max_import_bytes,
            ),
            (7, 8, 9, 10, 11, 13, 14, 15)
        );

        for (name, text) in [
            ("max_obstacle_voxels", "max_obstacle_voxels = 0"),
            ("max_yen_work", "max_yen_work = 0"),
            ("max_radius_results", "max_radius_results = 0"),
            ("max_nodes_scanned", "max_nodes_scanned = 0"),
            (
                "navigation_idle_timeout_ms",
                "navigation_idle_timeout_ms = 0",
            ),
            ("max_inflight_bytes", "max_inflight_bytes = 1024"),
            ("max_import_bytes", "max_import_bytes = 0"),
        ] {
            std::fs::write(&file, format!("[limits]\n{text}\n")).expect("written");
            let error = Config::load(Some(&file), Some(Path::new("db")), None)
                .expect_err("refused")
                .to_string();
            assert!(error.contains(&format!("limits.{name}")), "{error}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
