//! How the messages of one channel become omni messages: JSON with an omni schema, or raw
//! bytes in an omni wire encoding.

use omni_protocol::codec::{AnyMessage, parse_encoding};

use super::ChannelInfo;
use crate::json::{self, JSON_ENCODING};

/// How the messages of one channel become omni messages.
pub(super) enum Decoder {
    Json(String),
    Wire(String),
    None(String),
}

impl Decoder {
    pub fn for_channel(c: &ChannelInfo) -> Decoder {
        match (c.message_encoding.as_str(), &c.schema_name) {
            (JSON_ENCODING, Some(name)) => Decoder::Json(name.clone()),
            (JSON_ENCODING, None) => Decoder::None("json channel without a schema".into()),
            _ => match &c.zenoh_encoding {
                Some(enc) if parse_encoding(enc).is_some() => Decoder::Wire(enc.clone()),
                Some(enc) => Decoder::None(format!("not an omni encoding: {enc:?}")),
                None => Decoder::None(format!(
                    "{} channel without a Zenoh encoding",
                    c.message_encoding
                )),
            },
        }
    }

    pub fn decode(&self, data: &[u8]) -> Result<AnyMessage, String> {
        match self {
            Decoder::Json(name) => json::message_from_json(name, data).map_err(|e| e.to_string()),
            Decoder::Wire(enc) => AnyMessage::decode(enc, data).map_err(|e| e.to_string()),
            Decoder::None(why) => Err(why.clone()),
        }
    }
}
