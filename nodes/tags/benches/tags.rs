//! The tags benchmark (`omni_tags::bench`, also `omni bench tags`):
//!
//!   cargo bench -p omni-tags --bench tags

fn main() {
    if let Err(e) = omni_tags::bench::run() {
        eprintln!("bench: {e}");
        std::process::exit(1);
    }
}
