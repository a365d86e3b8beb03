//! The reconstruction on scenes and shapes outside the shipped scenarios (a dome, a steep
//! hyperbolic paraboloid held at its corners, a twisted cantilever strip, a plan with a hole,
//! members near both ends of the module's range, a sheet held at three vertices, a vertex of
//! valence 3 and one of valence 5), each against the rod ground truth.
//!
//! `cargo run --release -p meshtwin-bench --example new_scenes -- [NAME-FILTER,...]` (the scenes
//! whose name contains one of the comma-separated texts; all by default)
//!
//! Per scene: the truth is simulated as `meshtwin bench` makes it (the band settings for 95 %
//! then 100 % of the shape, each solved from the last, read through the ladders' 2 mm cells);
//! then the floor and the model error ([`meshtwin_bench::run::baselines`]), a cold
//! reconstruction of the 2 mm frame with the default options (iterations, converged, RMS and
//! largest error against the truth, the error over the floor, its warnings), and, with
//! `Options::softest_mode`, how far the readings leave its softest motion undetermined.
//! Nothing is asserted: it measures. The truths are not cached.

use meshtwin::generate::{Grid, Sides};
use meshtwin::module::ModuleParams;
use meshtwin::scene::Sensors;
use meshtwin::{Options, Reconstructor, Scene};
use meshtwin_bench::Scenario;
use meshtwin_bench::run::{baselines, vertex_error};
use meshtwin_bench::truth::{GroundTruth, simulate_settings, truth_scene};
use meshtwin_truth::{PhysicsOptions, settings_for_shape};

/// A sculpted target: the vertex positions of a scene at progress `t`.
type Target = Box<dyn Fn(&Scene, f64) -> Vec<[f64; 3]>>;

/// A probe: a scene and its sculpted target at progress `t` (vertex positions; anchors stay).
struct Probe {
    name: &'static str,
    scene: Scene,
    target: Target,
}

/// Moves every free vertex of `scene` by `f(p) * t` along z (the grids here are flat in z = 0).
fn along_z(f: impl Fn([f64; 3]) -> f64 + 'static) -> Target {
    Box::new(move |s: &Scene, t: f64| {
        s.vertices
            .iter()
            .enumerate()
            .map(|(v, &p)| {
                if s.is_anchor(v) {
                    p
                } else {
                    [p[0], p[1], p[2] + t * f(p)]
                }
            })
            .collect()
    })
}

/// A grid scene from vertex coordinates `xs` x `ys`, faces between them except those listed in
/// `holes` (face row, face column); vertices on no face are left out; `anchor(i, j)` picks the
/// anchors.
fn custom_grid(
    xs: &[f64],
    ys: &[f64],
    holes: &[(usize, usize)],
    anchor: impl Fn(usize, usize) -> bool,
) -> Scene {
    let (r, c) = (ys.len(), xs.len());
    let mut faces = Vec::new();
    let mut used = vec![false; r * c];
    for i in 0..r - 1 {
        for j in 0..c - 1 {
            if holes.contains(&(i, j)) {
                continue;
            }
            let f = [
                i * c + j,
                i * c + j + 1,
                (i + 1) * c + j + 1,
                (i + 1) * c + j,
            ];
            for &v in &f {
                used[v] = true;
            }
            faces.push(f);
        }
    }
    let mut index = vec![usize::MAX; r * c];
    let mut vertices = Vec::new();
    let mut anchors = Vec::new();
    for i in 0..r {
        for j in 0..c {
            if used[i * c + j] {
                index[i * c + j] = vertices.len();
                if anchor(i, j) {
                    anchors.push(vertices.len());
                }
                vertices.push([xs[j], ys[i], 0.0]);
            }
        }
    }
    let faces: Vec<[usize; 4]> = faces.iter().map(|f| f.map(|v| index[v])).collect();
    Scene::new(
        vertices,
        None,
        &faces,
        anchors,
        Sensors::OuterInner,
        ModuleParams::default(),
    )
    .expect("a valid custom grid")
}

fn grid(rows: usize, cols: usize, spacing: f64, sides: Sides) -> Scene {
    Grid::new(rows, cols, spacing, sides)
        .build()
        .expect("a valid grid")
}

/// Smoothstep of the distance to the rectangle's border, 0 on it, 1 from `w` inside.
fn fade(p: [f64; 3], x: [f64; 2], y: [f64; 2], w: f64) -> f64 {
    let d = (p[0] - x[0])
        .min(x[1] - p[0])
        .min(p[1] - y[0])
        .min(y[1] - p[1]);
    let t = (d / w).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

fn probes() -> Vec<Probe> {
    let mut out = Vec::new();
    // A dome over a square frame: a spherical cap of radius 4 m (0.29 m high) over the 2.1 m square, cut to
    // zero at the frame (which holds the cylinders flat, so it fades in over 0.35 m).
    let s = 0.35;
    out.push(Probe {
        name: "dome-7x7-framed",
        scene: grid(7, 7, s, Sides::ALL),
        target: along_z(|p| {
            let (cx, cy, r) = (1.05, 1.05, 4.0);
            let d2 = (p[0] - cx).powi(2) + (p[1] - cy).powi(2);
            ((r * r - d2).sqrt() - (r * r - 2.0 * 1.05f64.powi(2)).sqrt())
                * fade(p, [0.0, 2.1], [0.0, 2.1], 0.35)
        }),
    });
    // A steep hyperbolic paraboloid z = k (x - c)(y - c) on a 6 x 6 grid held at its four
    // corners only: the corners stay in the plane, the rest rises and falls +-0.3 m.
    out.push(Probe {
        name: "hypar-6x6-corners",
        scene: custom_grid(
            &[0.0, 0.3, 0.6, 0.9, 1.2, 1.5],
            &[0.0, 0.3, 0.6, 0.9, 1.2, 1.5],
            &[],
            |i, j| (i == 0 || i == 5) && (j == 0 || j == 5),
        ),
        target: along_z(|p| 0.5 * (p[0] - 0.75) * (p[1] - 0.75)),
    });
    // The same hypar framed on all sides is not a shape the frame allows; framed on the left
    // and right it is a twisted sheet held along two straight sides.
    out.push(Probe {
        name: "hypar-6x6-lr",
        scene: grid(
            6,
            6,
            0.3,
            Sides {
                left: true,
                right: true,
                ..Sides::default()
            },
        ),
        target: along_z(|p| {
            0.4 * (p[0] - 0.75) * (p[1] - 0.75) * fade(p, [0.0, 1.5], [-1.0, 2.5], 0.3)
        }),
    });
    // A twisted strip: 2 x 10, held at its left end (two vertices), twisting linearly along
    // its length to 30 degrees at the tip.
    out.push(Probe {
        name: "twisted-strip-2x10",
        scene: grid(
            2,
            10,
            0.3,
            Sides {
                left: true,
                ..Sides::default()
            },
        ),
        target: along_z(|p| (p[0] / 2.7 * 0.52).tan() * (p[1] - 0.15)),
    });
    // A 3 x 10 strip held at both ends, bowed upward.
    out.push(Probe {
        name: "strip-3x10-ends-bow",
        scene: grid(
            3,
            10,
            0.3,
            Sides {
                left: true,
                right: true,
                ..Sides::default()
            },
        ),
        target: along_z(|p| 0.25 * (std::f64::consts::PI * p[0] / 2.7).sin().powi(2)),
    });
    // A ring-shaped plan: 7 x 7 with the central 2 x 2 faces left out, framed outside, a bump
    // around the hole.
    out.push(Probe {
        name: "ring-7x7-hole",
        scene: custom_grid(
            &[0.0, 0.3, 0.6, 0.9, 1.2, 1.5, 1.8],
            &[0.0, 0.3, 0.6, 0.9, 1.2, 1.5, 1.8],
            &[(2, 2), (2, 3), (3, 2), (3, 3)],
            |i, j| i == 0 || j == 0 || i == 6 || j == 6,
        ),
        target: along_z(|p| 0.12 * fade(p, [0.0, 1.8], [0.0, 1.8], 0.5)),
    });
    // An L-shaped plan: 7 x 7 with the top-right 3 x 3 faces left out, framed on its left and
    // bottom sides, a bump in the corner of the L.
    let l_holes: Vec<(usize, usize)> = (3..6).flat_map(|i| (3..6).map(move |j| (i, j))).collect();
    out.push(Probe {
        name: "l-plan-7x7",
        scene: custom_grid(
            &[0.0, 0.3, 0.6, 0.9, 1.2, 1.5, 1.8],
            &[0.0, 0.3, 0.6, 0.9, 1.2, 1.5, 1.8],
            &l_holes,
            |i, j| i == 0 || j == 0,
        ),
        target: along_z(|p| {
            0.12 * (-((p[0] - 0.7).powi(2) + (p[1] - 0.7).powi(2)) / (2.0 * 0.3f64.powi(2))).exp()
        }),
    });
    // Members near both ends of the range: columns alternately 23 and 54 cm apart, rows 30 cm,
    // framed on all sides, a bump.
    let xs: Vec<f64> = [0.0, 0.23, 0.77, 1.0, 1.54, 1.77].into_iter().collect();
    out.push(Probe {
        name: "mixed-23-54cm",
        scene: custom_grid(&xs, &[0.0, 0.3, 0.6, 0.9, 1.2], &[], |i, j| {
            i == 0 || i == 4 || j == 0 || j == 5
        }),
        target: along_z(|p| {
            0.1 * (-((p[0] - 0.885).powi(2) + (p[1] - 0.6).powi(2)) / (2.0 * 0.3f64.powi(2))).exp()
        }),
    });
    // A 5 x 5 sheet held at three corners only, a bump.
    out.push(Probe {
        name: "three-anchors-5x5",
        scene: custom_grid(
            &[0.0, 0.3, 0.6, 0.9, 1.2],
            &[0.0, 0.3, 0.6, 0.9, 1.2],
            &[],
            |i, j| (i, j) == (0, 0) || (i, j) == (0, 4) || (i, j) == (4, 0),
        ),
        target: along_z(|p| {
            0.1 * (-((p[0] - 0.6).powi(2) + (p[1] - 0.6).powi(2)) / (2.0 * 0.3f64.powi(2))).exp()
        }),
    });
    // Two anchors: a 4 x 4 sheet held at two adjacent corners.
    out.push(Probe {
        name: "two-anchors-4x4",
        scene: custom_grid(&[0.0, 0.3, 0.6, 0.9], &[0.0, 0.3, 0.6, 0.9], &[], |i, j| {
            i == 0 && (j == 0 || j == 3)
        }),
        target: along_z(|p| 0.1 * (p[1] / 0.9).powi(2)),
    });
    // Irregular vertices: a centre of valence 3 (a hexagon split into three quads), and one of
    // valence 5 (a decagon split into five), each in a ring of quads anchored outside.
    out.push(irregular("valence3-hexagon", 3, 0.3, 1.85));
    out.push(irregular("valence5-decagon", 5, 0.4, 1.6));
    out
}

/// A patch of `k` quads around a centre of valence `k`: its boundary has `2k` vertices on a
/// circle of radius `r` (the even ones joined to the centre), and a ring of `2k` quads joins it
/// to `2k` anchored vertices at `factor * r` (the ring's outer sides are the rigid frame).
fn irregular(name: &'static str, k: usize, r: f64, factor: f64) -> Probe {
    let n = 2 * k;
    let mut vertices = vec![[0.0, 0.0, 0.0]];
    for j in 0..n {
        let a = std::f64::consts::TAU * j as f64 / n as f64;
        vertices.push([r * a.cos(), r * a.sin(), 0.0]);
    }
    for j in 0..n {
        let a = std::f64::consts::TAU * j as f64 / n as f64;
        vertices.push([factor * r * a.cos(), factor * r * a.sin(), 0.0]);
    }
    let b = |j: usize| 1 + j % n;
    let o = |j: usize| 1 + n + j % n;
    let mut faces = Vec::new();
    for i in 0..k {
        faces.push([0, b(2 * i), b(2 * i + 1), b(2 * i + 2)]);
    }
    for j in 0..n {
        faces.push([b(j), o(j), o(j + 1), b(j + 1)]);
    }
    let mut edges = Vec::new();
    for i in 0..k {
        edges.push([0, b(2 * i)]);
    }
    for j in 0..n {
        edges.push([b(j), b(j + 1)]);
        edges.push([b(j), o(j)]);
    }
    let scene = Scene::new(
        vertices,
        Some(&edges),
        &faces,
        (1 + n..1 + 2 * n).collect(),
        Sensors::OuterInner,
        ModuleParams::default(),
    )
    .expect("a valid irregular patch");
    Probe {
        name,
        scene,
        target: along_z(|p| 0.08 * (-(p[0] * p[0] + p[1] * p[1]) / (2.0 * 0.25f64.powi(2))).exp()),
    }
}

fn simulate(probe: &Probe) -> Result<GroundTruth, String> {
    let ts = truth_scene(&probe.scene);
    let settings = |t: f64| {
        settings_for_shape(&ts, &(probe.target)(&probe.scene, t))
            .map_err(|e| format!("settings: {e}"))
    };
    let pair = [settings(0.95)?, settings(1.0)?];
    simulate_settings(probe.name, &ts, pair, &PhysicsOptions::default()).map_err(|e| e.to_string())
}

fn main() {
    let filter = std::env::args().nth(1).unwrap_or_default();
    println!(
        "| scene | modules | truth | floor mm | model mm | cold: its, conv, RMS / max mm, x floor | warnings | softest: undetermined mm |"
    );
    println!("| --- | ---: | --- | ---: | ---: | --- | --- | --- |");
    for probe in probes() {
        if !filter.split(',').any(|f| probe.name.contains(f)) {
            continue;
        }
        let modules = probe.scene.edge_count();
        let sc = Scenario {
            name: probe.name.to_string(),
            description: String::new(),
            scene: probe.scene.clone(),
            shape: Vec::new(),
            anchor_falloff: 0.0,
            quick: false,
            dr: false,
            peer: false,
            load: None,
        };
        let gt = match simulate(&probe) {
            Ok(g) => g,
            Err(e) => {
                println!(
                    "| {} | {modules} | not simulated: {e} | | | | | |",
                    probe.name
                );
                continue;
            }
        };
        let truth_cell = format!(
            "{} ({:.1e} N, {:.0} s)",
            if gt.state.converged {
                "converged"
            } else {
                "**not converged**"
            },
            gt.state.residual_force,
            gt.seconds
        );
        let (floor, model) = match baselines(&sc, &gt) {
            Ok(b) => (b.floor_mm, b.model_rms_mm),
            Err(e) => {
                println!(
                    "| {} | {modules} | {truth_cell} | baselines: {e} | | | | |",
                    probe.name
                );
                (f64::NAN, f64::NAN)
            }
        };
        let frame = &gt.state.quantised;
        let cold = Reconstructor::new(probe.scene.clone()).solve(frame, &Options::default());
        if std::env::var("RESIDUALS").is_ok_and(|v| v == "1") {
            let terms = |g: &meshtwin::Geometry| {
                g.residuals
                    .terms
                    .iter()
                    .map(|(k, t)| {
                        format!("{k} rms {:.2e} max {:.2e} E {:.2e}", t.rms, t.max, t.energy)
                    })
                    .collect::<Vec<_>>()
                    .join("; ")
            };
            if let Ok(g) = &cold {
                println!("  cold: {}", terms(g));
            }
            if let Some(start) = meshtwin_bench::run::truth_start(&sc, &gt.state) {
                let mut r = Reconstructor::new(probe.scene.clone());
                if r.warm_start_from(&start, meshtwin::Variant::Full).is_ok()
                    && let Ok(g) = r.solve(frame, &Options::default())
                {
                    let (rms, _) = vertex_error(&sc, &g.vertices, &gt.state.vertices);
                    println!("  from the truth ({:.1} mm): {}", rms * 1e3, terms(&g));
                }
            }
        }
        let (cell, warnings) = match &cold {
            Ok(g) => {
                let (rms, max) = vertex_error(&sc, &g.vertices, &gt.state.vertices);
                let finite = g.vertices.iter().flatten().all(|c| c.is_finite());
                (
                    format!(
                        "{}, {}, {:.2} / {:.2}, {:.1}{}",
                        g.iterations,
                        if g.converged { "yes" } else { "**no**" },
                        rms * 1e3,
                        max * 1e3,
                        rms * 1e3 / floor.max(1e-9),
                        if finite { "" } else { " **NON-FINITE**" }
                    ),
                    if g.warnings.is_empty() {
                        "-".to_string()
                    } else {
                        g.warnings.join("; ")
                    },
                )
            }
            Err(e) => (format!("error: {e}"), "-".into()),
        };
        let soft = Reconstructor::new(probe.scene.clone()).solve(
            frame,
            &Options {
                softest_mode: true,
                ..Options::default()
            },
        );
        let soft_cell = match &soft {
            Ok(g) => match &g.residuals.softest_mode {
                Some(m) => format!(
                    "{} per cell, quantisation {} (vertex {}, {:.3e} J/m^2): {}",
                    m.undetermined_mm
                        .map_or("unseen".to_string(), |u| format!("{u:.1}")),
                    m.quantisation_mm
                        .map_or("-".to_string(), |u| format!("{u:.1}")),
                    m.largest_vertex,
                    m.stiffness,
                    if m.warning().is_some() {
                        "warned"
                    } else {
                        "not warned"
                    }
                ),
                None => "none".into(),
            },
            Err(e) => format!("error: {e}"),
        };
        println!(
            "| {} | {modules} | {truth_cell} | {floor:.2} | {model:.2} | {cell} | {warnings} | {soft_cell} |",
            probe.name
        );
    }
}
