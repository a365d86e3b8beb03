//! The one listener's HTTP side: the request head, the page and its vendored assets (compiled
//! into the binary), and the WebSocket upgrade.

use std::io::{Read, Write};
use std::net::TcpStream;

/// The WebSocket's path.
pub const WS_PATH: &str = "/ws";

/// Largest request head accepted, bytes.
const MAX_HEAD: usize = 16 * 1024;

/// The page and its assets: path, content type, bytes. three.js is vendored from npm
/// (`three@0.187.0`, MIT, `web/vendor/three-LICENSE`).
pub(crate) const ASSETS: &[(&str, &str, &[u8])] = &[
    (
        "/",
        "text/html; charset=utf-8",
        include_bytes!("../web/index.html"),
    ),
    (
        "/index.html",
        "text/html; charset=utf-8",
        include_bytes!("../web/index.html"),
    ),
    (
        "/app.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../web/app.js"),
    ),
    (
        "/vendor/three.module.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../web/vendor/three.module.js"),
    ),
    (
        "/vendor/three.core.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../web/vendor/three.core.js"),
    ),
    (
        "/vendor/OrbitControls.js",
        "text/javascript; charset=utf-8",
        include_bytes!("../web/vendor/OrbitControls.js"),
    ),
    (
        "/vendor/three-LICENSE",
        "text/plain; charset=utf-8",
        include_bytes!("../web/vendor/three-LICENSE"),
    ),
];

/// A parsed request head.
pub(crate) struct Request {
    pub method: String,
    pub path: String,
    /// `Sec-WebSocket-Key` when the request asks for a WebSocket upgrade (version 13).
    pub ws_key: Option<String>,
    /// Bytes read past the head.
    pub rest: Vec<u8>,
}

/// Reads one request head. `Err` carries the reason for a 400 (or an I/O failure).
pub(crate) fn read_request(stream: &mut TcpStream) -> Result<Request, String> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        let n = stream
            .read(&mut chunk)
            .map_err(|e| format!("reading the request: {e}"))?;
        if n == 0 {
            return Err("connection closed before the request head ended".into());
        }
        buf.extend_from_slice(&chunk[..n]);
        let mut headers = [httparse::EMPTY_HEADER; 64];
        let mut req = httparse::Request::new(&mut headers);
        match req.parse(&buf) {
            Ok(httparse::Status::Complete(len)) => {
                let header = |name: &str| {
                    req.headers
                        .iter()
                        .find(|h| h.name.eq_ignore_ascii_case(name))
                        .and_then(|h| std::str::from_utf8(h.value).ok())
                        .map(str::trim)
                };
                let has_token = |name: &str, token: &str| {
                    header(name)
                        .is_some_and(|v| v.split(',').any(|t| t.trim().eq_ignore_ascii_case(token)))
                };
                let upgrade = has_token("upgrade", "websocket")
                    && has_token("connection", "upgrade")
                    && header("sec-websocket-version") == Some("13");
                let ws_key = if upgrade {
                    header("sec-websocket-key").map(str::to_owned)
                } else {
                    None
                };
                let path = req.path.unwrap_or("/");
                let path = path.split(['?', '#']).next().unwrap_or("/").to_owned();
                return Ok(Request {
                    method: req.method.unwrap_or("").to_owned(),
                    path,
                    ws_key,
                    rest: buf[len..].to_vec(),
                });
            }
            Ok(httparse::Status::Partial) if buf.len() < MAX_HEAD => continue,
            Ok(httparse::Status::Partial) => return Err("request head too long".into()),
            Err(e) => return Err(format!("malformed request: {e}")),
        }
    }
}

/// Writes a complete response and leaves the connection to be closed.
pub(crate) fn respond(
    stream: &mut TcpStream,
    status: &str,
    content_type: &str,
    body: &[u8],
    head_only: bool,
) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\n\
         Cache-Control: no-cache\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n\r\n",
        body.len()
    );
    stream.write_all(head.as_bytes())?;
    if !head_only {
        stream.write_all(body)?;
    }
    stream.flush()
}

/// Serves a non-WebSocket request: an asset, 404, or 405.
pub(crate) fn serve(stream: &mut TcpStream, req: &Request) -> std::io::Result<()> {
    let head_only = req.method == "HEAD";
    if req.method != "GET" && !head_only {
        return respond(
            stream,
            "405 Method Not Allowed",
            "text/plain",
            b"only GET and HEAD\n",
            false,
        );
    }
    match ASSETS.iter().find(|(p, _, _)| *p == req.path) {
        Some((_, ty, body)) => respond(stream, "200 OK", ty, body, head_only),
        None => respond(
            stream,
            "404 Not Found",
            "text/plain",
            b"not found\n",
            head_only,
        ),
    }
}

/// Completes the WebSocket handshake for `key`.
pub(crate) fn accept_upgrade(stream: &mut TcpStream, key: &str) -> std::io::Result<()> {
    let accept = tungstenite::handshake::derive_accept_key(key.as_bytes());
    let head = format!(
        "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Accept: {accept}\r\n\r\n"
    );
    stream.write_all(head.as_bytes())?;
    stream.flush()
}
