//! Runtime parameters (`log/param`): what a node's parameters were changed to, and from, so a
//! recording shows when the numbers the robot drove with changed.

use serde::{Deserialize, Serialize};

use crate::cmd::{check_len, cut};
use crate::codec::InvalidValue;
use crate::common::Header;

/// The longest node name a [`ParamChange`] carries.
pub const PARAM_NODE_MAX_BYTES: usize = 64;
/// The longest dotted parameter name a [`ParamChange`] carries.
pub const PARAM_NAME_MAX_BYTES: usize = 160;
/// The longest value (JSON text) a [`ParamChange`] carries, new or previous.
pub const PARAM_VALUE_MAX_BYTES: usize = 512;

/// `log/param`: a node changed one of its runtime parameters (`omni param set`, Foxglove's
/// Parameters panel), so a recording shows when the numbers the robot drove with changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(schemars::JsonSchema))]
pub struct ParamChange {
    pub header: Header,
    /// The node that changed it (`controller`, `motor-bridge`, ...); at most
    /// [`PARAM_NODE_MAX_BYTES`].
    pub node: String,
    /// Full dotted name, `controller.gains.k_rho`; at most [`PARAM_NAME_MAX_BYTES`].
    pub name: String,
    /// The new value, as JSON text (`1.5`, `true`, `"boost"`); at most
    /// [`PARAM_VALUE_MAX_BYTES`].
    pub value: String,
    /// The value before, as JSON text; at most [`PARAM_VALUE_MAX_BYTES`].
    pub previous: String,
}

impl ParamChange {
    /// `node` changed `name` from `previous` to `value` (both JSON text). Each string is cut to
    /// its limit (on a char boundary), so a change always encodes within the decode limit; the
    /// header is the publisher's to stamp.
    pub fn new(node: &str, name: &str, value: &str, previous: &str) -> Self {
        Self {
            header: Header::default(),
            node: cut(node, PARAM_NODE_MAX_BYTES),
            name: cut(name, PARAM_NAME_MAX_BYTES),
            value: cut(value, PARAM_VALUE_MAX_BYTES),
            previous: cut(previous, PARAM_VALUE_MAX_BYTES),
        }
    }

    pub(crate) fn check(&self) -> Result<(), InvalidValue> {
        const W: &str = "ParamChange";
        check_len(W, "node (length)", &self.node, PARAM_NODE_MAX_BYTES)?;
        check_len(W, "name (length)", &self.name, PARAM_NAME_MAX_BYTES)?;
        check_len(W, "value (length)", &self.value, PARAM_VALUE_MAX_BYTES)?;
        check_len(W, "previous (length)", &self.previous, PARAM_VALUE_MAX_BYTES)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{AnyMessage, DecodeError, Message, decode, encode};

    fn change() -> ParamChange {
        ParamChange {
            header: Header::new(4, 1_000_000_000),
            ..ParamChange::new("controller", "controller.gains.k_rho", "1.5", "4.0")
        }
    }

    #[test]
    fn round_trips_through_the_codec() {
        let m = change();
        let bytes = encode(&m);
        assert_eq!(bytes[0], ParamChange::VERSION);
        assert_eq!(decode::<ParamChange>(&bytes).unwrap(), m);
        assert_eq!(ParamChange::ENCODING, "application/x-omni-bincode;omni.ParamChange/1");
        let any = AnyMessage::decode(ParamChange::ENCODING, &bytes).unwrap();
        assert_eq!(any.type_name(), "omni.ParamChange");
        assert_eq!(any, AnyMessage::ParamChange(m));
        // JSON text of any kind, and non-ASCII, travel as they are.
        let m = ParamChange::new("motor-bridge", "bridge.mode", "\"boost ✓\"", "null");
        assert_eq!(decode::<ParamChange>(&encode(&m)).unwrap(), m);
    }

    #[test]
    fn over_long_fields_are_refused_at_decode_naming_the_field() {
        let refused = |f: &dyn Fn(&mut ParamChange), field: &str| {
            let mut m = change();
            f(&mut m);
            let err = decode::<ParamChange>(&encode(&m)).unwrap_err();
            assert!(matches!(err, DecodeError::Invalid { .. }), "{err}");
            assert!(err.to_string().contains(&format!("ParamChange.{field} (length)")), "{err}");
        };
        refused(&|m| m.node = "n".repeat(PARAM_NODE_MAX_BYTES + 1), "node");
        refused(&|m| m.name = "a.".repeat(PARAM_NAME_MAX_BYTES / 2 + 1), "name");
        refused(&|m| m.value = "1".repeat(PARAM_VALUE_MAX_BYTES + 1), "value");
        refused(&|m| m.previous = "2".repeat(PARAM_VALUE_MAX_BYTES + 1), "previous");
        // At the limit is fine.
        let mut m = change();
        m.value = "1".repeat(PARAM_VALUE_MAX_BYTES);
        assert_eq!(decode::<ParamChange>(&encode(&m)).unwrap(), m);
    }

    #[test]
    fn new_cuts_every_string_on_a_char_boundary() {
        let long = "é".repeat(400);
        let m = ParamChange::new(&long, &long, &long, &long);
        assert_eq!(m.node.len(), PARAM_NODE_MAX_BYTES);
        assert_eq!(m.name.len(), PARAM_NAME_MAX_BYTES);
        assert_eq!(m.value.len(), PARAM_VALUE_MAX_BYTES);
        assert_eq!(m.previous.len(), PARAM_VALUE_MAX_BYTES);
        // The largest change there can be, with the widest header: within the decode limit.
        let m = ParamChange { header: Header::new(u64::MAX, u64::MAX), ..m };
        let bytes = encode(&m);
        assert!(bytes.len() <= crate::codec::DECODE_LIMIT_BYTES, "{} bytes", bytes.len());
        assert_eq!(decode::<ParamChange>(&bytes).unwrap(), m);
    }
}
