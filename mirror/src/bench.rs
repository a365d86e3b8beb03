//! Benchmarks of the mirror's transport: Zenoh's own loopback round trip for a given payload
//! size, what encoding and checking the JSON documents costs, and how many frames a second
//! the mirror's own streams carry from one studio to another.

use std::sync::Arc;
use std::time::{Duration, Instant};

use meshtwin::{Frame, Geometry, Scene};
use serde::Serialize;
use zenoh::bytes::ZBytes;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

use crate::error::{MirrorError, Result};
use crate::net::{self, LocalStudio, NetConfig, Presence, RemoteStudio, Stamp, StudioKey, wire};
use crate::studio::Percentiles;

/// Round trips of one payload size.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PingPong {
    /// Payload bytes each way.
    pub payload: usize,
    /// Round trips measured (after the warm-up).
    pub count: usize,
    /// Round-trip time, microseconds.
    pub rtt_us: Percentiles,
}

/// Zenoh's own loopback round trip: two peer sessions in this process over
/// `tcp/127.0.0.1`, one echoing every `ping` back as a `pong`, with the QoS the mirror
/// streams use (priority DataHigh, blocking congestion control, express). `count` timed
/// round trips follow `warmup` untimed ones.
pub fn ping_pong(payload: usize, count: usize, warmup: usize) -> Result<PingPong> {
    on_loopback_pair(|a, b| ping_pong_on(a, b, payload, count, warmup))
}

/// Runs `f` on two peer sessions in this process, A listening on a free `tcp/127.0.0.1`
/// port and B connected to it, and closes both after.
fn on_loopback_pair<T>(f: impl FnOnce(&Session, &Session) -> Result<T>) -> Result<T> {
    let port = net::free_loopback_port()?;
    let a = net::open(&NetConfig::loopback(Some(port), &[]))?;
    let b = net::open(&NetConfig::loopback(None, &[port]))?;
    let result = f(&a, &b);
    let _ = a.close().wait();
    let _ = b.close().wait();
    result
}

fn ping_pong_on(
    a: &Session,
    b: &Session,
    payload: usize,
    count: usize,
    warmup: usize,
) -> Result<PingPong> {
    let z = |what: &str| {
        let what = what.to_string();
        move |e: zenoh::Error| MirrorError::zenoh(what, e)
    };
    let (ping_key, pong_key) = ("meshtwin-bench/ping", "meshtwin-bench/pong");
    let pong = Arc::new(
        b.declare_publisher(pong_key)
            .priority(Priority::DataHigh)
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(z("pong publisher"))?,
    );
    let echo = Arc::clone(&pong);
    let _echo = b
        .declare_subscriber(ping_key)
        .callback(move |s: Sample| {
            if let Err(e) = echo.put(s.payload().clone()).wait() {
                tracing::warn!("pong: {e}");
            }
        })
        .wait()
        .map_err(z("ping subscriber"))?;
    let ping = a
        .declare_publisher(ping_key)
        .priority(Priority::DataHigh)
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(z("ping publisher"))?;
    let back = a
        .declare_subscriber(pong_key)
        .wait()
        .map_err(z("pong subscriber"))?;
    let body = ZBytes::from(vec![0x5au8; payload]);
    // Wait until the echo path is up: pings before B's subscription is known are lost.
    let up = Instant::now() + Duration::from_secs(10);
    loop {
        ping.put(body.clone()).wait().map_err(z("ping"))?;
        if back
            .recv_timeout(Duration::from_millis(100))
            .map_err(z("pong"))?
            .is_some()
        {
            break;
        }
        if Instant::now() > up {
            return Err(MirrorError::Timeout {
                what: "the first pong".into(),
                seconds: 10.0,
            });
        }
    }
    while back.try_recv().map_err(z("pong"))?.is_some() {}
    let mut rtt = Vec::with_capacity(count);
    for i in 0..warmup + count {
        let t0 = Instant::now();
        ping.put(body.clone()).wait().map_err(z("ping"))?;
        let Some(s) = back
            .recv_timeout(Duration::from_secs(5))
            .map_err(z("pong"))?
        else {
            return Err(MirrorError::Timeout {
                what: format!("pong {i}"),
                seconds: 5.0,
            });
        };
        let dt = t0.elapsed().as_secs_f64();
        if s.payload().len() != payload {
            return Err(MirrorError::Source(format!(
                "pong {i} has {} bytes, sent {payload}",
                s.payload().len()
            )));
        }
        if i >= warmup {
            rtt.push(dt * 1e6);
        }
    }
    let rtt_us =
        Percentiles::of(&rtt).ok_or_else(|| MirrorError::Source("no round trip".into()))?;
    Ok(PingPong {
        payload,
        count,
        rtt_us,
    })
}

/// What encoding and checking one document costs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Codec {
    /// Encoded bytes.
    pub bytes: usize,
    /// Encoding time, microseconds (median of the repetitions).
    pub encode_us: f64,
    /// Decoding and checking against the scene, microseconds (median).
    pub decode_us: f64,
}

fn median_us(mut f: impl FnMut() -> Result<()>, reps: usize) -> Result<f64> {
    let mut t = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let t0 = Instant::now();
        f()?;
        t.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    Ok(Percentiles::of(&t).map(|p| p.p50).unwrap_or(0.0))
}

/// The cost of a frame's JSON on the wire: bytes, encode, decode and check (median of `reps`).
pub fn frame_codec(scene: &Scene, frame: &Frame, reps: usize) -> Result<Codec> {
    let err = MirrorError::Source;
    let fb = wire::encode_frame(frame).map_err(err)?;
    let stamp = Stamp {
        seq: frame.seq.unwrap_or_default(),
        sent_ns: 0,
        frame_sent_ns: None,
    };
    Ok(Codec {
        bytes: fb.len(),
        encode_us: median_us(|| wire::encode_frame(frame).map(drop).map_err(err), reps)?,
        decode_us: median_us(
            || {
                wire::decode_frame(&fb, scene, &stamp)
                    .map(drop)
                    .map_err(err)
            },
            reps,
        )?,
    })
}

/// The cost of a frame's and a geometry's JSON on the wire: bytes, encode, decode and check.
pub fn codec(scene: &Scene, frame: &Frame, geometry: &Geometry, reps: usize) -> Result<[Codec; 2]> {
    let err = MirrorError::Source;
    let gb = wire::encode_geometry(geometry).map_err(err)?;
    let geometry_codec = Codec {
        bytes: gb.len(),
        encode_us: median_us(
            || wire::encode_geometry(geometry).map(drop).map_err(err),
            reps,
        )?,
        decode_us: median_us(
            || wire::decode_geometry(&gb, scene).map(drop).map_err(err),
            reps,
        )?,
    };
    Ok([frame_codec(scene, frame, reps)?, geometry_codec])
}

/// Frames carried from studio A to studio B on the mirror's own streams, with nothing done at
/// B but receiving, checking and decoding: what the transport sustains, without the solve.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Stream {
    /// T-Modules in the mesh.
    pub modules: usize,
    /// Frames A published.
    pub frames: u64,
    /// Frames B received, checked and decoded.
    pub delivered: u64,
    /// Frames B saw missing from the sequence.
    pub missed: u64,
    /// Messages B refused.
    pub rejected: u64,
    /// From the first frame's encoding at A to the last frame decoded at B, seconds.
    pub seconds: f64,
    /// The rate A published at, frames per second; `None`: as fast as it could.
    pub rate: Option<f64>,
    /// Frames delivered per second.
    pub frames_per_second: f64,
    /// Payload and stamp bytes per frame.
    pub bytes_per_frame: f64,
    /// Payload megabytes (1e6 bytes) delivered per second.
    pub megabytes_per_second: f64,
    /// A's encoding of a frame to JSON, milliseconds.
    pub encode_ms: Option<Percentiles>,
    /// From a frame leaving A (after its encoding) to its decoding and check at B, ms.
    pub latency_ms: Option<Percentiles>,
}

/// Streams `frames` (each with its `seq`, in increasing order) from a studio A to a studio B
/// of the same mesh, two peer sessions in this process over `tcp/127.0.0.1` with the mirror's
/// frame stream QoS (blocking congestion control: nothing is dropped, a slow B slows A down).
/// Once B is present, A publishes at `rate` frames per second, or with `None` as fast as it
/// can (the throughput; latency is then mostly queueing); B checks and decodes every frame.
pub fn stream(scene: &Scene, frames: &[Frame], rate: Option<f64>) -> Result<Stream> {
    if frames.is_empty() {
        return Err(MirrorError::Source("no frame to stream".into()));
    }
    // The last frame leaves `(n - 1) / r` after the first: a time a clock must count.
    if let Some(r) = rate
        && !(r.is_finite()
            && r > 0.0
            && Duration::try_from_secs_f64(frames.len() as f64 / r).is_ok())
    {
        return Err(MirrorError::Source(format!(
            "stream rate must be positive, and {} frames at it a time a clock can count, got {r}",
            frames.len()
        )));
    }
    on_loopback_pair(|a, b| stream_on(a, b, scene, frames, rate))
}

fn stream_on(
    a: &Session,
    b: &Session,
    scene: &Scene,
    frames: &[Frame],
    rate: Option<f64>,
) -> Result<Stream> {
    let key_a = StudioKey::new("bench-a", "stream")?;
    let key_b = StudioKey::new("bench-b", "stream")?;
    let presence = Presence::watch(a)?;
    let local = LocalStudio::open(a, key_a.clone(), scene)?;
    let join = Duration::from_secs(30);
    let remote = RemoteStudio::join(b, key_a, join)?;
    let inbox = remote.frames()?;
    // B's presence says its frame subscription is up.
    let _b = LocalStudio::open(b, key_b.clone(), scene)?;
    presence.wait_for(&key_b, join)?;
    let expected = frames.len();
    let receiver = std::thread::Builder::new()
        .name("bench-b".into())
        .spawn(move || -> Result<(Vec<(u64, u64)>, net::Counts)> {
            let mut got = Vec::with_capacity(expected);
            while got.len() < expected {
                match inbox.recv_timeout(Duration::from_secs(30))? {
                    Some(m) => got.push((m.stamp.sent_ns, m.received_ns)),
                    None => break,
                }
            }
            Ok((got, inbox.counts()))
        })
        .map_err(|e| MirrorError::Config(format!("cannot start the receiver: {e}")))?;
    let started = wire::now_ns();
    let mut encode = Vec::with_capacity(frames.len());
    let mut bytes = 0usize;
    let first = Instant::now();
    for (k, f) in frames.iter().enumerate() {
        if let Some(r) = rate {
            let due = first + Duration::from_secs_f64(k as f64 / r);
            std::thread::sleep(due.saturating_duration_since(Instant::now()));
        }
        let t0 = Instant::now();
        let published = local.publish_frame(f)?;
        // publish_frame encodes, stamps, then puts: the stamp splits encoding from the rest.
        let put_ns = wire::now_ns().saturating_sub(published.stamp.sent_ns);
        encode.push((t0.elapsed().as_secs_f64() - put_ns as f64 * 1e-9).max(0.0) * 1e3);
        bytes += published.bytes + published.attachment_bytes;
    }
    let (got, counts) = receiver
        .join()
        .map_err(|_| MirrorError::Source("the receiver panicked".into()))??;
    let last = got.iter().map(|&(_, r)| r).max().unwrap_or(started);
    let seconds = last.saturating_sub(started) as f64 * 1e-9;
    let latency: Vec<f64> = got
        .iter()
        .map(|&(s, r)| r.saturating_sub(s) as f64 * 1e-6)
        .collect();
    let delivered = got.len() as u64;
    let per_frame = bytes as f64 / frames.len() as f64;
    Ok(Stream {
        modules: scene.edge_count(),
        frames: frames.len() as u64,
        delivered,
        missed: counts.missed,
        rejected: counts.rejected,
        seconds,
        rate,
        frames_per_second: if seconds > 0.0 {
            delivered as f64 / seconds
        } else {
            0.0
        },
        bytes_per_frame: per_frame,
        megabytes_per_second: if seconds > 0.0 {
            delivered as f64 * per_frame / seconds * 1e-6
        } else {
            0.0
        },
        encode_ms: Percentiles::of(&encode),
        latency_ms: Percentiles::of(&latency),
    })
}
