//! `meshtwin measure`: the band readings a geometry gives (geometry to frame). The library's
//! checked `measure` refuses a geometry that is not of the scene or that measures to readings
//! no frame may hold, naming the member or vertex; nothing is written then.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use meshtwin::measure::measure;

use super::atomic::{check_not_inputs, write_atomic};
use super::io::{read_geometry, read_scene};

/// Arguments of `meshtwin measure`.
#[derive(Args, Debug)]
pub struct MeasureArgs {
    /// The scene (meshtwin/scene@1).
    #[arg(long)]
    pub scene: PathBuf,
    /// The geometry (meshtwin/geometry@1): one of the scene's shapes, with its T-Module layout.
    #[arg(long)]
    pub geometry: PathBuf,
    /// Where to write the frame (meshtwin/frame@1), atomically.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs the subcommand.
pub fn run(args: &MeasureArgs) -> Result<()> {
    check_not_inputs(&[&args.out], &[&args.scene, &args.geometry])?;
    let scene = read_scene(&args.scene)?;
    let geometry = read_geometry(&args.geometry)?;
    let frame = measure(&scene, &geometry)
        .with_context(|| format!("geometry file {}", args.geometry.display()))?;
    write_atomic(&args.out, |w| {
        frame.write(w)?;
        Ok(())
    })
}
