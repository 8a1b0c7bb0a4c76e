//! Runtime parameters: a node's config struct seen as named leaves that can be read and set
//! while it runs (`omni param`, Foxglove's Parameters panel).
//!
//! A [`ParamTable`] holds the config a node runs with. Its parameters are the leaves of the
//! config's serde form, named by their dotted path in the TOML file (`gains.k_rho` in
//! `configs/controller/*.toml`), so a name set at runtime is the key `--write` stores in the
//! file. A set goes through the same two checks as a file: serde (the type) and the config's
//! [`Validate`] (the rules), on the whole config with the new value in it; a value refused by
//! either changes nothing. Leaves under a read-only pattern (safety limits, structural
//! settings) are listed but cannot be set. Pure: no I/O, no clock; the Zenoh shell is
//! `omni_runtime::params`.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use thiserror::Error;

use crate::config::Validate;

/// One parameter as a node reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Param {
    /// Full dotted name, the node first: `controller.gains.k_rho`.
    pub name: String,
    pub value: Value,
    /// Listed, but not settable at runtime.
    pub read_only: bool,
}

/// A set that was applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParamSet {
    /// The parameter with its new value (as the config holds it: `2` set on a float is `2.0`).
    pub param: Param,
    pub previous: Value,
}

/// Why a parameter could not be read or set. Every variant names the parameter.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    #[error("{node} has no parameter {name:?} (omni param list {node})")]
    Unknown { node: String, name: String },
    #[error("{node}.{name} is ambiguous: it could be {candidates}")]
    Ambiguous { node: String, name: String, candidates: String },
    #[error(
        "{name} is read-only at runtime ({why}): change it in the node's file and restart the node"
    )]
    ReadOnly { name: String, why: String },
    #[error("{name} = {value}: {message}; nothing changed")]
    Refused { name: String, value: String, message: String },
}

/// A read-only pattern: a dotted path whose `*` chunks match any one chunk; it covers every
/// leaf under it.
#[derive(Debug, Clone, PartialEq)]
pub struct ReadOnly {
    pub pattern: &'static str,
    /// Why, for the error: "a safety limit", "the wiring".
    pub why: &'static str,
}

/// A node's config, as runtime parameters.
#[derive(Debug, Clone)]
pub struct ParamTable<T> {
    node: String,
    config: T,
    read_only: Vec<ReadOnly>,
}

impl<T: Serialize + DeserializeOwned + Validate + Clone> ParamTable<T> {
    /// `config` (already validated: the node runs with it) as `node`'s parameters.
    pub fn new(node: &str, config: T, read_only: Vec<ReadOnly>) -> Self {
        Self { node: node.to_owned(), config, read_only }
    }

    pub fn node(&self) -> &str {
        &self.node
    }

    /// The config with every set so far applied.
    pub fn config(&self) -> &T {
        &self.config
    }

    /// Every parameter, in path order.
    pub fn list(&self) -> Vec<Param> {
        let mut leaves = Vec::new();
        flatten("", &self.tree(), &mut leaves);
        leaves.into_iter().map(|(path, value)| self.param(&path, value)).collect()
    }

    /// The parameter `name` names: its path (`gains.k_rho`), or the end of exactly one path
    /// (`k_rho`); the node's own name in front (`controller.k_rho`) is allowed.
    pub fn get(&self, name: &str) -> Result<Param, ParamError> {
        let path = self.resolve(name)?;
        let value = lookup(&self.tree(), &path).cloned().unwrap_or(Value::Null);
        Ok(self.param(&path, value))
    }

    /// Sets `name` to `value` if the config with it passes serde and [`Validate`]; otherwise
    /// nothing changes.
    pub fn set(&mut self, name: &str, value: Value) -> Result<ParamSet, ParamError> {
        let path = self.resolve(name)?;
        let full = self.full_name(&path);
        if let Some(rule) = self.read_only_rule(&path) {
            return Err(ParamError::ReadOnly { name: full, why: rule.why.to_owned() });
        }
        let refused = |message: String| ParamError::Refused {
            name: full.clone(),
            value: value.to_string(),
            message,
        };
        let mut tree = self.tree();
        let slot = lookup_mut(&mut tree, &path).ok_or_else(|| refused("no such leaf".into()))?;
        if matches!(slot, Value::Object(_)) {
            return Err(refused("a table, not a value: set one of its keys".into()));
        }
        let previous = std::mem::replace(slot, value.clone());
        let config: T = serde_json::from_value(tree)
            .map_err(|e| refused(format!("not a value of this parameter's type ({e})")))?;
        config.validate().map_err(|invalid| {
            refused(format!("breaks the rule on {}: {}", invalid.key, invalid.message))
        })?;
        self.config = config;
        let now = lookup(&self.tree(), &path).cloned().unwrap_or(Value::Null);
        Ok(ParamSet { param: self.param(&path, now), previous })
    }

    fn tree(&self) -> Value {
        // A config of numbers, strings and tables always has a JSON form.
        serde_json::to_value(&self.config).unwrap_or(Value::Null)
    }

    fn full_name(&self, path: &str) -> String {
        format!("{}.{path}", self.node)
    }

    fn param(&self, path: &str, value: Value) -> Param {
        let read_only = self.read_only_rule(path).is_some();
        Param { name: self.full_name(path), value, read_only }
    }

    fn read_only_rule(&self, path: &str) -> Option<&ReadOnly> {
        self.read_only.iter().find(|r| covers(r.pattern, path))
    }

    fn resolve(&self, name: &str) -> Result<String, ParamError> {
        let own = format!("{}.", self.node);
        let name = name.strip_prefix(&own).unwrap_or(name);
        let mut leaves = Vec::new();
        flatten("", &self.tree(), &mut leaves);
        if leaves.iter().any(|(p, _)| p == name) {
            return Ok(name.to_owned());
        }
        let suffix = format!(".{name}");
        let matches: Vec<&String> =
            leaves.iter().map(|(p, _)| p).filter(|p| p.ends_with(&suffix)).collect();
        match matches.as_slice() {
            [one] => Ok((*one).clone()),
            [] => Err(ParamError::Unknown { node: self.node.clone(), name: name.to_owned() }),
            many => Err(ParamError::Ambiguous {
                node: self.node.clone(),
                name: name.to_owned(),
                candidates: many.iter().map(|p| self.full_name(p)).collect::<Vec<_>>().join(", "),
            }),
        }
    }
}

/// A value typed on the command line: JSON (`1.5`, `true`, `"boost"`, `[1, 2]`), or else the
/// text itself as a string (`boost`).
pub fn parse_value(text: &str) -> Value {
    serde_json::from_str(text.trim()).unwrap_or_else(|_| Value::String(text.trim().to_owned()))
}

/// Whether `pattern` (dotted, `*` for any one chunk) is `path` or a table above it.
fn covers(pattern: &str, path: &str) -> bool {
    let mut chunks = path.split('.');
    pattern.split('.').all(|p| chunks.next().is_some_and(|c| p == "*" || p == c))
}

fn flatten(prefix: &str, value: &Value, out: &mut Vec<(String, Value)>) {
    match value {
        Value::Object(map) => {
            for (k, v) in map {
                let path = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&path, v, out);
            }
        }
        leaf if !prefix.is_empty() => out.push((prefix.to_owned(), leaf.clone())),
        _ => {}
    }
}

fn lookup<'a>(value: &'a Value, path: &str) -> Option<&'a Value> {
    path.split('.').try_fold(value, |v, k| v.as_object()?.get(k))
}

fn lookup_mut<'a>(value: &'a mut Value, path: &str) -> Option<&'a mut Value> {
    path.split('.').try_fold(value, |v, k| v.as_object_mut()?.get_mut(k))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Invalid;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Gains {
        k_rho: f64,
        k_alpha: f64,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Limits {
        v_max_m_s: f64,
        k_rho: f64,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Params {
        ticks: u32,
        mode: String,
        gains: Gains,
        safety: Limits,
    }

    impl Validate for Params {
        fn validate(&self) -> Result<(), Invalid> {
            if self.gains.k_rho <= 0.0 {
                return Err(Invalid::new("gains.k_rho", "must be positive"));
            }
            if self.gains.k_alpha < self.gains.k_rho {
                return Err(Invalid::new("gains.k_alpha", "must be at least k_rho"));
            }
            Ok(())
        }
    }

    fn table() -> ParamTable<Params> {
        let config = Params {
            ticks: 3,
            mode: "boost".into(),
            gains: Gains { k_rho: 1.0, k_alpha: 4.0 },
            safety: Limits { v_max_m_s: 0.5, k_rho: 9.0 },
        };
        ParamTable::new(
            "controller",
            config,
            vec![ReadOnly { pattern: "safety", why: "a safety limit" }],
        )
    }

    #[test]
    fn lists_every_leaf_by_its_file_path() {
        let names: Vec<(String, bool)> =
            table().list().into_iter().map(|p| (p.name, p.read_only)).collect();
        assert_eq!(
            names,
            [
                ("controller.gains.k_alpha", false),
                ("controller.gains.k_rho", false),
                ("controller.mode", false),
                ("controller.safety.k_rho", true),
                ("controller.safety.v_max_m_s", true),
                ("controller.ticks", false),
            ]
            .map(|(n, r)| (n.to_owned(), r))
        );
    }

    #[test]
    fn a_unique_end_of_a_name_is_enough() {
        let t = table();
        assert_eq!(t.get("controller.k_alpha").unwrap().name, "controller.gains.k_alpha");
        assert_eq!(t.get("gains.k_alpha").unwrap().value, Value::from(4.0));
        assert_eq!(t.get("ticks").unwrap().value, Value::from(3));
        let err = t.get("k_rho").unwrap_err();
        assert!(
            matches!(&err, ParamError::Ambiguous { candidates, .. }
                if candidates == "controller.gains.k_rho, controller.safety.k_rho"),
            "{err}"
        );
        assert!(matches!(t.get("k_beta"), Err(ParamError::Unknown { .. })));
        // A table is not a parameter.
        assert!(matches!(t.get("gains"), Err(ParamError::Unknown { .. })));
    }

    #[test]
    fn a_set_is_checked_by_the_types_and_the_rules_and_a_refusal_changes_nothing() {
        let mut t = table();
        let set = t.set("controller.gains.k_rho", parse_value("2")).unwrap();
        assert_eq!(set.previous, Value::from(1.0));
        // As the config holds it: a float.
        assert_eq!(set.param.value, Value::from(2.0));
        assert_eq!(t.config().gains.k_rho, 2.0);

        let before = t.config().clone();
        let err = t.set("gains.k_rho", parse_value("-1")).unwrap_err().to_string();
        assert_eq!(
            err,
            "controller.gains.k_rho = -1: breaks the rule on gains.k_rho: must be positive; \
             nothing changed"
        );
        // A rule on another key, broken by this one.
        let err = t.set("gains.k_rho", parse_value("5")).unwrap_err().to_string();
        assert!(err.contains("gains.k_alpha: must be at least k_rho"), "{err}");
        let err = t.set("ticks", parse_value("1.5")).unwrap_err().to_string();
        assert!(err.starts_with("controller.ticks = 1.5: not a value of this parameter's type"));
        let err = t.set("gains.k_rho", parse_value("fast")).unwrap_err().to_string();
        assert!(err.contains("not a value of this parameter's type"), "{err}");
        assert_eq!(t.config(), &before);

        assert_eq!(t.set("mode", parse_value("zero")).unwrap().param.value, "zero");
    }

    #[test]
    fn read_only_parameters_are_listed_and_never_set() {
        let mut t = table();
        let err = t.set("safety.v_max_m_s", Value::from(5.0)).unwrap_err();
        assert_eq!(
            err.to_string(),
            "controller.safety.v_max_m_s is read-only at runtime (a safety limit): change it in \
             the node's file and restart the node"
        );
        assert_eq!(t.config().safety.v_max_m_s, 0.5);
        assert!(t.get("safety.v_max_m_s").unwrap().read_only);
    }

    #[test]
    fn patterns_match_chunks_not_prefixes_of_names() {
        assert!(covers("wheels.*.port", "wheels.fl.port"));
        assert!(!covers("wheels.*.port", "wheels.fl.sign"));
        assert!(covers("safety", "safety.max_speed_m_s"));
        assert!(!covers("safety", "safety_margin"));
        assert!(!covers("a.b", "a"));
    }
}
