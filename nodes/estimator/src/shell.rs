//! The estimator's Zenoh shell: integrates every `state/wheels` sample (in order, none skipped)
//! and publishes a `state/pose` for each.

use anyhow::Result;
use omni_protocol::{PoseEstimate, WheelState};
use omni_runtime::Node;
use tracing::warn;

use crate::Estimator;

pub async fn run(node: &Node, mut estimator: Estimator) -> Result<()> {
    let mut wheels = node.subscriber::<WheelState>().await?;
    let poses = node.publisher::<PoseEstimate>().await?;
    let shutdown = omni_runtime::shutdown_signal();
    tokio::pin!(shutdown);
    let mut rebaselines = 0;
    loop {
        let sample = tokio::select! {
            _ = &mut shutdown => return Ok(()),
            s = wheels.recv() => match s { Some(s) => s, None => return Ok(()) },
        };
        // Intervals come from the sender's own stamps: one clock, so they are exact, and the
        // difference between two machines' clocks never enters.
        let stamp_s = sample.msg.header.stamp_ns as f64 * 1e-9;
        let pose = estimator.on_wheels(&sample.msg, stamp_s);
        if estimator.rebaselines() != rebaselines {
            rebaselines = estimator.rebaselines();
            warn!(
                rebaselines,
                "wheel state interval out of range: re-baselined (sender restarted or samples lost)"
            );
        }
        poses.put(pose).await?;
    }
}
