//! Serves a WebXR page (three.js, vendored) and feeds it a mesh's live geometry over a WebSocket.
//!
//! [`VrServer::start`] binds one TCP port that serves the page and its assets over HTTP and a
//! WebSocket at [`WS_PATH`]. Every connection gets the scene's topology at once, then the
//! latest geometry, then every later [`VrServer::publish`]. Each client has a one-message slot
//! holding the latest update it has not been sent yet: the publisher only replaces slots, so a
//! slow or dead client never blocks it, and a client that falls behind skips to the latest
//! state instead of queueing old ones. Messages are JSON, tagged `meshtwin/vr@1` (see
//! `docs/vr.md`).

mod http;
mod message;

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use meshtwin::{Geometry, Scene};
use tungstenite::protocol::{Role, WebSocket};
use tungstenite::{Message, Utf8Bytes};

pub use http::WS_PATH;
pub use message::{Colouring, GeometryMsg, TopologyMsg, VR_FORMAT};

/// What can go wrong starting the server or publishing to it.
#[derive(Debug, thiserror::Error)]
pub enum VrError {
    /// The listener could not be bound or set up.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
    /// A geometry (or its colouring) does not fit the scene or holds a non-finite number.
    #[error("geometry refused: {0}")]
    Geometry(String),
    /// A message could not be encoded.
    #[error("encoding a message: {0}")]
    Encode(#[from] serde_json::Error),
}

/// How long a connection may take to send its request head.
const REQUEST_TIMEOUT: Duration = Duration::from_secs(5);
/// How long a client may leave one message unread before it is dropped as dead.
const STALL_TIMEOUT: Duration = Duration::from_secs(20);
/// How often an idle client's socket is read (for its messages and its close).
const IDLE_POLL: Duration = Duration::from_millis(50);
/// How often a client with a half-written message is flushed again.
const FLUSH_POLL: Duration = Duration::from_millis(2);
/// How many recent publish instants are kept to time the pages' `shown` replies.
const SENT_HISTORY: usize = 64;
/// Connections served at once (pages and plain requests); more are answered 503 and closed.
pub const MAX_CONNECTIONS: usize = 64;

/// A page's report that it drew an update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shown {
    /// The update's sequence number.
    pub seq: u64,
    /// From `publish` to the page's `shown` reply arriving: encoding, the WebSocket, the page's
    /// decoding and scene update, the frame it was drawn in, and the reply.
    pub latency: Duration,
}

/// Counters of a running server.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VrStats {
    /// Pages connected now.
    pub clients: usize,
    /// Connections accepted as WebSockets so far.
    pub connections: u64,
    /// Updates published.
    pub published: u64,
    /// Messages from pages that were not understood (logged and ignored).
    pub ignored: u64,
    /// The latest `shown` reply, of any page.
    pub last_shown: Option<Shown>,
}

struct Client {
    slot: Mutex<Slot>,
    wake: Condvar,
}

#[derive(Default)]
struct Slot {
    pending: Option<Utf8Bytes>,
    closed: bool,
}

struct Latest {
    seq: u64,
    message: Option<Utf8Bytes>,
    sent: VecDeque<(u64, Instant)>,
}

struct Shared {
    scene: Scene,
    topology: Utf8Bytes,
    latest: Mutex<Latest>,
    clients: Mutex<Vec<Arc<Client>>>,
    stop: AtomicBool,
    connections: AtomicU64,
    ignored: AtomicU64,
    last_shown: Mutex<Option<Shown>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panic elsewhere while holding the lock leaves plain data; keep serving it.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The WebXR page's server: HTTP and WebSocket on one port.
pub struct VrServer {
    addr: SocketAddr,
    shared: Arc<Shared>,
    acceptor: Option<JoinHandle<()>>,
}

impl VrServer {
    /// Binds `addr` (e.g. `127.0.0.1:0` for a free port) and starts serving `scene`'s page.
    pub fn start(addr: impl ToSocketAddrs, scene: Scene) -> Result<VrServer, VrError> {
        let shown = addr
            .to_socket_addrs()
            .map(|mut a| a.next().map(|a| a.to_string()).unwrap_or_default())
            .unwrap_or_default();
        let bind_err = |source| VrError::Bind {
            addr: shown.clone(),
            source,
        };
        let listener = TcpListener::bind(addr).map_err(bind_err)?;
        listener.set_nonblocking(true).map_err(bind_err)?;
        let local = listener.local_addr().map_err(bind_err)?;
        let topology = serde_json::to_string(&message::topology(&scene))?;
        let shared = Arc::new(Shared {
            scene,
            topology: topology.into(),
            latest: Mutex::new(Latest {
                seq: 0,
                message: None,
                sent: VecDeque::new(),
            }),
            clients: Mutex::new(Vec::new()),
            stop: AtomicBool::new(false),
            connections: AtomicU64::new(0),
            ignored: AtomicU64::new(0),
            last_shown: Mutex::new(None),
        });
        let s = shared.clone();
        let acceptor = std::thread::Builder::new()
            .name("vr-accept".into())
            .spawn(move || accept_loop(listener, s))
            .map_err(bind_err)?;
        tracing::info!("VR page at http://{local}/");
        Ok(VrServer {
            addr: local,
            shared,
            acceptor: Some(acceptor),
        })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// The page's URL (an unspecified bind address is shown as loopback).
    pub fn url(&self) -> String {
        let mut a = self.addr;
        if a.ip().is_unspecified() {
            a.set_ip(if a.is_ipv4() {
                std::net::Ipv4Addr::LOCALHOST.into()
            } else {
                std::net::Ipv6Addr::LOCALHOST.into()
            });
        }
        format!("http://{a}/")
    }

    /// Publishes a geometry of the scene, coloured by each member's extension
    /// ([`Colouring::extension`]). Returns the update's sequence number.
    pub fn publish(&self, geometry: &Geometry) -> Result<u64, VrError> {
        let colour = Colouring::extension(&self.shared.scene, geometry);
        self.publish_coloured(geometry, colour)
    }

    /// Publishes a geometry with the members coloured by `colour` (one value per member).
    /// Never waits for a client: each one is handed the latest update, replacing any it had
    /// not been sent yet. Returns the update's sequence number.
    pub fn publish_coloured(&self, geometry: &Geometry, colour: Colouring) -> Result<u64, VrError> {
        let mut latest = lock(&self.shared.latest);
        let seq = latest.seq + 1;
        let msg = message::geometry(&self.shared.scene, geometry, colour, seq)?;
        let text: Utf8Bytes = serde_json::to_string(&msg)?.into();
        latest.seq = seq;
        latest.message = Some(text.clone());
        latest.sent.push_back((seq, Instant::now()));
        if latest.sent.len() > SENT_HISTORY {
            latest.sent.pop_front();
        }
        let mut clients = lock(&self.shared.clients);
        clients.retain(|c| {
            let mut slot = lock(&c.slot);
            if slot.closed {
                return false;
            }
            slot.pending = Some(text.clone());
            c.wake.notify_one();
            true
        });
        Ok(seq)
    }

    /// The server's counters.
    pub fn stats(&self) -> VrStats {
        let published = lock(&self.shared.latest).seq;
        let clients = lock(&self.shared.clients)
            .iter()
            .filter(|c| !lock(&c.slot).closed)
            .count();
        VrStats {
            clients,
            connections: self.shared.connections.load(Ordering::Relaxed),
            published,
            ignored: self.shared.ignored.load(Ordering::Relaxed),
            last_shown: *lock(&self.shared.last_shown),
        }
    }

    /// Stops accepting, closes every page's WebSocket, and waits for the acceptor.
    pub fn shutdown(mut self) {
        self.stop();
    }

    fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        for c in lock(&self.shared.clients).iter() {
            c.wake.notify_one();
        }
        if let Some(h) = self.acceptor.take() {
            let _ = h.join();
        }
    }
}

impl Drop for VrServer {
    fn drop(&mut self) {
        self.stop();
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    let mut workers: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((mut stream, peer)) => {
                workers.retain(|h| !h.is_finished());
                if workers.len() >= MAX_CONNECTIONS {
                    tracing::warn!("{peer}: refused, {MAX_CONNECTIONS} connections already");
                    // Read what the client sent first: closing on unread bytes resets the
                    // connection, and the client would not see the answer. The acceptor
                    // spends at most 100 ms on each refusal.
                    let _ = stream.set_read_timeout(Some(Duration::from_millis(100)));
                    let _ = stream.set_write_timeout(Some(Duration::from_millis(100)));
                    let _ = std::io::Read::read(&mut stream, &mut [0u8; 4096]);
                    let _ = http::respond(
                        &mut stream,
                        "503 Service Unavailable",
                        "text/plain",
                        b"too many connections\n",
                        false,
                    );
                    let _ = stream.shutdown(std::net::Shutdown::Write);
                    continue;
                }
                let s = shared.clone();
                match std::thread::Builder::new()
                    .name("vr-conn".into())
                    .spawn(move || connection(stream, peer, s))
                {
                    Ok(h) => workers.push(h),
                    Err(e) => tracing::warn!("cannot start a thread for {peer}: {e}"),
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                std::thread::sleep(Duration::from_millis(10))
            }
            Err(e) => {
                tracing::warn!("accept failed: {e}");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    }
    for h in workers {
        let _ = h.join();
    }
}

fn connection(mut stream: TcpStream, peer: SocketAddr, shared: Arc<Shared>) {
    let setup = stream
        .set_nonblocking(false)
        .and_then(|_| stream.set_read_timeout(Some(REQUEST_TIMEOUT)))
        .and_then(|_| stream.set_write_timeout(Some(REQUEST_TIMEOUT)))
        .and_then(|_| stream.set_nodelay(true));
    if let Err(e) = setup {
        tracing::warn!("{peer}: cannot set the socket up: {e}");
        return;
    }
    let req = match http::read_request(&mut stream) {
        Ok(r) => r,
        Err(why) => {
            tracing::debug!("{peer}: {why}");
            let _ = http::respond(
                &mut stream,
                "400 Bad Request",
                "text/plain",
                format!("{why}\n").as_bytes(),
                false,
            );
            return;
        }
    };
    if req.path != WS_PATH {
        if let Err(e) = http::serve(&mut stream, &req) {
            tracing::debug!("{peer}: writing the response: {e}");
        }
        return;
    }
    let Some(key) = req.ws_key.as_deref().filter(|_| req.method == "GET") else {
        let _ = http::respond(
            &mut stream,
            "400 Bad Request",
            "text/plain",
            b"a WebSocket upgrade (version 13) is expected here\n",
            false,
        );
        return;
    };
    if let Err(e) = http::accept_upgrade(&mut stream, key) {
        tracing::debug!("{peer}: handshake: {e}");
        return;
    }
    if let Err(e) = stream.set_nonblocking(true) {
        tracing::warn!("{peer}: {e}");
        return;
    }
    let ws = WebSocket::from_partially_read(stream, req.rest, Role::Server, None);
    shared.connections.fetch_add(1, Ordering::Relaxed);
    tracing::info!("{peer}: page connected");
    let client = Arc::new(Client {
        slot: Mutex::new(Slot::default()),
        wake: Condvar::new(),
    });
    {
        // Registered under the latest-state lock: no publish falls between the state this
        // client starts from and its first slot update.
        let latest = lock(&shared.latest);
        lock(&client.slot).pending = latest.message.clone();
        lock(&shared.clients).push(client.clone());
    }
    let why = feed(ws, &client, &shared);
    lock(&client.slot).closed = true;
    tracing::info!("{peer}: page left ({why})");
}

/// Sends the topology, then whatever lands in the client's slot, until the page leaves or the
/// server stops. Returns why it ended.
fn feed(mut ws: WebSocket<TcpStream>, client: &Client, shared: &Shared) -> String {
    let mut in_flight: Option<Instant> = None;
    match ws.send(Message::Text(shared.topology.clone())) {
        Ok(()) => {}
        Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => {
            in_flight = Some(Instant::now())
        }
        Err(e) => return format!("sending the topology: {e}"),
    }
    loop {
        if shared.stop.load(Ordering::SeqCst) {
            let _ = ws.close(None);
            let until = Instant::now() + Duration::from_millis(200);
            while Instant::now() < until && ws.flush().is_err() {
                std::thread::sleep(FLUSH_POLL);
            }
            return "server stopped".into();
        }
        if let Some(since) = in_flight {
            match ws.flush() {
                Ok(()) => in_flight = None,
                Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => {
                    if since.elapsed() > STALL_TIMEOUT {
                        return format!("no progress writing for {STALL_TIMEOUT:?}");
                    }
                }
                Err(e) => return format!("writing: {e}"),
            }
        }
        if in_flight.is_none() {
            let next = lock(&client.slot).pending.take();
            if let Some(text) = next {
                match ws.send(Message::Text(text)) {
                    Ok(()) => {}
                    Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => {
                        in_flight = Some(Instant::now())
                    }
                    Err(e) => return format!("writing: {e}"),
                }
            }
        }
        loop {
            match ws.read() {
                Ok(Message::Text(t)) => on_client_text(t.as_str(), shared),
                Ok(Message::Binary(_)) => {
                    shared.ignored.fetch_add(1, Ordering::Relaxed);
                    tracing::warn!("page sent a binary message; ignored");
                }
                Ok(Message::Close(_)) => {
                    // tungstenite has queued the close reply; let it go out.
                    let _ = ws.flush();
                    return "closed by the page".into();
                }
                Ok(_) => {}
                Err(tungstenite::Error::Io(e)) if e.kind() == ErrorKind::WouldBlock => break,
                Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => {
                    return "connection closed".into();
                }
                Err(e) => return format!("reading: {e}"),
            }
        }
        let slot = lock(&client.slot);
        if slot.pending.is_none() || in_flight.is_some() {
            let wait = if in_flight.is_some() {
                FLUSH_POLL
            } else {
                IDLE_POLL
            };
            let _ = client.wake.wait_timeout(slot, wait);
        }
    }
}

fn on_client_text(text: &str, shared: &Shared) {
    let msg: message::ClientMsg = match serde_json::from_str(text) {
        Ok(m) => m,
        Err(e) => {
            shared.ignored.fetch_add(1, Ordering::Relaxed);
            tracing::warn!("page message ignored: {e}");
            return;
        }
    };
    if msg.format != VR_FORMAT || msg.kind != "shown" {
        shared.ignored.fetch_add(1, Ordering::Relaxed);
        tracing::warn!(
            "page message ignored: format {:?}, kind {:?} (expected {VR_FORMAT:?}, \"shown\")",
            msg.format,
            msg.kind
        );
        return;
    }
    let sent = lock(&shared.latest)
        .sent
        .iter()
        .find(|(s, _)| *s == msg.seq)
        .map(|(_, t)| *t);
    match sent {
        Some(t) => {
            *lock(&shared.last_shown) = Some(Shown {
                seq: msg.seq,
                latency: t.elapsed(),
            })
        }
        None => {
            shared.ignored.fetch_add(1, Ordering::Relaxed);
            tracing::warn!(
                "page says it showed update {}, not one of the recent ones",
                msg.seq
            );
        }
    }
}
