//! What the runtime's integration tests share: an in-process router on a free loopback port
//! and client arguments for it.

use omni_protocol::RobotName;
use omni_runtime::{CommonArgs, Mode, ZenohArgs};

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

pub async fn router(port: u16) -> zenoh::Session {
    let args = ZenohArgs {
        mode: Some(Mode::Router),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..Default::default()
    };
    omni_runtime::session::open(&args).await.unwrap()
}

pub fn client(port: u16, robot: &str) -> CommonArgs {
    CommonArgs {
        robot: RobotName::new(robot).unwrap(),
        zenoh: ZenohArgs { connect: vec![format!("tcp/127.0.0.1:{port}")], ..Default::default() },
    }
}
