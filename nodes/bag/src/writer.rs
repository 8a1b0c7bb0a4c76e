//! The MCAP writer `omni record` uses: one channel per key, omni types as JSON with their
//! schema, anything else raw (format in the crate docs).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use omni_protocol::codec::AnyMessage;

use crate::json::{self, JSON_ENCODING, SCHEMA_ENCODING};
use crate::{BagError, CHUNK_SIZE_BYTES, META_ZENOH_ENCODING, RAW_ENCODING};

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
    /// The file's name, for errors.
    file: String,
    writer: mcap::Writer<W>,
    channels: HashMap<ChannelKey, u16>,
    schemas: HashMap<&'static str, u16>,
    raw_counts: HashMap<u16, u32>,
    messages: u64,
    bytes: u64,
}

impl McapWriter<BufWriter<File>> {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> Result<Self, BagError> {
        let file = File::create(path)
            .map_err(|source| BagError::Create { path: path.to_owned(), source })?;
        McapWriter::new(&path.display().to_string(), BufWriter::with_capacity(256 * 1024, file))
    }
}

impl<W: Write + Seek> McapWriter<W> {
    /// Starts an MCAP file on `w`; `file` names it in errors.
    pub fn new(file: &str, w: W) -> Result<Self, BagError> {
        let writer = mcap::WriteOptions::new()
            .compression(None)
            .chunk_size(Some(CHUNK_SIZE_BYTES))
            // Buffer each chunk in memory and write it whole: no placeholder chunk headers on
            // disk to be left half-done by a kill -9.
            .disable_seeking(true)
            .library(concat!("omni ", env!("CARGO_PKG_VERSION")))
            .create(w)
            .map_err(|source| BagError::Mcap {
                file: file.to_owned(),
                what: "cannot start the MCAP file".into(),
                source,
            })?;
        Ok(Self {
            file: file.to_owned(),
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

    fn failed(&self, what: impl Into<String>) -> impl FnOnce(mcap::McapError) -> BagError + '_ {
        let what = what.into();
        move |source| BagError::Mcap { file: self.file.clone(), what, source }
    }

    fn schema_id(&mut self, type_name: &'static str) -> Result<u16, BagError> {
        if let Some(&id) = self.schemas.get(type_name) {
            return Ok(id);
        }
        let schema = json::json_schema_for(type_name).ok_or_else(|| BagError::NoSchema {
            file: self.file.clone(),
            type_name: type_name.to_owned(),
        })?;
        let data = schema.to_string().into_bytes();
        let id = self
            .writer
            .add_schema(type_name, SCHEMA_ENCODING, &data)
            .map_err(self.failed(format!("writing the schema of {type_name}")))?;
        self.schemas.insert(type_name, id);
        Ok(id)
    }

    fn channel_id(
        &mut self,
        ck: ChannelKey,
        type_name: Option<&'static str>,
    ) -> Result<u16, BagError> {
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
        let id = self
            .writer
            .add_channel(schema_id, &ck.key, encoding, &metadata)
            .map_err(self.failed(format!("adding the channel {}", ck.key)))?;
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
    ) -> Result<Stored, BagError> {
        if let Ok(msg) = AnyMessage::decode(zenoh_encoding, payload) {
            self.write_message(key, zenoh_encoding, &msg, receive_ns)?;
            return Ok(Stored::Json);
        }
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
        self.writer
            .write_to_known_channel(&header, payload)
            .map_err(self.failed(format!("writing a message on {key}")))?;
        self.messages += 1;
        self.bytes += payload.len() as u64;
        Ok(Stored::Raw)
    }

    /// Stores one decoded omni message as JSON.
    pub fn write_message(
        &mut self,
        key: &str,
        zenoh_encoding: &str,
        msg: &AnyMessage,
        receive_ns: u64,
    ) -> Result<(), BagError> {
        let type_name = msg.type_name();
        let ck = ChannelKey {
            key: key.to_owned(),
            zenoh_encoding: zenoh_encoding.to_owned(),
            json: true,
        };
        let channel_id = self.channel_id(ck, Some(type_name))?;
        let data = json::to_json_bytes(msg);
        let header = msg.header();
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: header.seq as u32,
            log_time: receive_ns,
            publish_time: header.stamp_ns,
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(self.failed(format!("writing a message on {key}")))?;
        self.messages += 1;
        self.bytes += data.len() as u64;
        Ok(())
    }

    /// Ends the current chunk and pushes it to the file: everything written so far survives
    /// a kill.
    pub fn flush(&mut self) -> Result<(), BagError> {
        self.writer.flush().map_err(self.failed("flushing the MCAP file"))
    }

    /// Writes the summary and footer; the file is complete. Hands back the output.
    pub fn finish(mut self) -> Result<W, BagError> {
        self.writer.finish().map_err(self.failed("finishing the MCAP file"))?;
        let file = self.file.clone();
        let mut inner = self.writer.into_inner();
        inner.flush().map_err(|source| BagError::Io {
            file,
            what: "flushing the MCAP file".into(),
            source,
        })?;
        Ok(inner)
    }
}
