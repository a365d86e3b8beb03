//! What goes on the wire: the project's JSON documents as payloads, a small JSON stamp as
//! each message's attachment, the status document, and the checks every received message
//! passes before it is used.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{SystemTime, UNIX_EPOCH};

use meshtwin::{Frame, Geometry, Scene};
use serde::{Deserialize, Serialize};

/// The format tag of a status document.
pub const STATUS_FORMAT: &str = "meshtwin/status@1";

/// The attachment of every stream message (all kinds but the topology): which frame it
/// belongs to and when it left its studio.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stamp {
    /// The sequence number of the frame the message is (frames) or was computed from
    /// (geometry, targets).
    pub seq: u64,
    /// When the message was published, nanoseconds since the Unix epoch (the publisher's
    /// clock).
    pub sent_ns: u64,
    /// For a message computed from a frame: when that frame left its studio (that studio's
    /// clock), so that the end-to-end latency can be measured where the clocks agree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame_sent_ns: Option<u64>,
}

impl Stamp {
    /// Encodes the stamp.
    pub fn to_bytes(&self) -> Vec<u8> {
        // A struct of integers always serialises.
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Decodes and checks a stamp.
    pub fn from_bytes(bytes: &[u8]) -> Result<Stamp, String> {
        serde_json::from_slice(bytes).map_err(|e| format!("attachment is not a stamp: {e}"))
    }
}

/// Nanoseconds since the Unix epoch, now.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

/// How a studio is doing (`meshtwin/status@1`), published under `.../status`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Status {
    /// Always [`STATUS_FORMAT`].
    pub format: String,
    /// The studio's role: `"source"` (senses a mesh), `"mirror"` (reconstructs another
    /// studio's frames), `"actuated"` (follows another studio's geometry).
    pub role: String,
    /// Frames handled so far (published by a source, reconstructed by a mirror).
    pub frames: u64,
    /// Received messages refused so far.
    pub rejected: u64,
    /// Frames missing from the received sequence so far.
    pub missed: u64,
    /// The last frame's sequence number, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_seq: Option<u64>,
    /// Whether the last solve converged (mirrors only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub converged: Option<bool>,
    /// The last solve's wall time, seconds (mirrors only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solve_seconds: Option<f64>,
}

impl Status {
    /// A status of the given role with nothing counted yet.
    pub fn new(role: &str) -> Self {
        Status {
            format: STATUS_FORMAT.to_string(),
            role: role.to_string(),
            frames: 0,
            rejected: 0,
            missed: 0,
            last_seq: None,
            converged: None,
            solve_seconds: None,
        }
    }

    /// Encodes the document.
    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Decodes and checks a status document.
    pub fn from_bytes(bytes: &[u8]) -> Result<Status, String> {
        let s: Status = serde_json::from_slice(bytes).map_err(|e| format!("status: {e}"))?;
        if s.format != STATUS_FORMAT {
            return Err(format!(
                "status: format tag {:?} is not {STATUS_FORMAT:?}",
                s.format
            ));
        }
        if s.solve_seconds.is_some_and(|x| !x.is_finite() || x < 0.0) {
            return Err("status: solve_seconds is not a finite non-negative number".into());
        }
        Ok(s)
    }
}

/// Encodes a frame document; refuses one without a sequence number.
pub fn encode_frame(frame: &Frame) -> Result<Vec<u8>, String> {
    if frame.seq.is_none() {
        return Err("a frame on the wire needs a seq".into());
    }
    let mut out = Vec::with_capacity(4096);
    frame.write(&mut out).map_err(|e| e.to_string())?;
    Ok(out)
}

/// Encodes a geometry document (refusing non-finite numbers).
pub fn encode_geometry(geometry: &Geometry) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(32 * 1024);
    geometry.write(&mut out).map_err(|e| e.to_string())?;
    Ok(out)
}

/// Encodes a scene document.
pub fn encode_scene(scene: &Scene) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(16 * 1024);
    scene.write(&mut out).map_err(|e| e.to_string())?;
    Ok(out)
}

/// Decodes a scene document.
pub fn decode_scene(bytes: &[u8]) -> Result<Scene, String> {
    Scene::read(bytes).map_err(|e| e.to_string())
}

/// Decodes a frame and checks it against the scene and its stamp: a valid document, one
/// plausible reading per scene edge, and a `seq` equal to the stamp's.
pub fn decode_frame(bytes: &[u8], scene: &Scene, stamp: &Stamp) -> Result<Frame, String> {
    let frame = Frame::read(bytes).map_err(|e| e.to_string())?;
    frame.check(scene).map_err(|e| e.to_string())?;
    match frame.seq {
        Some(s) if s == stamp.seq => Ok(frame),
        Some(s) => Err(format!(
            "frame seq {s} differs from its stamp's seq {}",
            stamp.seq
        )),
        None => Err("frame has no seq".into()),
    }
}

/// Decodes a geometry and checks it against the scene: finite numbers, one vertex per scene
/// vertex, one member per edge, each with the scene's T-Module point count.
pub fn decode_geometry(bytes: &[u8], scene: &Scene) -> Result<Geometry, String> {
    let g = Geometry::read(bytes).map_err(|e| e.to_string())?;
    g.check_layout(scene).map_err(|e| e.to_string())?;
    Ok(g)
}

/// What a receiver counted.
#[derive(Debug, Default)]
pub struct Counters {
    received: AtomicU64,
    rejected: AtomicU64,
    missed: AtomicU64,
    bytes: AtomicU64,
    last_error: Mutex<Option<String>>,
}

/// A snapshot of [`Counters`].
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Messages accepted.
    pub received: u64,
    /// Messages refused (malformed, invalid for the scene, out of order).
    pub rejected: u64,
    /// Sequence numbers skipped between accepted messages.
    pub missed: u64,
    /// Payload bytes of the accepted messages.
    pub bytes: u64,
    /// Why the last refused message was refused.
    pub last_error: Option<String>,
}

impl Counters {
    pub(crate) fn accept(&self, bytes: usize, missed: u64) {
        self.received.fetch_add(1, Ordering::Relaxed);
        self.bytes.fetch_add(bytes as u64, Ordering::Relaxed);
        self.missed.fetch_add(missed, Ordering::Relaxed);
    }

    pub(crate) fn reject(&self, key: &str, error: String) {
        tracing::warn!("refused a message on {key}: {error}");
        self.rejected.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut last) = self.last_error.lock() {
            *last = Some(format!("{key}: {error}"));
        }
    }

    /// The counts so far.
    pub fn snapshot(&self) -> Counts {
        Counts {
            received: self.received.load(Ordering::Relaxed),
            rejected: self.rejected.load(Ordering::Relaxed),
            missed: self.missed.load(Ordering::Relaxed),
            bytes: self.bytes.load(Ordering::Relaxed),
            last_error: self.last_error.lock().ok().and_then(|l| l.clone()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshtwin::generate::wall;
    use meshtwin::measure::{displaced, measure};

    #[test]
    fn stamps_and_status_round_trip_and_refuse_junk() {
        let s = Stamp {
            seq: 7,
            sent_ns: 123,
            frame_sent_ns: Some(100),
        };
        assert_eq!(Stamp::from_bytes(&s.to_bytes()).unwrap(), s);
        assert!(Stamp::from_bytes(b"{\"seq\":1}").is_err());
        assert!(Stamp::from_bytes(b"\xff\x00").is_err());
        assert!(Stamp::from_bytes(b"{\"seq\":1,\"sent_ns\":2,\"x\":3}").is_err());
        let st = Status::new("mirror");
        assert_eq!(Status::from_bytes(&st.to_bytes()).unwrap(), st);
        let mut bad = st.clone();
        bad.format = "meshtwin/status@0".into();
        assert!(Status::from_bytes(&bad.to_bytes()).is_err());
    }

    #[test]
    fn received_documents_are_checked_against_the_scene() {
        let scene = wall();
        let g = displaced(&scene, |_| 0.0).unwrap();
        let mut f = measure(&scene, &g).unwrap();
        f.seq = Some(3);
        let stamp = Stamp {
            seq: 3,
            sent_ns: 0,
            frame_sent_ns: None,
        };
        let bytes = encode_frame(&f).unwrap();
        assert_eq!(decode_frame(&bytes, &scene, &stamp).unwrap(), f);
        let other = Stamp { seq: 4, ..stamp };
        assert!(
            decode_frame(&bytes, &scene, &other)
                .unwrap_err()
                .contains("differs")
        );
        let mut short = f.clone();
        short.edges.pop();
        let err = decode_frame(&encode_frame(&short).unwrap(), &scene, &stamp).unwrap_err();
        assert!(err.contains("54 edges"), "{err}");
        assert!(decode_frame(b"not json", &scene, &stamp).is_err());

        let gb = encode_geometry(&g).unwrap();
        assert_eq!(decode_geometry(&gb, &scene).unwrap(), g);
        let mut cut = g.clone();
        cut.members[5].pop();
        let err = decode_geometry(&encode_geometry(&cut).unwrap(), &scene).unwrap_err();
        assert!(err.contains("member 5"), "{err}");
        let sb = encode_scene(&scene).unwrap();
        assert_eq!(decode_scene(&sb).unwrap(), scene);
        assert!(decode_scene(&sb[..sb.len() / 2]).is_err());
    }
}
