//! Where the reconstruction model departs from the rod ground truth, per span and per goal.
//!
//! For each scenario named on the command line (`wall`, `bench`, ... from
//! `examples/scenes/`, or `netN`: an N x N net framed on the top and both sides with a bump in
//! its lower middle), the ground truth is simulated as `meshtwin bench` does (95 % then 100 %
//! of the shape) and cached in the system's temporary directory. It prints:
//!
//! - per span, the truth's turning between its clamps (the cylinder's radial direction to the
//!   guide axis) against the band differential's `(e_o - e_i)/d`, and how far the outer and
//!   inner bands bow apart at mid-span (`SPANS=1` lists every span);
//! - the span chords of the truth's six-point polyline against the sensed arc lengths;
//! - the span chords (clamp to guide end) against the sensed arc, its chord at the sensed
//!   turning, and the arc less half the band spacing times the turning the clamps miss
//!   (`|truth - sensed|`: the bowed band's excess), from exact and from 2 mm readings;
//! - the refinement's energy per goal kind at the truth, the bend rows' in-plane and lateral
//!   parts apart (exact readings, and "oracle" readings
//!   made of the truth's own span arc lengths and turnings), and where the full pipeline goes
//!   when it starts from the truth;
//! - the coarse and full pipelines from the scene's start, for exact, 2 mm and oracle
//!   readings: RMS and largest error over the free vertices (`VERT=1`: per vertex,
//!   `TERMS=1`: residuals per term, `MAXIT=N`: the iteration budget, `SEG=N`: only the full
//!   pipeline with N pieces per span, `TURN=x`: the span turning rows' transition angle, rad,
//!   0 for none; `ORACLE_CHORD=1`: the oracle's span lengths are the truth's span chords
//!   instead of its bands' mean arc; `RUST_LOG=meshtwin=trace`: the solvers' steps on stderr).
//!
//! `cargo run --release -p meshtwin-bench --example model_diag -- wall net4`
mod common;

use meshtwin::generate::{Grid, Sides};
use meshtwin::{Frame, Options, Reading, Reconstructor, Variant};
use meshtwin_bench::Scenario;
use meshtwin_bench::scenario::Term;
use meshtwin_bench::truth::{frame_of, truth_scene};
use meshtwin_truth::{
    BandExtensions, LadderNoise, PhysicsOptions, TruthSim, TruthSolution, read_sensors,
    settings_for_shape,
};
use nalgebra::Vector3;

type V3 = Vector3<f64>;
/// `sin x / x`, 1 at 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-9 { 1.0 } else { x.sin() / x }
}

fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

fn scenario(arg: &str) -> Scenario {
    if arg.starts_with("net") && !arg.ends_with(".json") {
        // netN: N x N framed top and sides, a bump in the middle
        let n: usize = arg[3..].parse().unwrap();
        let scene = Grid::new(n, n, 0.3, Sides::WALL).build().unwrap();
        let c = 0.3 * (n - 1) as f64 / 2.0;
        return Scenario {
            name: arg.to_string(),
            description: String::new(),
            scene,
            shape: vec![Term::Bump {
                centre: [c, 0.3 * (n as f64 - 1.0) * 0.35, 0.0],
                radius: 0.15 * n as f64,
                height: 0.015 * n as f64,
            }],
            anchor_falloff: 0.0,
            quick: false,
            dr: false,
            peer: false,
            load: None,
        };
    }
    common::scenario(arg)
}

fn truth(sc: &Scenario) -> (Vec<BandExtensions>, TruthSolution) {
    let dir = std::env::temp_dir().join("meshtwin-truth-cache");
    let path = dir.join(format!("{}.json", sc.name));
    if let Ok(t) = std::fs::read_to_string(&path) {
        return serde_json::from_str(&t).unwrap();
    }
    let ts = truth_scene(&sc.scene);
    let mut sim = TruthSim::new(&ts, &PhysicsOptions::default()).unwrap();
    let mut out = None;
    for amount in [0.95, 1.0] {
        let s = settings_for_shape(&ts, &sc.target(amount)).unwrap();
        let sol = sim.set_extensions(&s).unwrap();
        out = Some((s, sol));
    }
    let out = out.unwrap();
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(&path, serde_json::to_string(&out).unwrap()).unwrap();
    out
}

fn err(sc: &Scenario, got: &[[f64; 3]], truth: &[[f64; 3]]) -> (f64, f64) {
    let d: Vec<f64> = (0..got.len())
        .filter(|&v| !sc.scene.is_anchor(v))
        .map(|v| (v3(got[v]) - v3(truth[v])).norm())
        .collect();
    let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    (rms * 1e3, d.iter().cloned().fold(0.0, f64::max) * 1e3)
}

/// Signed turn from tangent e1 to e2 about axis m.
fn turn(e1: V3, e2: V3, m: V3) -> f64 {
    m.dot(&e1.cross(&e2)).atan2(e1.dot(&e2))
}

fn main() {
    common::trace_from_env();
    let args: Vec<String> = std::env::args().skip(1).collect();
    for arg in &args {
        let mut sc = scenario(arg);
        let (settings, sol) = truth(&sc);
        let tv: Vec<[f64; 3]> = sol.vertices.iter().map(|v| v.centre).collect();
        let p = &sc.scene.module;
        let readings = read_sensors(&settings, &LadderNoise::default(), 7).unwrap();
        let exact = frame_of(&readings, true, 1.0);
        let quant = frame_of(&readings, false, 1.0);
        let topo = sc.scene.topology();
        // Per span: truth turning vs sensed.
        let mut dturn = Vec::new();
        let mut oracle_edges = Vec::new();
        let mut bow = Vec::new();
        let mut chord_gap: Vec<[f64; 5]> = Vec::new();
        for (e, edge) in topo.edges().iter().enumerate() {
            let [a, b] = edge.vertices;
            let na = v3(sol.vertices[a].axes[2]);
            let nb = v3(sol.vertices[b].axes[2]);
            let chord = v3(tv[b]) - v3(tv[a]);
            let m = (na + nb).cross(&chord).normalize();
            let bands = &sol.bands[e];
            let arc = |k: usize| -> f64 {
                bands[k]
                    .windows(2)
                    .map(|w| (v3(w[1]) - v3(w[0])).norm())
                    .sum()
            };
            // The centreline: centre a, side a's midline (clamp to guide end), five guide
            // points, side b's midline (guide end to clamp), centre b. Turning from the
            // cylinder's radial direction to the guide axis, and from it to cylinder b's.
            let cl = &sol.centrelines[e];
            let nc = cl.len();
            let seg = bands[0].len() - 1;
            let (ga, gb) = (1 + seg, seg + 7);
            let q = |k: usize| v3(cl[k]);
            let ta = turn(q(1) - q(0), q(gb) - q(ga), m);
            let tb = turn(q(gb) - q(ga), q(nc - 1) - q(nc - 2), m);
            let s = exact.edges[e].as_ref().unwrap().sensed(p);
            let t = s.turning.unwrap();
            dturn.push((ta - t[0], tb - t[1]));
            // Gap between the outer and inner band at mid-span.
            for (o, i) in [(0usize, 1usize), (2, 3)] {
                let k = bands[o].len() / 2;
                bow.push((v3(bands[o][k]) - v3(bands[i][k])).norm() - p.band_spacing);
            }
            // The span chords (clamp to guide end, straight) against what predicts them.
            let chords = [(q(ga) - q(1)).norm(), (q(nc - 2) - q(gb)).norm()];
            let sq = quant.edges[e].as_ref().unwrap().sensed(p);
            let tq = sq.turning.unwrap();
            for (k, (&chord, phi)) in chords.iter().zip([ta, tb]).enumerate() {
                let (l, theta) = (s.spans[k], t[k]);
                let bowed = l - 0.5 * p.band_spacing * (theta - phi).abs();
                let bowed_2mm = sq.spans[k] - 0.5 * p.band_spacing * (tq[k] - phi).abs();
                chord_gap.push([
                    chord - l,
                    chord - l * sinc(0.5 * theta),
                    chord - bowed,
                    chord - bowed * sinc(0.5 * phi),
                    chord - bowed_2mm,
                ]);
            }
            let spans = if std::env::var("ORACLE_CHORD").is_ok() {
                chords
            } else {
                [0.5 * (arc(0) + arc(1)), 0.5 * (arc(2) + arc(3))]
            };
            oracle_edges.push(Some(Reading::from_state(p, spans, [ta, tb], true)));
            if std::env::var("SPANS").is_ok() {
                println!(
                    "edge {e:3} [{a:3},{b:3}] anchors {}{} turn a truth {:+.4} sensed {:+.4} | b truth {:+.4} sensed {:+.4} | gap a {:+.1} b {:+.1} mm",
                    sc.scene.is_anchor(a) as u8,
                    sc.scene.is_anchor(b) as u8,
                    ta,
                    t[0],
                    tb,
                    t[1],
                    bow[bow.len() - 2] * 1e3,
                    bow[bow.len() - 1] * 1e3
                );
            }
        }
        let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
        let dt: Vec<f64> = dturn.iter().flat_map(|d| [d.0, d.1]).collect();
        println!(
            "== {}: {} modules, truth converged {}; turning truth-sensed rms {:.4} max {:.4} rad; band gap change rms {:.2} max {:.2} mm",
            sc.name,
            topo.edges().len(),
            sol.converged,
            rms(&dt),
            dt.iter().cloned().fold(0.0f64, |m, x| m.max(x.abs())),
            rms(&bow) * 1e3,
            bow.iter().cloned().fold(0.0f64, |m, x| m.max(x.abs())) * 1e3,
        );
        println!("start error {:.1} mm", err(&sc, &sc.scene.vertices, &tv).0);
        for (j, what) in [
            "the sensed arc",
            "the sensed arc's chord at the sensed turning",
            "the sensed arc less d/2 |truth turning - sensed|",
            "that, its chord at the truth turning",
            "the 2 mm readings' arc less d/2 |truth turning - their turning|",
        ]
        .iter()
        .enumerate()
        {
            let c: Vec<f64> = chord_gap.iter().map(|x| x[j]).collect();
            println!(
                "span chord minus {what}: mean {:+.3} rms {:.3} max {:.3} mm",
                c.iter().sum::<f64>() / c.len() as f64 * 1e3,
                rms(&c) * 1e3,
                c.iter().cloned().fold(0.0f64, |m, x| m.max(x.abs())) * 1e3
            );
        }
        let oracle = Frame::new(1.0, oracle_edges);
        if let Ok(seg) = std::env::var("SEG") {
            sc.scene.module.segments = seg.parse().unwrap();
            for (name, frame) in [("exact", &exact), ("oracle", &oracle)] {
                let g = meshtwin::reconstruct(&sc.scene, frame, &Options::default()).unwrap();
                let (rms, max) = err(&sc, &g.vertices, &tv);
                println!(
                    "SEG {seg} {name} full: rms {rms:.2} max {max:.2} mm conv {}",
                    g.converged
                );
            }
            continue;
        }
        // The truth as a six-point-polyline geometry.
        let truth_members: Vec<Vec<[f64; 3]>> = sol
            .centrelines
            .iter()
            .map(|cl| {
                let n = cl.len();
                let seg = (n - 9) / 2;
                vec![cl[0], cl[1], cl[1 + seg], cl[seg + 7], cl[n - 2], cl[n - 1]]
            })
            .collect();
        let truth_geom = meshtwin::Geometry {
            format: meshtwin::geometry::GEOMETRY_FORMAT.to_string(),
            vertices: tv.clone(),
            members: truth_members,
            converged: true,
            iterations: 0,
            seconds: 0.0,
            residuals: Default::default(),
            terms: vec![],
            warnings: vec![],
        };
        {
            let mut res = vec![Vec::new(); 5];
            for (e, m) in truth_geom.members.iter().enumerate() {
                let s = oracle.edges[e].as_ref().unwrap().sensed(p);
                let rest = [
                    p.vertex_radius,
                    s.spans[0],
                    p.guide_length,
                    s.spans[1],
                    p.vertex_radius,
                ];
                for k in 0..5 {
                    res[k].push(((v3(m[k + 1]) - v3(m[k])).norm() - rest[k]) * 1e3);
                }
            }
            for (k, r) in res.iter().enumerate() {
                println!(
                    "truth polyline segment {k} minus rest: mean {:.3} rms {:.3} min {:.3} mm",
                    r.iter().sum::<f64>() / r.len() as f64,
                    rms(r),
                    r.iter().cloned().fold(f64::INFINITY, f64::min)
                );
            }
        }
        for (name, frame) in [("exact", &exact), ("oracle", &oracle)] {
            let mut r = Reconstructor::new(recon_scene(&sc.scene));
            r.warm_start_from(&truth_geom, Variant::Full).unwrap();
            let prob = r.refinement_problem(frame, &Options::default()).unwrap();
            let mut line = format!("{name} energy at truth by goal kind:");
            for kind in ["distance", "bend", "turning", "coplanar", "anchor_plane"] {
                let mut q = prob.clone();
                q.goals.retain(|g| {
                    let k = serde_json::to_value(g).unwrap()["kind"]
                        .as_str()
                        .unwrap()
                        .to_string();
                    k == kind
                });
                line += &format!(
                    " {kind} {:.4e}",
                    q.energy_at(&q.particles).unwrap_or(f64::NAN)
                );
            }
            for (label, keep_plane) in [("bend in-plane", true), ("bend lateral", false)] {
                let mut q = prob.clone();
                q.goals.retain_mut(|g| match g {
                    meshtwin::solve::export::ExportedGoal::Bend {
                        weight,
                        lateral_weight,
                        ..
                    } => {
                        if keep_plane {
                            *lateral_weight = 0.0;
                        } else {
                            *weight = 0.0;
                        }
                        true
                    }
                    _ => false,
                });
                line += &format!(
                    " {label} {:.4e}",
                    q.energy_at(&q.particles).unwrap_or(f64::NAN)
                );
            }
            println!("{line}");
            let g = r.solve(frame, &Options::default()).unwrap();
            let (rms, max) = err(&sc, &g.vertices, &tv);
            println!(
                "{name} full from truth: rms {rms:.2} max {max:.2} mm conv {}",
                g.converged
            );
        }
        for (name, frame) in [("exact", &exact), ("quant", &quant), ("oracle", &oracle)] {
            for variant in [Variant::Coarse, Variant::Full] {
                let mut r = Reconstructor::new(recon_scene(&sc.scene));
                let g = r
                    .solve(
                        frame,
                        &Options {
                            variant,
                            max_iterations: std::env::var("MAXIT")
                                .ok()
                                .and_then(|v| v.parse().ok())
                                .unwrap_or(200),
                            ..Options::default()
                        },
                    )
                    .unwrap();
                let (rms, max) = err(&sc, &g.vertices, &tv);
                println!(
                    "{name:6} {variant:?}: rms {rms:.2} max {max:.2} mm conv {} it {} {:.1} ms",
                    g.converged,
                    g.iterations,
                    g.seconds * 1e3
                );
                if std::env::var("VERT").is_ok() && name == "exact" {
                    for (v, t) in tv.iter().enumerate() {
                        if sc.scene.is_anchor(v) {
                            continue;
                        }
                        let d = v3(g.vertices[v]) - v3(*t);
                        println!(
                            "   v{v:2} start {:?} truth z {:+.1} rec-truth [{:+.1} {:+.1} {:+.1}] mm",
                            sc.scene.vertices[v],
                            t[2] * 1e3,
                            d.x * 1e3,
                            d.y * 1e3,
                            d.z * 1e3
                        );
                    }
                }
                if std::env::var("TERMS").is_ok() {
                    for (k, t) in &g.residuals.terms {
                        println!("   {k}: {t:?}");
                    }
                }
            }
        }
    }
}

/// The scene the reconstructions run on: `TURN=x` sets the module's turning transition.
fn recon_scene(scene: &meshtwin::Scene) -> meshtwin::Scene {
    let mut s = scene.clone();
    if let Some(t) = std::env::var("TURN").ok().and_then(|v| v.parse().ok()) {
        s.module.turning_transition = t;
    }
    s
}
