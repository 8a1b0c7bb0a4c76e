//! Omni samples in MCAP files: what `omni record` writes and `omni replay`, `info` and `plot`
//! read.
//!
//! * One channel per Zenoh key (topic = the key, e.g. `omni/robot/state/pose`).
//! * Omni types are stored as `json` messages with a `jsonschema` schema named after the type
//!   (`omni.PoseEstimate`), generated from the Rust types by schemars: draft-07 with every
//!   subschema inlined (Foxglove does not follow `$ref`), so Foxglove and PlotJuggler can plot
//!   `pose.x`. JSON floats are printed shortest-round-trip, so JSON -> type -> codec gives back
//!   the exact bytes that were on the wire.
//! * Anything else (another encoding, an omni payload that does not decode) is stored as the
//!   raw bytes, with message encoding [`RAW_ENCODING`]; the Zenoh encoding is in the channel's
//!   metadata under [`META_ZENOH_ENCODING`] either way.
//! * `log_time` = receive time at the recorder, `publish_time` = the header stamp (receive time
//!   for raw samples), `sequence` = the header's seq (low 32 bits) or a per-channel count.
//! * Uncompressed chunks, buffered in memory and written whole: the file only ever grows by
//!   complete chunks, so a recorder killed with -9 leaves a file a streaming reader reads up to
//!   the last flushed chunk. The recorder flushes on a timer ([`McapWriter::flush`]).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use anyhow::Context as _;
use omni_protocol::codec::AnyMessage;
use omni_protocol::codec::{DecodeError, Message, parse_encoding};
use omni_protocol::with_message_type;
use thiserror::Error;

use crate::BadInput;

/// Message encoding of omni types.
pub const JSON_ENCODING: &str = "json";
/// Schema encoding of omni types.
pub const SCHEMA_ENCODING: &str = "jsonschema";
/// Message encoding of samples stored as they came (no schema).
pub const RAW_ENCODING: &str = "application/octet-stream";
/// Channel metadata key: the Zenoh encoding the samples of this channel arrived with.
pub const META_ZENOH_ENCODING: &str = "zenoh_encoding";
/// Target uncompressed chunk size; the recorder also flushes on a timer.
pub const CHUNK_SIZE_BYTES: u64 = 512 * 1024;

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
    Invalid { ty: &'static str, source: omni_protocol::codec::InvalidValue },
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
        AnyMessage::WheelDutyCmd(m) => wire(m),
        AnyMessage::WheelState(m) => wire(m),
        AnyMessage::PoseEstimate(m) => wire(m),
    }
}

/// A message as JSON: the fields of the Rust type (the untagged `AnyMessage` serialises as the
/// inner struct).
pub fn to_json(msg: &AnyMessage) -> serde_json::Value {
    // Plain structs of numbers, bools and strings always serialise.
    serde_json::to_value(msg).unwrap_or(serde_json::Value::Null)
}

/// How one sample was stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stored {
    /// Decoded, stored as JSON with its schema.
    Json,
    /// Stored as raw bytes (not an omni encoding, or it did not decode).
    Raw,
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct ChannelKey {
    key: String,
    zenoh_encoding: String,
    json: bool,
}

/// Writes samples to an MCAP file, one channel per key.
pub struct McapWriter<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channels: HashMap<ChannelKey, u16>,
    schemas: HashMap<&'static str, u16>,
    raw_counts: HashMap<u16, u32>,
    messages: u64,
    bytes: u64,
}

impl McapWriter<BufWriter<File>> {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let file = File::create(path)
            .map_err(|e| BadInput(format!("{}: cannot create: {e}", path.display())))?;
        McapWriter::new(BufWriter::with_capacity(256 * 1024, file))
            .with_context(|| format!("starting {}", path.display()))
    }
}

impl<W: Write + Seek> McapWriter<W> {
    pub fn new(w: W) -> anyhow::Result<Self> {
        let writer = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(CHUNK_SIZE_BYTES))
            // Buffer each chunk in memory and write it whole: no placeholder chunk headers on
            // disk to be left half-done by a kill -9.
            .disable_seeking(true)
            .library(concat!("omni ", env!("CARGO_PKG_VERSION")))
            .create(w)
            .context("cannot start the MCAP file")?;
        Ok(Self {
            writer,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            raw_counts: HashMap::new(),
            messages: 0,
            bytes: 0,
        })
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Message bytes written so far (payloads as stored, before MCAP framing).
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    fn schema_id(&mut self, type_name: &'static str) -> anyhow::Result<u16> {
        if let Some(&id) = self.schemas.get(type_name) {
            return Ok(id);
        }
        let schema = json_schema_for(type_name)
            .with_context(|| format!("no JSON schema for {type_name}"))?;
        let data = serde_json::to_vec(&schema)?;
        let id = self.writer.add_schema(type_name, SCHEMA_ENCODING, &data)?;
        self.schemas.insert(type_name, id);
        Ok(id)
    }

    fn channel_id(
        &mut self,
        ck: ChannelKey,
        type_name: Option<&'static str>,
    ) -> anyhow::Result<u16> {
        if let Some(&id) = self.channels.get(&ck) {
            return Ok(id);
        }
        let schema_id = match type_name {
            Some(name) if ck.json => self.schema_id(name)?,
            _ => 0,
        };
        let metadata =
            BTreeMap::from([(META_ZENOH_ENCODING.to_owned(), ck.zenoh_encoding.clone())]);
        let encoding = if ck.json { JSON_ENCODING } else { RAW_ENCODING };
        let id = self.writer.add_channel(schema_id, &ck.key, encoding, &metadata)?;
        self.channels.insert(ck, id);
        Ok(id)
    }

    /// Stores one sample received on `key` at `receive_ns` (wall clock, ns).
    pub fn write_sample(
        &mut self,
        key: &str,
        zenoh_encoding: &str,
        payload: &[u8],
        receive_ns: u64,
    ) -> anyhow::Result<Stored> {
        match AnyMessage::decode(zenoh_encoding, payload) {
            Ok(msg) => {
                self.write_message(key, zenoh_encoding, &msg, receive_ns)?;
                Ok(Stored::Json)
            }
            Err(_) => {
                let ck = ChannelKey {
                    key: key.to_owned(),
                    zenoh_encoding: zenoh_encoding.to_owned(),
                    json: false,
                };
                let channel_id = self.channel_id(ck, None)?;
                let count = self.raw_counts.entry(channel_id).or_insert(0);
                let sequence = *count;
                *count = count.wrapping_add(1);
                let header = mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time: receive_ns,
                    publish_time: receive_ns,
                };
                self.writer.write_to_known_channel(&header, payload)?;
                self.messages += 1;
                self.bytes += payload.len() as u64;
                Ok(Stored::Raw)
            }
        }
    }

    /// Stores one decoded omni message as JSON.
    pub fn write_message(
        &mut self,
        key: &str,
        zenoh_encoding: &str,
        msg: &AnyMessage,
        receive_ns: u64,
    ) -> anyhow::Result<()> {
        let type_name = msg.type_name();
        let ck = ChannelKey {
            key: key.to_owned(),
            zenoh_encoding: zenoh_encoding.to_owned(),
            json: true,
        };
        let channel_id = self.channel_id(ck, Some(type_name))?;
        let data = serde_json::to_vec(msg)?;
        let header = msg.header();
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: header.seq as u32,
            log_time: receive_ns,
            publish_time: header.stamp_ns,
        };
        self.writer.write_to_known_channel(&header, &data)?;
        self.messages += 1;
        self.bytes += data.len() as u64;
        Ok(())
    }

    /// Ends the current chunk and pushes it to the file: everything written so far survives
    /// a kill.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.writer.flush().context("flushing the MCAP file")
    }

    /// Writes the summary and footer; the file is complete. Hands back the output.
    pub fn finish(mut self) -> anyhow::Result<W> {
        self.writer.finish().context("finishing the MCAP file")?;
        let mut inner = self.writer.into_inner();
        inner.flush().context("flushing the MCAP file")?;
        Ok(inner)
    }
}

/// A channel of a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    /// The Zenoh key.
    pub key: String,
    pub message_encoding: String,
    pub schema_name: Option<String>,
    pub schema_encoding: Option<String>,
    /// The Zenoh encoding from the channel metadata.
    pub zenoh_encoding: Option<String>,
}

/// One stored message.
#[derive(Debug, Clone)]
pub struct RecordedMessage {
    pub channel_id: u16,
    pub key: String,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Vec<u8>,
    /// The omni message, for `json` channels with an omni schema and for raw channels whose
    /// bytes decode after all; otherwise why not.
    pub decoded: Result<AnyMessage, String>,
}

/// Everything a streaming read of a recording found.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// By id, in the order first seen.
    pub channels: Vec<ChannelInfo>,
    /// In file order.
    pub messages: Vec<RecordedMessage>,
    /// Why reading stopped before a proper end of file (a recorder killed mid-run), if it did.
    pub truncated: Option<String>,
}

impl Recording {
    pub fn channel(&self, id: u16) -> Option<&ChannelInfo> {
        self.channels.iter().find(|c| c.id == id)
    }

    /// The wire payload and Zenoh encoding to re-publish message `m` with: JSON re-encoded
    /// into the exact omni payload, raw bytes as they came.
    pub fn wire(&self, m: &RecordedMessage) -> Result<(Vec<u8>, String), String> {
        let channel = self.channel(m.channel_id).ok_or("message on an unknown channel")?;
        if channel.message_encoding == JSON_ENCODING {
            let msg = m.decoded.as_ref().map_err(Clone::clone)?;
            let (payload, encoding) = to_wire(msg);
            Ok((payload, encoding.to_owned()))
        } else {
            let encoding = channel.zenoh_encoding.clone().unwrap_or_default();
            Ok((m.data.clone(), encoding))
        }
    }
}

/// Reads a recording (complete or cut short) from memory.
pub fn read_bytes(bytes: &[u8]) -> Result<Recording, String> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err("not an MCAP file (no MCAP magic at the start)".into());
    }
    let stream =
        mcap::MessageStream::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| format!("not an MCAP file: {e}"))?;
    let mut rec = Recording::default();
    let mut decoders: HashMap<u16, Decoder> = HashMap::new();
    for item in stream {
        let m = match item {
            Ok(m) => m,
            Err(e) => {
                rec.truncated = Some(e.to_string());
                break;
            }
        };
        let channel = &m.channel;
        let decoder = decoders.entry(channel.id).or_insert_with(|| {
            let info = ChannelInfo {
                id: channel.id,
                key: channel.topic.clone(),
                message_encoding: channel.message_encoding.clone(),
                schema_name: channel.schema.as_ref().map(|s| s.name.clone()),
                schema_encoding: channel.schema.as_ref().map(|s| s.encoding.clone()),
                zenoh_encoding: channel.metadata.get(META_ZENOH_ENCODING).cloned(),
            };
            let d = Decoder::for_channel(&info);
            rec.channels.push(info);
            d
        });
        let decoded = decoder.decode(&m.data);
        rec.messages.push(RecordedMessage {
            channel_id: channel.id,
            key: channel.topic.clone(),
            sequence: m.sequence,
            log_time_ns: m.log_time,
            publish_time_ns: m.publish_time,
            data: m.data.into_owned(),
            decoded,
        });
    }
    // A file cut exactly between two chunks reads cleanly to its end: only the missing footer
    // and end magic tell.
    if rec.truncated.is_none()
        && (bytes.len() < 2 * mcap::MAGIC.len() || !bytes.ends_with(mcap::MAGIC))
    {
        rec.truncated = Some("no footer: the recorder did not finish the file".into());
    }
    Ok(rec)
}

/// Reads a recording from a file. A file that is not MCAP is the user's mistake (exit 2).
pub fn read_file(path: &Path) -> anyhow::Result<Recording> {
    let bytes = std::fs::read(path)
        .map_err(|e| BadInput(format!("{}: cannot read: {e}", path.display())))?;
    read_bytes(&bytes).map_err(|e| BadInput(format!("{}: {e}", path.display())).into())
}

/// How the messages of one channel become omni messages.
enum Decoder {
    Json(String),
    Wire(String),
    None(String),
}

impl Decoder {
    fn for_channel(c: &ChannelInfo) -> Decoder {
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

    fn decode(&self, data: &[u8]) -> Result<AnyMessage, String> {
        match self {
            Decoder::Json(name) => message_from_json(name, data).map_err(|e| e.to_string()),
            Decoder::Wire(enc) => {
                AnyMessage::decode(enc, data).map_err(|e: DecodeError| e.to_string())
            }
            Decoder::None(why) => Err(why.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use omni_protocol::{Header, Pose2, PoseEstimate, Twist2, TwistCmd, WheelState};

    use super::*;

    fn pose(seq: u64) -> PoseEstimate {
        PoseEstimate {
            header: Header::new(seq, 1_700_000_000_000_000_000 + seq * 1_000_000),
            pose: Pose2::new(0.1 * seq as f64, -1.0 / 3.0, std::f64::consts::PI / 7.0),
            twist: Twist2::new(1e-9, 0.3, -0.0),
        }
    }

    #[test]
    fn schemas_are_draft07_without_refs() {
        for name in omni_protocol::codec::TYPE_NAMES {
            let schema = json_schema_for(name).unwrap();
            let text = schema.to_string();
            assert!(!text.contains("$ref"), "{name}: {text}");
            assert!(!text.contains("definitions"), "{name}: {text}");
            assert_eq!(schema["$schema"], "http://json-schema.org/draft-07/schema#", "{name}");
            assert_eq!(schema["title"], name);
        }
        let pose = json_schema_for("omni.PoseEstimate").unwrap();
        assert_eq!(pose["properties"]["pose"]["properties"]["x"]["type"], "number");
        assert!(json_schema_for("omni.Nope").is_none());
    }

    #[test]
    fn json_round_trip_gives_the_exact_wire_bytes() {
        let msgs: Vec<AnyMessage> = vec![
            pose(3).into(),
            TwistCmd { header: Header::new(1, 2), twist: Twist2::new(0.1, 0.2, 0.3) }.into(),
            WheelState {
                header: Header::new(u64::MAX, 5),
                omega: [1.5, -2.25, 1e-300, 7.0],
                duty: [-255, 0, 17, 255],
            }
            .into(),
            omni_protocol::EStop::new(Header::new(0, 0), true, "bumper \"hit\" ✓").into(),
        ];
        for msg in msgs {
            let (wire, _) = to_wire(&msg);
            let json = serde_json::to_vec(&msg).unwrap();
            let back = message_from_json(msg.type_name(), &json).unwrap();
            assert_eq!(to_wire(&back).0, wire, "{}", String::from_utf8_lossy(&json));
        }
    }

    #[test]
    fn json_round_trip_is_exact_for_any_float() {
        // Without serde_json's float_roundtrip, about one float in a few thousand comes back
        // one ulp off (found by the replay test).
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            let v = f64::from_bits(state >> 2) * if state & 1 == 0 { 1.0 } else { -1.0 };
            if v.is_finite() { v } else { 0.5 }
        };
        for _ in 0..20_000 {
            let p = PoseEstimate {
                header: Header::new(1, 2),
                pose: Pose2::new(next(), next() * 1e-300, 1.0 / 3.0 + next() * 1e-12),
                twist: Twist2::new(next() % 1.0, 0.1 * 3.0, 3.2800000000000002),
            };
            let json = serde_json::to_vec(&p).unwrap();
            let back: PoseEstimate = serde_json::from_slice(&json).unwrap();
            assert_eq!(
                omni_protocol::encode(&back),
                omni_protocol::encode(&p),
                "{}",
                String::from_utf8_lossy(&json)
            );
        }
    }

    #[test]
    fn bad_json_is_a_clear_error() {
        let err = message_from_json("omni.TwistCmd", br#"{"header":{"seq":1}}"#).unwrap_err();
        assert!(err.to_string().contains("omni.TwistCmd"), "{err}");
        let err = message_from_json("omni.Nope", b"{}").unwrap_err();
        assert!(err.to_string().contains("omni.Nope"), "{err}");
    }

    fn write_some(flush_every: Option<usize>) -> Vec<u8> {
        let mut w = McapWriter::new(Cursor::new(Vec::new())).unwrap();
        for seq in 0..10 {
            let p = pose(seq);
            let stored = w
                .write_sample(
                    "omni/r/state/pose",
                    PoseEstimate::ENCODING,
                    &omni_protocol::encode(&p),
                    100 + seq,
                )
                .unwrap();
            assert_eq!(stored, Stored::Json);
            if flush_every.is_some_and(|n| (seq as usize + 1).is_multiple_of(n)) {
                w.flush().unwrap();
            }
        }
        let stored = w.write_sample("omni/r/extra", "text/plain", b"hello", 500).unwrap();
        assert_eq!(stored, Stored::Raw);
        // An omni encoding whose bytes do not decode is kept raw, never lost.
        let stored =
            w.write_sample("omni/r/state/pose", PoseEstimate::ENCODING, &[9, 9], 501).unwrap();
        assert_eq!(stored, Stored::Raw);
        assert_eq!(w.messages(), 12);
        w.finish().unwrap().into_inner()
    }

    #[test]
    fn write_then_read_back() {
        let bytes = write_some(None);
        let rec = read_bytes(&bytes).unwrap();
        assert!(rec.truncated.is_none(), "{:?}", rec.truncated);
        assert_eq!(rec.messages.len(), 12);
        assert_eq!(rec.channels.len(), 3);
        let pose_ch = rec.channels.iter().find(|c| c.message_encoding == JSON_ENCODING).unwrap();
        assert_eq!(pose_ch.key, "omni/r/state/pose");
        assert_eq!(pose_ch.schema_name.as_deref(), Some("omni.PoseEstimate"));
        assert_eq!(pose_ch.schema_encoding.as_deref(), Some(SCHEMA_ENCODING));
        assert_eq!(pose_ch.zenoh_encoding.as_deref(), Some(PoseEstimate::ENCODING));
        for (seq, m) in rec.messages.iter().take(10).enumerate() {
            let expected = pose(seq as u64);
            assert_eq!(m.log_time_ns, 100 + seq as u64);
            assert_eq!(m.publish_time_ns, expected.header.stamp_ns);
            assert_eq!(m.sequence, seq as u32);
            let (wire, enc) = rec.wire(m).unwrap();
            assert_eq!(wire, omni_protocol::encode(&expected));
            assert_eq!(enc, PoseEstimate::ENCODING);
        }
        let raw = &rec.messages[10];
        assert_eq!(rec.wire(raw).unwrap(), (b"hello".to_vec(), "text/plain".to_owned()));
        assert!(raw.decoded.is_err());
        let bad = &rec.messages[11];
        assert_eq!(rec.wire(bad).unwrap().0, vec![9, 9]);
    }

    #[test]
    fn a_cut_file_reads_up_to_the_last_whole_chunk() {
        let bytes = write_some(Some(4));
        let full = read_bytes(&bytes).unwrap();
        assert_eq!(full.messages.len(), 12);
        // Cut anywhere: never an error, never a message that was not written, and a prefix of
        // the messages in order.
        let mut seen_counts = std::collections::BTreeSet::new();
        for cut in 8..bytes.len() {
            let rec = read_bytes(&bytes[..cut]).unwrap();
            assert!(rec.truncated.is_some(), "cut at {cut} of {}", bytes.len());
            assert!(rec.messages.len() <= 12);
            for (a, b) in rec.messages.iter().zip(&full.messages) {
                assert_eq!(a.data, b.data);
            }
            seen_counts.insert(rec.messages.len());
        }
        // Chunks of 4 flushed: cuts land after 0, 4 and 8 messages.
        assert!(seen_counts.contains(&4) && seen_counts.contains(&8), "{seen_counts:?}");
        assert!(read_bytes(b"not mcap at all").is_err());
    }
}
