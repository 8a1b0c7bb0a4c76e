//! A Zenoh session from [`ZenohArgs`].

use anyhow::{Context, Result, anyhow};
use tracing::info;

use crate::args::{DEFAULT_ROUTER, Mode, ZenohArgs};

/// The Zenoh config these arguments describe.
///
/// Without a config file: client of `tcp/127.0.0.1:7447`, no multicast scouting, and a client
/// that keeps retrying its router instead of giving up (nodes may start before the router, and a
/// robot's router may reboot: the nodes reconnect on their own).
pub fn config(args: &ZenohArgs) -> Result<zenoh::Config> {
    let mut config = match &args.zenoh {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("cannot load Zenoh config {}", path.display()))?,
        None => {
            let mut c = zenoh::Config::default();
            set(&mut c, "scouting/multicast/enabled", "false")?;
            set(&mut c, "mode", "\"client\"")?;
            c
        }
    };
    if let Some(mode) = args.mode {
        set(&mut config, "mode", &format!("{:?}", mode.as_str()))?;
    }
    let mode = mode_of(&config);
    if !args.connect.is_empty() {
        set(&mut config, "connect/endpoints", &json_list(&args.connect))?;
    } else if args.zenoh.is_none() && mode != Mode::Router {
        set(&mut config, "connect/endpoints", &json_list(&[DEFAULT_ROUTER.to_owned()]))?;
    }
    if !args.listen.is_empty() {
        set(&mut config, "listen/endpoints", &json_list(&args.listen))?;
    } else if args.zenoh.is_none() && mode == Mode::Router {
        set(&mut config, "listen/endpoints", &json_list(&[DEFAULT_ROUTER.to_owned()]))?;
    }
    if args.zenoh.is_none() {
        // Keep trying the router (forever, every <= 1 s) rather than exiting at startup.
        set(&mut config, "connect/timeout_ms", "-1")?;
        set(&mut config, "connect/exit_on_failure", "false")?;
        set(
            &mut config,
            "connect/retry",
            "{period_init_ms: 50, period_max_ms: 1000, period_increase_factor: 2}",
        )?;
        // Peers must not find each other by gossip through a router either: explicit only.
        set(&mut config, "scouting/gossip/enabled", "false")?;
    }
    Ok(config)
}

/// Opens a session, logging how it is connected.
pub async fn open(args: &ZenohArgs) -> Result<zenoh::Session> {
    let config = config(args)?;
    let mode = mode_of(&config);
    if mode == Mode::Client {
        info!(connect = %config.get_json("connect/endpoints").unwrap_or_default(), "connecting to the router");
    }
    let session =
        zenoh::open(config).await.map_err(|e| anyhow!("cannot open a Zenoh session: {e}"))?;
    info!(zid = %session.zid(), mode = mode.as_str(), connect = ?args.connect, listen = ?args.listen, "zenoh session open");
    Ok(session)
}

fn mode_of(config: &zenoh::Config) -> Mode {
    match config.get_json("mode").ok().as_deref().map(|m| m.trim_matches('"')) {
        Some("router") => Mode::Router,
        Some("peer") => Mode::Peer,
        _ => Mode::Client,
    }
}

fn set(config: &mut zenoh::Config, key: &str, json5: &str) -> Result<()> {
    config.insert_json5(key, json5).map_err(|e| anyhow!("Zenoh config {key} = {json5}: {e}"))
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_a_loopback_client_without_multicast() {
        let c = config(&ZenohArgs::default()).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(c.get_json("connect/endpoints").unwrap().contains("tcp/127.0.0.1:7447"));
    }

    #[test]
    fn router_listens_where_told() {
        let args = ZenohArgs {
            mode: Some(Mode::Router),
            listen: vec!["tcp/127.0.0.1:17447".into()],
            ..Default::default()
        };
        let c = config(&args).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert!(c.get_json("listen/endpoints").unwrap().contains("17447"));
    }

    #[test]
    fn bad_config_file_names_the_file() {
        let args = ZenohArgs { zenoh: Some("/nonexistent/z.json5".into()), ..Default::default() };
        let err = format!("{:#}", config(&args).unwrap_err());
        assert!(err.contains("/nonexistent/z.json5"), "{err}");
    }
}
