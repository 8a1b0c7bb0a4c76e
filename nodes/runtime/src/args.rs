//! Command-line options shared by every node and tool.

use std::path::PathBuf;

use omni_protocol::RobotName;

/// The default rendezvous: the `omni router` of this machine.
pub const DEFAULT_ROUTER: &str = "tcp/127.0.0.1:7447";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Client,
    Peer,
    Router,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Client => "client",
            Mode::Peer => "peer",
            Mode::Router => "router",
        }
    }
}

/// How to reach Zenoh. Without any of these a node is a client of the router on
/// `tcp/127.0.0.1:7447`, with multicast scouting off (so nothing leaves the machine and
/// parallel test stacks on other ports never meet).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// A Zenoh config file (JSON5); --connect/--listen/--mode override what it says.
    #[arg(long, value_name = "FILE.json5", global = true)]
    pub zenoh: Option<PathBuf>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.20:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT", global = true)]
    pub connect: Vec<String>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long, value_name = "ENDPOINT", global = true)]
    pub listen: Vec<String>,
    /// Zenoh mode (default: client, or what the config file says).
    #[arg(long, value_enum, global = true)]
    pub mode: Option<Mode>,
    /// Zenoh username for the router's usrpwd authentication (default: $OMNI_ZENOH_USER);
    /// its password is read from --credentials.
    #[arg(long, value_name = "USER", global = true)]
    pub user: Option<String>,
    /// File of `user:password` lines, the format of the router's dictionary_file (default:
    /// $OMNI_ZENOH_CREDENTIALS, when a user is given). Without a user the file must hold
    /// exactly one line.
    #[arg(long, value_name = "FILE", global = true)]
    pub credentials: Option<PathBuf>,
}

/// What every node takes: which robot, and how to reach Zenoh.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Robot name: every key is omni/<robot>/...
    #[arg(long, default_value = "robot", value_parser = parse_robot, global = true)]
    pub robot: RobotName,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn parse_robot(s: &str) -> Result<RobotName, String> {
    RobotName::new(s).map_err(|e| e.to_string())
}
