//! Running the stack: a launch file's processes, the demo, the lockstep simulation.

pub mod demo;
pub mod launch;
pub mod proc_stats;
pub mod simulate;
