//! The Zenoh transport between studios (cargo feature `zenoh`).
//!
//! A studio publishes one mesh under `meshtwin/<studio>/<mesh>/` ([`keys`]): `topology` (the
//! scene), `frames`, `geometry`, `targets` and `status`, each a project JSON document with a
//! small stamp attached ([`wire`]); its presence is a liveliness token; a queryable gives late
//! joiners the topology and the latest of each kind ([`LocalStudio`]). Another studio joins it
//! and receives its streams, every message checked before use ([`RemoteStudio`]).

pub mod config;
pub mod keys;
mod local;
mod remote;
pub mod wire;

pub use config::{Credentials, Mode, NetConfig, TlsFiles};
pub use keys::{Kind, StudioKey};
pub use local::{LocalStudio, Published};
pub use remote::{Inbox, Message, Presence, PresenceEvent, RemoteStudio};
pub use wire::{Counts, Stamp, Status};

use zenoh::{Session, Wait};

use crate::error::{MirrorError, Result};

/// Opens a Zenoh session with the given configuration.
pub fn open(config: &NetConfig) -> Result<Session> {
    let c = config.to_zenoh()?;
    zenoh::open(c)
        .wait()
        .map_err(|e| MirrorError::zenoh("opening a session", e))
}

/// A free TCP port on 127.0.0.1 (bound and released; for tests and the in-process demo).
pub fn free_loopback_port() -> Result<u16> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| MirrorError::Config(format!("no free port on 127.0.0.1: {e}")))
}
