//! One streaming pass over a finished file's summary section, a record at a time: the
//! channels, and whether each chunk overlaps at most its neighbours in log time (then the
//! chunks can be read one after the other in log-time order, with nothing kept per chunk).

use std::collections::BTreeMap;
use std::io::{self, Read, Seek, SeekFrom};
use std::ops::Range;

use mcap::records::{Record, op};

use super::ChannelInfo;

/// Footer record: opcode, length, summary start, summary offset start, summary CRC.
const FOOTER_RECORD_BYTES: u64 = 1 + 8 + 8 + 8 + 4;
/// Opcode and length before each record's body.
const RECORD_HEAD_BYTES: u64 = 1 + 8;

/// The records in a range of the file (a summary section, or one chunk record), read in
/// order, one at a time.
#[derive(Debug, Clone)]
pub(super) struct Records {
    /// File offsets of the records not read yet.
    pub left: Range<u64>,
    /// No record is longer than this (the file's size).
    pub max_record_bytes: u64,
}

impl Records {
    /// Positions `input` at the next record: call it after any other read of the input.
    pub fn seek(&self, input: &mut impl Seek) -> io::Result<()> {
        input.seek(SeekFrom::Start(self.left.start)).map(drop)
    }

    /// The next record's opcode, with its body in `body`; `None` after the last one.
    pub fn next(&mut self, input: &mut impl Read, body: &mut Vec<u8>) -> io::Result<Option<u8>> {
        if self.left.is_empty() {
            return Ok(None);
        }
        let room = self.left.end - self.left.start;
        if room < RECORD_HEAD_BYTES {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "a record cut short"));
        }
        let mut head = [0u8; RECORD_HEAD_BYTES as usize];
        input.read_exact(&mut head)?;
        let len = u64::from_le_bytes(head[1..].try_into().unwrap_or_default());
        if len > room - RECORD_HEAD_BYTES || len > self.max_record_bytes {
            return Err(io::Error::new(io::ErrorKind::InvalidData, "a record past its end"));
        }
        body.resize(usize::try_from(len).unwrap_or(usize::MAX), 0);
        input.read_exact(body)?;
        self.left.start += RECORD_HEAD_BYTES + len;
        Ok(Some(head[0]))
    }
}

/// What the pass found.
pub(super) struct Scan {
    pub channels: Vec<ChannelInfo>,
    /// The whole summary section, to read the chunk indexes again from.
    pub records: Records,
    pub chunks: u64,
    /// Each chunk (in the summary's order) starts no earlier than the one before it, and not
    /// before the one two before it ends: a chunk overlaps in log time at most its
    /// neighbours, so a merge of two chunks at a time gives log-time order.
    pub in_order: bool,
}

/// Reads the summary of a file of `len` bytes that ends with the magic; `None` if it has no
/// summary, or one that does not read.
pub(super) fn scan(input: &mut (impl Read + Seek), len: u64) -> Option<Scan> {
    let footer_at = len.checked_sub(mcap::MAGIC.len() as u64 + FOOTER_RECORD_BYTES)?;
    input.seek(SeekFrom::Start(footer_at)).ok()?;
    let mut footer = [0u8; FOOTER_RECORD_BYTES as usize];
    input.read_exact(&mut footer).ok()?;
    let field = |at: usize| u64::from_le_bytes(footer[at..at + 8].try_into().unwrap_or_default());
    if footer[0] != op::FOOTER || field(1) != FOOTER_RECORD_BYTES - RECORD_HEAD_BYTES {
        return None;
    }
    let summary_start = field(9);
    if summary_start < mcap::MAGIC.len() as u64 || summary_start > footer_at {
        return None;
    }
    let records = Records { left: summary_start..footer_at, max_record_bytes: len };
    let mut scan = Scan { channels: vec![], records, chunks: 0, in_order: true };
    let mut reading = scan.records.clone();
    reading.seek(input).ok()?;
    // Schema id -> (name, encoding): the schema texts are not needed.
    let mut schemas = BTreeMap::new();
    let mut channels = vec![];
    // The previous chunk's start, and the ends of the previous two.
    let (mut last_start_ns, mut last_ends_ns) = (0, [0, 0]);
    let mut body = Vec::new();
    while let Some(opcode) = reading.next(input, &mut body).ok()? {
        if ![op::SCHEMA, op::CHANNEL, op::CHUNK_INDEX].contains(&opcode) {
            continue;
        }
        match mcap::parse_record(opcode, &body).ok()? {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(channel) => channels.push(channel),
            Record::ChunkIndex(chunk) => {
                let start_ns = chunk.message_start_time;
                scan.in_order &= start_ns >= last_start_ns && start_ns >= last_ends_ns[0];
                (last_start_ns, last_ends_ns) =
                    (start_ns, [last_ends_ns[1], chunk.message_end_time]);
                scan.chunks += 1;
            }
            _ => {}
        }
    }
    for c in channels {
        let schema = match c.schema_id {
            0 => None,
            id => Some(schemas.get(&id)?),
        };
        let schema = schema.map(|(name, encoding)| (name.as_str(), encoding.as_str()));
        scan.channels.push(ChannelInfo::new(
            c.id,
            &c.topic,
            &c.message_encoding,
            schema,
            &c.metadata,
        ));
    }
    Some(scan)
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use crate::McapWriter;

    /// Whether a file whose chunks hold these receive times is read by chunks (not merged
    /// through the whole index).
    fn in_order(chunks: &[&[u64]]) -> bool {
        let mut w = McapWriter::new("t.mcap", Cursor::new(Vec::new())).unwrap();
        for chunk in chunks {
            for &t in *chunk {
                w.write_sample("omni/r/x", "text/plain", b"x", t).unwrap();
            }
            w.flush().unwrap();
        }
        let bytes = w.finish().unwrap().into_inner();
        let scan = super::scan(&mut Cursor::new(&bytes), bytes.len() as u64).unwrap();
        assert_eq!(scan.chunks, chunks.len() as u64);
        assert_eq!(scan.channels.len(), 1);
        scan.in_order
    }

    #[test]
    fn chunks_may_overlap_their_neighbours_only() {
        assert!(in_order(&[&[3, 1, 2], &[5, 4, 5], &[5, 6]]));
        assert!(in_order(&[&[1, 2, 4], &[3, 5, 6], &[6, 7]]));
        // Overlaps the one two before.
        assert!(!in_order(&[&[1, 5], &[2, 6], &[4, 7]]));
        // Starts before the one before.
        assert!(!in_order(&[&[5], &[1], &[6]]));
    }
}
