//! `--set key.path=value` overrides applied to a scenario's TOML before it is parsed and validated, so every
//! override goes through the same checks as the file itself.
//!
//! Paths are dotted table keys; an integer segment indexes an array (`line.towers.2.span_m=380`). The value is
//! read as a TOML value (`50`, `0.5`, `true`, `"text"`, `[1, 2]`, `{ a = 1 }`); anything that does not parse as
//! one is taken as a plain string.

use thiserror::Error;
use toml::{Table, Value};

/// Why an override could not be applied.
#[derive(Debug, Error, PartialEq)]
pub enum OverrideError {
    /// The argument has no `=`.
    #[error("override `{0}` is not of the form key.path=value")]
    MissingEquals(String),
    /// The key path is empty or has an empty segment.
    #[error("override `{0}` has an empty key segment")]
    EmptySegment(String),
    /// A segment names something that is not a table or array (e.g. indexes into a number).
    #[error("override `{path}`: `{segment}` is not inside a table or array")]
    NotAContainer { path: String, segment: String },
    /// An array index is out of range or not a number.
    #[error("override `{path}`: `{segment}` is not a valid index (array has {len} items)")]
    BadIndex {
        path: String,
        segment: String,
        len: usize,
    },
    /// The scenario text itself is not valid TOML.
    #[error("scenario is not valid TOML: {0}")]
    Parse(String),
}

/// Applies every `key.path=value` override to the TOML text and returns the new text.
pub fn apply_overrides(text: &str, sets: &[String]) -> Result<String, OverrideError> {
    let table: Table = text
        .parse()
        .map_err(|e: toml::de::Error| OverrideError::Parse(e.to_string()))?;
    let mut root = Value::Table(table);
    for set in sets {
        apply_one(&mut root, set)?;
    }
    toml::to_string(&root).map_err(|e| OverrideError::Parse(e.to_string()))
}

fn parse_value(raw: &str) -> Value {
    match format!("v = {raw}").parse::<Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or_else(|| Value::String(raw.to_string())),
        Err(_) => Value::String(raw.to_string()),
    }
}

fn child<'a>(
    cursor: &'a mut Value,
    segment: &str,
    path: &str,
    create: bool,
) -> Result<&'a mut Value, OverrideError> {
    match cursor {
        Value::Table(t) => {
            if create && !t.contains_key(segment) {
                t.insert(segment.to_string(), Value::Table(Table::new()));
            }
            t.get_mut(segment)
                .ok_or_else(|| OverrideError::NotAContainer {
                    path: path.to_string(),
                    segment: segment.to_string(),
                })
        }
        Value::Array(a) => {
            let len = a.len();
            let bad = || OverrideError::BadIndex {
                path: path.to_string(),
                segment: segment.to_string(),
                len,
            };
            let index: usize = segment.parse().map_err(|_| bad())?;
            a.get_mut(index).ok_or_else(bad)
        }
        _ => Err(OverrideError::NotAContainer {
            path: path.to_string(),
            segment: segment.to_string(),
        }),
    }
}

fn apply_one(root: &mut Value, set: &str) -> Result<(), OverrideError> {
    let (path, raw) = set
        .split_once('=')
        .ok_or_else(|| OverrideError::MissingEquals(set.to_string()))?;
    let path = path.trim();
    let segments: Vec<&str> = path.split('.').map(str::trim).collect();
    if segments.iter().any(|s| s.is_empty()) {
        return Err(OverrideError::EmptySegment(set.to_string()));
    }
    let Some((last, parents)) = segments.split_last() else {
        return Err(OverrideError::EmptySegment(set.to_string()));
    };
    let mut cursor = root;
    for segment in parents {
        cursor = child(cursor, segment, path, true)?;
    }
    let value = parse_value(raw.trim());
    match cursor {
        Value::Table(t) => {
            t.insert((*last).to_string(), value);
            Ok(())
        }
        other => {
            *child(other, last, path, false)? = value;
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "seed = 1\n[flight]\naltitude_m = 45.0\n[[line.towers]]\nid = \"A\"\n[[line.towers]]\nid = \"B\"\nspan_m = 300.0\n";

    fn parsed(text: &str) -> Table {
        text.parse().unwrap()
    }

    #[test]
    fn sets_numbers_strings_and_array_items() {
        let sets = [
            "flight.altitude_m=50".to_string(),
            "line.towers.1.span_m = 380.5".to_string(),
            "name=paper run".to_string(),
            "link.loss = 0.1".to_string(),
        ];
        let t = parsed(&apply_overrides(TEXT, &sets).unwrap());
        assert_eq!(t["flight"]["altitude_m"].as_integer(), Some(50));
        assert_eq!(t["line"]["towers"][1]["span_m"].as_float(), Some(380.5));
        assert_eq!(t["name"].as_str(), Some("paper run"));
        assert_eq!(t["link"]["loss"].as_float(), Some(0.1));
        assert_eq!(t["line"]["towers"][0]["id"].as_str(), Some("A"));
    }

    #[test]
    fn bad_overrides_are_clear_errors() {
        assert!(matches!(
            apply_overrides(TEXT, &["flight.altitude_m".into()]),
            Err(OverrideError::MissingEquals(_))
        ));
        assert!(matches!(
            apply_overrides(TEXT, &["flight..x=1".into()]),
            Err(OverrideError::EmptySegment(_))
        ));
        assert!(matches!(
            apply_overrides(TEXT, &["line.towers.7.span_m=1".into()]),
            Err(OverrideError::BadIndex { len: 2, .. })
        ));
        assert!(matches!(
            apply_overrides(TEXT, &["seed.x=1".into()]),
            Err(OverrideError::NotAContainer { .. })
        ));
        assert!(matches!(
            apply_overrides("= broken", &[]),
            Err(OverrideError::Parse(_))
        ));
    }
}
