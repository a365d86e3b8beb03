//! How far one module's change moves the reconstruction: the premise of a warm frame that
//! solves only the modules near the readings that changed (`docs/bench.md`, "How far a
//! module's change reaches").
//!
//! `TMPDIR=DIR cargo run --release -p meshtwin-bench --example locality -- wall net-1k`
//!
//! For each scenario: the final frame of its ground truth (`common::truth`, as `solver_speed`
//! makes it and keeps it in `DIR/meshtwin-speed-cache/`) reconstructed to convergence, then, for each of a few
//! modules spread over the net, that frame with the module's readings changed by one ladder
//! cell (2 mm), solved warm by the same reconstructor. Per ring of vertices around the changed
//! module (ring 0: its two vertices; ring k: k members away), the largest and the RMS move of
//! the answer, and the ring beyond which no vertex moves more than 0.1, 0.5 and 2 mm. Two
//! changes: `length`, both bands of side a 2 mm longer (the span lengthens), and `turning`,
//! the outer band of side a alone (the span's turning changes by a cell). Where the warm solve
//! does not converge, the changed frame is also solved cold and how that ended goes to stderr.

mod common;

use std::collections::VecDeque;
use std::time::Instant;

use meshtwin::{Options, Reading, Reconstructor};

/// Graph distance (in members) of every vertex from the two vertices of edge `e`.
fn rings(scene: &meshtwin::Scene, e: usize) -> Vec<usize> {
    let topo = scene.topology();
    let mut dist = vec![usize::MAX; scene.vertices.len()];
    let mut queue = VecDeque::new();
    for v in topo.edges()[e].vertices {
        dist[v] = 0;
        queue.push_back(v);
    }
    while let Some(v) = queue.pop_front() {
        for &f in topo.vertex_edges(v) {
            let [a, b] = topo.edges()[f].vertices;
            let w = if a == v { b } else { a };
            if dist[w] == usize::MAX {
                dist[w] = dist[v] + 1;
                queue.push_back(w);
            }
        }
    }
    dist
}

fn main() {
    common::trace_from_env();
    let options = Options::default();
    println!(
        "| scenario | modules | module | change | warm iterations | ms | largest move, rings 0 / 1 / 2 / 4 / 8 / 16 (mm) | last ring moving > 0.1 / 0.5 / 2 mm | rings in all |"
    );
    println!("| --- | ---: | ---: | --- | ---: | ---: | --- | --- | ---: |");
    for name in common::names_or_wall() {
        let sc = common::scenario(&name);
        let scene = sc.scene.clone();
        let frame = common::truth(&sc).frame;
        let mut base = Reconstructor::new(scene.clone());
        let g0 = base.solve(&frame, &options).expect("the truth's frame");
        assert!(g0.converged, "{name}: the base frame did not converge");
        let checkpoint = base.checkpoint();
        // Modules spread over the net: those at a quarter, a half and three quarters of the
        // edge list, skipping any without band readings.
        let m = scene.edge_count();
        let picks: Vec<usize> = [m / 4, m / 2, 3 * m / 4]
            .into_iter()
            .filter(|&e| matches!(frame.edges[e], Some(Reading::Bands { .. })))
            .collect();
        for &e in &picks {
            let dist = rings(&scene, e);
            let deepest = dist
                .iter()
                .filter(|&&d| d != usize::MAX)
                .max()
                .copied()
                .unwrap_or(0);
            for change in ["length", "turning"] {
                let mut f = frame.clone();
                if let Some(Reading::Bands { outer, inner }) = &mut f.edges[e] {
                    outer[0] += 0.002;
                    if change == "length"
                        && let Some(i) = inner
                    {
                        i[0] += 0.002;
                    }
                }
                let mut r = Reconstructor::new(scene.clone());
                r.restore(&checkpoint).expect("the same scene");
                let t = Instant::now();
                let g1 = r.solve(&f, &options).expect("a changed frame");
                let ms = t.elapsed().as_secs_f64() * 1e3;
                if !g1.converged {
                    let t = Instant::now();
                    let cold = Reconstructor::new(scene.clone())
                        .solve(&f, &options)
                        .expect("cold");
                    eprintln!(
                        "{name} module {e} {change}: warm not converged ({:?}); cold: converged {} in {} iterations, {:.1} ms",
                        g1.warnings,
                        cold.converged,
                        cold.iterations,
                        t.elapsed().as_secs_f64() * 1e3
                    );
                }
                let mut largest = vec![0.0f64; deepest + 1];
                for (v, (a, b)) in g0.vertices.iter().zip(&g1.vertices).enumerate() {
                    if dist[v] == usize::MAX {
                        continue;
                    }
                    let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2))
                        .sqrt();
                    largest[dist[v]] = largest[dist[v]].max(d);
                }
                let at = |k: usize| {
                    largest
                        .get(k)
                        .map_or("-".to_string(), |d| format!("{:.2}", d * 1e3))
                };
                let last_above = |t: f64| {
                    largest
                        .iter()
                        .rposition(|&d| d > t)
                        .map_or("none".to_string(), |k| k.to_string())
                };
                println!(
                    "| {name} | {m} | {e} | {change} | {}{} | {ms:.1} | {} / {} / {} / {} / {} / {} | {} / {} / {} | {deepest} |",
                    g1.iterations,
                    if g1.converged { "" } else { " (not converged)" },
                    at(0),
                    at(1),
                    at(2),
                    at(4),
                    at(8),
                    at(16),
                    last_above(1e-4),
                    last_above(5e-4),
                    last_above(2e-3),
                );
            }
        }
    }
}
