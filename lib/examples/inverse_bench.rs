//! Benchmark of the inverse solve: the paper's wall on a bulge, and a grid of about 10 000
//! T-Modules on a wave (`--grid N`: N x N vertices instead of 71 x 71). Prints deviation,
//! time, the cold round trip and where the time went.
//!
//! `cargo run --release -p meshtwin --example inverse_bench [-- --grid N]`
//! (`RUST_LOG=meshtwin::inverse=debug` logs every fit, prediction and correction).

use std::f64::consts::PI;
use std::time::Instant;

use meshtwin::generate::{Grid, Sides, wall};
use meshtwin::inverse::{InverseOptions, TargetMesh, inverse};
use meshtwin::{Scene, reconstruct};

/// A height field z = f(x, y) over [x0, x1] x [y0, y1], step `h`, as the library makes it.
fn height_field(f: &dyn Fn(f64, f64) -> f64, x: [f64; 2], y: [f64; 2], h: f64) -> TargetMesh {
    TargetMesh::height_field(f, x, y, h).expect("a height field is a valid target")
}

fn rms_between(a: &meshtwin::Geometry, b: &meshtwin::Geometry) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (p, q) in a.vertices.iter().zip(&b.vertices) {
        sum += (0..3).map(|c| (p[c] - q[c]).powi(2)).sum::<f64>();
        n += 1;
    }
    (sum / n as f64).sqrt()
}

fn run(name: &str, scene: &Scene, target: &TargetMesh, options: &InverseOptions) {
    let started = Instant::now();
    let inv = inverse(scene, target, options).expect("inverse solve");
    let seconds = started.elapsed().as_secs_f64();
    let r = &inv.report;
    let t = Instant::now();
    let cold = reconstruct(scene, &inv.frame, &Default::default()).expect("reconstruct");
    let cold_seconds = t.elapsed().as_secs_f64();
    println!(
        "{name}: {} modules, {} target triangles: deviation {:.2} mm RMS, {:.2} mm max; {} rounds; {} sides at limits; {} tight bends; cold round trip {:.3} mm RMS; inverse {:.2} s; cold reconstruct {:.2} s, converged {} in {} iterations, {:.2} mm RMS from the prediction",
        scene.edge_count(),
        target.triangles.len(),
        r.deviation.rms * 1e3,
        r.deviation.max * 1e3,
        r.rounds,
        r.at_limits.len(),
        r.tight_bends.len(),
        r.round_trip.map_or(f64::NAN, |rt| rt.rms * 1e3),
        seconds,
        cold_seconds,
        cold.converged,
        cold.iterations,
        rms_between(&cold, &inv.geometry) * 1e3,
    );
    let t = &r.timing;
    for (phase, p) in [
        ("fit", t.fit),
        ("  of which surface rows", t.fit_closest),
        ("predict", t.predict),
        ("measure", t.measure),
        ("deviation", t.deviation),
        ("cold check", t.cold),
    ] {
        println!(
            "  {phase:<24} {:>4} calls {:>6} iterations {:>8.2} s",
            p.count, p.iterations, p.seconds
        );
    }
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let scene = wall();
    let (w, h) = (1.5, 1.8);
    let bulge = move |x: f64, y: f64| {
        0.25 * (PI * x / w).sin().powi(2) * (PI * (h - y) / (2.0 * h)).sin().powi(2)
    };
    run(
        "wall bulge",
        &scene,
        &height_field(&bulge, [-0.3, w + 0.3], [-0.3, h + 0.3], 0.03),
        &InverseOptions::default(),
    );
    let args: Vec<String> = std::env::args().collect();
    // `--grid N`: N x N vertices (default 71 x 71, 30 cm apart: 9 940 modules), framed on all
    // four sides.
    let n = args
        .iter()
        .position(|a| a == "--grid")
        .and_then(|i| args.get(i + 1))
        .map_or(71, |v| {
            v.parse().expect("--grid takes a vertex count per side")
        });
    let scene = Grid::new(n, n, 0.3, Sides::ALL).build().expect("grid");
    let l = (n - 1) as f64 * 0.3;
    let wave = move |x: f64, y: f64| {
        1.0 * (PI * x / l).sin().powi(2)
            * (PI * y / l).sin().powi(2)
            * (1.0 + 0.2 * (6.0 * PI * x / l).sin())
    };
    let target = height_field(&wave, [-0.3, l + 0.3], [-0.3, l + 0.3], 0.1);
    run("grid wave", &scene, &target, &InverseOptions::default());
}
