//! spark-dsg attribute fields <-> SPADE attributes.
//!
//! A field becomes one typed attribute under `dsg.` and its path (`dsg.bounding_box.dimensions`):
//! a bool, an integer, a real, a text, or a vector of reals (an array of numbers each exact as a
//! 64-bit float, at most [`MAX_VECTOR`] long). What no typed value holds exactly (a null, which is
//! how spark-dsg writes NaN; an array of objects; an integer beyond 64-bit signed range; an empty
//! object) is kept as its JSON text under `dsg_json.`. A field too long for either (a text or
//! JSON over the store's 4096 bytes, a vector over [`MAX_VECTOR`] values, such as an object's
//! mesh vertex list) is dropped and counted by name. [`unflatten`] gives the fields back.

use std::collections::BTreeMap;

use serde_json::{Map, Number, Value};
use spade_model::AttrValue;
use spade_storage::MAX_TEXT_BYTES;

use super::{ATTR_PREFIX, JSON_ATTR_PREFIX};

/// The longest array kept as a vector attribute.
pub const MAX_VECTOR: usize = 4096;

/// Integers up to this magnitude are exact as a 64-bit float.
const EXACT_F64_INT: u64 = 1 << 53;

/// Where [`flatten`] writes, and what it could not keep.
pub(super) struct Sink<'a> {
    /// The node's or edge's attributes.
    pub attributes: &'a mut BTreeMap<String, AttrValue>,
    /// Dropped fields by path, counted.
    pub dropped: &'a mut BTreeMap<String, u64>,
}

/// Writes `fields` (but those named in `skip`) under `root` (`""` for a node's own fields,
/// `room.R3.` for a room kept on its floor).
pub(super) fn flatten(fields: &Map<String, Value>, root: &str, skip: &[&str], sink: &mut Sink<'_>) {
    for (key, value) in fields {
        if skip.contains(&key.as_str()) {
            continue;
        }
        flatten_value(root, key, value, sink);
    }
}

fn flatten_value(root: &str, path: &str, value: &Value, sink: &mut Sink<'_>) {
    let typed = |value: AttrValue, sink: &mut Sink<'_>| {
        sink.attributes
            .insert(format!("{root}{ATTR_PREFIX}{path}"), value);
    };
    match value {
        Value::Bool(flag) => typed(AttrValue::Bool(*flag), sink),
        Value::Number(number) => match (number.as_i64(), number.as_f64()) {
            (Some(int), _) => typed(AttrValue::Int(int), sink),
            (None, Some(real)) if number.is_f64() => typed(AttrValue::Float(real), sink),
            _ => keep_json(root, path, value, sink),
        },
        Value::String(text) if text.len() <= MAX_TEXT_BYTES => {
            typed(AttrValue::Text(text.clone()), sink);
        }
        Value::String(_) => drop_field(path, sink),
        Value::Array(items) => match exact_reals(items) {
            Some(reals) if reals.len() <= MAX_VECTOR => typed(AttrValue::Vector(reals), sink),
            Some(_) => drop_field(path, sink),
            None => keep_json(root, path, value, sink),
        },
        Value::Object(fields) => {
            let nestable = !fields.is_empty()
                && fields
                    .keys()
                    .all(|key| !key.is_empty() && !key.contains('.'));
            if nestable {
                for (key, inner) in fields {
                    flatten_value(root, &format!("{path}.{key}"), inner, sink);
                }
            } else {
                keep_json(root, path, value, sink);
            }
        }
        Value::Null => keep_json(root, path, value, sink),
    }
}

fn keep_json(root: &str, path: &str, value: &Value, sink: &mut Sink<'_>) {
    let text = value.to_string();
    if text.len() <= MAX_TEXT_BYTES {
        sink.attributes.insert(
            format!("{root}{JSON_ATTR_PREFIX}{path}"),
            AttrValue::Text(text),
        );
    } else {
        drop_field(path, sink);
    }
}

fn drop_field(path: &str, sink: &mut Sink<'_>) {
    *sink.dropped.entry(path.to_owned()).or_default() += 1;
}

/// The array as reals when every element is a number exact as a 64-bit float.
fn exact_reals(items: &[Value]) -> Option<Vec<f64>> {
    items
        .iter()
        .map(|item| {
            let number = item.as_number()?;
            if let Some(int) = number.as_i64() {
                (int.unsigned_abs() <= EXACT_F64_INT).then_some(int as f64)
            } else if number.is_f64() {
                number.as_f64()
            } else {
                None
            }
        })
        .collect()
}

/// The fields [`flatten`] wrote under `root`, nested again. A vector's whole numbers are
/// written as integers (spark-dsg reads index lists and reals alike from them).
pub(super) fn unflatten(
    attributes: &BTreeMap<String, AttrValue>,
    root: &str,
) -> Map<String, Value> {
    let mut fields = Map::new();
    for (key, value) in attributes.range(root.to_owned()..) {
        let Some(rest) = key.strip_prefix(root) else {
            break;
        };
        let (path, value) = if let Some(path) = rest.strip_prefix(ATTR_PREFIX) {
            (path, typed_json(value))
        } else if let Some(path) = rest.strip_prefix(JSON_ATTR_PREFIX) {
            let AttrValue::Text(text) = value else {
                continue;
            };
            let Ok(value) = serde_json::from_str(text) else {
                continue;
            };
            (path, value)
        } else {
            continue;
        };
        insert_path(&mut fields, path, value);
    }
    fields
}

fn typed_json(value: &AttrValue) -> Value {
    match value {
        AttrValue::Bool(flag) => Value::Bool(*flag),
        AttrValue::Int(int) => Value::from(*int),
        AttrValue::Float(real) => Number::from_f64(*real).map_or(Value::Null, Value::Number),
        AttrValue::Text(text) => Value::String(text.clone()),
        AttrValue::Vector(reals) => {
            Value::Array(reals.iter().map(|real| real_json(*real)).collect())
        }
    }
}

fn real_json(real: f64) -> Value {
    if real.fract() == 0.0 && real.abs() <= EXACT_F64_INT as f64 {
        Value::from(real as i64)
    } else {
        Number::from_f64(real).map_or(Value::Null, Value::Number)
    }
}

fn insert_path(fields: &mut Map<String, Value>, path: &str, value: Value) {
    match path.split_once('.') {
        None => {
            fields.insert(path.to_owned(), value);
        }
        Some((head, rest)) => {
            let entry = fields
                .entry(head.to_owned())
                .or_insert_with(|| Value::Object(Map::new()));
            if let Value::Object(inner) = entry {
                insert_path(inner, rest, value);
            }
        }
    }
}

/// Rewrites the legacy (1.0) encodings of a node's fields into the current ones, so that both
/// encodings of one graph import alike: a colour array `[r, g, b(, a)]` becomes `{r, g, b, a}`,
/// a bounding box's `min`/`max` become its `dimensions` and centre.
pub(super) fn normalise_legacy(fields: &mut Map<String, Value>) {
    if let Some(Value::Array(channels)) = fields.get("color") {
        let channel = |index: usize, default: u64| {
            channels
                .get(index)
                .cloned()
                .unwrap_or_else(|| Value::from(default))
        };
        let color = serde_json::json!({
            "r": channel(0, 0), "g": channel(1, 0), "b": channel(2, 0), "a": channel(3, 255),
        });
        fields.insert(String::from("color"), color);
    }
    if let Some(Value::Object(bbox)) = fields.get_mut("bounding_box")
        && !bbox.contains_key("dimensions")
        && let (Some(min), Some(max)) = (vector3(bbox.get("min")), vector3(bbox.get("max")))
    {
        let dimensions: Vec<f64> = (0..3).map(|axis| max[axis] - min[axis]).collect();
        let center: Vec<f64> = (0..3).map(|axis| (max[axis] + min[axis]) / 2.0).collect();
        bbox.remove("min");
        bbox.remove("max");
        bbox.insert(String::from("dimensions"), Value::from(dimensions));
        bbox.entry("world_P_center")
            .or_insert_with(|| Value::from(center));
        bbox.entry("world_R_center")
            .or_insert_with(|| serde_json::json!({"w": 1.0, "x": 0.0, "y": 0.0, "z": 0.0}));
    }
}

fn vector3(value: Option<&Value>) -> Option<[f64; 3]> {
    match value?.as_array()?.as_slice() {
        [x, y, z] => Some([x.as_f64()?, y.as_f64()?, z.as_f64()?]),
        _ => None,
    }
}
