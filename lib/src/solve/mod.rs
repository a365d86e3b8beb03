//! The energy-minimisation problems of reconstruction and the two solvers behind one
//! interface.
//!
//! A [`Problem`] is a set of particles (some fixed) and weighted residual rows, energy
//! `E = 1/2 sum w r^2`. Every row touches a small fixed set of particles, so the sparsity
//! pattern never changes during a solve or between frames of a stream.
//!
//! - [`Solver::Dr`]: the baseline the paper ran, Kangaroo-style dynamic relaxation: every goal
//!   proposes a move for each of its particles, each particle moves by the weighted average
//!   of its proposals (a block-Jacobi step), with momentum, damping and restarts.
//! - [`Solver::Fast`]: Levenberg-Marquardt on the sparse normal equations, factored by faer's
//!   sparse Cholesky with a fill-reducing ordering whose symbolic analysis is computed once per
//!   pattern and reused.
//!
//! Both stop on the same certificate: the Gauss-Newton step at the final point, computed by
//! one sparse factorisation, must be shorter than the tolerance for every particle. A solver
//! that stops early for its budget reports `converged = false` with its residuals.

mod dr;
mod escape;
mod eval;
pub mod export;
mod factor;
mod frames;
mod lm;
mod normal;
mod secant;
mod softest;

use std::time::Instant;

use serde::{Deserialize, Serialize};

pub(crate) use eval::{Goal, MemberFrame, Problem};
pub use export::{ExportedGoal, ExportedMember, ExportedProblem, PROBLEM_FORMAT};
pub(crate) use normal::NormalEquations;
pub(crate) use softest::softest_vertex_motion;

/// Which solver to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Solver {
    /// Kangaroo-style dynamic relaxation (the paper's baseline).
    Dr,
    /// Levenberg-Marquardt with a sparse Cholesky (the default).
    #[default]
    Fast,
}

impl std::str::FromStr for Solver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "dr" => Ok(Solver::Dr),
            "fast" | "lm" => Ok(Solver::Fast),
            _ => Err(format!(
                "unknown solver {s:?} (expected \"dr\" or \"fast\")"
            )),
        }
    }
}

/// Limits of one solve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Converged when the Gauss-Newton step is shorter than this for every particle, metres.
    pub tolerance: f64,
    /// Largest number of iterations.
    pub max_iterations: usize,
}

/// How one solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outcome {
    /// Whether the certificate met the tolerance.
    pub converged: bool,
    /// Iterations run.
    pub iterations: usize,
    /// Largest Gauss-Newton step at the final point, metres (the certificate).
    pub step: f64,
    /// Energy at the final point, joules.
    pub energy: f64,
}

impl Solver {
    /// Runs the solver on `problem` in place, reusing `normal` (the pattern's symbolic
    /// factorisation) across calls.
    pub(crate) fn run(
        self,
        problem: &mut Problem,
        normal: &mut NormalEquations,
        limits: Limits,
    ) -> Outcome {
        let started = Instant::now();
        if problem.differentiate_frames {
            problem.link_frames();
        }
        let outcome = augmented_lagrangian(self, problem, normal, limits);
        tracing::debug!(
            solver = ?self,
            iterations = outcome.iterations,
            step = outcome.step,
            energy = outcome.energy,
            converged = outcome.converged,
            seconds = started.elapsed().as_secs_f64(),
            "solve finished"
        );
        outcome
    }
}

/// Largest number of augmented-Lagrangian updates.
const MAX_OUTER: usize = 30;

/// The fast solver leaves the multiplier rounds for the physical problem once a round moves
/// the multipliers by more than this fraction of the round before: the method of multipliers
/// then converges too slowly to be worth its rounds (see [`augmented_lagrangian`]).
const SLOW_ROUND: f64 = 0.5;

/// Most multiplier rounds the fast solver runs before it solves the physical problem. The
/// rounds after the second contracted quickly (a move a seventh of the last) but each cost two
/// or three iterations that the physical solve, started from where the second left, did not
/// need: with the turning rows' curvature, the seven `model_diag` scenes' 21 full-pipeline
/// solves 945 to 906 iterations in all, the wall 22 / 17 to 19 / 13 cold / warm, the same
/// answers (`docs/bench.md`, "Turning rows' curvature"). One round only left the cylinder's
/// 2 mm readings unconverged in 200.
const FAST_ROUNDS: usize = 2;

/// [`FAST_ROUNDS`] for a solve that starts from the last frame's multipliers
/// ([`Problem::warm_shift`]): they are the forces of a nearby answer, so the one round that
/// moves them to this frame's readings leaves the physical solve as close as two did. Over the
/// stream of `bench/examples/stream.rs` (K = 1, 10, 40, 160 frames on the six bench scenes)
/// 4 to 12 % fewer iterations in all, the same answers; the cylinder's single warm jump one
/// more (43 to 44), the 1 104-module net's 16 to 13 (`docs/bench.md`, "Warm frames: one
/// round, secant corrections"). None (straight to the physical problem) was worse on the
/// alcove, shelves and cylinder.
const FAST_WARM_ROUNDS: usize = 1;

/// The first multiplier round's inner tolerance (metres, 0.1 mm) in a cold solve; each later
/// round runs to a tenth of the multipliers' last move.
const FIRST_ROUND_TOLERANCE: f64 = 1e-4;

/// [`FIRST_ROUND_TOLERANCE`] for the fast solver's single round of a warm frame (one that
/// starts from the last frame's multipliers): 1 mm, half a reading's 2 mm cell. The physical
/// problem that follows solves to the tolerance asked for, with its secant corrections, so
/// the round need only carry the multipliers near this frame's; at 0.1 mm it walked the
/// valley of the lengths in steps the physical solve did not need (the wall's warm step: six
/// of the round's eight iterations for 7.5e-4 of its energy). Measured against 0.1 mm
/// (`docs/bench.md`, "A warm round to a millimetre"): the bench's warm step wall 12 to 7
/// iterations, bench 10 to 9, alcove 11 to 10, shelves 42 to 36, cylinder 39 to 29, the
/// 1 104-module net 13 to 12 (the 10 224-module net 13 to 14), the same answers; a stream's
/// iterations 2 177 to 1 849 over the six scenes. At 3 mm the bench's step took fewer on the
/// wall and shelves but a stream more (2 105), at 1 cm the alcove 18; in cold solves 1 mm
/// left the cylinder unconverged.
const WARM_ROUND_TOLERANCE: f64 = 1e-3;

/// Runs the solver with the stiff rows (weight above their cap) handled by the method of
/// multipliers: each stiff row of weight `w` is minimised with the weight
/// `c~ = w c / (w + c)` (c its cap) and its residual shifted by `f / c`, and after each inner
/// solve the multiplier becomes the row's force `f = c~ (r + f / c)`. The fixed point is the
/// original problem's (`f = w r`), while every inner problem keeps a stiffness ratio of at
/// most about the cap's: a near-inextensible member no longer makes the solver crawl along
/// the curved valley of its length constraints.
///
/// The rounds converge linearly, and slowly (a rate of at least `w / (w + c)`, above one
/// half) where stiff rows conflict with each other (lengths no shape meets exactly, as 2 mm
/// readings give): on the wall the multipliers moved by 0.6 to 0.85 of the last move per
/// round, and the loop stopped, on a move below the tolerance, about 0.75 mm short of the
/// physical minimum. The fast solver therefore runs the rounds only while they contract
/// quickly (each move below [`SLOW_ROUND`] of the last), at most [`FAST_ROUNDS`] of them, and
/// then solves the physical problem (true weights, no shifts) directly from where they left
/// it: Newton on the stiff rows from a point where their forces are nearly balanced. Its
/// certificate is the physical problem's. The baseline (dynamic relaxation, whose
/// block-Jacobi steps do suffer the stiffness ratio) keeps the rounds to the end.
fn augmented_lagrangian(
    solver: Solver,
    p: &mut Problem,
    normal: &mut NormalEquations,
    limits: Limits,
) -> Outcome {
    // The physical problem of a warm frame (one that starts from the last frame's
    // multipliers) starts near its minimum: there the fast solver's steps take secant
    // corrections (`secant.rs`). Elsewhere they cost more than they save or lose the way:
    // in every solve, the cylinder's cold 95 % frame no longer converged in 200 iterations;
    // in the warm multiplier round too, its exact readings' warm jump slid to its twisted
    // branch (`docs/bench.md`, "Warm frames: one round, secant corrections").
    let warm = p.warm_shift.len() == p.rows() && p.warm_shift.iter().all(|s| s.is_finite());
    // `certify`: whether the fast solver's result must carry its certificate (an undamped
    // step below the tolerance at the returned point). A multiplier round's result only
    // feeds the next round, and the fast solver always ends with the physical problem, whose
    // own solve certifies: a round ends at its first accepted step below its tolerance, and
    // saves the certificate's assembly and factorisation.
    let inner =
        |p: &mut Problem, normal: &mut NormalEquations, limits: Limits, certify: bool| match solver
        {
            Solver::Fast => lm::solve(p, normal, limits, certify, warm && certify),
            Solver::Dr => dr::solve(p, normal, limits),
        };
    let stiff: Vec<usize> = (0..p.rows())
        .filter(|&k| p.row_true_weight[k] > p.row_cap[k])
        .collect();
    if stiff.is_empty() {
        return inner(p, normal, limits, true);
    }
    let mut force = vec![0.0; stiff.len()];
    for &k in &stiff {
        let (w, c) = (p.row_true_weight[k], p.row_cap[k]);
        p.row_weight[k] = w * c / (w + c);
        p.row_shift[k] = if warm { p.warm_shift[k] } else { 0.0 };
    }
    let mut iterations = 0;
    let mut outcome = None;
    let mut physical_done = false;
    // Inexact inner solves: the first to its own tolerance, each later one to a tenth of the
    // last multiplier move; never below the tolerance asked for.
    let first_tolerance = if warm && solver == Solver::Fast {
        WARM_ROUND_TOLERANCE
    } else {
        FIRST_ROUND_TOLERANCE
    };
    let mut moved = f64::INFINITY;
    let mut last_moved = f64::INFINITY;
    let max_rounds = if warm { FAST_WARM_ROUNDS } else { FAST_ROUNDS };
    for round in 0..MAX_OUTER {
        let budget = limits.max_iterations.saturating_sub(iterations).max(1);
        let inner_tolerance = if round == 0 {
            first_tolerance
        } else {
            0.1 * moved
        }
        .max(limits.tolerance);
        let o = inner(
            p,
            normal,
            Limits {
                max_iterations: budget,
                tolerance: inner_tolerance,
            },
            false,
        );
        iterations += o.iterations;
        p.evaluate(false);
        moved = 0.0;
        for (i, &k) in stiff.iter().enumerate() {
            let c = p.row_cap[k];
            // p.r already includes the current shift f / c.
            force[i] = p.row_weight[k] * p.r[k];
            let shift = force[i] / c;
            moved = moved.max((shift - p.row_shift[k]).abs());
            p.row_shift[k] = shift;
        }
        // Done when the multipliers have stopped moving and the round's problem is solved to
        // the tolerance asked for: by a round asked for it, or by a looser round whose last
        // step was already below it (a frame that starts at its own answer). For the
        // baseline the round's step is its certificate; for the fast solver it is its last
        // step, and being done only ends the rounds: the physical problem's solve after them
        // certifies.
        let solved = inner_tolerance <= limits.tolerance || o.step < limits.tolerance;
        let done = o.converged && solved && moved < limits.tolerance;
        tracing::trace!(
            round,
            inner = o.iterations,
            inner_tolerance,
            moved,
            step = o.step,
            converged = o.converged,
            "augmented-Lagrangian round"
        );
        outcome = Some(Outcome {
            converged: done,
            iterations,
            ..o
        });
        if done || iterations >= limits.max_iterations {
            physical_done = solver == Solver::Dr;
            break;
        }
        if solver == Solver::Fast
            && (round + 1 >= max_rounds || (round > 0 && moved > SLOW_ROUND * last_moved))
        {
            break;
        }
        last_moved = moved;
    }
    // Report the physical problem: true weights, no shifts.
    for &k in &stiff {
        p.row_weight[k] = p.row_true_weight[k];
        p.row_shift[k] = 0.0;
    }
    if solver == Solver::Fast && !physical_done && iterations < limits.max_iterations {
        let o = inner(
            p,
            normal,
            Limits {
                max_iterations: limits.max_iterations - iterations,
                tolerance: limits.tolerance,
            },
            true,
        );
        iterations += o.iterations;
        tracing::trace!(
            iterations = o.iterations,
            step = o.step,
            converged = o.converged,
            "physical problem"
        );
        outcome = Some(Outcome { iterations, ..o });
    } else if solver == Solver::Fast {
        // Out of budget inside the rounds: the certificate must still be the physical one.
        let (step, energy) = certify(p, normal);
        outcome = Some(Outcome {
            converged: step < limits.tolerance,
            iterations,
            step,
            energy,
        });
    }
    p.evaluate(false);
    p.final_shift = vec![0.0; p.rows()];
    for &k in &stiff {
        let shift = p.row_weight[k] * p.r[k] / p.row_cap[k];
        p.final_shift[k] = if shift.is_finite() { shift } else { 0.0 };
    }
    let mut outcome = outcome.unwrap_or(Outcome {
        converged: false,
        iterations,
        step: f64::INFINITY,
        energy: f64::INFINITY,
    });
    outcome.energy = p.energy();
    outcome
}

/// The certificate at the current point: the largest Gauss-Newton step (metres) and the
/// energy. Infinite when the normal equations cannot be factored.
pub(crate) fn certify(problem: &mut Problem, normal: &mut NormalEquations) -> (f64, f64) {
    problem.refresh_frozen();
    problem.evaluate(true);
    let energy = problem.energy();
    // The full Hessian is singular along exact zero-energy modes (a pinned member turning
    // about its chord) and indefinite where compression is large; then the positive
    // semi-definite part certifies.
    for tension_only in [false, true] {
        normal.assemble_with(problem, tension_only);
        if let Some(step) = normal.solve_step(0.0) {
            // Leave the full Hessian assembled; it already is unless its positive part was.
            if tension_only {
                normal.assemble_with(problem, false);
            }
            return (max_block_norm(&step), energy);
        }
    }
    normal.assemble_with(problem, false);
    (f64::INFINITY, energy)
}

/// `n` numbers in (-1, 1) from a fixed pseudo-random sequence (splitmix64 of `seed + k`): a
/// start vector for an iteration that has a part along every direction but by accident, the
/// same on every run, so that a solve or a report is reproducible (the library has no random
/// number crate, and a hash of the index serves).
pub(crate) fn fixed_sequence(n: usize, seed: u64) -> Vec<f64> {
    (0..n as u64)
        .map(|k| {
            let mut z = k.wrapping_add(seed).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

/// Largest Euclidean norm of the 3-vectors in a flat vector.
pub(crate) fn max_block_norm(v: &[f64]) -> f64 {
    v.chunks_exact(3)
        .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt())
        .fold(0.0, f64::max)
}
