//! TOML configuration files: every error names the file, the key and the line.
//!
//! Every node's config goes through [`load`] / [`parse`]: serde does the syntax and the types
//! (unknown keys are refused by `deny_unknown_fields` on every config struct), then the type's
//! [`Validate`] checks the values and the failing key is located in the source for the message.

use std::fmt;
use std::path::Path;

use serde::de::DeserializeOwned;
use thiserror::Error;

/// A configuration file that could not be used.
#[derive(Debug, Clone, PartialEq, Error)]
pub struct ConfigError {
    /// The file (or `<built-in ...>` for embedded defaults).
    pub origin: String,
    /// 1-based line of the offending key, when known.
    pub line: Option<usize>,
    /// Dotted key path, when known.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.origin)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(key) = &self.key {
            write!(f, ": {key}")?;
        }
        write!(f, ": {}", self.message)
    }
}

/// A value check that names the failing key.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// Dotted path, e.g. `wheels.fl.port`.
    pub key: String,
    pub message: String,
}

impl Invalid {
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self { key: key.into(), message: message.into() }
    }
}

/// Checks a parsed config's values (ranges, consistency).
pub trait Validate {
    fn validate(&self) -> Result<(), Invalid>;
}

/// Reads and parses a config file.
pub fn load<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
        origin: origin.clone(),
        line: None,
        key: None,
        message: format!("cannot read: {e}"),
    })?;
    parse(&origin, &text)
}

/// Parses config text; `origin` names it in errors.
pub fn parse<T: DeserializeOwned + Validate>(origin: &str, text: &str) -> Result<T, ConfigError> {
    let value: T = toml::from_str(text).map_err(|e| {
        let line = e.span().map(|s| line_of_offset(text, s.start));
        ConfigError {
            origin: origin.to_owned(),
            line,
            key: None,
            message: e.message().trim().to_owned(),
        }
    })?;
    value.validate().map_err(|invalid| ConfigError {
        origin: origin.to_owned(),
        line: line_of_key(text, &invalid.key),
        key: Some(invalid.key),
        message: invalid.message,
    })?;
    Ok(value)
}

fn line_of_offset(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The 1-based line that sets the dotted `key` (`[table]` headers, `[[array]]` headers and
/// dotted keys are understood; an array index in `key` such as `waypoints.2` points at the
/// line holding the array's third element when elements sit one per line).
pub fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let mut table = String::new();
    // Inside a multi-line array: its dotted path and how many element lines came so far.
    let mut array: Option<(String, usize)> = None;
    for (n, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        if let Some((path, seen)) = &mut array {
            if line.starts_with(']') {
                array = None;
                continue;
            }
            let index = key.strip_prefix(path.as_str()).and_then(|r| r.strip_prefix('.'));
            if index.and_then(|i| i.split('.').next()?.parse::<usize>().ok()) == Some(*seen) {
                return Some(n + 1);
            }
            *seen += 1;
            continue;
        }
        if let Some(header) = line.strip_prefix('[') {
            table = unquote_path(header.trim_start_matches('[').trim_end_matches(']'));
            if table == key {
                return Some(n + 1);
            }
        } else if let Some((k, v)) = line.split_once('=') {
            let k = unquote_path(k);
            let full = if table.is_empty() { k } else { format!("{table}.{k}") };
            let v = v.trim();
            if full == key {
                return Some(n + 1);
            }
            if v.starts_with('[') && !v.ends_with(']') {
                array = Some((full, 0));
            } else if key.starts_with(&format!("{full}.")) {
                return Some(n + 1);
            }
        }
    }
    None
}

fn unquote_path(p: &str) -> String {
    p.split('.')
        .map(|c| c.trim().trim_matches('"').trim_matches('\''))
        .collect::<Vec<_>>()
        .join(".")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_keys_in_tables_and_arrays() {
        let text = "# robot\nname = \"x\"\n[wheels.fl]\nport = 3\n\n[wheels.fr]\nport = 2\n[course]\nwaypoints = [\n  [0, 0, 0],\n  [1, 1, 1],\n]\nscale = 0.8\n";
        assert_eq!(line_of_key(text, "name"), Some(2));
        assert_eq!(line_of_key(text, "wheels.fl.port"), Some(4));
        assert_eq!(line_of_key(text, "wheels.fr.port"), Some(7));
        assert_eq!(line_of_key(text, "wheels.fr"), Some(6));
        assert_eq!(line_of_key(text, "course.waypoints"), Some(9));
        assert_eq!(line_of_key(text, "course.waypoints.1"), Some(11));
        assert_eq!(line_of_key(text, "course.scale"), Some(13));
        assert_eq!(line_of_key(text, "nope"), None);
    }
}
