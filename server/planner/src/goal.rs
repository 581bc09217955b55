//! The goal grammar.
//!
//! ```text
//! goal  := "GoTo" place | "Inspect" thing
//! place := "#" id | target | level "of" target
//! thing := "#" id | class | feature-or-class "in" level "of" target
//! ```
//!
//! Keywords (`GoTo`, `Inspect`, `of`, `in`) are case-insensitive; names are exact. A name is a
//! run of non-blank characters, or a double-quoted string for names with blanks or names that
//! are keywords (`"of"`). A goal is at most [`MAX_GOAL_BYTES`] long.

use std::fmt;
use std::str::FromStr;

use spade_model::NodeId;

use crate::shown;

/// The longest goal [`parse_goal`] reads, bytes.
pub const MAX_GOAL_BYTES: usize = 1024;

/// A parsed navigation goal, before its names are resolved against a map.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Goal {
    /// `GoTo <target>`: enter the target's transition level.
    GoToTarget {
        /// Target name.
        target: String,
    },
    /// `GoTo <level> of <target>`: the level's transition pose.
    GoToLevel {
        /// Level name, within the target.
        level: String,
        /// Target name.
        target: String,
    },
    /// `Inspect <feature or class> in <level> of <target>`: the pose observing that feature
    /// (for a class, its instance nearest the robot).
    InspectIn {
        /// Feature name or feature class.
        feature: String,
        /// Level name, within the target.
        level: String,
        /// Target name.
        target: String,
    },
    /// `Inspect <class>`: the pose observing the instance of the class nearest the robot (a
    /// feature class; a target class if no feature has it).
    InspectClass {
        /// Semantic class.
        class: String,
    },
    /// `GoTo #<id>`: a target, level or pose by id (a feature: the pose observing it).
    GoToNode {
        /// The node.
        node_id: NodeId,
    },
    /// `Inspect #<id>`: as [`Goal::GoToNode`].
    InspectNode {
        /// The node.
        node_id: NodeId,
    },
}

/// Where and why a goal did not parse.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "goal does not parse at column {column} (byte {offset}): expected {expected}, found {found}"
)]
pub struct GoalParseError {
    /// Byte offset of the offending token (the input's length at its end).
    pub offset: usize,
    /// 1-based character column of the same place.
    pub column: usize,
    /// What the grammar wanted there.
    pub expected: String,
    /// What was there.
    pub found: String,
}

#[derive(Clone, Debug, PartialEq, Eq)]
enum Kind {
    Word,
    Quoted,
    Id(u64),
}

#[derive(Clone, Debug)]
struct Token<'a> {
    text: &'a str,
    offset: usize,
    kind: Kind,
}

struct Parser<'a> {
    input: &'a str,
    tokens: Vec<Token<'a>>,
    next: usize,
}

const KEYWORDS: [&str; 4] = ["goto", "inspect", "of", "in"];

fn is_keyword(word: &str) -> bool {
    KEYWORDS
        .iter()
        .any(|keyword| keyword.eq_ignore_ascii_case(word))
}

impl<'a> Parser<'a> {
    fn new(input: &'a str) -> Result<Parser<'a>, GoalParseError> {
        let mut parser = Parser {
            input,
            tokens: Vec::new(),
            next: 0,
        };
        let mut chars = input.char_indices().peekable();
        while let Some(&(start, c)) = chars.peek() {
            if c.is_whitespace() {
                chars.next();
                continue;
            }
            if c == '"' {
                chars.next();
                let mut end = None;
                for (at, c) in chars.by_ref() {
                    if c == '"' {
                        end = Some(at);
                        break;
                    }
                }
                let Some(end) = end else {
                    return Err(parser.error_at(start, "a closing `\"`", "end of input"));
                };
                let text = input.get(start + 1..end).unwrap_or_default();
                if text.is_empty() {
                    return Err(parser.error_at(start, "a name", "an empty quoted name"));
                }
                parser.tokens.push(Token {
                    text,
                    offset: start,
                    kind: Kind::Quoted,
                });
                continue;
            }
            let mut end = input.len();
            while let Some(&(at, c)) = chars.peek() {
                if c.is_whitespace() || c == '"' {
                    end = at;
                    break;
                }
                chars.next();
            }
            let text = input.get(start..end).unwrap_or_default();
            let kind = match text.strip_prefix('#') {
                Some(digits) => match digits.parse::<u64>() {
                    Ok(id) if id > 0 && digits.bytes().all(|b| b.is_ascii_digit()) => Kind::Id(id),
                    Ok(_) | Err(_) => {
                        return Err(parser.error_at(
                            start,
                            "a node id `#<1..2^64-1>`",
                            &format!("`{}`", shown(text)),
                        ));
                    }
                },
                None => Kind::Word,
            };
            parser.tokens.push(Token {
                text,
                offset: start,
                kind,
            });
        }
        Ok(parser)
    }

    fn error_at(&self, offset: usize, expected: &str, found: &str) -> GoalParseError {
        let column = self
            .input
            .get(..offset)
            .map_or(0, |head| head.chars().count())
            + 1;
        GoalParseError {
            offset,
            column,
            expected: expected.to_owned(),
            found: found.to_owned(),
        }
    }

    fn error_here(&self, expected: &str) -> GoalParseError {
        match self.tokens.get(self.next) {
            Some(token) => self.error_at(token.offset, expected, &describe(token)),
            None => self.error_at(self.input.len(), expected, "end of input"),
        }
    }

    fn peek(&self) -> Option<&Token<'a>> {
        self.tokens.get(self.next)
    }

    fn keyword(&mut self, keyword: &str) -> bool {
        let found = self.peek().is_some_and(|token| {
            token.kind == Kind::Word && token.text.eq_ignore_ascii_case(keyword)
        });
        if found {
            self.next += 1;
        }
        found
    }

    fn expect_keyword(&mut self, keyword: &str, display: &str) -> Result<(), GoalParseError> {
        if self.keyword(keyword) {
            Ok(())
        } else {
            Err(self.error_here(&format!("`{display}`")))
        }
    }

    fn name(&mut self, what: &str) -> Result<String, GoalParseError> {
        match self.peek() {
            Some(token) if token.kind == Kind::Quoted => {
                let name = token.text.to_owned();
                self.next += 1;
                Ok(name)
            }
            Some(token) if token.kind == Kind::Word && !is_keyword(token.text) => {
                let name = token.text.to_owned();
                self.next += 1;
                Ok(name)
            }
            Some(_) | None => Err(self.error_here(what)),
        }
    }

    fn node_id(&mut self) -> Option<NodeId> {
        let id = match self.peek()?.kind {
            Kind::Id(id) => id,
            Kind::Word | Kind::Quoted => return None,
        };
        self.next += 1;
        Some(NodeId(id))
    }

    fn end(&self) -> Result<(), GoalParseError> {
        match self.peek() {
            None => Ok(()),
            Some(_) => Err(self.error_here("end of goal")),
        }
    }
}

fn describe(token: &Token<'_>) -> String {
    match token.kind {
        Kind::Quoted => format!("\"{}\"", shown(token.text)),
        Kind::Word if is_keyword(token.text) => format!("keyword `{}`", token.text),
        Kind::Word | Kind::Id(_) => format!("`{}`", shown(token.text)),
    }
}

/// Parses a goal.
///
/// ```
/// use spade_planner::{Goal, parse_goal};
///
/// let goal = parse_goal("Inspect window in level-2 of building-1")?;
/// assert_eq!(
///     goal,
///     Goal::InspectIn {
///         feature: "window".into(),
///         level: "level-2".into(),
///         target: "building-1".into(),
///     }
/// );
/// let error = parse_goal("GoTo level-2 building-1").unwrap_err();
/// assert_eq!(error.column, 14);
/// # Ok::<(), spade_planner::GoalParseError>(())
/// ```
///
/// # Errors
/// [`GoalParseError`] with the byte offset and column of the first token that does not fit the
/// grammar; for a goal longer than [`MAX_GOAL_BYTES`], at the first byte past the limit (read
/// no further).
pub fn parse_goal(input: &str) -> Result<Goal, GoalParseError> {
    if input.len() > MAX_GOAL_BYTES {
        // The column of the last character boundary at or before the limit.
        let cut = (0..=MAX_GOAL_BYTES)
            .rev()
            .find(|at| input.is_char_boundary(*at))
            .unwrap_or(0);
        return Err(GoalParseError {
            offset: MAX_GOAL_BYTES,
            column: input.get(..cut).map_or(0, |head| head.chars().count()) + 1,
            expected: format!("a goal of at most {MAX_GOAL_BYTES} bytes"),
            found: format!("{} bytes", input.len()),
        });
    }
    let mut parser = Parser::new(input)?;
    let goal = if parser.keyword("goto") {
        if let Some(node_id) = parser.node_id() {
            Goal::GoToNode { node_id }
        } else {
            let first = parser.name("a target or level name, or `#<node id>`")?;
            if parser.keyword("of") {
                let target = parser.name("a target name")?;
                Goal::GoToLevel {
                    level: first,
                    target,
                }
            } else {
                Goal::GoToTarget { target: first }
            }
        }
    } else if parser.keyword("inspect") {
        if let Some(node_id) = parser.node_id() {
            Goal::InspectNode { node_id }
        } else {
            let first = parser.name("a feature name or class, or `#<node id>`")?;
            if parser.keyword("in") {
                let level = parser.name("a level name")?;
                parser.expect_keyword("of", "of")?;
                let target = parser.name("a target name")?;
                Goal::InspectIn {
                    feature: first,
                    level,
                    target,
                }
            } else {
                Goal::InspectClass { class: first }
            }
        }
    } else {
        return Err(parser.error_here("`GoTo` or `Inspect`"));
    };
    parser.end()?;
    Ok(goal)
}

impl FromStr for Goal {
    type Err = GoalParseError;

    fn from_str(input: &str) -> Result<Goal, GoalParseError> {
        parse_goal(input)
    }
}

/// A name as the grammar reads it back: quoted when it has blanks or is a keyword.
struct Name<'a>(&'a str);

impl fmt::Display for Name<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let plain = !self.0.is_empty()
            && !is_keyword(self.0)
            && !self.0.starts_with('#')
            && !self.0.chars().any(|c| c.is_whitespace() || c == '"');
        if plain {
            f.write_str(self.0)
        } else {
            write!(f, "\"{}\"", self.0)
        }
    }
}

impl fmt::Display for Goal {
    /// Writes the goal in the grammar [`parse_goal`] reads.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Goal::GoToTarget { target } => write!(f, "GoTo {}", Name(target)),
            Goal::GoToLevel { level, target } => {
                write!(f, "GoTo {} of {}", Name(level), Name(target))
            }
            Goal::InspectIn {
                feature,
                level,
                target,
            } => write!(
                f,
                "Inspect {} in {} of {}",
                Name(feature),
                Name(level),
                Name(target)
            ),
            Goal::InspectClass { class } => write!(f, "Inspect {}", Name(class)),
            Goal::GoToNode { node_id } => write!(f, "GoTo #{node_id}"),
            Goal::InspectNode { node_id } => write!(f, "Inspect #{node_id}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_form_parses() {
        let cases = [
            (
                "GoTo car-3",
                Goal::GoToTarget {
                    target: "car-3".into(),
                },
            ),
            (
                "goto level-1 OF building-2",
                Goal::GoToLevel {
                    level: "level-1".into(),
                    target: "building-2".into(),
                },
            ),
            (
                "Inspect open-window in Level-2 of Building-1",
                Goal::InspectIn {
                    feature: "open-window".into(),
                    level: "Level-2".into(),
                    target: "Building-1".into(),
                },
            ),
            (
                "Inspect crack",
                Goal::InspectClass {
                    class: "crack".into(),
                },
            ),
            (
                "GoTo #123",
                Goal::GoToNode {
                    node_id: NodeId(123),
                },
            ),
            ("Inspect #9", Goal::InspectNode { node_id: NodeId(9) }),
            (
                "GoTo \"main hall\" of \"of\"",
                Goal::GoToLevel {
                    level: "main hall".into(),
                    target: "of".into(),
                },
            ),
        ];
        for (text, goal) in cases {
            assert_eq!(parse_goal(text), Ok(goal.clone()), "{text}");
            assert_eq!(parse_goal(&goal.to_string()), Ok(goal), "{text}");
        }
    }

    #[test]
    fn errors_say_where() {
        let error = |text: &str| parse_goal(text).expect_err(text);
        assert_eq!(error("").offset, 0);
        assert_eq!(error("Fly to car-1").column, 1);
        let missing = error("GoTo");
        assert_eq!(
            (missing.offset, missing.found.as_str()),
            (4, "end of input")
        );
        assert_eq!(error("Inspect window in level-1 building-1").column, 27);
        assert_eq!(error("GoTo car-1 now").column, 12);
        assert_eq!(error("GoTo #12x").column, 6);
        assert_eq!(error("GoTo #0").column, 6);
        assert_eq!(error("GoTo \"car").column, 6);
        assert!(error("GoTo of").found.contains("keyword"));
        // columns count characters, offsets bytes
        let wide = error("GoTo é x");
        assert_eq!((wide.offset, wide.column), (8, 8));
    }
}
