//! TOML configuration files: every error names the file, the key and the line.
//!
//! Every node's config goes through [`load`] / [`parse`]: serde does the syntax and the types
//! (unknown keys are refused by `deny_unknown_fields` on every config struct), then the type's
//! [`Validate`] checks the values, and the failing key is located by the spans of `toml`'s own
//! parse ([`line_of_key`]) for the message.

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

/// The 1-based line that sets the dotted `key`, from the spans of `toml`'s own parse (so a `#`
/// or a `=` inside a string, quoted keys and inline tables are read as TOML reads them). A
/// numeric component indexes an array: `waypoints.2` is the line of the array's third element.
/// When the key is not written in full (a value left at its default), the line of the deepest
/// part that is; `None` when not even its first part is, or the text is not TOML.
pub fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let doc = toml::de::DeTable::parse(text).ok()?;
    let mut table = Some(doc.get_ref());
    let mut array: Option<&toml::de::DeArray> = None;
    let mut found: Option<std::ops::Range<usize>> = None;
    for part in key.split('.') {
        // A key's own span for a table entry, the element's for an array element.
        let value = if let Some(t) = table {
            let Some((k, v)) = t.get_key_value(part) else { break };
            found = Some(k.span());
            v
        } else if let Some(a) = array {
            let Some(v) = part.parse::<usize>().ok().and_then(|i| a.get(i)) else { break };
            found = Some(v.span());
            v
        } else {
            break;
        };
        (table, array) = match value.get_ref() {
            toml::de::DeValue::Table(t) => (Some(t), None),
            toml::de::DeValue::Array(a) => (None, Some(a)),
            _ => (None, None),
        };
    }
    found.map(|span| line_of_offset(text, span.start))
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
        // Written only in part: the deepest part that is.
        assert_eq!(line_of_key(text, "wheels.fl.gain_rad_s_per_duty"), Some(3));
    }

    #[test]
    fn a_hash_or_an_equals_sign_inside_a_string_is_not_a_comment_or_a_key() {
        let text = "name = \"robot # 1\" # the name\nnote = \"a = b\"\n[wheels.fl]\nport = \"#3\"\nsign = 1\n";
        assert_eq!(line_of_key(text, "note"), Some(2));
        assert_eq!(line_of_key(text, "wheels.fl.port"), Some(4));
        assert_eq!(line_of_key(text, "wheels.fl.sign"), Some(5));
    }

    #[test]
    fn arrays_of_tables_and_inline_tables_are_found() {
        let text = "[[process]]\nname = \"a\"\n\n[[process]]\nname = \"b\"\nargs = []\n\
                    point = { x = 1, y = 2 }\n";
        assert_eq!(line_of_key(text, "process.1.args"), Some(6));
        assert_eq!(line_of_key(text, "process.1.name"), Some(5));
        assert_eq!(line_of_key(text, "process.0.name"), Some(2));
        assert_eq!(line_of_key(text, "process.1.point.y"), Some(7));
    }

    /// A config whose check fails on a key written after a string holding `#`: a finder that
    /// cuts each line at its first `#` reads `tags = ["` as the start of a multi-line array and
    /// loses every line after it.
    #[derive(Debug, serde::Deserialize)]
    struct Named {
        name: String,
        #[serde(default)]
        tags: Vec<String>,
        #[serde(default)]
        limits: Limits,
    }

    #[derive(Debug, Default, serde::Deserialize)]
    struct Limits {
        speed: f64,
    }

    impl Validate for Named {
        fn validate(&self) -> Result<(), Invalid> {
            if self.limits.speed < 0.0 {
                return Err(Invalid::new("limits.speed", "must be >= 0"));
            }
            Ok(())
        }
    }

    #[test]
    fn a_bad_key_after_a_hash_in_a_string_names_its_line() {
        let text = "name = \"#1\"\ntags = [\"#a\", \"b\"]\n[limits]\nspeed = -1 # bad\n";
        let err = parse::<Named>("n.toml", text).unwrap_err();
        assert_eq!(err.to_string(), "n.toml:4: limits.speed: must be >= 0");
        assert_eq!(err.line, Some(4));
        let inline = "name = 'a # b'\nlimits = { speed = -2 }\n";
        let err = parse::<Named>("n.toml", inline).unwrap_err();
        assert_eq!(err.to_string(), "n.toml:2: limits.speed: must be >= 0");
        let ok = parse::<Named>("n.toml", "name = \"x\"\ntags = [\"#\"]\n").unwrap();
        assert_eq!((ok.name.as_str(), ok.tags.len()), ("x", 1));
    }
}
