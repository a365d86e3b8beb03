//! `meshtwin generate`: scenes for the paper's wall, grids, cylinders and OBJ quad meshes.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use meshtwin::generate::{Grid, Sides, cylinder, obj_scene, wall};
use meshtwin::{ModuleParams, Scene, Sensors};

use super::atomic::{check_not_inputs, write_atomic};

/// What to generate.
#[derive(Subcommand, Debug)]
pub enum GenerateKind {
    /// The paper's wall: 54 T-Modules framed on the top and both sides.
    Wall,
    /// A planar grid of modules framed on chosen sides.
    Grid {
        /// Vertex rows.
        #[arg(long)]
        rows: usize,
        /// Vertex columns.
        #[arg(long)]
        cols: usize,
        /// Vertex spacing, metres.
        #[arg(long, default_value_t = 0.3)]
        spacing: f64,
        /// Framed sides, any of t, b, l, r (e.g. "tlr" for the wall's frame).
        #[arg(long, default_value = "tlr")]
        anchored: String,
        /// Only outer bands carry sensors.
        #[arg(long)]
        outer_only: bool,
    },
    /// A cylinder anchored on its bottom ring.
    Cylinder {
        /// Vertex rings.
        #[arg(long, default_value_t = 4)]
        rings: usize,
        /// Vertices around.
        #[arg(long, default_value_t = 12)]
        around: usize,
        /// Radius, metres.
        #[arg(long, default_value_t = 0.6)]
        radius: f64,
        /// Ring spacing, metres.
        #[arg(long, default_value_t = 0.3)]
        height: f64,
    },
    /// A quad mesh from an OBJ file.
    Obj {
        /// The OBJ file.
        file: PathBuf,
        /// Anchored vertex indices (0-based), comma separated (spaces around them allowed).
        #[arg(long, value_delimiter = ',', value_parser = vertex_index)]
        anchors: Vec<usize>,
        /// Only outer bands carry sensors.
        #[arg(long)]
        outer_only: bool,
        /// Units of the file: metres per OBJ unit (0.001 for millimetres).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
    },
}

/// Arguments of `meshtwin generate`.
#[derive(Args, Debug)]
pub struct GenerateArgs {
    /// What to generate.
    #[command(subcommand)]
    pub kind: GenerateKind,
    /// Where to write the scene; standard output when absent.
    #[arg(long, global = true)]
    pub out: Option<PathBuf>,
}

fn sides(s: &str) -> Result<Sides> {
    let mut out = Sides::default();
    for c in s.chars() {
        match c {
            't' => out.top = true,
            'b' => out.bottom = true,
            'l' => out.left = true,
            'r' => out.right = true,
            _ => anyhow::bail!("--anchored: {c:?} is not one of t, b, l, r"),
        }
    }
    Ok(out)
}

fn sensors(outer_only: bool) -> Sensors {
    if outer_only {
        Sensors::Outer
    } else {
        Sensors::OuterInner
    }
}

/// A vertex index of `--anchors`, spaces around it allowed (`--anchors "0, 5"`).
fn vertex_index(s: &str) -> Result<usize, String> {
    s.trim()
        .parse()
        .map_err(|e| format!("{s:?} is not a vertex index (0, 1, 2, ...): {e}"))
}

/// A length as a warning shows it: millimetres to the micrometre, metres to the millimetre,
/// scientific where neither says anything (0.3 mm modules once read "0.000 m").
fn metres(x: f64) -> String {
    if (1e-3..1e4).contains(&x) {
        format!("{x:.3} m")
    } else if (1e-6..1e-3).contains(&x) {
        format!("{:.3} mm", x * 1e3)
    } else {
        format!("{x:.3e} m")
    }
}

/// Warns when modules of the scene's starting geometry are shorter or longer than a T-Module
/// reaches (anchors hold their positions; a whole scene out of range is usually a file in
/// millimetres), with the `--scale` hint when the scene came `from_file`.
fn warn_outside_module_range(scene: &Scene, from_file: bool) {
    let out = scene.edges_outside_module_range();
    let Some(&(short_e, short)) = out.iter().min_by(|a, b| a.1.total_cmp(&b.1)) else {
        return;
    };
    let Some(&(long_e, long)) = out.iter().max_by(|a, b| a.1.total_cmp(&b.1)) else {
        return;
    };
    let m = &scene.module;
    let hint = if from_file {
        "; if the file is in other units than metres, give --scale (0.001 for millimetres)"
    } else {
        ""
    };
    tracing::warn!(
        "{} of {} modules are {} (edge {short_e}) to {} (edge {long_e}) vertex to vertex \
         in the scene, outside the T-Module's {}..{} m: anchors hold these positions{hint}",
        out.len(),
        scene.edge_count(),
        metres(short),
        metres(long),
        m.min_length,
        m.max_length
    );
}

/// Runs the subcommand.
pub fn run(args: &GenerateArgs) -> Result<()> {
    let scene: Scene = match &args.kind {
        GenerateKind::Wall => wall(),
        GenerateKind::Grid {
            rows,
            cols,
            spacing,
            anchored,
            outer_only,
        } => {
            let mut g = Grid::new(*rows, *cols, *spacing, sides(anchored)?);
            g.sensors = sensors(*outer_only);
            g.build()?
        }
        GenerateKind::Cylinder {
            rings,
            around,
            radius,
            height,
        } => cylinder(*rings, *around, *radius, *height)?,
        GenerateKind::Obj {
            file,
            anchors,
            outer_only,
            scale,
        } => {
            if let Some(out) = &args.out {
                check_not_inputs(&[out], &[file])?;
            }
            let f = std::fs::File::open(file)
                .with_context(|| format!("cannot open {}", file.display()))?;
            obj_scene(
                f,
                *scale,
                anchors.clone(),
                sensors(*outer_only),
                ModuleParams::default(),
            )
            .with_context(|| format!("OBJ file {} (--scale {scale})", file.display()))?
        }
    };
    warn_outside_module_range(&scene, matches!(args.kind, GenerateKind::Obj { .. }));
    // What T-Modules cannot build: only an OBJ mesh can have most of it, but a grid framed on
    // no side has no anchor.
    for w in meshtwin::buildable::mesh_problems(&scene)?.warnings() {
        tracing::warn!("{w}");
    }
    match &args.out {
        Some(path) => write_atomic(path, |w| {
            scene.write(w)?;
            Ok(())
        }),
        None => {
            let mut out = std::io::stdout().lock();
            scene.write(&mut out)?;
            use std::io::Write;
            writeln!(out)?;
            Ok(())
        }
    }
}
