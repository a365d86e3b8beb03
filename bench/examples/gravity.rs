//! What gravity in the reconstruction model changes, on the scenarios whose ground truth
//! carries a load (`docs/bench.md`, "Gravity").
//!
//! `cargo run --release -p meshtwin-bench --example gravity -- [NAME|PATH ...]` (default
//! `wall-gravity saddle-gravity`; truths cached in `meshtwin-speed-cache/` in the system's
//! temporary directory, the files `meshtwin bench --truth-cache` writes). For each scenario
//! and each of its frames (the exact band settings and the 2 mm readings), the fast full
//! pipeline from the scene's start, weightless (the default) and told the scenario's gravity
//! (`Options::gravity`, the load as [`Scenario::model_gravity`] gives it): iterations, whether
//! it converged, wall time, RMS and largest vertex error against the rods. Nothing here is
//! asserted: it measures.

mod common;

use std::time::Instant;

use meshtwin::{Options, Reconstructor};
use meshtwin_bench::run::vertex_error;
use meshtwin_bench::truth::ground_truth_cached;
use meshtwin_truth::PhysicsOptions;

fn main() {
    common::trace_from_env();
    let mut names: Vec<String> = std::env::args().skip(1).collect();
    if names.is_empty() {
        names = vec!["wall-gravity".into(), "saddle-gravity".into()];
    }
    let dir = std::env::temp_dir().join("meshtwin-speed-cache");
    println!("| scenario | readings | model | iterations | converged | ms | RMS mm | max mm |");
    println!("| --- | --- | --- | ---: | --- | ---: | ---: | ---: |");
    for name in &names {
        // A name, or a path to a scenario file (e.g. one whose scene changes the model's
        // stiffness; the truth's cache key does not hold the model's parameters).
        let sc = if name.ends_with(".json") {
            meshtwin_bench::Scenario::read(std::path::Path::new(name))
                .unwrap_or_else(|e| panic!("{name}: {e}"))
        } else {
            common::scenario(name)
        };
        let (gt, _) = ground_truth_cached(&sc, &PhysicsOptions::default(), Some(&dir))
            .unwrap_or_else(|e| panic!("{name}: ground truth: {e}"));
        for (readings, frame) in [("exact", &gt.state.exact), ("2 mm", &gt.state.quantised)] {
            for (model, gravity) in [("weightless", None), ("gravity", sc.model_gravity())] {
                if model == "gravity" && gravity.is_none() {
                    continue;
                }
                // `MAX_ITERATIONS=N`: each pass's budget (default the library's, 200).
                let max_iterations = std::env::var("MAX_ITERATIONS")
                    .ok()
                    .and_then(|s| s.parse().ok())
                    .unwrap_or(Options::default().max_iterations);
                let options = Options {
                    gravity,
                    max_iterations,
                    ..Options::default()
                };
                let t = Instant::now();
                let g = Reconstructor::new(sc.scene.clone())
                    .solve(frame, &options)
                    .unwrap_or_else(|e| panic!("{name}: {e}"));
                let ms = t.elapsed().as_secs_f64() * 1e3;
                let (rms, max) = vertex_error(&sc, &g.vertices, &gt.state.vertices);
                println!(
                    "| {name} | {readings} | {model} | {} | {} | {ms:.1} | {:.2} | {:.2} |",
                    g.iterations,
                    if g.converged { "yes" } else { "**no**" },
                    rms * 1e3,
                    max * 1e3
                );
            }
        }
    }
}
