//! Reading back what `omni record` wrote, complete or cut short (a recorder killed with -9
//! leaves no summary and no end magic).

use std::path::Path;

/// The messages a streaming reader gets from `path` (complete or not), and the error it stopped
/// at, if any.
pub fn stream(path: &Path) -> (Vec<mcap::Message<'static>>, Option<String>) {
    let Ok(bytes) = std::fs::read(path) else { return (Vec::new(), Some("no file yet".into())) };
    let Ok(reader) =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
    else {
        return (Vec::new(), Some("not MCAP yet".into()));
    };
    let mut out = Vec::new();
    for m in reader {
        match m {
            Ok(m) => out.push(m),
            Err(e) => return (out, Some(e.to_string())),
        }
    }
    (out, None)
}
