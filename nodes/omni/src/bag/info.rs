//! `omni info FILE.mcap`: channels, types, counts, duration and rates of a recording, read in
//! one streaming pass (summary logic in [`omni_bag::info`]).

use std::path::PathBuf;

use omni_bag::info::{Summarizer, format_summary};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    pub file: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut reader = crate::bag::open(&args.file)?;
    let mut summary = Summarizer::default();
    for m in reader.by_ref() {
        summary.push(&m);
    }
    let summary = summary.finish(reader.truncated().map(str::to_owned));
    let size = std::fs::metadata(&args.file).map(|m| m.len()).unwrap_or(0);
    print!("{}", format_summary(&args.file.display().to_string(), size, &summary));
    Ok(())
}
