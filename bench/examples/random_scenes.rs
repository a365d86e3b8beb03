//! The reconstruction on scenes nobody tuned it on: random framed grids sculpted into random
//! shapes, against the rod ground truth, with the quantisation floor and the model error of
//! each (`docs/bench.md`, "Random scenes").
//!
//! `cargo run --release -p meshtwin-bench --example random_scenes -- [COUNT] [FIRST_SEED]`
//!
//! Each seed draws a grid (3 to 7 vertex rows and columns, 0.26 to 0.45 m apart, framed on one
//! to four sides), and a shape of one or two terms (bumps and dents, plateaus, waves, saddles)
//! scaled to stay within what the modules reach and fading out toward the frame; the ground truth is simulated as `meshtwin
//! bench` makes it (95 % then 100 % of the shape, the ladders' 2 mm readings) and kept in
//! `meshtwin-random-cache/` in the system's temporary directory. Per scene it prints the floor
//! and model error (as the bench measures them), the fast solver's full pipeline cold and warm
//! (from a checkpoint after the 95 % frame, as a stream) with iterations, whether it
//! converged, wall time, RMS and largest error against the truth, the error over the floor,
//! and the warnings the geometry carries. A scene whose truth cannot be simulated (a shape the
//! modules cannot take) is reported and skipped. Nothing here is asserted: it measures.
//!
//! `FROM_TRUTH=1` also prints, after the table, a second one that asks whether a scene's
//! failure is its start: the 2 mm frame solved from the truth's own shape (its vertices and
//! member centrelines, as the bench's references) beside the cold solve, each with whether it
//! converged, its iterations and its energy (the physical problem's as exported for the peer,
//! without the multiplier rounds' shifts: total and the length rows' share), and the two
//! answers' RMS distance.

mod common;

use std::time::Instant;

use meshtwin::generate::{Grid, Sides};
use meshtwin::{Options, Reconstructor};
use meshtwin_bench::Scenario;
use meshtwin_bench::run::{baselines, truth_start, vertex_error};
use meshtwin_bench::scenario::Term;
use meshtwin_bench::truth::ground_truth_cached;
use meshtwin_truth::PhysicsOptions;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Reproducible draws per seed (ChaCha8, as the ladder model's noise).
struct Draw(ChaCha8Rng);

impl Draw {
    fn new(seed: u64) -> Self {
        Draw(ChaCha8Rng::seed_from_u64(seed))
    }
    /// Uniform in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0.random_range(lo..hi)
    }
    /// Uniform integer in `lo..=hi`.
    fn int(&mut self, lo: usize, hi: usize) -> usize {
        self.0.random_range(lo..=hi)
    }
    /// +1 or -1, evenly.
    fn sign(&mut self) -> f64 {
        if self.0.random::<bool>() { 1.0 } else { -1.0 }
    }
}

/// One random scene: its grid, its frame and its shape. The grid's plane is `z = 0`, rows along
/// `y`; shapes displace along the normal (`Scenario::target`).
fn random_scenario(seed: u64) -> (Scenario, String) {
    let mut d = Draw::new(seed);
    let (rows, cols) = (d.int(3, 7), d.int(3, 7));
    let spacing = d.uniform(0.26, 0.45);
    let frames = ["tlr", "t", "b", "tb", "lr", "tblr", "l", "tl"];
    let anchored = frames[d.int(0, frames.len() - 1)];
    let sides = Sides {
        top: anchored.contains('t'),
        bottom: anchored.contains('b'),
        left: anchored.contains('l'),
        right: anchored.contains('r'),
    };
    let scene = Grid::new(rows, cols, spacing, sides)
        .build()
        .expect("a valid grid");
    let (w, h) = (spacing * (cols - 1) as f64, spacing * (rows - 1) as f64);
    let size = w.min(h);
    let mut shape = Vec::new();
    let mut kinds = Vec::new();
    for _ in 0..d.int(1, 2) {
        let centre = [d.uniform(0.2, 0.8) * w, d.uniform(0.2, 0.8) * h, 0.0];
        match d.int(0, 3) {
            0 => {
                let radius = d.uniform(0.2, 0.45) * size;
                let height = d.sign() * d.uniform(0.1, 0.3) * radius;
                kinds.push(format!("bump {:+.0} mm", height * 1e3));
                shape.push(Term::Bump {
                    centre,
                    radius,
                    height,
                });
            }
            1 => {
                let radius = d.uniform(0.1, 0.25) * size;
                let falloff = d.uniform(0.3, 0.6) * size;
                let height = d.sign() * d.uniform(0.05, 0.15) * falloff;
                kinds.push(format!("plateau {:+.0} mm", height * 1e3));
                shape.push(Term::Plateau {
                    centre,
                    radius,
                    falloff,
                    height,
                    taper: [0.0; 3],
                });
            }
            2 => {
                let k = std::f64::consts::PI / d.uniform(0.6, 1.2) / size;
                let angle = d.uniform(0.0, std::f64::consts::PI);
                let amplitude = d.uniform(0.04, 0.1) / k;
                kinds.push(format!("wave {:.0} mm", amplitude * 1e3));
                shape.push(Term::Wave {
                    amplitude,
                    wave: [k * angle.cos(), k * angle.sin(), 0.0],
                    phase: d.uniform(0.0, std::f64::consts::TAU),
                });
            }
            _ => {
                let angle = d.uniform(0.0, std::f64::consts::PI);
                let amplitude = d.sign() * d.uniform(0.03, 0.08) * size;
                kinds.push(format!("saddle {:+.0} mm", amplitude * 1e3));
                shape.push(Term::Saddle {
                    centre,
                    u: [angle.cos(), angle.sin(), 0.0],
                    w: [-angle.sin(), angle.cos(), 0.0],
                    scale: 0.5 * size,
                    amplitude,
                });
            }
        }
    }
    // The shape fades out toward the frame, as the shipped scenarios' do (0.3 to 0.9 m):
    // without it a shape steps at the anchors, which no mesh can follow.
    let anchor_falloff = d.uniform(0.3, 0.9);
    let name = format!("random-{seed}");
    let description = format!(
        "{rows}x{cols} at {:.0} mm framed {anchored}: {}, fading over {:.0} mm",
        spacing * 1e3,
        kinds.join(", "),
        anchor_falloff * 1e3
    );
    (
        Scenario {
            name,
            description: description.clone(),
            scene,
            shape,
            anchor_falloff,
            quick: false,
            dr: false,
            peer: false,
            load: None,
        },
        description,
    )
}

fn main() {
    common::trace_from_env();
    let args: Vec<u64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("COUNT and FIRST_SEED are integers"))
        .collect();
    let count = args.first().copied().unwrap_or(12);
    let first = args.get(1).copied().unwrap_or(0);
    let dir = std::env::temp_dir().join("meshtwin-random-cache");
    // `TRUTH_ITERATIONS=N`: the simulator's Newton budget per equilibrium solve (default its
    // own, 200).
    let mut physics = PhysicsOptions::default();
    if let Some(n) = std::env::var("TRUTH_ITERATIONS")
        .ok()
        .and_then(|s| s.parse().ok())
    {
        physics.solver.max_iterations = n;
    }
    println!(
        "| seed | scene | modules | truth | floor mm | model mm | cold: its, conv, ms, RMS / max mm, x floor | warm: its, conv, ms, RMS mm, x floor | warnings |"
    );
    println!("| ---: | --- | ---: | --- | ---: | ---: | --- | --- | --- |");
    let from_truth = std::env::var("FROM_TRUTH").is_ok_and(|v| v == "1");
    let mut start_rows = Vec::new();
    for seed in first..first + count {
        let (sc, description) = random_scenario(seed);
        let modules = sc.scene.edge_count();
        let (gt, _) = match ground_truth_cached(&sc, &physics, Some(&dir)) {
            Ok(t) => t,
            Err(e) => {
                println!(
                    "| {seed} | {description} | {modules} | not simulated: {e} | - | - | - | - | - |"
                );
                continue;
            }
        };
        let base = match baselines(&sc, &gt) {
            Ok(b) => b,
            Err(e) => {
                println!(
                    "| {seed} | {description} | {modules} | baselines failed: {e} | - | - | - | - | - |"
                );
                continue;
            }
        };
        let options = Options::default();
        let frame = &gt.state.quantised;
        let t = Instant::now();
        let cold = Reconstructor::new(sc.scene.clone()).solve(frame, &options);
        let cold_s = t.elapsed().as_secs_f64();
        let mut r = Reconstructor::new(sc.scene.clone());
        let warmed = r
            .solve(&gt.before.quantised, &options)
            .map(|_| r.checkpoint());
        let warm = warmed.and_then(|c| {
            r.restore(&c)?;
            let t = Instant::now();
            let g = r.solve(frame, &options)?;
            Ok((g, t.elapsed().as_secs_f64()))
        });
        let floor = base.floor_mm.max(1e-9);
        let (cold_cell, mut warnings) = match &cold {
            Ok(g) => {
                let (rms, max) = vertex_error(&sc, &g.vertices, &gt.state.vertices);
                (
                    format!(
                        "{}, {}, {:.1}, {:.2} / {:.2}, {:.2}",
                        g.iterations,
                        if g.converged { "yes" } else { "**no**" },
                        cold_s * 1e3,
                        rms * 1e3,
                        max * 1e3,
                        rms * 1e3 / floor
                    ),
                    g.warnings.clone(),
                )
            }
            Err(e) => (format!("error: {e}"), Vec::new()),
        };
        let warm_cell = match &warm {
            Ok((g, s)) => {
                let (rms, _) = vertex_error(&sc, &g.vertices, &gt.state.vertices);
                warnings.extend(g.warnings.iter().map(|w| format!("warm: {w}")));
                format!(
                    "{}, {}, {:.1}, {:.2}, {:.2}",
                    g.iterations,
                    if g.converged { "yes" } else { "**no**" },
                    s * 1e3,
                    rms * 1e3,
                    rms * 1e3 / floor
                )
            }
            Err(e) => format!("error: {e}"),
        };
        warnings.dedup();
        if from_truth {
            start_rows.push(start_row(seed, &sc, &gt, &options, cold.as_ref().ok()));
        }
        println!(
            "| {seed} | {description} | {modules} | {} | {:.2} | {:.2} | {cold_cell} | {warm_cell} | {} |",
            if gt.state.converged {
                format!("converged, {:.0} mm from the start", base.start_rms_mm)
            } else {
                format!(
                    "**not converged** ({:.1e} N), {:.0} mm from the start",
                    gt.state.residual_force, base.start_rms_mm
                )
            },
            base.floor_mm,
            base.model_rms_mm,
            if warnings.is_empty() {
                "-".to_string()
            } else {
                warnings.join("; ")
            }
        );
    }
    if from_truth {
        println!();
        println!(
            "| seed | from the truth: conv, its, energy J (lengths J) | cold: conv, its, energy J (lengths J) | apart, RMS mm |"
        );
        println!("| ---: | --- | --- | ---: |");
        for row in start_rows {
            println!("{row}");
        }
    }
}

/// One row of the `FROM_TRUTH` table: the 2 mm frame solved from the truth's shape beside the
/// cold solve `cold` (`None` when it failed).
fn start_row(
    seed: u64,
    sc: &Scenario,
    gt: &meshtwin_bench::truth::GroundTruth,
    options: &Options,
    cold: Option<&meshtwin::Geometry>,
) -> String {
    // Energies of the physical problem (the refinement problem as exported for the peer: no
    // multiplier shifts, which differ between the two solves' histories), total and its
    // distance goals (the length rows), at each answer.
    let energies = |g: &meshtwin::Geometry| -> Option<(f64, f64)> {
        let mut r = Reconstructor::new(sc.scene.clone());
        r.warm_start_from(g, meshtwin::Variant::Full).ok()?;
        let q = r.refinement_problem(&gt.state.quantised, options).ok()?;
        let total = q.energy_at(&q.particles)?;
        let mut d = q.clone();
        d.goals
            .retain(|g| matches!(g, meshtwin::solve::export::ExportedGoal::Distance { .. }));
        Some((total, d.energy_at(&d.particles)?))
    };
    let cell = |g: &meshtwin::Geometry| {
        let (total, lengths) = energies(g).unwrap_or((f64::NAN, f64::NAN));
        format!(
            "{}, {}, {total:.4} ({lengths:.4})",
            if g.converged { "yes" } else { "**no**" },
            g.iterations
        )
    };
    let Some(start) = truth_start(sc, &gt.state) else {
        return format!("| {seed} | no polylines in the cached truth | - | - |");
    };
    let mut r = Reconstructor::new(sc.scene.clone());
    if let Err(e) = r.warm_start_from(&start, meshtwin::Variant::Full) {
        return format!("| {seed} | the truth's shape is no start: {e} | - | - |");
    }
    match (r.solve(&gt.state.quantised, options), cold) {
        (Ok(t), Some(c)) => {
            let (apart, _) = vertex_error(sc, &t.vertices, &c.vertices);
            format!(
                "| {seed} | {} | {} | {:.1} |",
                cell(&t),
                cell(c),
                apart * 1e3
            )
        }
        (Ok(t), None) => format!("| {seed} | {} | failed | - |", cell(&t)),
        (Err(e), _) => format!("| {seed} | error: {e} | - | - |"),
    }
}
