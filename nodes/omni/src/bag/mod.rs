//! MCAP recordings: record, replay and summarise.

pub mod info;
pub mod mcap_io;
pub mod record;
pub mod replay;
