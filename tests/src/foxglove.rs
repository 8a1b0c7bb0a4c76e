//! A Foxglove WebSocket client's first step, as the Foxglove app takes it: the connection to
//! `omni view` with the subprotocol `foxglove.sdk.v1`, retried until the view listens.

use std::time::{Duration, Instant};

use tokio_tungstenite::tungstenite::client::IntoClientRequest as _;

pub type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Connects to `omni view` on `port` (deadline 30 s); the server must agree to
/// `foxglove.sdk.v1`.
pub async fn connect(port: u16) -> Socket {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let mut request = format!("ws://127.0.0.1:{port}").into_client_request().unwrap();
        request.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
        match tokio_tungstenite::connect_async(request).await {
            Ok((socket, response)) => {
                let protocol = response.headers().get("Sec-WebSocket-Protocol").cloned();
                assert_eq!(protocol.unwrap(), "foxglove.sdk.v1");
                return socket;
            }
            Err(_) if Instant::now() < deadline => {
                tokio::time::sleep(Duration::from_millis(100)).await
            }
            Err(e) => panic!("omni view not listening on {port} within 30 s: {e}"),
        }
    }
}
