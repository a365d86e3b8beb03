//! Whether the saddle's answer is determined along its in-plane shear (`docs/bench.md`, "How
//! far a module's change reaches"): the final truth frame reconstructed cold, then the same
//! frame with module `MODULE`'s outer band of side a one ladder cell (2 mm) longer (the
//! locality example's `turning` change), solved cold with a budget of `BUDGET` iterations
//! (default 4 000), and the unchanged frame solved again from points on the straight line
//! between the two answers. Prints, for each, whether it converged, its energy and how far
//! its vertices are from the unchanged answer, and how much the distances between vertices
//! changed (a rigid motion changes none; the net's shear changes them).
//!
//! `TMPDIR=DIR MODULE=21 cargo run --release -p meshtwin-bench --example saddle_shear`

mod common;

use meshtwin::{Geometry, Options, Reading, Reconstructor, Variant};

/// Largest distance between the same vertex in `a` and `b`, metres.
fn largest_move(a: &Geometry, b: &Geometry) -> f64 {
    a.vertices
        .iter()
        .zip(&b.vertices)
        .map(|(p, q)| distance(p, q))
        .fold(0.0, f64::max)
}

fn distance(p: &[f64; 3], q: &[f64; 3]) -> f64 {
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
}

/// Largest change of a distance between two vertices from `a` to `b`, metres.
fn largest_strain(a: &Geometry, b: &Geometry) -> f64 {
    let (va, vb) = (&a.vertices, &b.vertices);
    let mut worst = 0.0f64;
    for i in 0..va.len() {
        for j in 0..i {
            worst = worst.max((distance(&va[i], &va[j]) - distance(&vb[i], &vb[j])).abs());
        }
    }
    worst
}

fn energy(g: &Geometry) -> f64 {
    g.residuals.terms.values().map(|t| t.energy).sum()
}

/// `a + t (b - a)`, vertices and member points alike.
fn blend(a: &Geometry, b: &Geometry, t: f64) -> Geometry {
    let mix = |p: &[f64; 3], q: &[f64; 3]| std::array::from_fn(|c| p[c] + t * (q[c] - p[c]));
    let mut g = a.clone();
    g.vertices = a
        .vertices
        .iter()
        .zip(&b.vertices)
        .map(|(p, q)| mix(p, q))
        .collect();
    g.members = a
        .members
        .iter()
        .zip(&b.members)
        .map(|(m, n)| m.iter().zip(n).map(|(p, q)| mix(p, q)).collect())
        .collect();
    g
}

fn main() {
    common::trace_from_env();
    let module: usize = std::env::var("MODULE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(21);
    let budget: usize = std::env::var("BUDGET")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(4000);
    let sc = common::scenario("saddle");
    let frame = common::truth(&sc).frame;
    let options = Options {
        max_iterations: budget,
        ..Options::default()
    };
    let base = Reconstructor::new(sc.scene.clone())
        .solve(&frame, &options)
        .expect("the truth's frame");
    println!(
        "unchanged frame, cold: converged {} in {} iterations, energy {:.9} J",
        base.converged,
        base.iterations,
        energy(&base)
    );
    let mut changed = frame.clone();
    match &mut changed.edges[module] {
        Some(Reading::Bands { outer, .. }) => outer[0] += 0.002,
        _ => panic!("module {module} has no band readings"),
    }
    let far = Reconstructor::new(sc.scene.clone())
        .solve(&changed, &options)
        .expect("the changed frame");
    println!(
        "module {module}'s turning one cell more, cold: converged {} in {} iterations, energy {:.9} J, {:.1} mm from the unchanged answer (distances between vertices {:.1} mm changed); {:?}",
        far.converged,
        far.iterations,
        energy(&far),
        largest_move(&far, &base) * 1e3,
        largest_strain(&far, &base) * 1e3,
        far.warnings
    );
    for t in [0.005, 0.02, 0.1, 0.5, 1.0] {
        let mut r = Reconstructor::new(sc.scene.clone());
        r.warm_start_from(&blend(&base, &far, t), Variant::Full)
            .expect("a geometry of the scene");
        let g = r.solve(&frame, &options).expect("the truth's frame");
        println!(
            "unchanged frame from {t} of the way to the changed answer: converged {} in {} iterations, energy {:.9} J, {:.1} mm from the unchanged answer (distances between vertices {:.1} mm changed)",
            g.converged,
            g.iterations,
            energy(&g),
            largest_move(&g, &base) * 1e3,
            largest_strain(&g, &base) * 1e3,
        );
    }
}
