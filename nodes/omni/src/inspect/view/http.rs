//! The dashboard's page, served by `omni view` (`--http-port`): one HTML file embedded in the
//! binary (plain JavaScript, nothing fetched) that speaks the Foxglove WebSocket protocol to
//! the view's own server. A minimal HTTP/1.1 responder: GET of `/` only, one request per
//! connection, the request head bounded in size and time.

use std::time::Duration;

use tokio::io::{AsyncReadExt as _, AsyncWriteExt as _};
use tokio::net::{TcpListener, TcpStream};
use tracing::debug;

/// The page, with the WebSocket port written in where it says `DEFAULT_WS_PORT`.
const PAGE: &str = include_str!("../../../assets/dashboard/index.html");

/// A request head longer than this is refused.
const MAX_HEAD: usize = 8 * 1024;
/// A client that has not sent its request head within this is dropped.
const HEAD_TIMEOUT: Duration = Duration::from_secs(5);

/// The page for a WebSocket server on `ws_port`.
pub fn page(ws_port: u16) -> String {
    PAGE.replace("DEFAULT_WS_PORT", &ws_port.to_string())
}

/// The response to a request head: status line and body.
pub fn respond(head: &[u8], page: &str) -> (&'static str, &'static str, String) {
    let text = String::from_utf8_lossy(head);
    let mut parts = text.lines().next().unwrap_or_default().split_whitespace();
    let (method, target) = (parts.next().unwrap_or_default(), parts.next().unwrap_or_default());
    let path = target.split('?').next().unwrap_or_default();
    match (method, path) {
        ("GET", "/" | "/index.html") => ("200 OK", "text/html; charset=utf-8", page.to_owned()),
        ("GET", _) => {
            ("404 Not Found", "text/plain", format!("{path}: not here; the dashboard is /\n"))
        }
        _ => ("405 Method Not Allowed", "text/plain", format!("{method}: only GET\n")),
    }
}

/// Serves the page on `listener` until the task is dropped.
pub async fn serve(listener: TcpListener, page: String) {
    let page: std::sync::Arc<str> = page.into();
    loop {
        let Ok((stream, peer)) = listener.accept().await else { continue };
        let page = page.clone();
        tokio::spawn(async move {
            if let Err(e) = one(stream, &page).await {
                debug!("dashboard request from {peer}: {e}");
            }
        });
    }
}

async fn one(mut stream: TcpStream, page: &str) -> std::io::Result<()> {
    let mut head = Vec::with_capacity(1024);
    let mut buf = [0u8; 1024];
    let read = async {
        while !head.windows(4).any(|w| w == b"\r\n\r\n") {
            let n = stream.read(&mut buf).await?;
            if n == 0 || head.len() + n > MAX_HEAD {
                return Err(std::io::Error::other("no complete request head"));
            }
            head.extend_from_slice(&buf[..n]);
        }
        Ok(())
    };
    tokio::time::timeout(HEAD_TIMEOUT, read)
        .await
        .map_err(|_| std::io::Error::other("request head timed out"))??;
    let (status, content_type, body) = respond(&head, page);
    let response = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\
         Cache-Control: no-store\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    stream.write_all(response.as_bytes()).await?;
    stream.shutdown().await
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_page_is_served_at_the_root_only() {
        let page = page(9876);
        assert!(page.contains(":9876"), "the WebSocket port is written in");
        assert!(!page.contains("DEFAULT_WS_PORT"));
        for id in ["id=\"pose\"", "id=\"status\"", "id=\"estop\""] {
            assert!(page.contains(id), "{id}: the ids tests read");
        }
        assert!(!page.contains("http://") && !page.contains("https://"), "nothing fetched");
        let (status, _, body) = respond(b"GET /?ws=x HTTP/1.1\r\nHost: a\r\n\r\n", &page);
        assert_eq!((status, body.len()), ("200 OK", page.len()));
        assert_eq!(respond(b"GET /etc/passwd HTTP/1.1\r\n\r\n", &page).0, "404 Not Found");
        assert_eq!(respond(b"POST / HTTP/1.1\r\n\r\n", &page).0, "405 Method Not Allowed");
        assert_eq!(respond(b"\xff\xfe garbage", &page).0, "405 Method Not Allowed");
    }
}
