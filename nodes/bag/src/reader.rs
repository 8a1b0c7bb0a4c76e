//! The streaming reader: messages of a recording one at a time, in log-time order, with one
//! chunk in memory at a time whatever the file's size.
//!
//! A complete file is read through its summary: the chunk indexes say where each chunk is and
//! which log times it holds, and mcap's sans-io `IndexedReader` asks for one chunk at a time.
//! Memory is one chunk plus the chunk indexes: about 100 bytes per chunk kept (a few hundred
//! while the summary is read), a chunk being 0.5 s of recording or 512 kB, whichever is first.
//! A file without a summary (a recorder killed with -9) is scanned linearly, one chunk at a
//! time, up to its last complete chunk; its messages come in file order (= receive order, as
//! the recorder writes them).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;
use std::sync::Arc;

use mcap::sans_io::indexed_reader::ReadOrder;
use mcap::sans_io::{
    IndexedReadEvent, IndexedReader, IndexedReaderOptions, LinearReaderOptions, MessageReadEvent,
    MessageReader, SummaryReadEvent, SummaryReader, SummaryReaderOptions,
};
use omni_protocol::codec::{AnyMessage, parse_encoding};

use crate::json::{self, JSON_ENCODING};
use crate::{BagError, META_ZENOH_ENCODING};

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

impl ChannelInfo {
    fn of(channel: &mcap::Channel<'_>) -> ChannelInfo {
        ChannelInfo {
            id: channel.id,
            key: channel.topic.clone(),
            message_encoding: channel.message_encoding.clone(),
            schema_name: channel.schema.as_ref().map(|s| s.name.clone()),
            schema_encoding: channel.schema.as_ref().map(|s| s.encoding.clone()),
            zenoh_encoding: channel.metadata.get(META_ZENOH_ENCODING).cloned(),
        }
    }
}

/// One stored message.
#[derive(Debug, Clone)]
pub struct RecordedMessage {
    /// The channel it was stored on.
    pub channel: Arc<ChannelInfo>,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: Vec<u8>,
    /// The omni message, for `json` channels with an omni schema and for raw channels whose
    /// bytes decode after all; otherwise why not.
    pub decoded: Result<AnyMessage, String>,
}

impl RecordedMessage {
    /// The Zenoh key it was received on.
    pub fn key(&self) -> &str {
        &self.channel.key
    }

    /// The wire payload and Zenoh encoding to re-publish it with: JSON re-encoded into the
    /// exact omni payload, raw bytes as they came.
    pub fn wire(&self) -> Result<(Vec<u8>, String), String> {
        if self.channel.message_encoding == JSON_ENCODING {
            let msg = self.decoded.as_ref().map_err(Clone::clone)?;
            let (payload, encoding) = json::to_wire(msg);
            Ok((payload, encoding.to_owned()))
        } else {
            let encoding = self.channel.zenoh_encoding.clone().unwrap_or_default();
            Ok((self.data.clone(), encoding))
        }
    }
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
            Decoder::Json(name) => json::message_from_json(name, data).map_err(|e| e.to_string()),
            Decoder::Wire(enc) => AnyMessage::decode(enc, data).map_err(|e| e.to_string()),
            Decoder::None(why) => Err(why.clone()),
        }
    }
}

enum Source {
    /// Through the summary's chunk indexes, in log-time order; `buf` holds one chunk.
    Indexed {
        reader: Box<IndexedReader>,
        buf: Vec<u8>,
    },
    /// A linear scan, in file order.
    Linear(Box<MessageReader>),
    Done,
}

/// Reads a recording (complete or cut short) one message at a time.
pub struct BagReader<R: Read + Seek> {
    file: String,
    input: R,
    source: Source,
    /// By id, in the order first seen (all of them up front for a file with a summary).
    channels: BTreeMap<u16, (Arc<ChannelInfo>, Decoder)>,
    truncated: Option<String>,
    /// No record is longer than the file: a corrupt length must not ask for gigabytes.
    max_record_bytes: usize,
}

impl BagReader<BufReader<File>> {
    /// Opens `path`. A missing file, or one that is not MCAP, is an error here; a file cut
    /// short is not (see [`BagReader::truncated`]).
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let file =
            File::open(path).map_err(|source| BagError::Open { path: path.to_owned(), source })?;
        BagReader::new(&path.display().to_string(), BufReader::with_capacity(64 * 1024, file))
    }
}

impl<R: Read + Seek> BagReader<R> {
    /// Reads from `input`; `file` names it in errors.
    pub fn new(file: &str, mut input: R) -> Result<Self, BagError> {
        let io = |what: &str| {
            let (file, what) = (file.to_owned(), what.to_owned());
            move |source| BagError::Io { file, what, source }
        };
        let len = input.seek(SeekFrom::End(0)).map_err(io("finding its size"))?;
        let mut magic = [0u8; 8];
        input.seek(SeekFrom::Start(0)).map_err(io("reading"))?;
        let head = read_up_to(&mut input, &mut magic).map_err(io("reading"))?;
        if head < magic.len() || &magic[..] != mcap::MAGIC {
            return Err(BagError::NotMcap {
                file: file.to_owned(),
                why: "no MCAP magic at the start".into(),
            });
        }
        input.seek(SeekFrom::Start(len.saturating_sub(8))).map_err(io("reading"))?;
        let tail = read_up_to(&mut input, &mut magic).map_err(io("reading"))?;
        let finished = len >= 16 && tail == magic.len() && &magic[..] == mcap::MAGIC;
        let mut reader = BagReader {
            file: file.to_owned(),
            input,
            source: Source::Done,
            channels: BTreeMap::new(),
            truncated: None,
            max_record_bytes: usize::try_from(len).unwrap_or(usize::MAX),
        };
        // A summary with chunk indexes gives log-time order; a file cut exactly between two
        // chunks reads cleanly to its end, so only the missing end magic tells.
        let summary = if finished { reader.read_summary() } else { None };
        match summary {
            Some(mut summary) if !summary.chunk_indexes.is_empty() => {
                for channel in summary.channels.values() {
                    reader.add_channel(channel);
                }
                // The indexed reader finds messages by parsing each chunk; the per-channel
                // message index offsets are most of a chunk index's size and go unused.
                for chunk in &mut summary.chunk_indexes {
                    chunk.message_index_offsets.clear();
                }
                let options = IndexedReaderOptions::new()
                    .with_order(ReadOrder::LogTime)
                    .with_record_length_limit(reader.max_record_bytes);
                match IndexedReader::new_with_options(&summary, options) {
                    Ok(r) => reader.source = Source::Indexed { reader: Box::new(r), buf: vec![] },
                    Err(_) => reader.start_linear(),
                }
            }
            _ => {
                if !finished {
                    reader.truncated =
                        Some("no footer: the recorder did not finish the file".into());
                }
                reader.start_linear();
            }
        }
        Ok(reader)
    }

    /// The summary section, if the file has one that reads.
    fn read_summary(&mut self) -> Option<mcap::Summary> {
        let options =
            SummaryReaderOptions::default().with_record_length_limit(self.max_record_bytes);
        let mut summary = SummaryReader::new_with_options(options);
        while let Some(event) = summary.next_event() {
            match event.ok()? {
                SummaryReadEvent::ReadRequest(n) => {
                    let read = self.input.read(summary.insert(n)).ok()?;
                    summary.notify_read(read);
                }
                SummaryReadEvent::SeekRequest(to) => {
                    summary.notify_seeked(self.input.seek(to).ok()?);
                }
            }
        }
        summary.finish()
    }

    fn start_linear(&mut self) {
        self.source = match self.input.seek(SeekFrom::Start(0)) {
            Ok(_) => Source::Linear(Box::new(MessageReader::new_with_options(
                LinearReaderOptions::default().with_record_length_limit(self.max_record_bytes),
            ))),
            Err(e) => {
                self.truncated = Some(format!("cannot read: {e}"));
                Source::Done
            }
        };
    }

    fn add_channel(&mut self, channel: &mcap::Channel<'_>) -> Arc<ChannelInfo> {
        let entry = self.channels.entry(channel.id).or_insert_with(|| {
            let info = ChannelInfo::of(channel);
            let decoder = Decoder::for_channel(&info);
            (Arc::new(info), decoder)
        });
        entry.0.clone()
    }

    /// The file's name, as given.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The channels known so far: all of them for a complete file, those seen so far in a
    /// file cut short.
    pub fn channels(&self) -> impl Iterator<Item = &ChannelInfo> {
        self.channels.values().map(|(c, _)| c.as_ref())
    }

    /// Why reading stops (or stopped) before a proper end of file (a recorder killed
    /// mid-run), if it does.
    pub fn truncated(&self) -> Option<&str> {
        self.truncated.as_deref()
    }

    fn stop(&mut self, why: String) -> Option<RecordedMessage> {
        self.truncated.get_or_insert(why);
        self.source = Source::Done;
        None
    }

    /// The next message: log-time order for a complete file, file order for one cut short.
    /// `None` at the end, or where a cut file stops (then [`Self::truncated`] says why).
    pub fn next_message(&mut self) -> Option<RecordedMessage> {
        loop {
            let (header, data) = match &mut self.source {
                Source::Done => return None,
                Source::Indexed { reader, buf } => match reader.next_event()? {
                    Ok(IndexedReadEvent::Message { header, data }) => (header, data.to_vec()),
                    Ok(IndexedReadEvent::ReadChunkRequest { offset, length }) => {
                        buf.resize(length, 0);
                        let read = self
                            .input
                            .seek(SeekFrom::Start(offset))
                            .and_then(|_| self.input.read_exact(buf));
                        if let Err(e) = read {
                            return self.stop(format!("cannot read the chunk at {offset}: {e}"));
                        }
                        if let Err(e) = reader.insert_chunk_record_data(offset, buf) {
                            return self.stop(format!("the chunk at {offset}: {e}"));
                        }
                        continue;
                    }
                    Err(e) => return self.stop(e.to_string()),
                },
                Source::Linear(reader) => match reader.next_event()? {
                    Ok(MessageReadEvent::ReadRequest(n)) => {
                        let buf = reader.insert(n);
                        match self.input.read(buf) {
                            Ok(read) => reader.notify_read(read),
                            Err(e) => return self.stop(format!("cannot read: {e}")),
                        }
                        continue;
                    }
                    Ok(MessageReadEvent::Message(m)) => {
                        self.add_channel(&m.channel);
                        let header = mcap::records::MessageHeader {
                            channel_id: m.channel.id,
                            sequence: m.sequence,
                            log_time: m.log_time,
                            publish_time: m.publish_time,
                        };
                        (header, m.data.into_owned())
                    }
                    Err(e) => return self.stop(e.to_string()),
                },
            };
            let Some((channel, decoder)) = self.channels.get(&header.channel_id) else {
                return self.stop(format!("a message on unknown channel {}", header.channel_id));
            };
            return Some(RecordedMessage {
                channel: channel.clone(),
                sequence: header.sequence,
                log_time_ns: header.log_time,
                publish_time_ns: header.publish_time,
                decoded: decoder.decode(&data),
                data,
            });
        }
    }
}

impl<R: Read + Seek> Iterator for BagReader<R> {
    type Item = RecordedMessage;

    fn next(&mut self) -> Option<RecordedMessage> {
        self.next_message()
    }
}

/// Reads until `buf` is full or the input ends; how many bytes were read.
fn read_up_to(input: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match input.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}
