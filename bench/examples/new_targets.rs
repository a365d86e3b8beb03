//! The inverse solve on target shapes outside the shipped examples (a dome, a steep wave, a
//! cone, a shape that needs members longer than the module's 56 cm, a frame that needs them
//! shorter than 22 cm), then the round trip: the inverse's band extensions set on the rod
//! ground truth, its readings reconstructed, and each answer compared with the target.
//!
//! `cargo run --release -p meshtwin-bench --example new_targets -- [NAME-FILTER]`
//!
//! Per target it prints the inverse report's figures (reached, converged, rounds, RMS and
//! largest deviation, member sides at a limit, tight bends, warnings), a check of that
//! deviation (each predicted vertex's vertical distance to the height field, an upper bound
//! on its distance to the surface), whether every extension is inside the module's travel,
//! and the round trip: how far the truth's equilibrium is from the target and from the
//! prediction, and how far the reconstruction of the truth's 2 mm readings is from the truth
//! (its iterations, convergence and warnings). Nothing is asserted: it measures.

use meshtwin::generate::{Grid, Sides};
use meshtwin::inverse::{InverseOptions, TargetMesh, inverse};
use meshtwin::module::ModuleParams;
use meshtwin::scene::Sensors;
use meshtwin::{Options, Reading, Reconstructor, Scene};
use meshtwin_bench::Scenario;
use meshtwin_bench::run::baselines;
use meshtwin_bench::truth::{GroundTruth, TruthState, frame_of, model_joints, truth_scene};
use meshtwin_truth::{BandExtensions, LadderNoise, PhysicsOptions, TruthSim, read_sensors};

type Field = Box<dyn Fn(f64, f64) -> f64>;

/// A height field z = f(x, y) over [x0, x1] x [y0, y1], step `h`, as the library makes it.
fn height_field(f: &dyn Fn(f64, f64) -> f64, x: [f64; 2], y: [f64; 2], h: f64) -> TargetMesh {
    TargetMesh::height_field(f, x, y, h).expect("a height field is a valid target")
}

fn smooth(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// RMS and largest distance between vertex lists (all vertices), metres.
fn apart(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, f64) {
    let d: Vec<f64> = a
        .iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .collect();
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms, d.iter().copied().fold(0.0, f64::max))
}

fn main() {
    let filter = std::env::args().nth(1).unwrap_or_default();
    let framed = |n: usize, s: f64| Grid::new(n, n, s, Sides::ALL).build().expect("grid");
    let wall_like = |n: usize, s: f64| Grid::new(n, n, s, Sides::WALL).build().expect("grid");
    // A frame 0.8 m across with five columns: every member starts at 20 cm, under the range.
    let squeezed = {
        let g = Grid::new(5, 5, 0.3, Sides::ALL).build().expect("grid");
        let vertices: Vec<[f64; 3]> = g
            .vertices
            .iter()
            .map(|p| [p[0] * 0.2 / 0.3, p[1] * 0.2 / 0.3, 0.0])
            .collect();
        let faces: Vec<[usize; 4]> = g.topology().faces().to_vec();
        Scene::new(
            vertices,
            Some(&g.topology().edge_vertices()),
            &faces,
            g.anchors.clone(),
            Sensors::OuterInner,
            ModuleParams::default(),
        )
        .expect("scene")
    };
    let cases: Vec<(&str, Scene, Field, [f64; 2])> = vec![
        (
            // A spherical cap of radius 1.6 m over a 7 x 7 grid (2.1 m), fading in over 0.35 m
            // at the frame (the frame holds the cylinders flat).
            "dome",
            framed(7, 0.35),
            Box::new(|x, y| {
                let d = (x - 1.05f64).hypot(y - 1.05);
                let r = 1.6f64;
                let rim = 1.05 * 2f64.sqrt();
                let edge = (x.min(2.1 - x).min(y).min(2.1 - y) / 0.35).clamp(0.0, 1.0);
                ((r * r - d * d).max(0.0).sqrt() - (r * r - rim * rim).sqrt()) * smooth(edge)
            }),
            [-0.2, 2.3],
        ),
        (
            // A steep wave: 0.15 m amplitude, 1.2 m wavelength, on the wall frame (7 x 7 at
            // 0.3 m), fading in over 0.3 m from the anchored sides.
            "steep-wave",
            wall_like(7, 0.3),
            Box::new(|x, y| {
                let edge = (x.min(1.8 - x).min(1.8 - y) / 0.3).clamp(0.0, 1.0);
                0.15 * (std::f64::consts::TAU * x / 1.2).sin() * smooth(edge) * (y / 1.8 + 0.3)
            }),
            [-0.2, 2.0],
        ),
        (
            // A cone: apex 0.35 m high at the centre of a 7 x 7 framed grid (2.1 m), falling
            // linearly to the frame's inscribed circle.
            "cone",
            framed(7, 0.35),
            Box::new(|x, y| {
                let d = (x - 1.05f64).hypot(y - 1.05);
                0.35 * (1.0 - d / 1.05).max(0.0)
            }),
            [-0.2, 2.3],
        ),
        (
            // A dome 0.8 m high on a 5 x 5 framed grid of 0.5 m spacing (2 m): its members would
            // have to be far longer than 56 cm.
            "too-tall-dome",
            framed(5, 0.5),
            Box::new(|x, y| {
                let edge = (x.min(2.0 - x).min(y).min(2.0 - y) / 0.5).clamp(0.0, 1.0);
                0.8 * smooth(edge)
            }),
            [-0.2, 2.2],
        ),
        (
            // A flat target on a frame 0.8 m across whose 5 x 5 members start at 20 cm: they
            // would have to be shorter than 22 cm.
            "squeezed-flat",
            squeezed,
            Box::new(|_, _| 0.0),
            [-0.2, 1.0],
        ),
    ];
    for (name, scene, f, span) in cases {
        if !name.contains(&filter) {
            continue;
        }
        println!("## {name} ({} modules)", scene.edge_count());
        let target = height_field(&*f, span, span, 0.02);
        let inv = match inverse(&scene, &target, &InverseOptions::default()) {
            Ok(i) => i,
            Err(e) => {
                println!("inverse: error: {e}");
                continue;
            }
        };
        let r = &inv.report;
        println!(
            "report: reached {}, converged {}, rounds {}, deviation RMS {:.2} mm max {:.2} mm, {} sides at a limit, {} tight bends, round trip {:?}",
            r.reached,
            r.converged,
            r.rounds,
            r.deviation.rms * 1e3,
            r.deviation.max * 1e3,
            r.at_limits.len(),
            r.tight_bends.len(),
            r.round_trip
                .as_ref()
                .map(|t| (t.rms * 1e3, t.converged, t.from_cold))
        );
        for w in &r.warnings {
            println!("  warning: {w}");
        }
        println!(
            "prediction: converged {}, {} its, warnings {:?}",
            inv.geometry.converged, inv.geometry.iterations, inv.geometry.warnings
        );
        let vertical: Vec<f64> = inv
            .geometry
            .vertices
            .iter()
            .map(|p| (p[2] - f(p[0], p[1])).abs())
            .collect();
        let vmax = vertical.iter().copied().fold(0.0, f64::max);
        let vrms = (vertical.iter().map(|x| x * x).sum::<f64>() / vertical.len() as f64).sqrt();
        let report_vmax = r.vertices.iter().copied().fold(0.0, f64::max);
        // Brute force: each vertex's distance to the nearest of the target's 2 cm samples
        // (within 1.5 cm of its distance to the surface), against the report's.
        let samples = height_field(&*f, span, span, 0.02);
        let worst = inv
            .geometry
            .vertices
            .iter()
            .zip(&r.vertices)
            .map(|(p, reported)| {
                let d = samples
                    .positions
                    .iter()
                    .map(|q| {
                        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2))
                            .sqrt()
                    })
                    .fold(f64::INFINITY, f64::min);
                (d - reported).abs()
            })
            .fold(0.0, f64::max);
        println!(
            "check: the report's vertex distances against the nearest target samples differ by at most {:.1} mm",
            worst * 1e3
        );
        println!(
            "check: vertices' vertical distance RMS {:.2} mm max {:.2} mm (report's vertices max {:.2} mm)",
            vrms * 1e3,
            vmax * 1e3,
            report_vmax * 1e3
        );
        let travel = scene.module.travel();
        let mut outside = 0;
        let mut settings = Vec::new();
        for reading in &inv.frame.edges {
            match reading {
                Some(Reading::Bands {
                    outer,
                    inner: Some(inner),
                }) => {
                    for e in outer.iter().chain(inner) {
                        if !(e.is_finite() && (-1e-12..=travel + 1e-12).contains(e)) {
                            outside += 1;
                        }
                    }
                    settings.push(BandExtensions {
                        outer_a: outer[0],
                        inner_a: inner[0],
                        outer_b: outer[1],
                        inner_b: inner[1],
                    });
                }
                other => {
                    println!("frame: an edge's reading is {other:?}");
                    settings.push(BandExtensions::uniform(0.0));
                }
            }
        }
        let lengths_out = inv
            .geometry
            .members
            .iter()
            .filter(|m| {
                let l: f64 = m
                    .windows(2)
                    .map(|w| {
                        ((w[1][0] - w[0][0]).powi(2)
                            + (w[1][1] - w[0][1]).powi(2)
                            + (w[1][2] - w[0][2]).powi(2))
                        .sqrt()
                    })
                    .sum();
                l < scene.module.min_length - 1e-3 || l > scene.module.max_length + 1e-3
            })
            .count();
        println!(
            "frame: {outside} extensions outside [0, {travel}] m; prediction: {lengths_out} members outside the length range by more than 1 mm"
        );
        // Round trip through the truth.
        let ts = truth_scene(&scene);
        let mut sim = match TruthSim::new(&ts, &PhysicsOptions::default()) {
            Ok(s) => s,
            Err(e) => {
                println!("truth: {e}");
                continue;
            }
        };
        let sol = match sim.set_extensions(&settings) {
            Ok(s) => s,
            Err(e) => {
                println!("truth: {e}");
                continue;
            }
        };
        let truth: Vec<[f64; 3]> = sol.vertices.iter().map(|v| v.centre).collect();
        let tv: Vec<f64> = truth.iter().map(|p| (p[2] - f(p[0], p[1])).abs()).collect();
        let (tp_rms, tp_max) = apart(&truth, &inv.geometry.vertices);
        let nearest = |p: &[f64; 3]| {
            samples
                .positions
                .iter()
                .map(|q| {
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min)
        };
        let built: Vec<f64> = truth.iter().map(nearest).collect();
        let rms_of = |d: &[f64]| (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        println!(
            "built (the truth) against the target: vertices' distance to the nearest 2 cm sample RMS {:.2} mm max {:.2} mm; the report's vertices RMS {:.2} mm max {:.2} mm",
            rms_of(&built) * 1e3,
            built.iter().copied().fold(0.0, f64::max) * 1e3,
            rms_of(&r.vertices) * 1e3,
            report_vmax * 1e3
        );
        println!(
            "truth: converged {} ({:.1e} N); vertical distance to target RMS {:.2} mm max {:.2} mm; from the prediction RMS {:.2} mm max {:.2} mm",
            sol.converged,
            sol.residual_force,
            (tv.iter().map(|x| x * x).sum::<f64>() / tv.len() as f64).sqrt() * 1e3,
            tv.iter().copied().fold(0.0, f64::max) * 1e3,
            tp_rms * 1e3,
            tp_max * 1e3
        );
        let readings = read_sensors(&settings, &LadderNoise::default(), 7).expect("readings");
        let frame = frame_of(&readings, false, 0.0);
        let state = TruthState {
            vertices: truth.clone(),
            settings: settings.clone(),
            exact: frame_of(&readings, true, 0.0),
            quantised: frame.clone(),
            converged: sol.converged,
            residual_force: sol.residual_force,
            polylines: sol
                .centrelines
                .iter()
                .map(|c| model_joints(c))
                .collect::<Option<Vec<_>>>()
                .unwrap_or_default(),
        };
        let sc = Scenario {
            name: name.to_string(),
            description: String::new(),
            scene: scene.clone(),
            shape: Vec::new(),
            anchor_falloff: 0.0,
            quick: false,
            dr: false,
            peer: false,
            load: None,
        };
        let gt = GroundTruth {
            before: state.clone(),
            state,
            seconds: 0.0,
        };
        match baselines(&sc, &gt) {
            Ok(b) => println!(
                "truth's readings: floor {:.2} mm, model error {:.2} mm RMS ({:.2} max), references converged {}",
                b.floor_mm, b.model_rms_mm, b.model_max_mm, b.references_converged
            ),
            Err(e) => println!("baselines: {e}"),
        }
        match Reconstructor::new(scene.clone()).solve(&frame, &Options::default()) {
            Ok(g) => {
                let (rms, max) = apart(&g.vertices, &truth);
                println!(
                    "reconstruction of the truth's 2 mm readings: {} its, converged {}, RMS {:.2} mm max {:.2} mm from the truth; warnings: {:?}",
                    g.iterations,
                    g.converged,
                    rms * 1e3,
                    max * 1e3,
                    g.warnings
                );
            }
            Err(e) => println!("reconstruction: error: {e}"),
        }
    }
}
