//! The sweep: every solver, variant and start of one scenario over its iteration budgets, each
//! timed and compared with the ground truth.

use std::time::Instant;

use meshtwin::module::{MemberLayout, SegmentKind};
use meshtwin::{Checkpoint, Frame, Geometry, Options, Reconstructor, Solver, Variant};
use serde::{Deserialize, Serialize};

use crate::alloc;
use crate::error::{BenchError, Result};
use crate::scenario::Scenario;
use crate::truth::{GroundTruth, TruthState};

/// One measured reconstruction.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Run {
    /// The scenario's name.
    pub scenario: String,
    /// `"fast"`, `"dr"` or `"scipy"`.
    pub solver: String,
    /// `"coarse"` or `"full"`.
    pub variant: String,
    /// `"cold"` (from the scene's starting geometry) or `"warm"` (from the reconstruction of
    /// the previous sculpting step, as in a stream: the reconstructor's state after it,
    /// multipliers included).
    pub start: String,
    /// Iteration budget of each pass (for scipy, `max_nfev`); `None`: the solver's default.
    pub budget: Option<usize>,
    /// Iterations the solver reported (scipy: function evaluations).
    pub iterations: usize,
    /// Whether the solver reported convergence.
    pub converged: bool,
    /// Wall time of the reconstruction (median of the repeats), seconds.
    pub seconds: f64,
    /// RMS distance of the free vertices from the ground truth, mm.
    pub rms_mm: f64,
    /// Largest distance of a free vertex from the ground truth, mm.
    pub max_mm: f64,
    /// The scenario's sensor-quantisation floor, mm.
    pub floor_mm: f64,
}

/// How a sweep runs.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepOptions {
    /// Budgets of the fast solver.
    pub fast_budgets: Vec<usize>,
    /// Budgets of the dynamic-relaxation baseline.
    pub dr_budgets: Vec<usize>,
    /// Repeat a run until this much time is spent (at least once, at most `max_repeats`), and
    /// report the median.
    pub repeat_seconds: f64,
    /// Most repeats of one run.
    pub max_repeats: usize,
}

impl SweepOptions {
    /// The full sweep.
    pub fn full() -> Self {
        SweepOptions {
            fast_budgets: vec![1, 2, 3, 5, 8, 13, 21, 34, 55, 200],
            dr_budgets: vec![100, 300, 1_000, 3_000, 10_000, 30_000, 100_000, 300_000],
            repeat_seconds: 0.5,
            max_repeats: 15,
        }
    }

    /// The quick sweep (`meshtwin bench --quick`).
    pub fn quick() -> Self {
        SweepOptions {
            fast_budgets: vec![1, 2, 4, 8, 16, 200],
            dr_budgets: vec![1_000, 10_000, 50_000],
            repeat_seconds: 0.1,
            max_repeats: 5,
        }
    }
}

/// Distances of the free vertices of `got` from `truth`: (RMS, largest), metres.
pub fn vertex_error(scenario: &Scenario, got: &[[f64; 3]], truth: &[[f64; 3]]) -> (f64, f64) {
    let mut sum = 0.0;
    let mut max = 0.0f64;
    let mut n = 0usize;
    for (v, (p, q)) in got.iter().zip(truth).enumerate() {
        if scenario.scene.is_anchor(v) {
            continue;
        }
        let d = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        let d = if d.is_finite() { d } else { f64::MAX };
        sum += d * d;
        max = max.max(d);
        n += 1;
    }
    if n == 0 {
        return (0.0, 0.0);
    }
    ((sum / n as f64).sqrt(), max)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Per-scenario figures beside the runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Baselines {
    /// The quantisation floor: RMS distance between the reconstructions of the exact and of
    /// the 2 mm readings, both refined from the ground truth's shape (see [`baselines`];
    /// certified when [`Baselines::references_converged`]), mm.
    pub floor_mm: f64,
    /// The model error: the reconstruction of the exact readings against the ground truth,
    /// RMS mm (what no solver can remove: the reconstruction model's own simplification).
    pub model_rms_mm: f64,
    /// As `model_rms_mm`, the largest vertex, mm.
    pub model_max_mm: f64,
    /// The scene's starting geometry against the ground truth, RMS mm: the error of not
    /// reconstructing at all, the reference every reconstruction must beat.
    pub start_rms_mm: f64,
    /// Peak heap of a cold full reconstruction above what was held before it, bytes (`None`
    /// without the counting allocator).
    pub peak_bytes: Option<usize>,
    /// Whether both reference reconstructions (exact and 2 mm readings) converged: when not,
    /// the floor and the model error are measured from points the solver did not certify.
    #[serde(default = "yes")]
    pub references_converged: bool,
    /// Whether the references were refined from the truth's own shape (else cold solves from
    /// the scene's start: a truth cached without its member polylines).
    #[serde(default)]
    pub references_from_truth: bool,
}

/// Reports written before the field existed did not record it: read unflagged, as they were shown.
fn yes() -> bool {
    true
}

/// A reconstructor that has reconstructed `before` with `variant`, and the state it carries
/// to the next frame (its result, and the fast solver's multipliers), so that every repeat of
/// a warm run starts as the next frame of a stream does.
fn warmed(
    scenario: &Scenario,
    before: &Frame,
    variant: Variant,
) -> Result<(Reconstructor, Checkpoint)> {
    let mut r = Reconstructor::new(scenario.scene.clone());
    r.solve(
        before,
        &Options {
            variant,
            ..Options::default()
        },
    )
    .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
    let checkpoint = r.checkpoint();
    Ok((r, checkpoint))
}

/// The floor, the model error and the memory of one scenario.
///
/// The floor is meant as the error the 2 mm readings alone cause under a perfect solver, and
/// the model error as what the model's own simplifications cost: both are measured on the
/// model equilibrium of the branch the sculpted mesh is on. Where the model has several
/// equilibria for the same readings (the cylinder: `docs/bench.md`, "Which equilibrium"), a
/// solve from the scene's start may settle on another one, or not converge, and distances
/// between branches would say nothing of the readings. So both references (the exact and the
/// 2 mm readings) are refined from the ground truth's own member centrelines (its
/// [`TruthState::polylines`], a span of several model pieces split evenly between its
/// joints). A truth cached without them falls back to cold solves from the scene's start
/// ([`Baselines::references_from_truth`] says which).
pub fn baselines(scenario: &Scenario, truth: &GroundTruth) -> Result<Baselines> {
    let solve = |frame: &Frame, start: Option<&Geometry>| {
        let mut r = Reconstructor::new(scenario.scene.clone());
        if let Some(g) = start {
            r.warm_start_from(g, Variant::Full)
                .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
        }
        r.solve(frame, &Options::default())
            .map_err(|e| BenchError::reconstruct(&scenario.name, e))
    };
    // The first reconstruction in a process also allocates what then lives as long as the
    // process (one-time statics): measured, 3.6 MiB counted against whichever scenario ran
    // first. One reconstruction before the measured one leaves the peak to what a
    // reconstruction itself holds; each is cold (a new reconstructor) from the scene's start.
    drop(solve(&truth.state.exact, None)?);
    let base = alloc::current();
    alloc::reset_peak();
    let cold = solve(&truth.state.exact, None)?;
    let peak_bytes = alloc::peak_above(base);
    let start = truth_start(scenario, &truth.state);
    let exact = match &start {
        Some(g) => solve(&truth.state.exact, Some(g))?,
        None => cold,
    };
    let quantised = solve(&truth.state.quantised, start.as_ref())?;
    let (floor, _) = vertex_error(scenario, &quantised.vertices, &exact.vertices);
    let (model_rms, model_max) = vertex_error(scenario, &exact.vertices, &truth.state.vertices);
    let (start_rms, _) = vertex_error(scenario, &scenario.scene.vertices, &truth.state.vertices);
    Ok(Baselines {
        floor_mm: floor * 1e3,
        model_rms_mm: model_rms * 1e3,
        model_max_mm: model_max * 1e3,
        start_rms_mm: start_rms * 1e3,
        peak_bytes,
        references_converged: exact.converged && quantised.converged,
        references_from_truth: start.is_some(),
    })
}

/// The truth's shape as a starting geometry for the reconstruction model: its vertex centres
/// and its member centrelines at the model's points (`None` when the truth was cached without
/// its polylines, or they do not match the scene). [`baselines`] refines its references from
/// it; `examples/random_scenes.rs` (`FROM_TRUTH=1`) compares a solve from it with a cold one.
pub fn truth_start(scenario: &Scenario, state: &TruthState) -> Option<Geometry> {
    let scene = &scenario.scene;
    if state.polylines.len() != scene.edge_count() || state.vertices.len() != scene.vertices.len() {
        return None;
    }
    let members = state
        .polylines
        .iter()
        .zip(&state.exact.edges)
        .map(|(joints, reading)| {
            let sensed = reading.as_ref()?.sensed(&scene.module);
            Some(model_polyline(
                joints,
                &scene.module.layout(sensed.spans[0], sensed.spans[1]),
            ))
        })
        .collect::<Option<Vec<_>>>()?;
    Some(Geometry::of_shape(state.vertices.clone(), members))
}

/// A member's points for `layout` from the truth's six joints: each segment ends at its joint,
/// a span's pieces split the straight line between the span's two joints evenly.
fn model_polyline(joints: &[[f64; 3]; 6], layout: &MemberLayout) -> Vec<[f64; 3]> {
    let lerp = |a: [f64; 3], b: [f64; 3], t: f64| [0, 1, 2].map(|k| a[k] + (b[k] - a[k]) * t);
    let pieces = |kind| {
        layout
            .segments
            .iter()
            .filter(|s| s.0 == kind)
            .count()
            .max(1) as f64
    };
    let (na, nb) = (pieces(SegmentKind::SpanA), pieces(SegmentKind::SpanB));
    let (mut ia, mut ib, mut past_a) = (0.0, 0.0, false);
    let mut points = vec![joints[0]];
    for (kind, _) in &layout.segments {
        points.push(match kind {
            SegmentKind::Cylinder if !past_a => joints[1],
            SegmentKind::Cylinder => joints[5],
            SegmentKind::SpanA => {
                past_a = true;
                ia += 1.0;
                lerp(joints[1], joints[2], ia / na)
            }
            SegmentKind::Guide => {
                past_a = true;
                joints[3]
            }
            SegmentKind::SpanB => {
                past_a = true;
                ib += 1.0;
                lerp(joints[3], joints[4], ib / nb)
            }
        });
    }
    points
}

/// Runs the sweep of one scenario on its 2 mm readings: the fast solver and (where the
/// scenario asks for it) the baseline, coarse and full, cold and warm, over the budgets.
pub fn sweep(
    scenario: &Scenario,
    truth: &GroundTruth,
    floor_mm: f64,
    opts: &SweepOptions,
) -> Result<Vec<Run>> {
    let mut runs = Vec::new();
    let mut solvers = vec![(Solver::Fast, &opts.fast_budgets)];
    if scenario.dr {
        solvers.push((Solver::Dr, &opts.dr_budgets));
    }
    let frame = &truth.state.quantised;
    for (solver, budgets) in solvers {
        for variant in [Variant::Coarse, Variant::Full] {
            for warm in [false, true] {
                let mut warm_state = if warm {
                    Some(warmed(scenario, &truth.before.quantised, variant)?)
                } else {
                    None
                };
                for &budget in budgets.iter() {
                    let options = Options {
                        solver,
                        variant,
                        max_iterations: budget,
                        ..Options::default()
                    };
                    let mut times = Vec::new();
                    let spent = Instant::now();
                    let mut last = None;
                    while times.is_empty()
                        || (spent.elapsed().as_secs_f64() < opts.repeat_seconds
                            && times.len() < opts.max_repeats)
                    {
                        let (g, seconds) = match warm_state.as_mut() {
                            Some((r, checkpoint)) => {
                                r.restore(checkpoint)
                                    .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
                                let t = Instant::now();
                                let g = r.solve(frame, &options);
                                (g, t.elapsed().as_secs_f64())
                            }
                            None => {
                                let t = Instant::now();
                                let mut r = Reconstructor::new(scenario.scene.clone());
                                let g = r.solve(frame, &options);
                                (g, t.elapsed().as_secs_f64())
                            }
                        };
                        let g = g.map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
                        times.push(seconds);
                        last = Some(g);
                    }
                    let g = last.expect("at least one repeat");
                    let (rms, max) = vertex_error(scenario, &g.vertices, &truth.state.vertices);
                    tracing::debug!(
                        scenario = %scenario.name, ?solver, ?variant, warm, budget,
                        rms_mm = rms * 1e3, "run"
                    );
                    runs.push(Run {
                        scenario: scenario.name.clone(),
                        solver: solver_name(solver).to_string(),
                        variant: variant_name(variant).to_string(),
                        start: if warm { "warm" } else { "cold" }.to_string(),
                        budget: Some(budget),
                        iterations: g.iterations,
                        converged: g.converged,
                        seconds: median(times),
                        rms_mm: rms * 1e3,
                        max_mm: max * 1e3,
                        floor_mm,
                    });
                }
            }
        }
    }
    Ok(runs)
}

/// The name of a solver in reports.
pub fn solver_name(s: Solver) -> &'static str {
    match s {
        Solver::Fast => "fast",
        Solver::Dr => "dr",
    }
}

/// The name of a variant in reports.
pub fn variant_name(v: Variant) -> &'static str {
    match v {
        Variant::Coarse => "coarse",
        Variant::Full => "full",
    }
}

/// The speed-up of `fast` over `other` at equal error: the error level both reach (the larger
/// of their best errors, plus 1 % and 0.01 mm), and the ratio of the shortest times at which
/// each is within it. `None` when either never gets there.
pub fn ratio_at_equal_error(fast: &[&Run], other: &[&Run]) -> Option<(f64, f64)> {
    let best = |rs: &[&Run]| rs.iter().map(|r| r.rms_mm).fold(f64::INFINITY, f64::min);
    let level = best(fast).max(best(other)) * 1.01 + 0.01;
    if !level.is_finite() {
        return None;
    }
    let time = |rs: &[&Run]| {
        rs.iter()
            .filter(|r| r.rms_mm <= level)
            .map(|r| r.seconds)
            .fold(f64::INFINITY, f64::min)
    };
    let (tf, to) = (time(fast), time(other));
    (tf.is_finite() && to.is_finite() && tf > 0.0).then_some((level, to / tf))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The truth's six joints become the model's points for one piece per span and for
    /// several: the joints kept, the extra points evenly between a span's two joints.
    #[test]
    fn truth_joints_fill_any_layout() {
        let joints = [
            [0.0, 0.0, 0.0],
            [0.03, 0.0, 0.0],
            [0.13, 0.01, 0.0],
            [0.23, 0.01, 0.0],
            [0.33, 0.0, 0.0],
            [0.36, 0.0, 0.0],
        ];
        let mut p = meshtwin::ModuleParams::default();
        let one = model_polyline(&joints, &p.layout(0.1, 0.1));
        assert_eq!(one, joints.to_vec());
        p.segments = 3;
        let layout = p.layout(0.1, 0.1);
        let three = model_polyline(&joints, &layout);
        assert_eq!(three.len(), layout.point_count());
        assert_eq!(three.len(), 10);
        assert_eq!([three[0], three[1]], [joints[0], joints[1]]);
        assert_eq!([three[4], three[5]], [joints[2], joints[3]]);
        assert_eq!([three[8], three[9]], [joints[4], joints[5]]);
        for k in 0..3 {
            assert!(
                (three[2][k] - (joints[1][k] + (joints[2][k] - joints[1][k]) / 3.0)).abs() < 1e-15
            );
            assert!(
                (three[7][k] - (joints[3][k] + 2.0 * (joints[4][k] - joints[3][k]) / 3.0)).abs()
                    < 1e-15
            );
        }
    }

    /// A simulated centreline's model joints are its vertex centres, clamps and guide ends.
    #[test]
    fn model_joints_pick_the_clamps_and_the_guide_ends() {
        let n = 16;
        let line: Vec<[f64; 3]> = (0..2 * n + 9).map(|i| [i as f64, 0.0, 0.0]).collect();
        let j = crate::truth::model_joints(&line).unwrap();
        let x = j.map(|p| p[0] as usize);
        assert_eq!(x, [0, 1, 1 + n, n + 7, 2 * n + 7, 2 * n + 8]);
        assert!(crate::truth::model_joints(&line[..10]).is_none());
        assert!(crate::truth::model_joints(&line[..2 * n + 8]).is_none());
    }
}
