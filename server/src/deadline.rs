//! The time a call may take: the client's `grpc-timeout`, else
//! [`Limits::default_timeout_ms`](crate::Limits). tonic drops a call's future at the client's
//! deadline, but not the blocking work it started: that work checks the deadline itself, and a
//! write checks it last, right before its commit ([`Store::apply_before`]), so that nothing is
//! committed after its caller was told it failed.
//!
//! [`Store::apply_before`]: spade_storage::Store::apply_before

use std::time::{Duration, Instant};

use tonic::Request;

use crate::error::RpcError;

/// When a call must be answered by, from when the server took it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Deadline {
    /// The time the call may take.
    pub limit: Duration,
    /// When it ends.
    pub at: Instant,
}

impl Deadline {
    /// The deadline of `request`, from now.
    pub fn of<T>(request: &Request<T>, default_ms: u64) -> Deadline {
        let limit = request
            .metadata()
            .get("grpc-timeout")
            .and_then(|value| value.to_str().ok())
            .and_then(parse_grpc_timeout)
            .unwrap_or(Duration::from_millis(default_ms));
        let now = Instant::now();
        Deadline {
            limit,
            at: now
                .checked_add(limit)
                .unwrap_or(now + Duration::from_secs(86_400)),
        }
    }

    /// Whether it has passed.
    pub fn passed(&self) -> bool {
        Instant::now() >= self.at
    }

    /// [`RpcError::WriteTimeout`] of `message` if it has passed.
    ///
    /// # Errors
    /// That one.
    pub fn check_write(&self, message: &'static str) -> Result<(), RpcError> {
        if self.passed() {
            Err(self.write_timeout(message))
        } else {
            Ok(())
        }
    }

    /// The write of `message` was not committed in time.
    pub fn write_timeout(&self, message: &'static str) -> RpcError {
        RpcError::WriteTimeout {
            message,
            limit: self.limit,
        }
    }
}

/// `grpc-timeout` as the gRPC spec writes it: at most 8 digits and a unit (H, M, S, m, u, n).
fn parse_grpc_timeout(text: &str) -> Option<Duration> {
    let split = text.len().checked_sub(1)?;
    let (digits, unit) = (text.get(..split)?, text.get(split..)?);
    if digits.is_empty() || digits.len() > 8 {
        return None;
    }
    let value: u64 = digits.parse().ok()?;
    Some(match unit {
        "H" => Duration::from_secs(value.saturating_mul(3600)),
        "M" => Duration::from_secs(value.saturating_mul(60)),
        "S" => Duration::from_secs(value),
        "m" => Duration::from_millis(value),
        "u" => Duration::from_micros(value),
        "n" => Duration::from_nanos(value),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grpc_timeouts_parse_as_the_spec_writes_them() {
        assert_eq!(parse_grpc_timeout("100m"), Some(Duration::from_millis(100)));
        assert_eq!(parse_grpc_timeout("2S"), Some(Duration::from_secs(2)));
        assert_eq!(parse_grpc_timeout("1H"), Some(Duration::from_secs(3600)));
        assert_eq!(parse_grpc_timeout("5u"), Some(Duration::from_micros(5)));
        assert_eq!(parse_grpc_timeout("m"), None);
        assert_eq!(parse_grpc_timeout("123456789S"), None);
        assert_eq!(parse_grpc_timeout("10x"), None);
        assert_eq!(parse_grpc_timeout(""), None);
    }

    #[test]
    fn a_call_without_grpc_timeout_has_the_default_deadline() {
        let deadline = Deadline::of(&Request::new(()), 250);
        assert_eq!(deadline.limit, Duration::from_millis(250));
        let mut request = Request::new(());
        request.metadata_mut().insert(
            "grpc-timeout",
            tonic::metadata::MetadataValue::from_static("3m"),
        );
        assert_eq!(Deadline::of(&request, 250).limit, Duration::from_millis(3));
    }
}
