//! The streaming reader: messages of a recording one at a time, in log-time order, with one
//! chunk (and the rest of the one before) in memory at a time whatever the file's size.
//!
//! A complete file is read through its summary, streamed a record at a time (`summary`):
//! one pass finds the channels and checks that each chunk overlaps at most its neighbours in
//! log time (it starts no earlier than the chunk before, and not before the one two before
//! ends). Omni's recorder writes in receive order with log time = receive time, so its chunks
//! pass (at most a few receive times stamped out of order around a flush). The chunks are then
//! read one after the other from the chunk indexes, 64 positions at a time, each merged with
//! the rest of the previous one (`chunks`). Memory is two chunks at most (a chunk is 0.5 s
//! of recording or 512 kB, whichever is first), plus the channels: nothing per chunk.
//!
//! A file whose chunks overlap more (a foreign file, or a wall clock that stepped back during
//! the recording) goes through mcap's sans-io `IndexedReader`, which merges all of them:
//! memory is then one chunk plus about 100 bytes per chunk for the chunk indexes (a few
//! hundred while the summary is read), i.e. it grows with the file.
//!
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
use omni_protocol::codec::AnyMessage;

use crate::json::{self, JSON_ENCODING};
use crate::{BagError, META_ZENOH_ENCODING};

mod chunks;
mod decoder;
mod summary;

use decoder::Decoder;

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
    /// From a channel record and its schema's (name, encoding).
    fn new(
        id: u16,
        topic: &str,
        message_encoding: &str,
        schema: Option<(&str, &str)>,
        metadata: &BTreeMap<String, String>,
    ) -> ChannelInfo {
        ChannelInfo {
            id,
            key: topic.to_owned(),
            message_encoding: message_encoding.to_owned(),
            schema_name: schema.map(|(name, _)| name.to_owned()),
            schema_encoding: schema.map(|(_, encoding)| encoding.to_owned()),
            zenoh_encoding: metadata.get(META_ZENOH_ENCODING).cloned(),
        }
    }

    fn of(channel: &mcap::Channel<'_>) -> ChannelInfo {
        let c = channel;
        let schema = c.schema.as_ref().map(|s| (s.name.as_str(), s.encoding.as_str()));
        ChannelInfo::new(c.id, &c.topic, &c.message_encoding, schema, &c.metadata)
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

enum Source {
    /// The chunks one after the other, for chunks that follow each other in log time.
    Chunks(Box<chunks::ChunkStream>),
    /// Merged through the summary's chunk indexes, in log-time order; `buf` holds one chunk.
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
        let scan = if finished { summary::scan(&mut reader.input, len) } else { None };
        match scan {
            Some(scan) if scan.chunks > 0 => {
                for channel in scan.channels {
                    reader.add_channel(channel);
                }
                if scan.in_order {
                    reader.source =
                        Source::Chunks(Box::new(chunks::ChunkStream::new(scan.records)));
                } else {
                    reader.start_indexed();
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

    /// Merges overlapping chunks through the whole summary, held in memory.
    fn start_indexed(&mut self) {
        let Some(mut summary) = self.read_summary() else {
            return self.start_linear();
        };
        // The indexed reader finds messages by parsing each chunk; the per-channel message
        // index offsets are most of a chunk index's size and go unused.
        for chunk in &mut summary.chunk_indexes {
            chunk.message_index_offsets.clear();
        }
        let options = IndexedReaderOptions::new()
            .with_order(ReadOrder::LogTime)
            .with_record_length_limit(self.max_record_bytes);
        match IndexedReader::new_with_options(&summary, options) {
            Ok(r) => self.source = Source::Indexed { reader: Box::new(r), buf: vec![] },
            Err(_) => self.start_linear(),
        }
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

    fn add_channel(&mut self, info: ChannelInfo) {
        self.channels.entry(info.id).or_insert_with(|| {
            let decoder = Decoder::for_channel(&info);
            (Arc::new(info), decoder)
        });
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
                Source::Chunks(chunks) => match chunks.next(&mut self.input)? {
                    Ok(message) => message,
                    Err(e) => return self.stop(e),
                },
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
                        if !self.channels.contains_key(&m.channel.id) {
                            self.add_channel(ChannelInfo::of(&m.channel));
                        }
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
