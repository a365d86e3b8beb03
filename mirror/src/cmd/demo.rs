//! `meshtwin demo`: two studios mirrored over Zenoh in one process, with no hardware.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use meshtwin::generate::{Grid, Sides, wall};
use meshtwin::{Options, Solver};
use meshtwin_meshsim::SimConfig;
use meshtwin_mirror::demo::{Demo, DemoReport, Pace};
use meshtwin_mirror::studio::{
    ActuatedSimConfig, ActuatedStudio, FrameSource, Sculptor, SerialSource, SimulatedActuated,
    View, Views, VrView,
};

use super::atomic::write_atomic;
use crate::cmd::out;

/// Arguments of `meshtwin demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Frames studio A sends (the bulge grows over them).
    #[arg(long, default_value_t = 60)]
    pub frames: u64,
    /// Frames per second studio A sends.
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// How far the scripted person pulls the bulge out of the wall, metres.
    #[arg(long, default_value_t = 0.12)]
    pub amplitude: f64,
    /// Where studio A's frames come from: `serial` (the wall as a simulated mesh, every module
    /// running the firmware over timed UART links, its relay on a pseudo-terminal read by the
    /// bridge: the path of a physical mesh) or `direct` (the designed shape measured band by
    /// band and rounded to `--ladder-step`, no mesh in between).
    #[arg(long, value_enum, default_value_t = Source::Serial)]
    pub source: Source,
    /// With `--source direct`: the ladder's resolution, band extensions rounded to it, metres
    /// (0: exact). The serial source's firmware reads its own ladders.
    #[arg(long, default_value_t = Sculptor::LADDER_STEP)]
    pub ladder_step: f64,
    /// Studio C's actuated mesh, which follows B's geometry by retargeting: `grid` (another
    /// topology and size than A's wall: 6 x 5 vertices 36 cm apart, 49 T-Modules, framed as
    /// the wall), `wall` (a copy of A's wall) or `none`.
    #[arg(long, value_enum, default_value_t = StudioC::Grid)]
    pub studio_c: StudioC,
    /// Also show studio B's geometry on the WebXR page, served on this address (e.g.
    /// `127.0.0.1:8090`; its URL is printed): open it in a headset's browser.
    #[arg(long, value_name = "ADDR")]
    pub vr: Option<String>,
    /// Where to write the figures (JSON), atomically; they are printed either way.
    #[arg(long, value_name = "F")]
    pub json: Option<PathBuf>,
    /// Where studio B records its geometry for the Rerun viewer 0.36.
    #[cfg(feature = "rerun")]
    #[arg(long, value_name = "FILE", default_value = "meshtwin-demo.rrd")]
    pub rrd: PathBuf,
    /// Stream studio B's geometry to a running Rerun viewer instead of a file
    /// (default address rerun+http://127.0.0.1:9876/proxy).
    #[cfg(feature = "rerun")]
    #[arg(long, value_name = "URL", num_args = 0..=1,
          default_missing_value = meshtwin_mirror::view::DEFAULT_VIEWER)]
    pub connect: Option<String>,
    /// Record nothing.
    #[cfg(feature = "rerun")]
    #[arg(long)]
    pub no_rrd: bool,
}

/// Studio A's frames.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Source {
    /// A simulated mesh read through a pseudo-terminal by the bridge.
    Serial,
    /// The designed shape measured directly.
    Direct,
}

/// Studio C's mesh.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum StudioC {
    /// 6 x 5 vertices, 36 cm apart, framed as the wall.
    Grid,
    /// A copy of studio A's wall.
    Wall,
    /// No studio C.
    None,
}

fn studio_c(which: StudioC) -> Result<Option<Box<dyn ActuatedStudio>>> {
    let scene = match which {
        StudioC::None => return Ok(None),
        StudioC::Wall => wall(),
        StudioC::Grid => {
            let mut g = Grid::new(6, 5, 0.36, Sides::WALL);
            g.frame_edges_are_rigid = true;
            let mut s = g.build().context("studio C's grid")?;
            s.name = Some("studio-c-grid".into());
            s
        }
    };
    let c = SimulatedActuated::new(scene, ActuatedSimConfig::default())
        .context("starting studio C's actuated mesh")?;
    Ok(Some(Box::new(c)))
}

#[cfg(feature = "rerun")]
fn view(args: &DemoArgs) -> Result<Option<Box<dyn View>>> {
    use meshtwin_mirror::view::{EntityView, Sink, Viewer};
    let sink = match (&args.connect, args.no_rrd) {
        (Some(url), _) => Sink::Connect(url.clone()),
        (None, false) => Sink::File(args.rrd.clone()),
        (None, true) => return Ok(None),
    };
    let viewer = Viewer::open("meshtwin demo: studio B", &sink)?;
    Ok(Some(Box::new(EntityView::new(viewer, "studio-b/wall"))))
}

#[cfg(not(feature = "rerun"))]
fn view(_: &DemoArgs) -> Result<Option<Box<dyn View>>> {
    Ok(None)
}

/// Prints the report for people (stderr).
pub fn print_report(r: &DemoReport) {
    let ms = |p: &Option<meshtwin_mirror::studio::Percentiles>| match p {
        Some(p) => format!("p50 {:.2} ms, p99 {:.2} ms", p.p50, p.p99),
        None => "none".into(),
    };
    let mm = |x: Option<f64>| match x {
        Some(x) => format!("{x:.4} mm"),
        None => "none".into(),
    };
    eprintln!(
        "{} frames sent, {} geometries back ({} converged), {:.1} per second",
        r.frames, r.reconstructed, r.converged, r.throughput_fps
    );
    eprintln!(
        "mirror RMS {} (against {}); {} from the designed surface",
        mm(r.mirror_rms_mm),
        r.mirror_reference,
        mm(r.designed_rms_mm)
    );
    eprintln!(
        "latency, frame leaving A to B's geometry: {}; back at A: {}; B's solve: {}",
        ms(&r.latency_ms),
        ms(&r.roundtrip_ms),
        ms(&r.solve_ms)
    );
    eprintln!(
        "{:.0} bytes per frame, {:.0} per geometry; {} refused, {} missed",
        r.bytes.frame, r.bytes.geometry, r.rejected, r.missed,
    );
    match r.actuated_tracking_rms_mm {
        Some(x) => eprintln!(
            "actuated studio C: followed {} geometries; tracking RMS {x:.2} mm from B's surface \
             (retarget fit {}, motors and sensors against the prediction {}); follow time {}; \
             {} band motors stopped by a fault",
            r.actuated_frames,
            mm(r.actuated_fit_rms_mm),
            mm(r.actuated_prediction_rms_mm),
            ms(&r.actuated_follow_ms),
            r.actuated_stopped_bands
        ),
        None => eprintln!("actuated studio C: none"),
    }
}

/// Runs the subcommand.
pub fn run(args: &DemoArgs) -> Result<()> {
    if args.frames == 0 {
        anyhow::bail!("--frames must be at least 1");
    }
    if !(args.rate.is_finite() && args.rate > 0.0) {
        anyhow::bail!("--rate must be a positive number, got {}", args.rate);
    }
    if !(args.ladder_step.is_finite() && args.ladder_step >= 0.0) {
        anyhow::bail!("--ladder-step must be 0 or more, got {}", args.ladder_step);
    }
    let sculptor =
        Sculptor::new(wall(), args.frames, args.rate, args.amplitude)?.with_step(args.ladder_step);
    let mut source: Box<dyn FrameSource> = match args.source {
        Source::Serial => Box::new(
            SerialSource::simulated(sculptor, args.frames, SimConfig::default())
                .context("starting studio A's simulated mesh and its bridge")?,
        ),
        Source::Direct => Box::new(sculptor),
    };
    let mut demo = Demo::new("wall", Pace::Rate(args.rate))?;
    demo.options = Options::for_solver(Solver::Fast);
    let mut views: Vec<Box<dyn View>> = view(args)?.into_iter().collect();
    if let Some(addr) = &args.vr {
        let vr = VrView::start(addr, wall())?;
        eprintln!("WebXR page: {}", vr.url());
        views.push(Box::new(vr));
    }
    let view: Option<Box<dyn View>> = match views.len() {
        0 => None,
        1 => views.pop(),
        _ => Some(Box::new(Views(views))),
    };
    let report = demo
        .run(source.as_mut(), view, studio_c(args.studio_c)?)
        .context("running the two-studio demo")?;
    print_report(&report);
    let json = serde_json::to_string(&report)?;
    out!("{json}")?;
    if let Some(path) = &args.json {
        write_atomic(path, |w| {
            w.write_all(json.as_bytes())?;
            w.write_all(b"\n")?;
            Ok(())
        })?;
    }
    Ok(())
}
