//! The fast solver's speed, cold and warm, with its error against the ground truth: one table
//! for the wall, the 1 104-module net and the 10 224-module net (`docs/bench.md`, "Solver
//! speed").
//!
//! `cargo run --release -p meshtwin-bench --example solver_speed -- wall net-1k net-10k`
//!
//! Scenarios up to 2 000 modules (`ROD_MAX=N`: N) get the rod ground truth as `meshtwin bench`
//! makes it (95 % then 100 % of the shape, 2 mm readings), kept in the system's temporary
//! directory (`meshtwin-speed-cache/`, the same files as `meshtwin bench --truth-cache`; the
//! net-1k's takes minutes, the net-10k's an hour). Larger ones get the readings `measure` gives
//! for the designed shape (`displaced`, exact readings): their error column is then against
//! the designed surface, which is not an equilibrium of the model.
//!
//! Each run is repeated until 0.5 s are spent (at most 15 times, once above 2 000 modules) and
//! the median wall time reported, beside the mean CPU time of the solving thread (the machine
//! is shared: wall time also counts other jobs' turns). `cold`: a new reconstructor on the
//! final frame (symbolic factorisations included); `warm`: a reconstructor that has just
//! reconstructed the 95 % frame (not timed), as in a stream. With `SAVE=DIR` the final
//! vertices of every run are written to DIR; with `REF=DIR` the largest distance of each
//! run's vertices from the saved ones is printed (the "moved" column: did a change of the
//! solver move the converged geometry?). `REPEAT_S=S` changes the time spent per run;
//! `RUNS=full-cold,coarse-warm` keeps only those runs; `FRAMES=frozen` freezes the bend rows'
//! frames during each step (`meshtwin::Frames`); `TOL=M` sets the solver's tolerance
//! (metres; default the library's); `BUDGET=N` the iteration budget of each pass (as the
//! bench's budget sweep sets it).

mod common;

use std::path::PathBuf;
use std::time::Instant;

use meshtwin::{Frames, Geometry, Options, Reconstructor, Variant};
use meshtwin_bench::run::vertex_error;

/// CPU time this thread has run, seconds (`/proc/thread-self/schedstat`; the machine is shared,
/// and wall time counts the other jobs' turns); `None` where the kernel does not say.
fn cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    common::trace_from_env();
    let names = common::names_or_wall();
    let save = std::env::var("SAVE").ok().map(PathBuf::from);
    let reference = std::env::var("REF").ok().map(PathBuf::from);
    let repeat_s: f64 = std::env::var("REPEAT_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0.5);
    let tolerance = std::env::var("TOL")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(Options::default().tolerance);
    let max_iterations = std::env::var("BUDGET")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(Options::default().max_iterations);
    let frames = match std::env::var("FRAMES").as_deref() {
        Ok("frozen") => Frames::Frozen,
        _ => Frames::Linked,
    };
    println!(
        "| scenario | modules | truth | variant | start | iterations | converged | ms | CPU ms | RMS mm | max mm | energy J | moved mm |"
    );
    println!(
        "| --- | ---: | --- | --- | --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for name in &names {
        let sc = common::scenario(name);
        let t = common::truth(&sc);
        let big = sc.scene.edge_count() > 2_000;
        for variant in [Variant::Coarse, Variant::Full] {
            let options = Options {
                variant,
                tolerance,
                frames,
                max_iterations,
                ..Options::default()
            };
            for warm in [false, true] {
                let variant_name = meshtwin_bench::run::variant_name(variant);
                let start = if warm { "warm" } else { "cold" };
                if let Ok(runs) = std::env::var("RUNS")
                    && !runs
                        .split(',')
                        .any(|r| r == format!("{variant_name}-{start}"))
                {
                    continue;
                }
                let mut times = Vec::new();
                let mut cpu = Vec::new();
                let spent = Instant::now();
                let mut last: Option<Geometry> = None;
                while times.is_empty()
                    || (!big && spent.elapsed().as_secs_f64() < repeat_s && times.len() < 15)
                {
                    // Warm: a reconstructor that has just reconstructed the 95 % frame, as in a
                    // stream (its result and its multipliers carry over), to convergence
                    // whatever the budget; not timed.
                    let mut r = Reconstructor::new(sc.scene.clone());
                    if warm {
                        let converge = Options {
                            max_iterations: Options::default().max_iterations,
                            ..options
                        };
                        r.solve(&t.before, &converge).expect("warm-up solve");
                    }
                    let started = Instant::now();
                    let cpu_started = cpu_seconds();
                    let g = r.solve(&t.frame, &options).expect("solve");
                    times.push(started.elapsed().as_secs_f64());
                    if let (Some(a), Some(b)) = (cpu_started, cpu_seconds()) {
                        cpu.push(b - a);
                    }
                    last = Some(g);
                }
                let g = last.expect("one run");
                let (rms, max) = vertex_error(&sc, &g.vertices, &t.vertices);
                let file = format!("{name}-{variant_name}-{start}.json");
                if let Some(dir) = &save {
                    std::fs::create_dir_all(dir).ok();
                    std::fs::write(dir.join(&file), serde_json::to_string(&g.vertices).unwrap())
                        .expect("save vertices");
                }
                let moved = reference
                    .as_ref()
                    .and_then(|dir| std::fs::read_to_string(dir.join(&file)).ok())
                    .and_then(|s| serde_json::from_str::<Vec<[f64; 3]>>(&s).ok())
                    .map(|old| {
                        let (_, max) = vertex_error(&sc, &g.vertices, &old);
                        format!("{:.3}", max * 1e3)
                    })
                    .unwrap_or_else(|| "-".into());
                let cpu_mean = if cpu.is_empty() {
                    "-".to_string()
                } else {
                    format!("{:.2}", cpu.iter().sum::<f64>() / cpu.len() as f64 * 1e3)
                };
                let energy: f64 = g.residuals.terms.values().map(|t| t.energy).sum();
                println!(
                    "| {name} | {} | {} | {variant_name} | {start} | {} | {} | {:.2} | {cpu_mean} | {:.2} | {:.2} | {energy:.6e} | {moved} |",
                    sc.scene.edge_count(),
                    t.kind,
                    g.iterations,
                    if g.converged { "yes" } else { "no" },
                    median(times) * 1e3,
                    rms * 1e3,
                    max * 1e3,
                );
            }
        }
    }
}
