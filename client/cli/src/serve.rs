//! `spade serve`: the config file, the command line's TLS and token flags over it, and the
//! server until SIGINT or SIGTERM.

use std::path::Path;

use anyhow::{Context, Result};
use spade_server::auth::Secret;

use crate::args::ServeSecurity;
use crate::remote::block_on;

/// The variable inline tokens come from (`ROLE TOKEN` entries separated by `;` or newlines).
pub const TOKENS_VAR: &str = "SPADE_TOKENS";

/// Puts the command line's TLS and token flags over the config file's `[security]`, and the
/// tokens of [`TOKENS_VAR`] if it is set (tokens both from a file and from [`TOKENS_VAR`] are
/// refused by [`spade_server::Security::validate`]).
fn apply(flags: &ServeSecurity, security: &mut spade_server::Security) {
    if let Some(cert) = &flags.tls_cert {
        security.tls_cert = Some(cert.clone());
    }
    if let Some(key) = &flags.tls_key {
        security.tls_key = Some(key.clone());
    }
    if let Some(ca) = &flags.tls_client_ca {
        security.tls_client_ca = Some(ca.clone());
    }
    if let Some(tokens) = &flags.tokens {
        security.tokens_file = Some(tokens.clone());
    }
    security.insecure |= flags.insecure;
    let inline = std::env::var(TOKENS_VAR)
        .ok()
        .filter(|text| !text.trim().is_empty());
    if let Some(inline) = inline {
        security.tokens = Some(Secret::new(inline));
    }
}

/// Where the config comes from: the command line's store, address and metrics address over
/// the config file's.
pub struct Sources<'a> {
    /// `--db`.
    pub db: Option<&'a Path>,
    /// `--addr`.
    pub addr: Option<&'a str>,
    /// `--config`.
    pub config_file: Option<&'a Path>,
    /// `--metrics-addr`.
    pub metrics_addr: Option<std::net::SocketAddr>,
}

/// `spade serve`: serves the store until SIGINT or SIGTERM, then shuts down gracefully.
///
/// # Errors
/// A bad config, an address that cannot be bound or that may not be served without TLS and
/// tokens, a store that cannot be opened.
pub fn serve(sources: &Sources<'_>, flags: &ServeSecurity) -> Result<()> {
    let mut config = spade_server::Config::load(sources.config_file, sources.db, sources.addr)?;
    apply(flags, &mut config.security);
    if let Some(metrics_addr) = sources.metrics_addr {
        config.operations.metrics_addr = Some(metrics_addr);
    }
    config.security.validate()?;
    spade_server::auth::check_exposure(config.addr, &config.security)?;
    block_on(async move {
        let listener = tokio::net::TcpListener::bind(config.addr)
            .await
            .with_context(|| format!("cannot listen on {}", config.addr))?;
        let local = listener.local_addr()?;
        let metrics = match config.operations.metrics_addr {
            None => None,
            Some(addr) => Some(
                tokio::net::TcpListener::bind(addr)
                    .await
                    .with_context(|| format!("cannot serve metrics on {addr}"))?,
            ),
        };
        let scheme = if config.security.tls() {
            "TLS"
        } else {
            "plaintext"
        };
        let tokens = if config.security.authenticates() {
            "clients authenticated"
        } else {
            "no authentication"
        };
        let db = config.db.clone();
        let mut server = spade_server::Server::open(config)
            .await
            .context("the server failed")?;
        // Only now: a client (or a supervisor) that waits for this line finds the store open.
        eprintln!(
            "spade: serving {} on {local} ({scheme}, {tokens}; SIGINT or SIGTERM stops it)",
            db.display()
        );
        if let Some(metrics) = metrics {
            eprintln!("spade: metrics at http://{}/metrics", metrics.local_addr()?);
            server = server.with_metrics(metrics);
        }
        server
            .serve(listener, shutdown_signal())
            .await
            .context("the server failed")?;
        eprintln!("spade: stopped; the store is flushed");
        Ok(())
    })
}

/// Resolves on SIGINT (Ctrl-C) or, on Unix, SIGTERM.
async fn shutdown_signal() {
    let interrupt = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let terminate = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut signal) => {
                signal.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let terminate = std::future::pending::<()>();
    tokio::select! {
        () = interrupt => {}
        () = terminate => {}
    }
}
