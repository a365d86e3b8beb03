//! Iterations of the fast solver against the size of the rigid parts of the T-Module (the
//! vertex cylinders' radius, the guide's length): `docs/stability.md`, "Short rigid parts".
//!
//! `cargo run --release -p meshtwin --example rigid_parts -- radius 0.005 0.01 0.03`
//! (`guide` for the guide). For each size, a 5 x 5 grid and the wall's 7 x 6 frame, both
//! framed on the top and both sides, each with the readings `measure` gives for three designed
//! shapes (a bump that also lifts the top and right anchors, so its readings are partly
//! contradictory; a saddle and a dome vanishing on the anchors), exact readings, the library's
//! default options. Sizes below the floors (`MIN_VERTEX_RADIUS`,
//! `MIN_GUIDE_LENGTH`) are refused by the scene, and the line says so.

use std::f64::consts::PI;

use meshtwin::generate::{Grid, Sides};
use meshtwin::measure::{displaced, measure};
use meshtwin::{Options, reconstruct};

fn main() {
    let mut args = std::env::args().skip(1);
    let part = args.next().unwrap_or_default();
    if part != "radius" && part != "guide" {
        eprintln!("usage: rigid_parts radius|guide SIZE...  (metres)");
        std::process::exit(2);
    }
    let sizes: Vec<f64> = args
        .map(|a| {
            a.parse().unwrap_or_else(|_| {
                eprintln!("not a size in metres: {a}");
                std::process::exit(2)
            })
        })
        .collect();
    println!("| {part} | shape | scene | converged | iterations | largest length error (mm) |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for &size in &sizes {
        for shape in ["bump", "saddle", "dome"] {
            for (name, rows, cols, rigid_frame) in
                [("grid 5 x 5", 5, 5, false), ("wall", 7, 6, true)]
            {
                let mut grid = Grid::new(rows, cols, 0.30, Sides::WALL);
                grid.frame_edges_are_rigid = rigid_frame;
                match part.as_str() {
                    "radius" => grid.module.vertex_radius = size,
                    _ => grid.module.guide_length = size,
                }
                let scene = match grid.build() {
                    Ok(s) => s,
                    Err(e) => {
                        println!("| {size} | {shape} | {name} | refused: {e} | | |");
                        continue;
                    }
                };
                let (lo, hi) =
                    scene
                        .vertices
                        .iter()
                        .fold(([f64::MAX; 2], [f64::MIN; 2]), |(lo, hi), v| {
                            (
                                [lo[0].min(v[0]), lo[1].min(v[1])],
                                [hi[0].max(v[0]), hi[1].max(v[1])],
                            )
                        });
                let offset = |p: [f64; 3]| {
                    let u = (p[0] - lo[0]) / (hi[0] - lo[0]);
                    let v = (p[1] - lo[1]) / (hi[1] - lo[1]);
                    match shape {
                        "bump" => 0.06 * (p[0] * 3.0).sin() * (p[1] * 2.0).cos(),
                        "saddle" => 0.08 * (2.0 * PI * u).sin() * (PI * v).sin(),
                        _ => 0.10 * (PI * u).sin() * (PI * v).sin(),
                    }
                };
                let designed = displaced(&scene, offset).expect("the grids' layout");
                let frame = measure(&scene, &designed).expect("a reachable shape");
                let g = reconstruct(&scene, &frame, &Options::default())
                    .expect("a valid scene and frame");
                println!(
                    "| {size} | {shape} | {name} | {} | {} | {:.2} |",
                    if g.converged { "yes" } else { "no" },
                    g.iterations,
                    g.residuals.max_length_error * 1e3
                );
            }
        }
    }
}
