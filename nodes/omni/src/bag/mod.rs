//! MCAP recordings: record, replay and summarise. The format, the streaming reader and the
//! pure logic are in the `omni-bag` crate; these are its Zenoh and command-line shells.

pub mod info;
pub mod record;
pub mod replay;

use omni_bag::{BagError, BagReader};

use crate::BadInput;

/// A recording error for the binary: a file that is missing or not MCAP is the user's
/// mistake (exit 2).
pub fn bag_error(e: BagError) -> anyhow::Error {
    if e.is_bad_input() { BadInput(e.to_string()).into() } else { e.into() }
}

/// Opens a recording for streaming.
pub fn open(
    path: &std::path::Path,
) -> anyhow::Result<BagReader<std::io::BufReader<std::fs::File>>> {
    BagReader::open(path).map_err(bag_error)
}
