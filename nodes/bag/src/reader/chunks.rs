//! Log-time order for a file whose chunks overlap at most their neighbours in log time: the
//! chunks one after the other, in the order of the summary's chunk indexes, each one's
//! messages merged with what is left of the previous chunk and handed out up to where the next
//! chunk starts. Receive times stamped by several threads may come a few microseconds out of
//! order, inside a chunk or across a flush; this keeps them in log-time order.
//! Memory is two chunks at most and a fixed batch of chunk positions, whatever the number of
//! chunks.

use std::collections::VecDeque;
use std::io::{Read, Seek};

use mcap::read::ChunkReader;
use mcap::records::{MessageHeader, Record, op};

use super::summary::Records;

/// Chunk positions read from the summary at a time: each read of the summary costs a seek
/// and a buffer refill, but memory must not grow with the number of chunks.
const BATCH: usize = 64;

type Message = (MessageHeader, Vec<u8>);

/// Where a chunk is and when its messages start.
#[derive(Debug, Clone, Copy)]
struct NextChunk {
    offset: u64,
    length_bytes: u64,
    start_ns: u64,
}

/// The messages of the chunks, one chunk read at a time.
pub(super) struct ChunkStream {
    /// The summary records not looked through for chunk indexes yet.
    summary: Records,
    /// The next chunks, in the summary's order.
    next_chunks: VecDeque<NextChunk>,
    /// Messages that no later chunk can precede, in log-time order, to hand out.
    ready: std::vec::IntoIter<Message>,
    /// The rest of the chunks read so far (later than where the next chunk starts), in
    /// log-time order: part of the last chunk read.
    held: Vec<Message>,
    /// The current chunk record, then reused for the next.
    buf: Vec<u8>,
}

impl ChunkStream {
    /// Reads the chunks indexed in `summary`, which must start in order, each at or after
    /// the end of the one two before it (see `summary::Scan::in_order`).
    pub fn new(summary: Records) -> ChunkStream {
        ChunkStream {
            summary,
            next_chunks: VecDeque::with_capacity(BATCH),
            ready: Vec::new().into_iter(),
            held: Vec::new(),
            buf: Vec::new(),
        }
    }

    /// The next message, `None` after the last chunk; an error says why reading stops.
    pub fn next(&mut self, input: &mut (impl Read + Seek)) -> Option<Result<Message, String>> {
        loop {
            if let Some(m) = self.ready.next() {
                return Some(Ok(m));
            }
            // The next chunk, and where the one after it starts.
            if self.next_chunks.len() < 2
                && let Err(e) = self.next_batch(input)
            {
                return Some(Err(format!("cannot read the chunk indexes: {e}")));
            }
            // After the last chunk, nothing is held: no chunk came after it.
            let chunk = self.next_chunks.pop_front()?;
            if let Err(e) = self.read_chunk(input, chunk) {
                return Some(Err(format!("the chunk at {}: {e}", chunk.offset)));
            }
        }
    }

    /// Up to [`BATCH`] chunk positions from the summary.
    fn next_batch(&mut self, input: &mut (impl Read + Seek)) -> Result<(), String> {
        if self.summary.left.is_empty() {
            return Ok(());
        }
        self.summary.seek(input).map_err(|e| e.to_string())?;
        while self.next_chunks.len() < BATCH {
            let Some(opcode) =
                self.summary.next(input, &mut self.buf).map_err(|e| e.to_string())?
            else {
                break;
            };
            if opcode != op::CHUNK_INDEX {
                continue;
            }
            if let Record::ChunkIndex(c) =
                mcap::parse_record(opcode, &self.buf).map_err(|e| e.to_string())?
            {
                self.next_chunks.push_back(NextChunk {
                    offset: c.chunk_start_offset,
                    length_bytes: c.chunk_length,
                    start_ns: c.message_start_time,
                });
            }
        }
        Ok(())
    }

    /// Reads `chunk`; its messages up to where the next chunk starts become ready.
    fn read_chunk(
        &mut self,
        input: &mut (impl Read + Seek),
        chunk: NextChunk,
    ) -> Result<(), String> {
        let mut record = Records {
            left: chunk.offset..chunk.offset.saturating_add(chunk.length_bytes),
            max_record_bytes: self.summary.max_record_bytes,
        };
        record.seek(input).map_err(|e| e.to_string())?;
        match record.next(input, &mut self.buf).map_err(|e| e.to_string())? {
            Some(op::CHUNK) => {}
            _ => return Err("not a chunk record".into()),
        }
        let Record::Chunk { header, data } =
            mcap::parse_record(op::CHUNK, &self.buf).map_err(|e| e.to_string())?
        else {
            return Err("not a chunk record".into());
        };
        let mut messages = std::mem::take(&mut self.held);
        for record in ChunkReader::new(header, &data).map_err(|e| e.to_string())? {
            if let Record::Message { header, data } = record.map_err(|e| e.to_string())? {
                messages.push((header, data.into_owned()));
            }
        }
        // Stable: equal log times stay in file order (what was held first).
        messages.sort_by_key(|(header, _)| header.log_time);
        // Later chunks start no earlier than the next one: nothing of theirs comes before
        // its start.
        let next_start_ns = self.next_chunks.front().map_or(u64::MAX, |c| c.start_ns);
        let later = messages.partition_point(|(header, _)| header.log_time <= next_start_ns);
        self.held = messages.split_off(later);
        self.ready = messages.into_iter();
        Ok(())
    }
}
