//! A Zenoh session from [`ZenohArgs`].

use std::path::Path;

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
    let user = args.user.clone().or_else(|| env_nonempty(USER_ENV));
    let file = match &args.credentials {
        Some(file) => Some(file.clone()),
        // From the environment alone the file only serves a process that knows its user: a
        // router started from the same shell needs none.
        None if user.is_some() => env_nonempty(CREDENTIALS_ENV).map(Into::into),
        None => None,
    };
    if let Some((user, password)) = credentials(user.as_deref(), file.as_deref())? {
        set(&mut config, "transport/auth/usrpwd/user", &json_str(&user))?;
        set(&mut config, "transport/auth/usrpwd/password", &json_str(&password))?;
    }
    Ok(config)
}

/// The Zenoh username when `--user` is not given.
pub const USER_ENV: &str = "OMNI_ZENOH_USER";
/// The credentials file when `--credentials` is not given (used only once a user is known,
/// from `--user` or [`USER_ENV`]).
pub const CREDENTIALS_ENV: &str = "OMNI_ZENOH_CREDENTIALS";

fn env_nonempty(name: &str) -> Option<String> {
    std::env::var(name).ok().filter(|v| !v.trim().is_empty())
}

/// The (user, password) to present: `user`'s line of `file`, or its only line without a user.
/// Neither given: none (the config file's own `transport/auth/usrpwd`, if any, stays).
pub fn credentials(user: Option<&str>, file: Option<&Path>) -> Result<Option<(String, String)>> {
    let Some(file) = file else {
        return match user {
            Some(user) => Err(anyhow!(
                "Zenoh user {user:?} needs a password: give --credentials FILE or set {CREDENTIALS_ENV}"
            )),
            None => Ok(None),
        };
    };
    let text = std::fs::read_to_string(file)
        .with_context(|| format!("cannot read credentials {}", file.display()))?;
    let entries = parse_credentials(&text)
        .map_err(|(line, why)| anyhow!("{}:{line}: {why}", file.display()))?;
    match user {
        Some(user) => entries
            .into_iter()
            .find(|(u, _)| u == user)
            .map(Some)
            .ok_or_else(|| anyhow!("{}: no line for Zenoh user {user:?}", file.display())),
        None if entries.len() == 1 => Ok(entries.into_iter().next()),
        None => Err(anyhow!(
            "{} holds {} users: say which with --user or {USER_ENV}",
            file.display(),
            entries.len()
        )),
    }
}

/// `user:password` lines, parsed the way Zenoh parses its `dictionary_file` (split at the first
/// `:`, both sides trimmed, blank lines skipped) so one file format serves both ends.
/// Errors carry the 1-based line number.
pub fn parse_credentials(text: &str) -> Result<Vec<(String, String)>, (usize, &'static str)> {
    let mut entries = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let (user, password) = line.split_once(':').ok_or((i + 1, "expected user:password"))?;
        let (user, password) = (user.trim(), password.trim());
        if user.is_empty() {
            return Err((i + 1, "empty user"));
        }
        if password.is_empty() {
            return Err((i + 1, "empty password"));
        }
        entries.push((user.to_owned(), password.to_owned()));
    }
    Ok(entries)
}

/// A JSON string literal.
fn json_str(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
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
    fn credentials_pick_the_users_line() {
        let dir = std::env::temp_dir().join(format!("omni-cred-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("credentials");
        std::fs::write(&file, "planner: p\"1\n\n operator :o:2 \n").unwrap();
        let args = ZenohArgs {
            user: Some("operator".into()),
            credentials: Some(file.clone()),
            ..Default::default()
        };
        let c = config(&args).unwrap();
        assert_eq!(c.get_json("transport/auth/usrpwd/user").unwrap(), "\"operator\"");
        let pick = |u: Option<&str>| credentials(u, Some(&file));
        assert_eq!(pick(Some("planner")).unwrap(), Some(("planner".into(), "p\"1".into())));
        assert_eq!(pick(Some("operator")).unwrap(), Some(("operator".into(), "o:2".into())));
        let nobody = format!("{:#}", pick(Some("nobody")).unwrap_err());
        assert!(nobody.contains("no line for Zenoh user \"nobody\""), "{nobody}");
        let which = format!("{:#}", pick(None).unwrap_err());
        assert!(which.contains("holds 2 users"), "{which}");
        let no_file = format!("{:#}", credentials(Some("planner"), None).unwrap_err());
        assert!(no_file.contains("--credentials"), "{no_file}");
        assert_eq!(credentials(None, None).unwrap(), None);
        std::fs::write(&file, "operator:o\nbroken\n").unwrap();
        let bad = format!("{:#}", pick(Some("operator")).unwrap_err());
        assert!(bad.contains("credentials:2: expected user:password"), "{bad}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn json_strings_are_escaped() {
        assert_eq!(json_str("a\"b\\c\n"), r#""a\"b\\c\u000a""#);
    }

    #[test]
    fn bad_config_file_names_the_file() {
        let args = ZenohArgs { zenoh: Some("/nonexistent/z.json5".into()), ..Default::default() };
        let err = format!("{:#}", config(&args).unwrap_err());
        assert!(err.contains("/nonexistent/z.json5"), "{err}");
    }
}
