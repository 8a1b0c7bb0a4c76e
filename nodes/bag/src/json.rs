//! Omni types as JSON with a JSON Schema: what a recording stores and what a live view
//! (Foxglove over WebSocket) sends for a sample of a known key.
//!
//! Schemas are draft-07 with every subschema inlined (Foxglove does not follow `$ref`), titled
//! with the type's stable name (`omni.PoseEstimate`), so Foxglove and PlotJuggler can plot
//! `pose.x`. JSON floats are printed shortest-round-trip and parsed exactly, so
//! wire -> JSON -> type -> wire gives back the exact bytes that were on the wire.

use omni_protocol::codec::{AnyMessage, DecodeError, InvalidValue, Message};
use omni_protocol::with_message_type;
use thiserror::Error;

/// Message encoding of omni types (MCAP `message_encoding`, Foxglove channel `encoding`).
pub const JSON_ENCODING: &str = "json";
/// Schema encoding of omni types.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// The JSON Schema of an omni type: draft-07, no `$ref` (subschemas inlined), titled with the
/// type's stable name.
pub fn json_schema<T: Message + schemars::JsonSchema>() -> serde_json::Value {
    let generator = schemars::generate::SchemaSettings::draft07()
        .with(|s| s.inline_subschemas = true)
        .into_generator();
    let mut schema = generator.into_root_schema_for::<T>().to_value();
    if let Some(obj) = schema.as_object_mut() {
        obj.insert("title".into(), T::TYPE_NAME.into());
    }
    schema
}

/// The JSON Schema of the omni type named `type_name` (e.g. `omni.Goal`).
pub fn json_schema_for(type_name: &str) -> Option<serde_json::Value> {
    with_message_type!(type_name, |T| Some(json_schema::<T>()), None)
}

/// Why a stored JSON message could not be turned back into an omni payload.
#[derive(Debug, Error)]
pub enum FromJsonError {
    #[error("unknown omni type {0:?}")]
    UnknownType(String),
    #[error("{ty}: not valid JSON for this type: {source}")]
    Json { ty: &'static str, source: serde_json::Error },
    #[error("{ty}: {source}")]
    Invalid { ty: &'static str, source: InvalidValue },
}

/// JSON (as stored in a recording) -> the omni type named `type_name`.
pub fn message_from_json(type_name: &str, json: &[u8]) -> Result<AnyMessage, FromJsonError> {
    with_message_type!(
        type_name,
        |T| {
            let msg: T = serde_json::from_slice(json)
                .map_err(|source| FromJsonError::Json { ty: T::TYPE_NAME, source })?;
            msg.validate().map_err(|source| FromJsonError::Invalid { ty: T::TYPE_NAME, source })?;
            Ok(AnyMessage::from(msg))
        },
        Err(FromJsonError::UnknownType(type_name.to_owned()))
    )
}

/// The wire payload and Zenoh encoding of a message: exactly what its publisher put.
pub fn to_wire(msg: &AnyMessage) -> (Vec<u8>, &'static str) {
    fn wire<T: Message>(m: &T) -> (Vec<u8>, &'static str) {
        (omni_protocol::encode(m), T::ENCODING)
    }
    match msg {
        AnyMessage::Goal(m) => wire(m),
        AnyMessage::GoalStatus(m) => wire(m),
        AnyMessage::TwistCmd(m) => wire(m),
        AnyMessage::EStop(m) => wire(m),
        AnyMessage::EStopRelease(m) => wire(m),
        AnyMessage::BridgeStatus(m) => wire(m),
        AnyMessage::WheelDutyCmd(m) => wire(m),
        AnyMessage::WheelState(m) => wire(m),
        AnyMessage::PoseEstimate(m) => wire(m),
        AnyMessage::LandmarkDetections(m) => wire(m),
        AnyMessage::LandmarkMapState(m) => wire(m),
        AnyMessage::ParamChange(m) => wire(m),
    }
}

/// A message as JSON: the fields of the Rust type (the untagged `AnyMessage` serialises as the
/// inner struct).
pub fn to_json(msg: &AnyMessage) -> serde_json::Value {
    // Plain structs of numbers, bools and strings always serialise.
    serde_json::to_value(msg).unwrap_or(serde_json::Value::Null)
}

/// The JSON bytes of a message, as a recording stores them.
pub fn to_json_bytes(msg: &AnyMessage) -> Vec<u8> {
    // As in `to_json`: omni types always serialise.
    serde_json::to_vec(msg).unwrap_or_default()
}

/// One wire sample as JSON, with what a viewer needs to show it.
#[derive(Debug, Clone)]
pub struct JsonSample {
    pub message: AnyMessage,
    /// The schema name and title, e.g. `omni.PoseEstimate`.
    pub type_name: &'static str,
    /// The message as JSON bytes (fields of the Rust type).
    pub json: Vec<u8>,
}

impl JsonSample {
    /// The JSON Schema of this sample's type ([`json_schema_for`] of [`Self::type_name`]).
    pub fn schema(&self) -> serde_json::Value {
        json_schema_for(self.type_name).unwrap_or(serde_json::Value::Null)
    }
}

/// A Zenoh sample (its encoding string and payload) -> JSON, if it is an omni type.
pub fn sample_to_json(zenoh_encoding: &str, payload: &[u8]) -> Result<JsonSample, DecodeError> {
    let message = AnyMessage::decode(zenoh_encoding, payload)?;
    Ok(JsonSample { type_name: message.type_name(), json: to_json_bytes(&message), message })
}
