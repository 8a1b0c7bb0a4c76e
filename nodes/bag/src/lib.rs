//! Omni recordings in MCAP: the writer `omni record` uses, a streaming reader (one chunk in
//! memory at a time, any file size) for `omni replay`, `info` and `plot`, the omni-type <-> JSON
//! conversion and schema (shared with a live view), and the pure parts of replay and info.
//!
//! The file format:
//! * One channel per Zenoh key (topic = the key, e.g. `omni/robot/state/pose`).
//! * Omni types are stored as `json` messages with a `jsonschema` schema named after the type
//!   (`omni.PoseEstimate`), generated from the Rust types by schemars ([`json`]).
//! * Anything else (another encoding, an omni payload that does not decode) is stored as the
//!   raw bytes, with message encoding [`RAW_ENCODING`]; the Zenoh encoding is in the channel's
//!   metadata under [`META_ZENOH_ENCODING`] either way.
//! * `log_time` = receive time at the recorder, `publish_time` = the header stamp (receive time
//!   for raw samples), `sequence` = the header's seq (low 32 bits) or a per-channel count.
//! * Uncompressed chunks, buffered in memory and written whole: the file only ever grows by
//!   complete chunks, so a recorder killed with -9 leaves a file the reader reads up to the
//!   last flushed chunk. The recorder flushes every [`FLUSH_EVERY`].

use std::path::PathBuf;
use std::time::Duration;

use thiserror::Error;

pub mod info;
pub mod json;
pub mod reader;
pub mod replay;
pub mod writer;

pub use json::{JSON_ENCODING, SCHEMA_ENCODING};
pub use reader::{BagReader, ChannelInfo, RecordedMessage};
pub use writer::{McapWriter, Stored};

/// Message encoding of samples stored as they came (no schema).
pub const RAW_ENCODING: &str = "application/octet-stream";
/// Channel metadata key: the Zenoh encoding the samples of this channel arrived with.
pub const META_ZENOH_ENCODING: &str = "zenoh_encoding";
/// Target uncompressed chunk size; the recorder also flushes on a timer.
pub const CHUNK_SIZE_BYTES: u64 = 512 * 1024;
/// How often the recorder closes the open chunk and writes it out: a recorder killed with -9
/// loses at most this much.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);

/// What went wrong with a recording, naming the file.
#[derive(Debug, Error)]
pub enum BagError {
    #[error("{}: cannot create: {source}", path.display())]
    Create { path: PathBuf, source: std::io::Error },
    #[error("{}: cannot read: {source}", path.display())]
    Open { path: PathBuf, source: std::io::Error },
    #[error("{file}: not an MCAP file ({why})")]
    NotMcap { file: String, why: String },
    #[error("{file}: {what}: {source}")]
    Mcap { file: String, what: String, source: mcap::McapError },
    #[error("{file}: {what}: {source}")]
    Io { file: String, what: String, source: std::io::Error },
    #[error("{file}: no JSON schema for {type_name}")]
    NoSchema { file: String, type_name: String },
}

impl BagError {
    /// A mistake of whoever named the file (missing, unreadable, not MCAP), not a fault of
    /// ours: the binary exits 2 for these.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, BagError::Create { .. } | BagError::Open { .. } | BagError::NotMcap { .. })
    }
}
