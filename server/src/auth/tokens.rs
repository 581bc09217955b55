//! Bearer tokens and their roles: the file's format, and the lookup of a presented token.
//!
//! ```text
//! # one ROLE TOKEN per line; blank lines and lines starting with # are skipped
//! read      7d1f0c5e9a2b4c6d8e0f1a3b5c7d9e1f
//! navigate  0a9b8c7d6e5f4a3b2c1d0e9f8a7b6c5d
//! write     f1e2d3c4b5a69788796a5b4c3d2e1f00
//! ```
//!
//! A token given on several lines has each line's role. Inline (`SPADE_TOKENS`), entries may
//! also be separated by `;`. Tokens are 16 to 512 characters of `A-Z a-z 0-9 - . _ ~ + / =`
//! (hex, base64 and base64url fit), so that they travel in an `authorization` header as they
//! are. No error, log line or `Debug` output repeats a token.

use subtle::{ConditionallySelectable, ConstantTimeEq};

use super::Role;

/// The shortest token taken, characters.
pub const MIN_TOKEN_CHARS: usize = 16;
/// The longest token taken, characters.
pub const MAX_TOKEN_CHARS: usize = 512;

/// Text that must not be printed (tokens): `Debug` shows `<redacted>`.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(String);

impl Secret {
    /// Wraps `text`.
    pub fn new(text: impl Into<String>) -> Secret {
        Secret(text.into())
    }

    /// The text, for the one place that parses it.
    pub(crate) fn expose(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        formatter.write_str("<redacted>")
    }
}

/// A set of roles, as bits.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Roles(u8);

impl Roles {
    /// No role: a token that matched nothing.
    pub const NONE: Roles = Roles(0);

    fn bit(role: Role) -> u8 {
        match role {
            Role::Read => 1,
            Role::Navigate => 2,
            Role::Write => 4,
            Role::Admin => 8,
        }
    }

    /// The set with `role` added.
    pub fn with(self, role: Role) -> Roles {
        Roles(self.0 | Roles::bit(role))
    }

    /// Whether `role` is in the set.
    pub fn contains(self, role: Role) -> bool {
        self.0 & Roles::bit(role) != 0
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The roles in the set, in [`Role::ALL`] order.
    pub fn iter(self) -> impl Iterator<Item = Role> {
        Role::ALL
            .into_iter()
            .filter(move |role| self.contains(*role))
    }
}

/// A tokens file that does not parse: the line and what is wrong, never the token.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {reason}")]
pub struct TokensError {
    /// The line (or `;`-separated entry), from 1.
    pub line: usize,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// The tokens a server takes, each with its roles.
#[derive(Clone, Default)]
pub struct Tokens {
    entries: Vec<(Vec<u8>, Roles)>,
}

impl std::fmt::Debug for Tokens {
    fn fmt(&self, formatter: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(formatter, "Tokens({} tokens)", self.entries.len())
    }
}

fn token_char(byte: u8) -> bool {
    byte.is_ascii_alphanumeric() || b"-._~+/=".contains(&byte)
}

impl Tokens {
    /// Parses the file's format (newline- or `;`-separated entries).
    ///
    /// # Errors
    /// [`TokensError`] for an entry that is not `ROLE TOKEN`, an unknown role, or a token too
    /// short, too long or of other characters.
    pub fn parse(text: &str) -> Result<Tokens, TokensError> {
        let mut entries: Vec<(Vec<u8>, Roles)> = Vec::new();
        for (index, entry) in text.split(['\n', ';']).enumerate() {
            let line = index + 1;
            let entry = entry.trim();
            if entry.is_empty() || entry.starts_with('#') {
                continue;
            }
            let error = |reason| TokensError { line, reason };
            let mut words = entry.split_whitespace();
            let (Some(role), Some(token), None) = (words.next(), words.next(), words.next()) else {
                return Err(error("expected `ROLE TOKEN`"));
            };
            let Some(role) = Role::from_name(role) else {
                return Err(error(
                    "the first word is not a role: read, navigate, write or admin",
                ));
            };
            let token = token.as_bytes();
            if !(MIN_TOKEN_CHARS..=MAX_TOKEN_CHARS).contains(&token.len()) {
                return Err(error("a token must be 16 to 512 characters long"));
            }
            if !token.iter().copied().all(token_char) {
                return Err(error(
                    "a token may only hold the characters A-Z a-z 0-9 - . _ ~ + / =",
                ));
            }
            match entries.iter_mut().find(|(known, _)| known == token) {
                Some((_, roles)) => *roles = roles.with(role),
                None => entries.push((token.to_vec(), Roles::NONE.with(role))),
            }
        }
        Ok(Tokens { entries })
    }

    /// How many distinct tokens there are.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether there is no token (every call but health is refused).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The roles of `presented`; none if no token is equal to it. Every token is compared, each
    /// in constant time, so the time taken does not tell how much of a token was right (only,
    /// at most, whether a token of that length exists).
    pub fn roles_of(&self, presented: &[u8]) -> Roles {
        let mut roles = 0u8;
        for (token, token_roles) in &self.entries {
            let equal = token.as_slice().ct_eq(presented);
            roles |= u8::conditional_select(&0, &token_roles.0, equal);
        }
        Roles(roles)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const READER: &str = "reader-token-0123456789";
    const WRITER: &str = "writer-token-0123456789";

    #[test]
    fn each_token_has_the_roles_of_its_lines() {
        let text = format!("# comment\n\nread {READER}\n  write   {WRITER}  \nread {WRITER}\n");
        let tokens = Tokens::parse(&text).expect("parses");
        assert_eq!(tokens.len(), 2);
        assert_eq!(
            tokens.roles_of(READER.as_bytes()),
            Roles::NONE.with(Role::Read)
        );
        let writer = tokens.roles_of(WRITER.as_bytes());
        assert!(writer.contains(Role::Write) && writer.contains(Role::Read));
        assert!(!writer.contains(Role::Admin));
        assert!(tokens.roles_of(b"reader-token-012345678").is_empty());
        assert!(tokens.roles_of(b"").is_empty());
        let inline = Tokens::parse(&format!("read {READER}; admin {WRITER}")).expect("parses");
        assert!(inline.roles_of(WRITER.as_bytes()).contains(Role::Admin));
    }

    #[test]
    fn a_bad_line_is_named_without_its_token() {
        let cases = [
            (format!("read {READER}\nreed {WRITER}"), 2, "role"),
            (READER.to_owned(), 1, "ROLE TOKEN"),
            (format!("{READER} read"), 1, "role"),
            ("read short".to_owned(), 1, "16 to 512"),
            (format!("write {READER}\"x"), 1, "characters"),
            (format!("read {READER} extra"), 1, "ROLE TOKEN"),
        ];
        for (text, line, names) in cases {
            let error = Tokens::parse(&text).expect_err("refused");
            let message = error.to_string();
            assert_eq!(error.line, line, "{message}");
            assert!(message.contains(names), "{message}");
            assert!(
                !message.contains(READER) && !message.contains(WRITER),
                "{message}"
            );
        }
    }

    #[test]
    fn debug_output_shows_no_token() {
        let tokens = Tokens::parse(&format!("read {READER}")).expect("parses");
        let shown = format!("{tokens:?} {:?}", Secret::new(READER));
        assert!(!shown.contains(READER), "{shown}");
    }
}
