//! `meshtwin inverse`: the band extensions that put a scene's mesh on a target shape (a CAD
//! triangle mesh), and the geometry they are predicted to give.

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;
use meshtwin::inverse::{InverseOptions, MeshFormat, TargetMesh, inverse};

use super::atomic::{Output, check_distinct, check_not_inputs, write_all_atomic};
use super::io::read_scene;
use crate::cmd::out;

/// Arguments of `meshtwin inverse`.
#[derive(Args, Debug)]
pub struct InverseArgs {
    /// The scene (meshtwin/scene@1): topology, anchors, module parameters.
    #[arg(long)]
    pub scene: PathBuf,
    /// The target triangle mesh: .obj, .stl, .ply or .glb.
    #[arg(long)]
    pub target: PathBuf,
    /// Units of the target: metres per target unit (0.001 for millimetres).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Where to write the frame of band extensions (meshtwin/frame@1), atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// Where to write the predicted geometry (meshtwin/geometry@1), atomically.
    #[arg(long)]
    pub geometry: PathBuf,
    /// Where to write the report (meshtwin/inverse-report@1), atomically.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn run(args: &InverseArgs) -> Result<()> {
    let mut paths = vec![args.out.as_path(), args.geometry.as_path()];
    paths.extend(args.report.as_deref());
    check_distinct(&paths)?;
    check_not_inputs(&paths, &[&args.scene, &args.target])?;
    let scene = read_scene(&args.scene)?;
    let name = args.target.to_string_lossy();
    let Some(format) = MeshFormat::from_extension(&name) else {
        bail!("target file {name}: unknown extension (expected .obj, .stl, .ply or .glb)");
    };
    let file =
        File::open(&args.target).with_context(|| format!("cannot open target file {name}"))?;
    let target = TargetMesh::read(BufReader::new(file), format, args.scale)
        .with_context(|| format!("target file {name}"))?;
    // What was read, so that a part left out or a file in other units shows at once.
    let (lo, hi) = target.bounds();
    eprintln!(
        "read {name}: {} triangles, {} vertices, {:.3} x {:.3} x {:.3} m (x {:.3} to {:.3}, y \
         {:.3} to {:.3}, z {:.3} to {:.3})",
        target.triangles.len(),
        target.positions.len(),
        hi[0] - lo[0],
        hi[1] - lo[1],
        hi[2] - lo[2],
        lo[0],
        hi[0],
        lo[1],
        hi[1],
        lo[2],
        hi[2]
    );
    let result = inverse(&scene, &target, &InverseOptions::default())
        .with_context(|| format!("inverse of {} onto {name}", args.scene.display()))?;
    let r = &result.report;
    // The frame, the geometry and the report are written all or none.
    let mut outputs: Vec<Output<'_>> = vec![
        (&args.out, Box::new(|w| Ok(result.frame.write(w)?))),
        (&args.geometry, Box::new(|w| Ok(result.geometry.write(w)?))),
    ];
    if let Some(path) = &args.report {
        outputs.push((path, Box::new(|w| Ok(r.write(w)?))));
    }
    write_all_atomic(outputs)?;
    out!(
        "{}: deviation {:.2} mm RMS, {:.2} mm max; {} member sides at limits; {} tight bends; {} anchors off the surface; {:.2} s",
        if r.reached { "reached" } else { "not reached" },
        r.deviation.rms * 1e3,
        r.deviation.max * 1e3,
        r.at_limits.len(),
        r.tight_bends.len(),
        r.anchors_off_surface.len(),
        r.seconds
    )?;
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}
