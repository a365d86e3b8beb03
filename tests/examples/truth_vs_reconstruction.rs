//! Reconstruction error against ground truth, with run time, for the paper's wall.
//!
//! Ground truth is `meshtwin-truth`: each FR4 band a discrete elastic rod, rigid cylinders and
//! guides, anchors; independent of, and finer than, the reconstruction model. A person's band
//! settings for a bulge are simulated to equilibrium; the ladders' readings (exact, 2 mm
//! quantised, and quantised with 1 mm head noise) are reconstructed by both solvers; the
//! vertex centres are compared with the simulated ones. The quantisation floor is the error the
//! 2 mm readings alone cause: the distance between reconstructions of exact and of quantised
//! readings.
//!
//! `cargo run --release -p meshtwin-e2e --example truth_vs_reconstruction`

use std::f64::consts::{FRAC_PI_2, PI};
use std::time::Instant;

use meshtwin::generate::wall;
use meshtwin::{Frame, Geometry, Options, Solver, reconstruct};
use meshtwin_bench::truth::frame_of;
use meshtwin_truth::{LadderNoise, PhysicsOptions, read_sensors, settings_for_shape, simulate};

fn rms_max(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, f64) {
    let d: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .collect();
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms, d.iter().cloned().fold(0.0, f64::max))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scene = wall();
    let truth_scene = meshtwin_bench::truth::truth_scene(&scene);
    let (w, top) = (1.5, 1.8);
    let target: Vec<[f64; 3]> = scene
        .vertices
        .iter()
        .map(|&[x, y, _]| {
            [
                x,
                y,
                0.15 * (PI * x / w).sin() * (FRAC_PI_2 * (1.0 - y / top)).sin(),
            ]
        })
        .collect();
    let settings = settings_for_shape(&truth_scene, &target)?;
    let started = Instant::now();
    let truth = simulate(&truth_scene, &settings, &PhysicsOptions::default())?;
    println!(
        "ground truth: {} modules, converged {}, residual force {:.1e} N, {:.1} s",
        scene.edge_count(),
        truth.converged,
        truth.residual_force,
        started.elapsed().as_secs_f64()
    );
    let truth_vertices: Vec<[f64; 3]> = truth.vertices.iter().map(|v| v.centre).collect();
    let frame_of = |noise: Option<LadderNoise>| -> Result<Frame, Box<dyn std::error::Error>> {
        let readings = read_sensors(&settings, &noise.unwrap_or_default(), 7)?;
        Ok(frame_of(&readings, noise.is_none(), 0.0))
    };
    let exact = frame_of(None)?;
    let quantised = frame_of(Some(LadderNoise::default()))?;
    let noisy = frame_of(Some(LadderNoise {
        position_sigma_mm: 1.0,
        ..LadderNoise::default()
    }))?;
    let solve = |f: &Frame, s: Solver| -> Result<Geometry, Box<dyn std::error::Error>> {
        Ok(reconstruct(&scene, f, &Options::for_solver(s))?)
    };
    let exact_fast = solve(&exact, Solver::Fast)?;
    let quant_fast = solve(&quantised, Solver::Fast)?;
    let (floor, _) = rms_max(&exact_fast.vertices, &quant_fast.vertices);
    if std::env::var("DIAG").is_ok() {
        let v = 3; // a free vertex on the bottom row
        println!(
            "truth z {:.3}, exact z {:.3}, quantised z {:.3}",
            truth_vertices[v][2], exact_fast.vertices[v][2], quant_fast.vertices[v][2]
        );
        let mut s2 = scene.clone();
        s2.prior = meshtwin::Prior::Outward;
        let g = reconstruct(&s2, &exact, &Options::default())?;
        let (rms, max) = rms_max(&g.vertices, &truth_vertices);
        println!(
            "exact, prior outward: z {:.3}, rms {:.1} mm max {:.1} mm conv {}",
            g.vertices[v][2],
            rms * 1e3,
            max * 1e3,
            g.converged
        );
        let g = reconstruct(
            &scene,
            &exact,
            &Options {
                variant: meshtwin::Variant::Coarse,
                ..Options::default()
            },
        )?;
        let (rms, max) = rms_max(&g.vertices, &truth_vertices);
        println!(
            "exact, coarse only: z {:.3}, rms {:.1} mm max {:.1} mm",
            g.vertices[v][2],
            rms * 1e3,
            max * 1e3
        );
        return Ok(());
    }
    println!(
        "quantisation floor (exact vs 2 mm readings, same solver): {:.2} mm RMS",
        floor * 1e3
    );
    println!(
        "| readings | solver | converged | iterations | ms | RMS error (mm) | max error (mm) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (name, frame) in [
        ("exact", &exact),
        ("2 mm quantised", &quantised),
        ("quantised + 1 mm noise", &noisy),
    ] {
        for solver in [Solver::Fast, Solver::Dr] {
            let g = solve(frame, solver)?;
            let (rms, max) = rms_max(&g.vertices, &truth_vertices);
            println!(
                "| {name} | {solver:?} | {} | {} | {:.1} | {:.1} | {:.1} |",
                g.converged,
                g.iterations,
                g.seconds * 1e3,
                rms * 1e3,
                max * 1e3
            );
        }
    }
    Ok(())
}
