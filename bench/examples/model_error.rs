//! Where the model error comes from: per member, the ground truth's centreline length and
//! chord against what the exact readings say and what the reconstruction makes of them.
//!
//! `cargo run --release -p meshtwin-bench --example model_error [SCENARIO_FILE]`

use std::path::PathBuf;

use meshtwin::{Options, Reconstructor};
use meshtwin_bench::Scenario;
use meshtwin_bench::truth::truth_scene;
use meshtwin_truth::{PhysicsOptions, settings_for_shape, simulate};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../examples/scenes/wall.scenario.json")
        });
    let sc = Scenario::read(&path)?;
    let physics = PhysicsOptions {
        hinged_vertices: std::env::var("CLAMPED").is_err(),
        ..PhysicsOptions::default()
    };
    let gt = meshtwin_bench::truth::ground_truth(&sc, &physics)?;
    let ts = truth_scene(&sc.scene);
    let first = settings_for_shape(&ts, &sc.target(1.0))?;
    let sol = simulate(&ts, &first, &physics)?;
    let p = &sc.scene.module;
    let mut r = Reconstructor::new(sc.scene.clone());
    let g = r.solve(&gt.state.exact, &Options::default())?;
    println!("converged {} it {}", g.converged, g.iterations);
    let topo = sc.scene.topology();
    let mut dl = Vec::new();
    let mut dc = Vec::new();
    for (e, edge) in topo.edges().iter().enumerate() {
        let [a, b] = edge.vertices;
        let reading = gt.state.exact.edges[e].as_ref().unwrap();
        let sensed = reading.sensed(p);
        let len_sensed = sensed.length(p);
        let len_truth = sol.member_lengths[e];
        let chord = |v: &[[f64; 3]]| {
            let (x, y) = (v[a], v[b]);
            ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt()
        };
        let truth_v: Vec<[f64; 3]> = sol.vertices.iter().map(|v| v.centre).collect();
        let c_truth = chord(&truth_v);
        let c_rec = chord(&g.vertices);
        let arc_rec: f64 = g.members[e]
            .windows(2)
            .map(|w| {
                ((w[1][0] - w[0][0]).powi(2)
                    + (w[1][1] - w[0][1]).powi(2)
                    + (w[1][2] - w[0][2]).powi(2))
                .sqrt()
            })
            .sum();
        dl.push((len_sensed - len_truth) * 1e3);
        dc.push((c_rec - c_truth) * 1e3);
        if e < 12 || std::env::var("ALL").is_ok() {
            println!(
                "edge {e:2} [{a:2},{b:2}]: length truth {:.2} sensed {:.2} rec arc {:.2} | chord truth {:.2} rec {:.2} mm | turning {:?}",
                len_truth * 1e3,
                len_sensed * 1e3,
                arc_rec * 1e3,
                c_truth * 1e3,
                c_rec * 1e3,
                sensed.turning
            );
        }
    }
    let stat = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let max = v.iter().cloned().fold(0.0f64, |m, x| m.max(x.abs()));
        (mean, rms, max)
    };
    println!("sensed - truth length (mm): mean/rms/max {:?}", stat(&dl));
    println!("rec - truth chord (mm): mean/rms/max {:?}", stat(&dc));
    let mut worst: Vec<(usize, f64)> = g
        .vertices
        .iter()
        .zip(&gt.state.vertices)
        .enumerate()
        .map(|(v, (p, q))| {
            (
                v,
                ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
                    * 1e3,
            )
        })
        .collect();
    worst.sort_by(|a, b| b.1.total_cmp(&a.1));
    for (v, d) in worst.iter().take(8) {
        println!(
            "vertex {v}: error {d:.1} mm truth {:?} rec {:?}",
            gt.state.vertices[*v], g.vertices[*v]
        );
    }
    Ok(())
}
