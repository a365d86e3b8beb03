//! The sweep: every solver, variant and start of one scenario over its iteration budgets, each
//! timed and compared with the ground truth.

use std::time::Instant;

use meshtwin::{Frame, Geometry, Options, Reconstructor, Solver, Variant};
use serde::{Deserialize, Serialize};

use crate::alloc;
use crate::error::{BenchError, Result};
use crate::scenario::Scenario;
use crate::truth::GroundTruth;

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
    /// the previous sculpting step).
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
    /// The quantisation floor: RMS distance between the converged reconstructions of the exact
    /// and of the 2 mm readings, mm.
    pub floor_mm: f64,
    /// The model error: the converged reconstruction of the exact readings against the ground
    /// truth, RMS mm (what no solver can remove: the reconstruction model's own simplification).
    pub model_rms_mm: f64,
    /// As `model_rms_mm`, the largest vertex, mm.
    pub model_max_mm: f64,
    /// The scene's starting geometry against the ground truth, RMS mm: the error of not
    /// reconstructing at all, the reference every reconstruction must beat.
    pub start_rms_mm: f64,
    /// Peak heap of a cold full reconstruction above what was held before it, bytes (`None`
    /// without the counting allocator).
    pub peak_bytes: Option<usize>,
}

/// A reconstructor that has reconstructed `before` with `variant` converged, so that the next
/// frame starts warm.
fn warmed(
    scenario: &Scenario,
    before: &Frame,
    variant: Variant,
) -> Result<(Reconstructor, Geometry)> {
    let mut r = Reconstructor::new(scenario.scene.clone());
    let g = r
        .solve(
            before,
            &Options {
                variant,
                ..Options::default()
            },
        )
        .map_err(|e| BenchError::reconstruct(&scenario.name, e))?;
    Ok((r, g))
}

/// The floor, the model error and the memory of one scenario.
pub fn baselines(scenario: &Scenario, truth: &GroundTruth) -> Result<Baselines> {
    let solve = |frame: &Frame| {
        let mut r = Reconstructor::new(scenario.scene.clone());
        r.solve(frame, &Options::default())
            .map_err(|e| BenchError::reconstruct(&scenario.name, e))
    };
    // The first reconstruction in a process also allocates what then lives as long as the
    // process (one-time statics): measured, 3.6 MiB counted against whichever scenario ran
    // first. One reconstruction before the measured one leaves the peak to what a
    // reconstruction itself holds; each is cold (a new reconstructor).
    drop(solve(&truth.state.exact)?);
    let base = alloc::current();
    alloc::reset_peak();
    let exact = solve(&truth.state.exact)?;
    let peak_bytes = alloc::peak_above(base);
    let quantised = solve(&truth.state.quantised)?;
    let (floor, _) = vertex_error(scenario, &quantised.vertices, &exact.vertices);
    let (model_rms, model_max) = vertex_error(scenario, &exact.vertices, &truth.state.vertices);
    let (start_rms, _) = vertex_error(scenario, &scenario.scene.vertices, &truth.state.vertices);
    Ok(Baselines {
        floor_mm: floor * 1e3,
        model_rms_mm: model_rms * 1e3,
        model_max_mm: model_max * 1e3,
        start_rms_mm: start_rms * 1e3,
        peak_bytes,
    })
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
                            Some((r, before)) => {
                                r.warm_start_from(before, variant);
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
