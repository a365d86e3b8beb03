//! `meshtwin studio source|mirror`: one studio of a mirror, in its own process, over the
//! network (the demo runs both in one).

use std::sync::atomic::AtomicBool;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use meshtwin::generate::wall;
use meshtwin::{Options, Solver};
use meshtwin_mirror::demo::{MirrorConfig, Pace, run_mirror, run_source};
use meshtwin_mirror::net::{self, StudioKey};
use meshtwin_mirror::studio::{Sculptor, View};

use super::net_args::NetArgs;

/// Arguments of `meshtwin studio`.
#[derive(Args, Debug)]
pub struct StudioArgs {
    /// The studio's role.
    #[command(subcommand)]
    pub role: Role,
}

/// A studio's role.
#[derive(Subcommand, Debug)]
pub enum Role {
    /// Studio A: publish the simulated wall's frames as a scripted person sculpts it.
    Source(SourceArgs),
    /// Studio B: reconstruct another studio's frames and publish the geometry.
    Mirror(MirrorArgs),
}

/// Arguments of `meshtwin studio source`.
#[derive(Args, Debug)]
pub struct SourceArgs {
    /// This studio's name (the key prefix is meshtwin/<name>/wall).
    #[arg(long, default_value = "studio-a")]
    pub name: String,
    /// Frames to send.
    #[arg(long, default_value_t = 600)]
    pub frames: u64,
    /// Frames per second.
    #[arg(long, default_value_t = 10.0)]
    pub rate: f64,
    /// Wait for this mirror studio before sending, and collect its geometry.
    #[arg(long, value_name = "STUDIO")]
    pub wait_for: Option<String>,
    /// The network.
    #[command(flatten)]
    pub net: NetArgs,
}

/// Arguments of `meshtwin studio mirror`.
#[derive(Args, Debug)]
pub struct MirrorArgs {
    /// This studio's name.
    #[arg(long, default_value = "studio-b")]
    pub name: String,
    /// The studio whose mesh is mirrored.
    #[arg(long, default_value = "studio-a")]
    pub from: String,
    /// The mesh's name.
    #[arg(long, default_value = "wall")]
    pub mesh: String,
    /// Record the geometry to this .rrd file (Rerun viewer 0.36).
    #[cfg(feature = "rerun")]
    #[arg(long, value_name = "FILE")]
    pub rrd: Option<std::path::PathBuf>,
    /// Stream the geometry to a running Rerun viewer.
    #[cfg(feature = "rerun")]
    #[arg(long, value_name = "URL", num_args = 0..=1,
          default_missing_value = meshtwin_mirror::view::DEFAULT_VIEWER)]
    pub viewer: Option<String>,
    /// How long to wait for the source's topology, seconds.
    #[arg(long, default_value_t = 60.0)]
    pub join_timeout: f64,
    /// Reconstruct only the newest frame waiting, passing over older ones (for meshes whose
    /// solve is slower than their frames come).
    #[arg(long)]
    pub latest_only: bool,
    /// How the bend rows' frames follow the particles (see `meshtwin reconstruct --frames`).
    #[arg(long, value_enum, default_value = "linked")]
    pub frames: super::reconstruct::FramesArg,
    /// Also compute, for every frame, the motion its readings pin down least, and warn (in
    /// the published geometry and the closing count) where they leave the shape undetermined
    /// (see `meshtwin reconstruct --softest-mode`; a factorisation and tens of solves more
    /// per frame).
    #[arg(long)]
    pub softest_mode: bool,
    /// The network.
    #[command(flatten)]
    pub net: NetArgs,
}

#[cfg(feature = "rerun")]
fn view(args: &MirrorArgs) -> Result<Option<Box<dyn View>>> {
    use meshtwin_mirror::view::{EntityView, Sink, Viewer};
    let sink = match (&args.viewer, &args.rrd) {
        (Some(url), _) => Sink::Connect(url.clone()),
        (None, Some(path)) => Sink::File(path.clone()),
        (None, None) => return Ok(None),
    };
    let viewer = Viewer::open(&format!("meshtwin {}", args.name), &sink)?;
    Ok(Some(Box::new(EntityView::new(
        viewer,
        format!("{}/{}", args.name, args.mesh),
    ))))
}

#[cfg(not(feature = "rerun"))]
fn view(_: &MirrorArgs) -> Result<Option<Box<dyn View>>> {
    Ok(None)
}

/// Runs the subcommand.
pub fn run(args: &StudioArgs) -> Result<()> {
    match &args.role {
        Role::Source(a) => {
            if !(a.rate.is_finite() && a.rate > 0.0) {
                anyhow::bail!("--rate must be a positive number, got {}", a.rate);
            }
            let key = StudioKey::new(&a.name, "wall")?;
            let mirror = a
                .wait_for
                .as_deref()
                .map(|m| StudioKey::new(m, "wall"))
                .transpose()?;
            let session = net::open(&a.net.config())?;
            let mut source = Sculptor::new(wall(), a.frames, a.rate, 0.12)?;
            eprintln!(
                "{}: sending {} frames at {} Hz",
                key.prefix(),
                a.frames,
                a.rate
            );
            let run = run_source(
                &session,
                &key,
                &mut source,
                Pace::Rate(a.rate),
                mirror.as_ref(),
                &[],
                Duration::from_secs(300),
                Duration::from_secs(10),
            )
            .context("studio source")?;
            let back = run.trips.iter().filter(|t| t.geometry.is_some()).count();
            eprintln!(
                "sent {} frames in {:.1} s; {back} geometries back",
                run.trips.len(),
                run.seconds
            );
            Ok(())
        }
        Role::Mirror(a) => {
            if !(a.join_timeout.is_finite() && a.join_timeout > 0.0) {
                anyhow::bail!("--join-timeout must be a positive number of seconds");
            }
            let config = MirrorConfig {
                source: StudioKey::new(&a.from, &a.mesh)?,
                own: StudioKey::new(&a.name, &a.mesh)?,
                options: Options {
                    frames: a.frames.into(),
                    softest_mode: a.softest_mode,
                    ..Options::for_solver(Solver::Fast)
                },
                join_timeout: Duration::from_secs_f64(a.join_timeout.clamp(0.1, 86_400.0)),
                latest_only: a.latest_only,
            };
            let session = net::open(&a.net.config())?;
            let mut view = view(a)?;
            let v = view.as_deref_mut();
            eprintln!(
                "{}: mirroring {}",
                config.own.prefix(),
                config.source.prefix()
            );
            let stop = AtomicBool::new(false);
            let s = run_mirror(&session, &config, v, &stop).context("studio mirror")?;
            let undetermined = if a.softest_mode {
                format!(", {} left undetermined by their readings", s.undetermined)
            } else {
                String::new()
            };
            eprintln!(
                "{} left: {} frames reconstructed ({} converged{undetermined}), {} passed over for newer, {} refused, {} missed",
                config.source.prefix(),
                s.frames,
                s.converged,
                s.superseded,
                s.counts.rejected,
                s.counts.missed
            );
            Ok(())
        }
    }
}
