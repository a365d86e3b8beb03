//! The mirror's benchmarks measure what they say: the transport stream delivers every frame,
//! counts its bytes and times them; latest-only mirroring passes over stale frames and never
//! the newest; `bench-mirror` writes its figures.
#![cfg(feature = "zenoh")]

use std::process::Command;

use meshtwin::Frame;
use meshtwin::generate::{Grid, Sides, wall};
use meshtwin_mirror::bench::{frame_codec, stream};
use meshtwin_mirror::demo::{Demo, Pace};
use meshtwin_mirror::net::wire;
use meshtwin_mirror::studio::{FrameSource, Sculptor};

fn frames_of(mut s: Sculptor) -> Vec<Frame> {
    let mut out = Vec::new();
    while let Some(f) = s.next_frame().unwrap() {
        out.push(f);
    }
    out
}

#[test]
fn the_stream_delivers_every_frame_of_a_large_net_and_counts_its_bytes() {
    // 30 x 30 vertices framed on three sides: 1 740 T-Modules, frames of about 70 kB.
    let scene = Grid::new(30, 30, 0.3, Sides::WALL).build().unwrap();
    let frames = frames_of(Sculptor::new(scene.clone(), 12, 10.0, 0.2).unwrap());
    let s = stream(&scene, &frames, None).unwrap();
    assert_eq!(s.modules, 1740);
    assert_eq!((s.frames, s.delivered), (12, 12));
    assert_eq!((s.missed, s.rejected), (0, 0));
    // Bytes per frame: the JSON payload and its stamp.
    let payloads: usize = frames
        .iter()
        .map(|f| wire::encode_frame(f).unwrap().len())
        .sum();
    let mean = payloads as f64 / frames.len() as f64;
    assert!(
        s.bytes_per_frame > mean && s.bytes_per_frame < mean + 200.0,
        "{} vs payload {mean}",
        s.bytes_per_frame
    );
    assert!(s.seconds > 0.0 && s.frames_per_second > 0.0, "{s:?}");
    let expected = s.delivered as f64 / s.seconds;
    assert!((s.frames_per_second - expected).abs() < 1e-9 * expected);
    let lat = s.latency_ms.unwrap();
    assert!(lat.p50 > 0.0 && lat.p50 <= lat.p99 && lat.p99 <= lat.max);
    let codec = frame_codec(&scene, &frames[1], 3).unwrap();
    assert_eq!(codec.bytes, wire::encode_frame(&frames[1]).unwrap().len());
    assert!(codec.encode_us > 0.0 && codec.decode_us > 0.0);
}

#[test]
fn a_paced_stream_takes_at_least_its_frames_time() {
    let frames = frames_of(Sculptor::new(wall(), 10, 10.0, 0.12).unwrap());
    let s = stream(&wall(), &frames, Some(50.0)).unwrap();
    assert_eq!(s.delivered, 10);
    // Ten frames at 50 Hz: the last leaves 180 ms after the first.
    assert!(s.seconds >= 0.18, "{s:?}");
    assert_eq!(s.rate, Some(50.0));
    assert!(stream(&wall(), &frames, Some(0.0)).is_err());
    // So slow that the frames' times pass what a duration holds: refused, not a panic.
    let err = stream(&wall(), &frames, Some(1e-300))
        .unwrap_err()
        .to_string();
    assert!(err.contains("stream rate"), "{err}");
    assert!(stream(&wall(), &[], None).is_err());
}

#[test]
fn latest_only_mirroring_passes_over_stale_frames_but_never_the_newest() {
    // Every frame at once: B is still solving the first when the others arrive.
    let mut source = Sculptor::new(wall(), 30, 10.0, 0.12).unwrap();
    let mut demo = Demo::new("wall", Pace::Flood).unwrap();
    demo.latest_only = true;
    let r = demo.run(&mut source, None, None).unwrap();
    assert_eq!(r.frames, 30);
    assert_eq!((r.rejected, r.missed), (0, 0));
    assert!(r.superseded >= 1, "{r:?}");
    assert_eq!(r.reconstructed + r.superseded, 30, "{r:?}");
    // B's geometries start from other warm starts than A's own chain: close, not identical.
    assert!(r.mirror_rms_mm.unwrap() < 5.0, "{r:?}");
    // Without it, B solves them all.
    let mut source = Sculptor::new(wall(), 8, 10.0, 0.12).unwrap();
    let r = Demo::new("wall", Pace::Flood)
        .unwrap()
        .run(&mut source, None, None)
        .unwrap();
    assert_eq!((r.reconstructed, r.superseded), (8, 0));
}

#[test]
fn the_bench_mirror_command_writes_its_figures() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let out = Command::new(env!("CARGO_BIN_EXE_meshtwin"))
        .args([
            "bench-mirror",
            "--frames",
            "4",
            "--pings",
            "20",
            "--stream-frames",
            "16",
            "--large",
            "8",
            "--large-frames",
            "2",
            "--large-rate",
            "40",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["zenoh_ping_pong"].as_array().unwrap().len(), 3);
    assert_eq!(v["stream"]["delivered"], 16);
    assert_eq!(v["stream"]["modules"], 54);
    assert_eq!(v["lockstep"]["reconstructed"], 4);
    // An 8 x 8 net framed on three sides: 2 * 8 * 7 modules.
    assert_eq!(v["large"]["modules"], 112);
    assert_eq!(v["large"]["stream"]["delivered"], 16);
    assert_eq!(v["large"]["stream_paced"]["rate"], 40.0);
    assert_eq!(v["large"]["lockstep"]["reconstructed"], 2);
    assert!(v["large"]["frame_codec"]["bytes"].as_u64().unwrap() > 1000);
    let bad = Command::new(env!("CARGO_BIN_EXE_meshtwin"))
        .args(["bench-mirror", "--large", "1"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--large"));
}
