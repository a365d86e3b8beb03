//! `meshtwin reconstruct`: band readings to a reconstructed geometry.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use meshtwin::{Frames, Options, Solver, Variant, reconstruct};

use super::atomic::{check_not_inputs, write_atomic};
use super::io::{read_frame, read_scene};

/// Which solver runs the passes.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SolverArg {
    /// Kangaroo-style dynamic relaxation (the paper's baseline).
    Dr,
    /// Levenberg-Marquardt with a sparse Cholesky.
    Fast,
}

/// Which passes run.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum VariantArg {
    /// The coarse vertex pass and interpolated members only.
    Coarse,
    /// Coarse pass and full refinement.
    Full,
}

/// Arguments of `meshtwin reconstruct`.
#[derive(Args, Debug)]
pub struct ReconstructArgs {
    /// The scene (meshtwin/scene@1).
    #[arg(long)]
    pub scene: PathBuf,
    /// The frame of readings (meshtwin/frame@1).
    #[arg(long)]
    pub frame: PathBuf,
    /// Where to write the geometry (meshtwin/geometry@1), atomically.
    #[arg(long)]
    pub out: PathBuf,
    /// The solver.
    #[arg(long, value_enum, default_value = "fast")]
    pub solver: SolverArg,
    /// Convergence tolerance on the Gauss-Newton step, metres.
    #[arg(long, default_value_t = 1e-6)]
    pub tolerance: f64,
    /// Iteration budget of each pass (default: 200 fast, 200000 dr).
    #[arg(long)]
    pub max_iterations: Option<usize>,
    /// Which passes run.
    #[arg(long, value_enum, default_value = "full")]
    pub variant: VariantArg,
    /// How the bend rows' frames follow the particles: `linked` (inside the rows; right where
    /// the mesh turns fast) or `frozen` (refreshed between steps; each iteration 2.4x to 3.5x
    /// cheaper, for near-flat scenes).
    #[arg(long, value_enum, default_value = "linked")]
    pub frames: FramesArg,
    /// Also report the answer's softest vertex motion and how far the readings leave it
    /// undetermined (`softest_mode` in the geometry's residuals; warned where no reading
    /// sees it at first order or their quantisation moves the answer beyond 10 cm along it).
    #[arg(long)]
    pub softest_mode: bool,
}

/// How the bend rows' frames follow the particles (`meshtwin::Frames`).
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum FramesArg {
    /// Computed from the particles at every evaluation, their derivatives in the rows.
    Linked,
    /// Frozen during each step, refreshed after it.
    Frozen,
}

impl From<FramesArg> for Frames {
    fn from(f: FramesArg) -> Self {
        match f {
            FramesArg::Linked => Frames::Linked,
            FramesArg::Frozen => Frames::Frozen,
        }
    }
}

/// Runs the subcommand: prints a one-line summary to stderr, writes the geometry.
pub fn run(args: &ReconstructArgs) -> Result<()> {
    let solver = match args.solver {
        SolverArg::Dr => Solver::Dr,
        SolverArg::Fast => Solver::Fast,
    };
    let mut options = Options::for_solver(solver);
    options.tolerance = args.tolerance;
    if let Some(n) = args.max_iterations {
        options.max_iterations = n;
    }
    options.variant = match args.variant {
        VariantArg::Coarse => Variant::Coarse,
        VariantArg::Full => Variant::Full,
    };
    options.frames = args.frames.into();
    options.softest_mode = args.softest_mode;
    // The library's own check (the tolerance's bounds, the budget), before any file is read.
    options.check().context("--tolerance or --max-iterations")?;
    check_not_inputs(&[&args.out], &[&args.scene, &args.frame])?;
    let scene = read_scene(&args.scene)?;
    let frame = read_frame(&args.frame, &scene)?;
    let geometry = reconstruct(&scene, &frame, &options)
        .with_context(|| format!("reconstructing {}", args.frame.display()))?;
    write_atomic(&args.out, |w| {
        geometry.write(w)?;
        Ok(())
    })?;
    eprintln!(
        "{}: {} vertices, {} members, {} in {} iterations, {:.1} ms, largest length error {:.3} mm",
        args.out.display(),
        geometry.vertices.len(),
        geometry.members.len(),
        if geometry.converged {
            "converged"
        } else {
            "NOT converged"
        },
        geometry.iterations,
        geometry.seconds * 1e3,
        geometry.residuals.max_length_error * 1e3
    );
    if let Some(mode) = &geometry.residuals.softest_mode {
        eprintln!(
            "softest motion: {:.3e} J/m^2, {:.3e} J at 10 mm of vertex {}; readings change {:.3} mm per mm, {}; their quantisation moves it {}",
            mode.stiffness,
            mode.energy_at_10mm,
            mode.largest_vertex,
            mode.reading_change_ratio,
            mode.undetermined_mm.map_or(
                "no reading changes at first order".to_string(),
                |mm| format!("{mm:.1} mm to a ladder cell")
            ),
            mode.quantisation_mm
                .map_or("an unknown distance".to_string(), |q| format!(
                    // An RMS is never negative: `+ 0.0` shows a negative zero as 0.0.
                    "{:.1} mm RMS",
                    q.abs() + 0.0
                ))
        );
    }
    for w in &geometry.warnings {
        eprintln!("warning: {w}");
    }
    Ok(())
}
