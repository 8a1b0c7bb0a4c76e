//! Present so that the `[build-dependencies]` in Cargo.toml take part in feature unification
//! for the host (proc-macro) side.
fn main() {}
