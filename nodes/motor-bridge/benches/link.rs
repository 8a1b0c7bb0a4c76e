//! The link benchmark (`omni_motor_bridge::link_bench`, also `omni bench hop`):
//!
//!     cargo bench -p omni-motor-bridge --bench link

fn main() {
    if let Err(e) = omni_motor_bridge::link_bench::run(&[], false) {
        eprintln!("bench: {e:#}");
        std::process::exit(1);
    }
}
