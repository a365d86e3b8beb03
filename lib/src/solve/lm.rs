//! Levenberg-Marquardt on the sparse normal equations (the fast solver).
//!
//! Each iteration evaluates residuals and Jacobian (refreshing frozen frames after each
//! accepted step; linked frames follow every evaluation), assembles
//! `J^T W J` into the fixed pattern, and solves the damped system with the cached symbolic
//! Cholesky. The damping follows Nielsen's rule: it shrinks after good steps and grows
//! (doubling its growth) after rejected ones. A trust radius caps every particle's move: it
//! grows after a well-predicted step and shrinks after a rejected or poorly predicted one.
//! A certificate taken where the full matrix is indefinite is first checked for a saddle of
//! compressed members, which is left (`escape.rs`).

use super::escape;
use super::eval::Problem;
use super::normal::NormalEquations;
use super::secant::Secant;
use super::{Limits, Outcome, max_block_norm};

/// Chord corrections tried after each step (each while the one before was taken).
const CORRECTIONS: usize = 4;

/// Most corrections after one step: past [`CORRECTIONS`], a correction is followed by another
/// only while it gained at least [`KEEP_CORRECTING`] of the step's own decrease. On the
/// 10 224-module net the secant corrections of a warm frame went on gaining a tenth to
/// three quarters of their step's decrease each, sixteen in a row, while on the 54-module
/// scenes those past the second gained under a thousandth: the rule spends them where the
/// valley is long (`docs/bench.md`, "Corrections while they gain"). At 32 the net took as
/// many iterations as at 16.
const MAX_CORRECTIONS: usize = 16;

/// The fraction of a step's own decrease a correction past [`CORRECTIONS`] must gain for
/// another to follow. At 0.05 every scene measured took within two iterations of these, and
/// the 10 224-module net no less time.
const KEEP_CORRECTING: f64 = 0.1;

/// Saddles one solve leaves at most ([`escape::leave_saddle`]): each is left for a lower
/// energy, so a solve cannot come back to one, and the bound only stops a long cascade.
const MAX_ESCAPES: usize = 8;

/// Largest damping before the solve gives up on the current point.
const MAX_LAMBDA: f64 = 1e16;

/// After a rejected step the trust radius (the largest particle move) becomes this fraction
/// of the rejected step's length.
const RADIUS_SHRINK: f64 = 0.5;

/// After an accepted step whose decrease the model predicted well (`rho` above
/// [`RHO_GOOD`]) the trust radius may grow to this multiple of the step's length.
const RADIUS_GROW: f64 = 2.0;

/// Agreement of actual and predicted decrease above which the trust radius may grow.
const RHO_GOOD: f64 = 0.75;

/// Well-predicted steps the trust radius waits, after a step at a length it had just grown to
/// was rejected, before it grows again. Without the wait a crease in the energy (a folded
/// vertex's normal turning: `docs/stability.md`) was walked as one rejected step every other
/// iteration, the radius doubling back each time to the length that had just failed. One
/// step, measured against waits that double with each failure in a row (2 to 64 steps): those
/// took the folded mesh from 183 to 162 iterations but left the contradictory lengths'
/// certificate 7 % above the tolerance at an energy flat to 13 digits.
const REGROW_HOLD: u32 = 1;

/// Agreement above which a whole step of the tension-only matrix (the full one indefinite) is
/// followed further along its direction ([`MAX_EXTENSIONS`] doublings at most): a decrease
/// well above the predicted one says the step is too short, not too long.
const RHO_EXTEND: f64 = 1.5;

/// Doublings of a step that [`RHO_EXTEND`] lets go on.
const MAX_EXTENSIONS: usize = 6;

/// Agreement below which an accepted step still shrinks the trust radius (to
/// [`RADIUS_SHRINK`] of its length): the model is poor at that length.
const RHO_POOR: f64 = 0.25;

/// Runs Levenberg-Marquardt on `p` from its current point. `certify`: end with the
/// certificate (else at the first accepted step below the tolerance). `secant`: correct each
/// step with secant corrections instead of plain chord corrections.
pub(crate) fn solve(
    p: &mut Problem,
    normal: &mut NormalEquations,
    limits: Limits,
    certify: bool,
    secant: bool,
) -> Outcome {
    let mut secant = secant.then(Secant::default);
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
    // The trust radius on every particle's move: the problem's largest step, shrunk after a
    // rejected step and regrown by at most RADIUS_GROW per accepted one. Nielsen's damping
    // alone, once it has shrunk to 1e-8 of the diagonal, lets the step grow threefold after
    // every accepted one; where compressed members leave directions the Gauss-Newton model
    // sees as nearly free, the next step then overshoots and is rejected, and the damping
    // needs three or four more factorisations to shorten it (`docs/bench.md`, "Solver speed,
    // second pass").
    let cap = if p.max_step > 0.0 {
        p.max_step
    } else {
        f64::INFINITY
    };
    let mut radius = cap;
    // Well-predicted steps the radius waits before it grows again: set after a step at a
    // length it had just grown to is rejected.
    let mut hold = 0u32;
    // Whether the step being tried is at a length the radius has just grown to.
    let mut testing_growth = false;
    // Saddles left so far.
    let mut escapes = 0;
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
        // Whether the step comes from the tension-only matrix (the full one did not factor).
        let mut indefinite = false;
        let step = match normal.solve_step(damping) {
            Some(step) => Some(step),
            None => {
                indefinite = true;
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
                // At a point where the full matrix is indefinite the small step may be a
                // saddle's (compressed members that would bow): left along its negative
                // curvature when the energy falls there, and the solve goes on.
                if p.leave_saddles
                    && indefinite
                    && escapes < MAX_ESCAPES
                    && escape::leave_saddle(p, normal, energy).is_some()
                {
                    escapes += 1;
                    p.refresh_frozen();
                    p.evaluate(true);
                    evaluated = true;
                    assembled = false;
                    energy = p.energy();
                    lambda = 1e-6;
                    nu = 2.0;
                    radius = cap;
                    hold = 0;
                    testing_growth = false;
                    continue;
                }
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
        let scale = if full_norm > radius {
            radius / full_norm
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
        let mut corrected = 0;
        // Chord corrections with the same factorisation: a straight step along a curved
        // valley of near-inextensible members leaves length errors of second order; one
        // back-substitution per correction pulls them back, the way a second-order
        // correction does in trust-region methods.
        // Secant corrections also learn the curvature the matrix lacks along the moves they
        // make (`secant.rs`).
        if let Some(secant) = secant.as_mut() {
            secant.start(&step, scale, &normal.gradient);
        }
        // The step's own decrease, against which the corrections past the first few are
        // weighed.
        let stepped = energy - trial;
        for _ in 0..MAX_CORRECTIONS {
            normal.gradient_into(p, &mut gradient);
            let c = match secant.as_mut() {
                Some(secant) => secant.next(&gradient, |q| normal.resolve(q)),
                None => normal.resolve(&gradient),
            };
            let Some(c) = c else {
                break;
            };
            before.copy_from_slice(&p.x);
            apply(p, &c, 1.0);
            p.evaluate(true);
            let e = p.energy();
            if e.is_finite() && e < trial {
                let gain = trial - e;
                trial = e;
                corrected += 1;
                if !corrects_again(corrected, gain, stepped) {
                    break;
                }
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
            iterations, energy, trial, predicted, rho, lambda, step_norm, corrected, "lm step"
        );
        if trial.is_finite() && rho > 0.0 {
            // A whole step from the tension-only matrix that lowered the energy by well more
            // than it predicted: the compressed members' negative curvature it leaves out
            // runs along the step, whose length the matrix underestimates. Go on along it,
            // doubling, while the energy falls, within the trust radius.
            let mut extended = 0;
            if indefinite && rho > RHO_EXTEND && scale == 1.0 {
                let mut total = 1.0;
                while extended < MAX_EXTENSIONS && 2.0 * total * full_norm <= radius {
                    before.copy_from_slice(&p.x);
                    apply(p, &step, total);
                    p.evaluate(true);
                    let e = p.energy();
                    if e.is_finite() && e < trial {
                        trial = e;
                        total *= 2.0;
                        extended += 1;
                        at_point = true;
                    } else {
                        p.x.copy_from_slice(&before);
                        at_point = false;
                        break;
                    }
                }
            }
            if extended > 0 {
                tracing::trace!(iterations, extended, trial, "lm step extended");
            }
            lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
            lambda = lambda.max(1e-12);
            nu = 2.0;
            // The classical trust-region rule: grow after a well-predicted step, shrink after
            // a poorly predicted one even when it is taken. Regrowing after every accepted
            // step made the radius climb back to a length the model had just failed at, and
            // a long valley (a squeezed member's kink in the contradictory lengths) was then
            // walked as one rejection every other iteration.
            testing_growth = false;
            if rho > RHO_GOOD {
                if hold > 0 {
                    hold -= 1;
                } else {
                    let grown = radius.max(RADIUS_GROW * step_norm).min(cap);
                    testing_growth = grown > radius;
                    radius = grown;
                }
            } else if rho < RHO_POOR {
                radius = (RADIUS_SHRINK * step_norm).max(limits.tolerance);
            }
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
            // Undamped enough and tiny: the next, undamped, solve is the certificate (or,
            // uncertified, the solve ends here).
            if step_norm < limits.tolerance && lambda < 1e-3 {
                if !certify {
                    return uncertified(iterations, step_norm, energy);
                }
                certifying = true;
            }
        } else {
            p.x.copy_from_slice(&saved);
            evaluated = false;
            if testing_growth {
                hold = REGROW_HOLD;
            }
            testing_growth = false;
            // A step below the tolerance whose decrease is lost in the energy's round-off
            // (predicted 1e-17 J of 0.18 J: rho of either sign) says nothing about the point;
            // the undamped step there does. Without this, the damping climbed through a dozen
            // such rejections to 1e13 before the loop stopped.
            if step_norm < limits.tolerance {
                if !certify {
                    return uncertified(iterations, step_norm, energy);
                }
                certifying = true;
            } else {
                radius = (RADIUS_SHRINK * step_norm).max(limits.tolerance);
            }
            lambda *= nu;
            nu *= 2.0;
            if lambda > MAX_LAMBDA {
                break;
            }
        }
    }
    if !certify {
        return Outcome {
            converged: false,
            iterations,
            step: f64::INFINITY,
            energy,
        };
    }
    let (step, energy) = super::certify(p, normal);
    Outcome {
        converged: step < limits.tolerance,
        iterations,
        step,
        energy,
    }
}

/// Whether the `k`-th correction of a step (from 1), taken with a `gain` in energy, is followed
/// by another, the step itself having lowered the energy by `stepped`: always among the first
/// [`CORRECTIONS`], then while it gains [`KEEP_CORRECTING`] of the step (never after a step
/// that did not lower the energy), up to [`MAX_CORRECTIONS`].
fn corrects_again(k: usize, gain: f64, stepped: f64) -> bool {
    k < CORRECTIONS || (k < MAX_CORRECTIONS && stepped > 0.0 && gain >= KEEP_CORRECTING * stepped)
}

/// The end of a solve that need not carry its certificate (a multiplier round): its last step
/// was below the tolerance.
fn uncertified(iterations: usize, step: f64, energy: f64) -> Outcome {
    Outcome {
        converged: true,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corrections_past_the_first_few_go_on_only_while_they_gain() {
        // The first few follow one another whatever they gain.
        for k in 1..CORRECTIONS {
            assert!(corrects_again(k, 0.0, 1.0));
            assert!(corrects_again(k, 0.0, f64::NAN));
        }
        // Then a tenth of the step's decrease is the threshold.
        assert!(corrects_again(CORRECTIONS, 0.1, 1.0));
        assert!(!corrects_again(CORRECTIONS, 0.099, 1.0));
        assert!(corrects_again(MAX_CORRECTIONS - 1, 0.5, 1.0));
        // Never past the most, nor after a step that raised the energy or whose decrease
        // is not a number.
        assert!(!corrects_again(MAX_CORRECTIONS, 0.5, 1.0));
        assert!(!corrects_again(CORRECTIONS, 2.0, -1.0));
        assert!(!corrects_again(CORRECTIONS, 2.0, 0.0));
        assert!(!corrects_again(CORRECTIONS, 2.0, f64::NAN));
    }
}
