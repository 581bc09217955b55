//! Who may reach the server and what each caller may do: TLS (rustls, with optional client
//! certificates), bearer tokens with roles, and the rule that only loopback is served without
//! them.
//!
//! * [`access`]: the one table from each rpc to the roles that may call it.
//! * [`tokens`]: the tokens file's format and the constant-time lookup of a presented token.
//! * [`layer`]: the one check of every call, a tower layer in front of all services.
//!
//! The roles: `read` (queries, plans, history, reflection), `navigate` (plans, navigation
//! streams, obstruction reports), `write` (batches, status writes, obstruction reports) and
//! `admin` (every rpc, store maintenance included). Health is open to everyone. A token with
//! several roles is listed once per role.
//!
//! The tokens file is re-read when its content changes (checked every `tokens_reload_ms`): a
//! token removed from it is refused from the next check on, with no restart. A file that no longer parses (or cannot be read) leaves the tokens loaded before in
//! force, with a warning in the log; an empty file refuses every token.

pub mod access;
pub mod layer;
pub mod tokens;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use tonic::transport::{Certificate, Identity, ServerTlsConfig};

pub use layer::{CheckLayer, Gate};
pub use tokens::{Secret, Tokens, TokensError};

use crate::config::Security;
use crate::{Result, ServerError};

/// How long a client may take over its TLS handshake before the connection is dropped.
const TLS_HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// What a token may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// Queries, plans, history, reflection.
    Read,
    /// Plans, navigation streams, obstruction reports.
    Navigate,
    /// Batches, status writes, obstruction reports.
    Write,
    /// Every rpc.
    Admin,
}

impl Role {
    /// Every role.
    pub const ALL: [Role; 4] = [Role::Read, Role::Navigate, Role::Write, Role::Admin];

    /// The role's name in the tokens file.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Read => "read",
            Role::Navigate => "navigate",
            Role::Write => "write",
            Role::Admin => "admin",
        }
    }

    /// The role of a name.
    pub fn from_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|role| role.as_str() == name)
    }
}

fn config_error(reason: String) -> ServerError {
    ServerError::Config { reason }
}

/// Refuses to serve `addr` in the clear or to anyone: an address other than loopback needs TLS
/// and client authentication (tokens or client certificates), unless `insecure` says the
/// network is trusted.
///
/// # Errors
/// [`ServerError::Config`] saying what is missing and how to give it.
pub fn check_exposure(addr: SocketAddr, security: &Security) -> Result<()> {
    if addr.ip().is_loopback() {
        return Ok(());
    }
    let missing = match (security.tls(), security.authenticates()) {
        (true, true) => return Ok(()),
        (false, false) => "TLS and tokens (--tls-cert, --tls-key, --tokens)",
        (false, true) => "TLS (--tls-cert, --tls-key): tokens would cross the network in the clear",
        (true, false) => "tokens (--tokens FILE, or --tls-client-ca for client certificates)",
    };
    if security.insecure {
        tracing::warn!(%addr, "serving beyond loopback without {missing}, as --insecure asks");
        return Ok(());
    }
    Err(config_error(format!(
        "refusing to serve {addr} without {missing}: anyone who reaches this address could read \
         and change the map; give them, listen on loopback (127.0.0.1), or pass --insecure on a \
         network you trust"
    )))
}

fn read_file(what: &str, path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path)
        .map_err(|error| config_error(format!("cannot read {what} {}: {error}", path.display())))
}

/// The TLS settings of `security`, if it sets a certificate: the server's identity and the CA
/// client certificates must be signed by.
///
/// # Errors
/// [`ServerError::Config`] for a file that cannot be read.
pub fn tls_config(security: &Security) -> Result<Option<ServerTlsConfig>> {
    let (Some(cert), Some(key)) = (&security.tls_cert, &security.tls_key) else {
        return Ok(None);
    };
    let identity = Identity::from_pem(
        read_file("security.tls_cert", cert)?,
        read_file("security.tls_key", key)?,
    );
    let mut tls = ServerTlsConfig::new()
        .identity(identity)
        .timeout(TLS_HANDSHAKE_TIMEOUT);
    if let Some(ca) = &security.tls_client_ca {
        tls = tls.client_ca_root(Certificate::from_pem(read_file(
            "security.tls_client_ca",
            ca,
        )?));
    }
    Ok(Some(tls))
}

/// Where the tokens come from, and what the file held when it was read last.
#[derive(Debug)]
struct TokensFile {
    path: PathBuf,
    /// A digest of the content read last, or why it could not be read.
    seen: Option<std::result::Result<u64, std::io::ErrorKind>>,
}

/// A digest of a file's content, to tell a change. Not a defence: whoever can write the file
/// chooses the tokens anyway.
fn digest(bytes: &[u8]) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut hasher = std::hash::DefaultHasher::new();
    bytes.hash(&mut hasher);
    hasher.finish()
}

impl TokensFile {
    fn new(path: PathBuf) -> TokensFile {
        TokensFile { path, seen: None }
    }

    /// The tokens of the file now.
    fn read(&mut self) -> Result<Tokens> {
        let read = std::fs::read(&self.path);
        self.seen = Some(
            read.as_ref()
                .map(|bytes| digest(bytes))
                .map_err(|error| error.kind()),
        );
        self.parse(read)
    }

    /// The tokens of the file if its content changed since it was read last. Its content, not
    /// its modification time and size: an operator who rotates a token to one of the same
    /// length within one tick of the file system's clock leaves both as they were.
    fn read_if_changed(&mut self) -> Option<Result<Tokens>> {
        let read = std::fs::read(&self.path);
        let now = read
            .as_ref()
            .map(|bytes| digest(bytes))
            .map_err(|error| error.kind());
        if self.seen.as_ref() == Some(&now) {
            return None;
        }
        self.seen = Some(now);
        Some(self.parse(read))
    }

    fn parse(&self, read: std::io::Result<Vec<u8>>) -> Result<Tokens> {
        let shown = self.path.display();
        let bytes = read.map_err(|error| {
            config_error(format!("cannot read security.tokens_file {shown}: {error}"))
        })?;
        let text = String::from_utf8(bytes)
            .map_err(|_| config_error(format!("security.tokens_file {shown}: not UTF-8")))?;
        Tokens::parse(&text)
            .map_err(|error| config_error(format!("security.tokens_file {shown}: {error}")))
    }
}

/// The check of every call, and the task that keeps its tokens up to date with the file.
#[derive(Debug)]
pub struct Guard {
    /// The tokens in force; `None` when the server takes no tokens.
    pub gate: Option<Arc<Gate>>,
    reload: Option<tokio::task::JoinHandle<()>>,
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(reload) = self.reload.take() {
            reload.abort();
        }
    }
}

impl Guard {
    /// Loads the tokens of `security` (from its file or inline) and, for a file, starts the
    /// task that reloads it when it changes. Must be called within a tokio runtime.
    ///
    /// # Errors
    /// [`ServerError::Config`] for a file that cannot be read or does not parse.
    pub fn start(security: &Security) -> Result<Guard> {
        if let Some(inline) = &security.tokens {
            let tokens = Tokens::parse(inline.expose())
                .map_err(|error| config_error(format!("SPADE_TOKENS: {error}")))?;
            announce(&tokens);
            return Ok(Guard {
                gate: Some(Arc::new(Gate::new(tokens))),
                reload: None,
            });
        }
        let Some(path) = &security.tokens_file else {
            return Ok(Guard {
                gate: None,
                reload: None,
            });
        };
        let mut file = TokensFile::new(path.clone());
        let tokens = file.read()?;
        announce(&tokens);
        let gate = Arc::new(Gate::new(tokens));
        let every = Duration::from_millis(security.tokens_reload_ms);
        let reload = tokio::spawn(reload_on_change(file, gate.clone(), every));
        Ok(Guard {
            gate: Some(gate),
            reload: Some(reload),
        })
    }
}

fn announce(tokens: &Tokens) {
    if tokens.is_empty() {
        tracing::warn!("no tokens: every call but health is refused");
    } else {
        tracing::info!(tokens = tokens.len(), "bearer tokens required");
    }
}

/// Re-reads the tokens file whenever its content changed since the last read; a file that does
/// not parse leaves the tokens in force.
async fn reload_on_change(mut file: TokensFile, gate: Arc<Gate>, every: Duration) {
    let mut ticks = tokio::time::interval(every);
    ticks.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        ticks.tick().await;
        let Some(read) = file.read_if_changed() else {
            continue;
        };
        match read {
            Ok(tokens) => {
                tracing::info!(tokens = tokens.len(), "tokens file reloaded");
                gate.replace(tokens);
            }
            Err(error) => {
                let kept = gate.tokens().len();
                tracing::warn!(%error, kept, "tokens file not reloaded; the tokens before stay");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_rotated_to_one_of_the_same_length_within_one_clock_tick_is_reloaded() {
        let dir = tempfile::tempdir().expect("a folder");
        let path = dir.path().join("tokens");
        let old = "old-token-0123456789";
        let new = "new-token-0123456789";
        std::fs::write(&path, format!("write {old}\n")).expect("written");
        let mut file = TokensFile::new(path.clone());
        let tokens = file.read().expect("parses");
        assert!(!tokens.roles_of(old.as_bytes()).is_empty());
        assert!(file.read_if_changed().is_none(), "nothing changed yet");

        // The same size, and the modification time put back: only the content tells.
        let modified = std::fs::metadata(&path)
            .and_then(|metadata| metadata.modified())
            .expect("a modification time");
        std::fs::write(&path, format!("write {new}\n")).expect("rewritten");
        std::fs::File::options()
            .write(true)
            .open(&path)
            .and_then(|rewritten| rewritten.set_modified(modified))
            .expect("the old time set");
        let reloaded = file
            .read_if_changed()
            .expect("the change is seen")
            .expect("parses");
        assert!(reloaded.roles_of(old.as_bytes()).is_empty(), "revoked");
        assert!(!reloaded.roles_of(new.as_bytes()).is_empty());
        assert!(file.read_if_changed().is_none());

        // A file that cannot be read is reported once, not at every check.
        std::fs::remove_file(&path).expect("removed");
        assert!(matches!(file.read_if_changed(), Some(Err(_))));
        assert!(file.read_if_changed().is_none());
    }

    #[test]
    fn only_loopback_is_served_without_tls_and_tokens() {
        let open = Security::default();
        let loopback: SocketAddr = "127.0.0.1:50051".parse().expect("an address");
        let ipv6_loopback: SocketAddr = "[::1]:50051".parse().expect("an address");
        let everyone: SocketAddr = "0.0.0.0:50051".parse().expect("an address");
        assert!(check_exposure(loopback, &open).is_ok());
        assert!(check_exposure(ipv6_loopback, &open).is_ok());
        let refused = check_exposure(everyone, &open)
            .expect_err("refused")
            .to_string();
        assert!(
            refused.contains("without TLS and tokens") && refused.contains("--insecure"),
            "{refused}"
        );
        let tokens_only = Security {
            tokens_file: Some("tokens".into()),
            ..Security::default()
        };
        let refused = check_exposure(everyone, &tokens_only)
            .expect_err("tokens in the clear")
            .to_string();
        assert!(refused.contains("in the clear"), "{refused}");
        let secured = Security {
            tls_cert: Some("cert".into()),
            tls_key: Some("key".into()),
            ..tokens_only
        };
        assert!(check_exposure(everyone, &secured).is_ok());
        let insecure = Security {
            insecure: true,
            ..Security::default()
        };
        assert!(check_exposure(everyone, &insecure).is_ok());
    }
}
