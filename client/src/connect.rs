//! How the client reaches a server: the address, TLS (a CA to trust, a name to check, a client
//! certificate for mutual TLS) and the bearer token sent with every call.

use tonic::metadata::{AsciiMetadataValue, MetadataValue};
use tonic::service::Interceptor;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};
use tonic::{Request, Status};

use crate::{ClientError, Result};

/// What [`crate::Client::connect_with`] needs besides the address. The default is plaintext
/// without a token: what a server on loopback takes without configuration.
#[derive(Clone, Default)]
pub struct ConnectOptions {
    token: Option<String>,
    tls_ca_pem: Option<Vec<u8>>,
    tls_domain: Option<String>,
    identity: Option<(Vec<u8>, Vec<u8>)>,
}

impl std::fmt::Debug for ConnectOptions {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter
            .debug_struct("ConnectOptions")
            .field("token", &self.token.as_ref().map(|_| "<redacted>"))
            .field("tls", &self.tls())
            .field("tls_domain", &self.tls_domain)
            .field("client_certificate", &self.identity.is_some())
            .finish()
    }
}

impl ConnectOptions {
    /// Sends `token` with every call, as `authorization: Bearer TOKEN`.
    pub fn with_token(mut self, token: impl Into<String>) -> ConnectOptions {
        self.token = Some(token.into());
        self
    }

    /// Speaks TLS and trusts server certificates signed by this CA (PEM).
    pub fn with_tls_ca(mut self, ca_pem: impl Into<Vec<u8>>) -> ConnectOptions {
        self.tls_ca_pem = Some(ca_pem.into());
        self
    }

    /// The name the server's certificate must carry, when it is not the address's host (a
    /// server reached by its IP address whose certificate names its host).
    pub fn with_tls_domain(mut self, domain: impl Into<String>) -> ConnectOptions {
        self.tls_domain = Some(domain.into());
        self
    }

    /// Presents this certificate and key (PEM) to a server that asks for client certificates.
    pub fn with_client_identity(
        mut self,
        cert_pem: impl Into<Vec<u8>>,
        key_pem: impl Into<Vec<u8>>,
    ) -> ConnectOptions {
        self.identity = Some((cert_pem.into(), key_pem.into()));
        self
    }

    /// Whether the client speaks TLS.
    pub fn tls(&self) -> bool {
        self.tls_ca_pem.is_some()
    }

    /// The channel to `addr` (`host:port` is taken as `http://`, or `https://` with TLS).
    pub(crate) async fn channel(&self, addr: &str) -> Result<Channel> {
        let uri = match (addr.contains("://"), self.tls()) {
            (true, _) => addr.to_owned(),
            (false, false) => format!("http://{addr}"),
            (false, true) => format!("https://{addr}"),
        };
        if uri.starts_with("https://") && !self.tls() {
            return Err(ClientError::Config {
                reason: format!(
                    "{addr}: an https address needs the CA that signed the server's certificate \
                     (--tls-ca FILE)"
                ),
            });
        }
        let connect_error = |source| ClientError::Connect {
            addr: addr.to_owned(),
            source,
        };
        let mut endpoint = Endpoint::from_shared(uri).map_err(connect_error)?;
        if let Some(ca) = &self.tls_ca_pem {
            let mut tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca));
            if let Some(domain) = &self.tls_domain {
                tls = tls.domain_name(domain.clone());
            }
            if let Some((cert, key)) = &self.identity {
                tls = tls.identity(Identity::from_pem(cert, key));
            }
            endpoint = endpoint.tls_config(tls).map_err(connect_error)?;
        }
        endpoint.connect().await.map_err(connect_error)
    }

    /// The credentials every call carries.
    pub(crate) fn credentials(&self) -> Result<Credentials> {
        let Some(token) = &self.token else {
            return Ok(Credentials::none());
        };
        let mut header: AsciiMetadataValue = MetadataValue::try_from(format!("Bearer {token}"))
            .map_err(|_| ClientError::Config {
                reason: "the token is not valid in a header (visible ASCII only)".to_owned(),
            })?;
        // Kept out of `Debug` output and out of HTTP/2 header compression tables.
        header.set_sensitive(true);
        Ok(Credentials {
            header: Some(header),
        })
    }
}

/// The bearer token every call of a [`crate::Client`] carries, if any.
#[derive(Clone)]
pub struct Credentials {
    header: Option<AsciiMetadataValue>,
}

impl Credentials {
    /// No token: calls carry no `authorization` header.
    pub fn none() -> Credentials {
        Credentials { header: None }
    }
}

impl std::fmt::Debug for Credentials {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let token = if self.header.is_some() {
            "<redacted>"
        } else {
            "none"
        };
        write!(formatter, "Credentials({token})")
    }
}

impl Interceptor for Credentials {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(header) = &self.header {
            request
                .metadata_mut()
                .insert("authorization", header.clone());
        }
        Ok(request)
    }
}

/// What each service client of a [`crate::Client`] sends through: the channel, with the
/// credentials added to every call.
pub type Transport = InterceptedService<Channel, Credentials>;
