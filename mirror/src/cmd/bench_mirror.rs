//! `meshtwin bench-mirror`: the mirror's end-to-end latency and throughput for the wall and
//! for a 10 000-module net, beside Zenoh's own loopback round trip measured in the same run.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use meshtwin::generate::{Grid, Sides, wall};
use meshtwin::{Frame, Options, Reconstructor, Scene};
use meshtwin_mirror::bench::{Codec, PingPong, Stream, codec, frame_codec, ping_pong, stream};
use meshtwin_mirror::demo::{Demo, DemoReport, Pace};
use meshtwin_mirror::studio::{FrameSource, Sculptor};
use serde::Serialize;

use super::atomic::write_atomic;
use crate::cmd::out;

/// Arguments of `meshtwin bench-mirror`.
#[derive(Args, Debug)]
pub struct BenchMirrorArgs {
    /// Frames per mirror run.
    #[arg(long, default_value_t = 200)]
    pub frames: u64,
    /// Round trips per ping-pong size.
    #[arg(long, default_value_t = 2000)]
    pub pings: usize,
    /// Frames per second of the paced run.
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// Frames streamed (no solve at B) per transport run.
    #[arg(long, default_value_t = 500)]
    pub stream_frames: u64,
    /// Vertex rows and columns of the large net (72: 10 224 T-Modules; 0 leaves it out).
    #[arg(long, default_value_t = 72)]
    pub large: usize,
    /// Frames of the large net mirrored one at a time (B reconstructs each; the first is a
    /// cold solve).
    #[arg(long, default_value_t = 4)]
    pub large_frames: u64,
    /// Frames per second of the large net's paced stream.
    #[arg(long, default_value_t = 5.0)]
    pub large_rate: f64,
    /// Where to write the figures (JSON), atomically.
    #[arg(long, value_name = "F")]
    pub json: Option<PathBuf>,
}

/// All the figures of one run.
#[derive(Debug, Serialize)]
struct BenchReport {
    /// Zenoh's own loopback round trips: 64 B, a wall frame, a wall geometry.
    zenoh_ping_pong: Vec<PingPong>,
    /// The frame and geometry JSON: bytes, encode and decode times.
    codec: [Codec; 2],
    /// Frames sent at the sensor rate.
    paced: DemoReport,
    /// One frame in flight at a time: latency without queueing.
    lockstep: DemoReport,
    /// All frames at once: throughput with B the bottleneck.
    flood: DemoReport,
    /// The wall's frames carried with no solve at B: the transport's throughput.
    stream: Stream,
    /// The large net, when measured.
    large: Option<LargeReport>,
}

/// The large net's figures.
#[derive(Debug, Serialize)]
struct LargeReport {
    /// T-Modules.
    modules: usize,
    /// Zenoh's own loopback round trip with the net's frame size.
    zenoh_ping_pong: PingPong,
    /// The frame's JSON: bytes, encode, decode and check.
    frame_codec: Codec,
    /// Frames carried with no solve at B, as fast as A can send them.
    stream: Stream,
    /// The same at `--large-rate`: latency without queueing.
    stream_paced: Stream,
    /// One frame in flight at a time, B reconstructing each (warm from the previous one).
    lockstep: DemoReport,
}

/// The wall's frames as the sculptor makes them, `n` of them (a few distinct ones repeated
/// with fresh sequence numbers when `n` is large: making a frame costs more than sending it).
fn frames_of(scene: Scene, n: u64, distinct: u64, rate: f64) -> Result<Vec<Frame>> {
    let distinct = distinct.clamp(1, n.max(1));
    let mut s = Sculptor::new(scene, distinct, rate, 0.12)?;
    let mut made = Vec::new();
    while let Some(f) = s.next_frame()? {
        made.push(f);
    }
    Ok((0..n)
        .map(|k| {
            let mut f = made[(k % distinct) as usize].clone();
            f.seq = Some(k);
            f.t = k as f64 / rate;
            f
        })
        .collect())
}

/// "p50 X p99 Y", or "none".
fn p(x: &Option<meshtwin_mirror::studio::Percentiles>) -> String {
    x.map(|p| format!("p50 {:.2} p99 {:.2}", p.p50, p.p99))
        .unwrap_or_else(|| "none".into())
}

fn print_stream(name: &str, s: &Stream) {
    eprintln!(
        "stream {name:<8}: {} modules, {}/{} delivered ({} missed, {} refused), {:.1} frames/s, {:.0} B/frame, {:.1} MB/s, encode ms {}, latency ms {}",
        s.modules,
        s.delivered,
        s.frames,
        s.missed,
        s.rejected,
        s.frames_per_second,
        s.bytes_per_frame,
        s.megabytes_per_second,
        p(&s.encode_ms),
        p(&s.latency_ms)
    );
}

fn large(args: &BenchMirrorArgs) -> Result<LargeReport> {
    // As examples/scenes/net-10k.scene.json: framed on the top and both sides.
    let scene = Grid::new(args.large, args.large, 0.30, Sides::WALL).build()?;
    let modules = scene.edge_count();
    let frames = frames_of(scene.clone(), args.stream_frames.clamp(1, 50), 4, args.rate)?;
    let frame_codec = frame_codec(&scene, &frames[1.min(frames.len() - 1)], 10)?;
    eprintln!(
        "large frame JSON {} B (encode {:.1} ms, decode+check {:.1} ms)",
        frame_codec.bytes,
        frame_codec.encode_us * 1e-3,
        frame_codec.decode_us * 1e-3
    );
    let pp = ping_pong(frame_codec.bytes, (args.pings / 20).max(10), 5)?;
    eprintln!(
        "zenoh ping-pong {:>6} B: round trip p50 {:.0} us, p99 {:.0} us ({} trips)",
        pp.payload, pp.rtt_us.p50, pp.rtt_us.p99, pp.count
    );
    let st = stream(&scene, &frames, None)?;
    print_stream("large", &st);
    let paced = stream(&scene, &frames, Some(args.large_rate))?;
    print_stream("large@", &paced);
    let mut source = Sculptor::new(scene, args.large_frames.max(1), args.rate, 0.12)?;
    let mut demo = Demo::new("large", Pace::Lockstep)?;
    demo.drain = std::time::Duration::from_secs(600);
    let lockstep = demo.run(&mut source, None, None)?;
    print_mirror("large", &lockstep);
    Ok(LargeReport {
        modules,
        zenoh_ping_pong: pp,
        frame_codec,
        stream: st,
        stream_paced: paced,
        lockstep,
    })
}

fn print_mirror(name: &str, r: &DemoReport) {
    eprintln!(
        "mirror {name:<8}: {}/{} back ({} converged), latency ms {}, solve ms {}, {:.2} frames/s, {:.0} B/frame, {:.0} B/geometry",
        r.reconstructed,
        r.frames,
        r.converged,
        p(&r.latency_ms),
        p(&r.solve_ms),
        r.throughput_fps,
        r.bytes.frame,
        r.bytes.geometry
    );
}

fn mirror(frames: u64, pace: Pace, rate: f64) -> Result<DemoReport> {
    let mut source = Sculptor::new(wall(), frames, rate, 0.12)?;
    let mut demo = Demo::new("wall", pace)?;
    demo.drain = std::time::Duration::from_secs(120);
    Ok(demo.run(&mut source, None, None)?)
}

/// Runs the subcommand.
pub fn run(args: &BenchMirrorArgs) -> Result<()> {
    if args.frames == 0 || args.pings == 0 || args.stream_frames == 0 {
        anyhow::bail!("--frames, --pings and --stream-frames must be at least 1");
    }
    if !(args.large_rate.is_finite() && args.large_rate > 0.0) {
        anyhow::bail!("--large-rate must be a positive number of frames per second");
    }
    if args.large == 1 {
        anyhow::bail!("--large: a net needs at least 2 rows (0 leaves it out)");
    }
    // A representative frame and geometry: the wall half pulled out.
    let mut s = Sculptor::new(wall(), 3, args.rate, 0.12)?;
    s.next_frame()?;
    let frame = s.next_frame()?.expect("the second of three frames");
    let geometry = Reconstructor::new(wall()).solve(&frame, &Options::default())?;
    let codec = codec(s.scene(), &frame, &geometry, 200)?;
    eprintln!(
        "frame JSON {} B (encode {:.0} us, decode+check {:.0} us); geometry JSON {} B (encode {:.0} us, decode+check {:.0} us)",
        codec[0].bytes,
        codec[0].encode_us,
        codec[0].decode_us,
        codec[1].bytes,
        codec[1].encode_us,
        codec[1].decode_us
    );
    let mut pp = Vec::new();
    for size in [64, codec[0].bytes, codec[1].bytes] {
        let p = ping_pong(size, args.pings, args.pings / 10 + 10)?;
        eprintln!(
            "zenoh ping-pong {:>6} B: round trip p50 {:.0} us, p99 {:.0} us ({} trips)",
            p.payload, p.rtt_us.p50, p.rtt_us.p99, p.count
        );
        pp.push(p);
    }
    let mut runs = Vec::new();
    for (name, pace) in [
        ("paced", Pace::Rate(args.rate)),
        ("lockstep", Pace::Lockstep),
        ("flood", Pace::Flood),
    ] {
        let r = mirror(args.frames, pace, args.rate)?;
        print_mirror(name, &r);
        runs.push(r);
    }
    let wall_stream = stream(
        &wall(),
        &frames_of(wall(), args.stream_frames, 20, args.rate)?,
        None,
    )?;
    print_stream("wall", &wall_stream);
    let large = if args.large > 0 {
        Some(large(args)?)
    } else {
        None
    };
    let flood = runs.pop().expect("three runs");
    let lockstep = runs.pop().expect("three runs");
    let paced = runs.pop().expect("three runs");
    let report = BenchReport {
        zenoh_ping_pong: pp,
        codec,
        paced,
        lockstep,
        flood,
        stream: wall_stream,
        large,
    };
    let json = serde_json::to_string_pretty(&report)?;
    out!("{json}")?;
    if let Some(path) = &args.json {
        write_atomic(path, |w| {
            w.write_all(json.as_bytes())?;
            Ok(())
        })?;
    }
    Ok(())
}
