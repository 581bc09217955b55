//! The goal parser (`spade_planner::parse_goal`): token soups of keywords in any case, names,
//! quoted names (closed or not), node ids (valid, zero, overflowing, with trailing junk) and
//! unusual blanks, goals around the length limit with multi-byte characters across it, and
//! every goal the grammar can write read back.

use proptest::prelude::*;
use spade_fuzz::{DEFAULT_CASES, cases, run};
use spade_model::NodeId;
use spade_planner::{Goal, GoalParseError, MAX_GOAL_BYTES, parse_goal};

fn token() -> BoxedStrategy<String> {
    prop_oneof![
        3 => prop_oneof![
            Just("GoTo"), Just("goto"), Just("GOTO"), Just("Inspect"), Just("inspect"),
            Just("of"), Just("OF"), Just("in"), Just("In"),
        ]
        .prop_map(str::to_owned),
        3 => "[A-Za-z][A-Za-z0-9_-]{0,10}",
        1 => any::<u64>().prop_map(|id| format!("#{id}")),
        1 => prop_oneof![
            Just("#0"), Just("#"), Just("#18446744073709551616"), Just("#12x"), Just("#-1"),
            Just("#+5"), Just("#٣"),
        ]
        .prop_map(str::to_owned),
        1 => "\"[^\"]{0,8}\"?",
        1 => "\\PC{1,6}",
        1 => "[é漢🚀\u{300}]{1,4}",
    ]
    .boxed()
}

fn blank() -> impl Strategy<Value = &'static str> {
    prop_oneof![
        6 => Just(" "),
        1 => Just(""),
        1 => Just("\t"),
        1 => Just("  \n"),
        1 => Just("\u{3000}"),
        1 => Just("\u{85}"),
        1 => Just("\u{a0}"),
    ]
}

fn soup() -> BoxedStrategy<String> {
    proptest::collection::vec((blank(), token()), 0..9)
        .prop_map(|parts| {
            parts
                .into_iter()
                .map(|(blank, token)| format!("{blank}{token}"))
                .collect()
        })
        .boxed()
}

/// A goal just under, at or over the limit, padded with a name of multi-byte characters so
/// that the limit may fall inside one.
fn long() -> BoxedStrategy<String> {
    (
        prop_oneof![Just("GoTo "), Just("Inspect x in y of ")],
        prop_oneof![Just("a"), Just("é"), Just("漢"), Just("🚀")],
        (MAX_GOAL_BYTES - 8)..(MAX_GOAL_BYTES + 8),
    )
        .prop_map(|(head, unit, bytes)| {
            let mut goal = head.to_owned();
            while goal.len() < bytes {
                goal.push_str(unit);
            }
            goal
        })
        .boxed()
}

fn name() -> BoxedStrategy<String> {
    prop_oneof![
        4 => "[A-Za-z0-9][A-Za-z0-9_-]{0,10}",
        1 => prop_oneof![Just("of"), Just("GOTO"), Just("In"), Just("#12"), Just("#")]
            .prop_map(str::to_owned),
        1 => "[a-z]{1,4} [a-z]{1,4}",
        1 => "[^\"]{1,8}",
    ]
    .boxed()
}

fn goal() -> BoxedStrategy<Goal> {
    prop_oneof![
        name().prop_map(|target| Goal::GoToTarget { target }),
        (name(), name()).prop_map(|(level, target)| Goal::GoToLevel { level, target }),
        (name(), name(), name()).prop_map(|(feature, level, target)| Goal::InspectIn {
            feature,
            level,
            target
        }),
        name().prop_map(|class| Goal::InspectClass { class }),
        (1..=u64::MAX).prop_map(|id| Goal::GoToNode {
            node_id: NodeId(id)
        }),
        (1..=u64::MAX).prop_map(|id| Goal::InspectNode {
            node_id: NodeId(id)
        }),
    ]
    .boxed()
}

/// The error points into the input: a byte offset at most its length, the column of that
/// place, a short echo of what was found.
fn check_error(input: &str, error: &GoalParseError) -> Result<(), TestCaseError> {
    prop_assert!(
        error.offset <= input.len(),
        "offset past the end: {error:?}"
    );
    prop_assert!(!error.expected.is_empty());
    prop_assert!(
        error.found.chars().count() <= 80,
        "echoes too much: {error:?}"
    );
    if input.len() <= MAX_GOAL_BYTES {
        prop_assert!(input.is_char_boundary(error.offset), "{error:?}");
        let column = input[..error.offset].chars().count() + 1;
        prop_assert_eq!(error.column, column);
    } else {
        prop_assert_eq!(error.offset, MAX_GOAL_BYTES);
    }
    Ok(())
}

#[test]
fn goal_parser_refuses_with_a_position() {
    let inputs = prop_oneof![6 => soup(), 1 => long(), 1 => "\\PC{0,40}"];
    run("goal", cases(DEFAULT_CASES), inputs, |input| {
        match parse_goal(&input) {
            Ok(goal) => {
                prop_assert!(input.len() <= MAX_GOAL_BYTES);
                prop_assert_eq!(parse_goal(&goal.to_string()), Ok(goal));
            }
            Err(error) => check_error(&input, &error)?,
        }
        Ok(())
    });
}

#[test]
fn goal_parser_reads_back_every_goal_it_writes() {
    run("goal-roundtrip", cases(DEFAULT_CASES), goal(), |goal| {
        let text = goal.to_string();
        prop_assert_eq!(parse_goal(&text), Ok(goal), "{}", text);
        Ok(())
    });
}
