//! Who is alive: every node holds a token `omni/<robot>/alive/<node>`.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use anyhow::{Result, anyhow, bail};
use omni_protocol::RobotName;

/// The names of this robot's live nodes.
pub async fn alive(session: &zenoh::Session, robot: &RobotName) -> Result<BTreeSet<String>> {
    let replies = session
        .liveliness()
        .get(robot.alive_pattern())
        .timeout(Duration::from_millis(500))
        .await
        .map_err(|e| anyhow!("liveliness query failed: {e}"))?;
    let mut names = BTreeSet::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Some(name) = sample.key_expr().as_str().rsplit('/').next()
        {
            names.insert(name.to_owned());
        }
    }
    Ok(names)
}

/// Polls until every node in `names` is alive, or fails naming the missing ones.
pub async fn wait_for(
    session: &zenoh::Session,
    robot: &RobotName,
    names: &[&str],
    timeout: Duration,
) -> Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        let live = alive(session, robot).await?;
        let missing: Vec<&str> = names.iter().copied().filter(|n| !live.contains(*n)).collect();
        if missing.is_empty() {
            return Ok(());
        }
        if Instant::now() >= deadline {
            bail!("nodes not alive after {:.1} s: {}", timeout.as_secs_f64(), missing.join(", "));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
