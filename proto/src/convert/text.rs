//! The bounds the protos set on free text, and how an error shows a client's text.
//!
//! Names, classes, custom symbolic kinds, batch sessions and reasons are at most
//! [`MAX_TEXT_BYTES`]: a name longer than a goal (1 KiB) could never be planned to, and none
//! of them is free-form data (attributes are, within the store's own 4 KiB bound). An error
//! shows at most [`MAX_SHOWN_CHARS`] characters of what the client sent ([`shown`]), so that a
//! large input is never echoed into a status message (whose header has a size limit).

use super::{WireError, WireErrorKind, WireResult};

/// The longest name, class, custom kind, session or reason a request may carry, bytes.
pub const MAX_TEXT_BYTES: usize = 1024;

/// The most characters of a client's text that an error repeats.
pub const MAX_SHOWN_CHARS: usize = 64;

/// `text` as an error shows it: at most [`MAX_SHOWN_CHARS`] characters, then `…` and its
/// length in bytes.
pub fn shown(text: &str) -> String {
    match text.char_indices().nth(MAX_SHOWN_CHARS) {
        None => text.to_owned(),
        Some((cut, _)) => format!(
            "{}… ({} bytes)",
            text.get(..cut).unwrap_or_default(),
            text.len()
        ),
    }
}

/// `text`, if it is at most [`MAX_TEXT_BYTES`] long.
///
/// # Errors
/// [`WireErrorKind::TooLong`] at `path`.
pub fn bounded(text: &str, path: &str) -> WireResult<()> {
    if text.len() > MAX_TEXT_BYTES {
        return Err(WireError::new(
            path,
            WireErrorKind::TooLong {
                len: text.len(),
                max: MAX_TEXT_BYTES,
            },
        ));
    }
    Ok(())
}

/// A batch's session: 1..=[`MAX_TEXT_BYTES`] bytes.
///
/// # Errors
/// [`WireErrorKind::Missing`] for an empty one, [`WireErrorKind::TooLong`].
pub fn session_from_wire(session: &str, path: &str) -> WireResult<()> {
    if session.is_empty() {
        return Err(WireError::missing(path));
    }
    bounded(session, path)
}

/// An optional reason (empty = none): at most [`MAX_TEXT_BYTES`] bytes.
///
/// # Errors
/// [`WireErrorKind::TooLong`].
pub fn reason_from_wire<'a>(reason: &'a str, path: &str) -> WireResult<Option<&'a str>> {
    bounded(reason, path)?;
    Ok((!reason.is_empty()).then_some(reason))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_text_is_shown_as_a_prefix_with_its_length() {
        assert_eq!(shown("kiosk-9"), "kiosk-9");
        let long = "é".repeat(100);
        let text = shown(&long);
        assert!(text.starts_with(&"é".repeat(MAX_SHOWN_CHARS)), "{text}");
        assert!(text.ends_with("… (200 bytes)"), "{text}");
    }

    #[test]
    fn sessions_and_reasons_are_bounded() {
        let most = "s".repeat(MAX_TEXT_BYTES);
        assert!(session_from_wire(&most, "session").is_ok());
        assert_eq!(
            session_from_wire("", "session").map_err(|error| error.to_string()),
            Err("session: required".to_owned())
        );
        let over = format!("{most}s");
        assert_eq!(
            reason_from_wire(&over, "reason").map_err(|error| error.to_string()),
            Err("reason: 1025 bytes, at most 1024".to_owned())
        );
        assert_eq!(reason_from_wire("", "reason"), Ok(None));
    }
}
