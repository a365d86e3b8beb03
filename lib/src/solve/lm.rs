//! Levenberg-Marquardt on the sparse normal equations (the fast solver).
//!
//! Each iteration evaluates residuals and Jacobian (refreshing frozen frames after each
//! accepted step; linked frames follow every evaluation), assembles
//! `J^T W J` into the fixed pattern, and solves the damped system with the cached symbolic
//! Cholesky. The damping follows Nielsen's rule: it shrinks after good steps and grows
//! (doubling its growth) after rejected ones.

use super::eval::Problem;
use super::normal::NormalEquations;
use super::{Limits, Outcome, max_block_norm};

/// Chord corrections tried after each step.
const CORRECTIONS: usize = 4;

/// Largest damping before the solve gives up on the current point.
const MAX_LAMBDA: f64 = 1e16;

pub(crate) fn solve(p: &mut Problem, normal: &mut NormalEquations, limits: Limits) -> Outcome {
    let mut lambda = 1e-6;
    let mut nu = 2.0;
    let mut iterations = 0;
    p.refresh_frozen();
    p.evaluate(true);
    let mut energy = p.energy();
    // Whether `normal` holds the assembly at the current point (a rejected step restores the
    // point, and the matrix with it: only the damping changes).
    let mut assembled = false;
    // Whether the problem's last evaluation (with Jacobian) is at the current point.
    let mut evaluated = true;
    // The next solve is undamped: the step it gives is the certificate.
    let mut certifying = false;
    let mut saved = p.x.clone();
    let mut before = p.x.clone();
    let mut gradient = Vec::new();
    while iterations < limits.max_iterations {
        iterations += 1;
        if !assembled {
            if !evaluated {
                p.evaluate(true);
                evaluated = true;
            }
            normal.assemble_with(p, false);
            assembled = true;
        }
        let damping = if certifying { 0.0 } else { lambda };
        let step = match normal.solve_step(damping) {
            Some(step) => Some(step),
            None => {
                if !evaluated {
                    p.evaluate(true);
                    evaluated = true;
                }
                normal.assemble_with(p, true);
                // The tension-only matrix is not the one a later rejection may reuse.
                assembled = false;
                normal.solve_step(damping)
            }
        };
        let Some(step) = step else {
            certifying = false;
            lambda = (lambda * 10.0).max(1e-6);
            if lambda > MAX_LAMBDA {
                break;
            }
            continue;
        };
        let full_norm = max_block_norm(&step);
        if certifying {
            certifying = false;
            if full_norm < limits.tolerance {
                // The undamped step at this point, computed as the certificate computes it
                // (full Hessian, else its tension-only part), is below the tolerance: it is
                // the certificate, and no step is taken.
                return Outcome {
                    converged: true,
                    iterations: iterations - 1,
                    step: full_norm,
                    energy,
                };
            }
        }
        // A trust radius on every particle's move: a long straight step can carry a member
        // through its neighbours into another basin (a flipped span) that the quadratic model
        // cannot see.
        let scale = if p.max_step > 0.0 && full_norm > p.max_step {
            p.max_step / full_norm
        } else {
            1.0
        };
        let predicted = predicted_decrease(normal, &step, damping, scale);
        let step_norm = full_norm * scale;
        saved.copy_from_slice(&p.x);
        apply(p, &step, scale);
        p.evaluate(true);
        let mut trial = p.energy();
        // Whether the last evaluation is at the current point (a rejected correction restores
        // the point but not the evaluation).
        let mut at_point = true;
        // Chord corrections with the same factorisation: a straight step along a curved
        // valley of near-inextensible members leaves length errors of second order; one
        // back-substitution per correction pulls them back, the way a second-order
        // correction does in trust-region methods.
        for _ in 0..CORRECTIONS {
            normal.gradient_into(p, &mut gradient);
            let Some(c) = normal.resolve(&gradient) else {
                break;
            };
            before.copy_from_slice(&p.x);
            apply(p, &c, 1.0);
            p.evaluate(true);
            let e = p.energy();
            if e.is_finite() && e < trial {
                trial = e;
            } else {
                p.x.copy_from_slice(&before);
                at_point = false;
                break;
            }
        }
        let actual = energy - trial;
        let rho = if predicted > 0.0 {
            actual / predicted
        } else {
            -1.0
        };
        tracing::trace!(
            iterations, energy, trial, predicted, rho, lambda, step_norm, "lm step"
        );
        if trial.is_finite() && rho > 0.0 {
            lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            lambda = lambda.max(1e-12);
            nu = 2.0;
            // Frozen frames are refreshed here and define the next iteration's objective; a
            // linked problem is evaluated again only when its last evaluation was at a
            // rejected correction.
            if p.links.is_none() || !at_point {
                p.refresh_frozen();
                p.evaluate(true);
            }
            evaluated = true;
            assembled = false;
            energy = p.energy();
            // Undamped enough and tiny: the next, undamped, solve is the certificate.
            if step_norm < limits.tolerance && lambda < 1e-3 {
                certifying = true;
            }
        } else {
            p.x.copy_from_slice(&saved);
            evaluated = false;
            lambda *= nu;
            nu *= 2.0;
            if lambda > MAX_LAMBDA {
                break;
            }
        }
    }
    let (step, energy) = super::certify(p, normal);
    Outcome {
        converged: step < limits.tolerance,
        iterations,
        step,
        energy,
    }
}

/// The decrease of the quadratic model for the damped step `dx` scaled by `t`:
/// `-t g.dx - t^2/2 dx.H.dx`, where `(H + lambda D) dx = -g` gives
/// `dx.H.dx = -g.dx - lambda dx.D.dx`.
fn predicted_decrease(normal: &NormalEquations, step: &[f64], lambda: f64, t: f64) -> f64 {
    let d = normal.diagonal();
    let (mut gd, mut dd) = (0.0, 0.0);
    for ((s, g), d) in step.iter().zip(&normal.gradient).zip(d) {
        gd += g * s;
        dd += d * s * s;
    }
    -t * gd + 0.5 * t * t * (gd + lambda * dd)
}

/// Moves every free particle by its block of `step` times `scale`.
pub(crate) fn apply(p: &mut Problem, step: &[f64], scale: f64) {
    for (i, u) in p.unknown.iter().enumerate() {
        if let Some(u) = *u {
            for c in 0..3 {
                p.x[i][c] += scale * step[3 * u + c];
            }
        }
    }
}
