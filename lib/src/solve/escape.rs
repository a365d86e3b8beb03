//! Leaving a saddle point along a direction of negative curvature.
//!
//! A member whose bands read longer than the chord its end vertices leave it, and that starts
//! straight, sits at a saddle of the energy: its stiff rows are compressed and it would bow out
//! (to either side) to relieve them, but the gradient has no part along the bow, so Newton's
//! method, stepping with the positive semi-definite part of the Hessian where the full one is
//! indefinite, stops there with a step below the tolerance. Random framed nets showed it: the
//! vertices where the rods put them, lengths unmet by 0.7 mm in every compressed rigid part,
//! and an energy 60 times the bowed answer's, falling all the way along the straight line to
//! it (`docs/bench.md`, "Saddles").
//!
//! The compressed rows' geometric stiffness `C` is what the positive part `M = H + C` leaves
//! out of the Hessian `H`, so `H v = mu M v` holds where `M^-1 C v = (1 - mu) v`: power
//! iteration on `M^-1 C` (one back-substitution with the factor the certificate already holds
//! and one product with `C` per step) finds the motion `v` with the most negative `mu`. Where
//! `mu < 0` the energy falls along `v` to second order, and a search over both signs and a
//! doubling amplitude, on the energy itself, takes the lower side, or nothing when the energy
//! does not fall (the Gauss-Newton matrix is not the whole Hessian) or falls by less than a
//! thousandth. Only the members' own points may lead the motion: one that moves the form
//! itself (the vertices) is an ambiguity the readings leave, which the solver does not settle
//! by picking a side.

use super::eval::Problem;
use super::normal::NormalEquations;

/// Power-iteration steps at most.
const MAX_POWER_STEPS: usize = 60;

/// The iteration stops when the eigenvalue estimate changes by less than this fraction.
const POWER_TOLERANCE: f64 = 1e-3;

/// `1 - mu` must exceed this for the motion to count as one of negative curvature.
const NEGATIVE_MARGIN: f64 = 1.01;

/// The first amplitude tried (metres, the largest particle move), doubled while the energy
/// keeps falling.
const FIRST_AMPLITUDE: f64 = 1e-4;

/// Doublings of the amplitude at most (to 0.1 mm times 2^12, 41 cm).
const MAX_DOUBLINGS: usize = 12;

/// The largest free-vertex move, as a fraction of the largest particle move, of a motion that
/// is left along: the members' own points must lead it. The bows of the random nets moved
/// their vertices by under 1e-7 of it; a motion that moves the form itself (a vertex leading,
/// as on studio C's 6 x 5 grid read back through 2 mm cells: it gained 0.6 % of the energy and
/// took the answer 15 mm RMS further from the shape the mesh was in) is an ambiguity of the
/// form that the readings leave, not a member stuck in compression, and is left to the
/// certificate (and to `Options::softest_mode`, which reports such motions).
const MAX_VERTEX_SHARE: f64 = 0.1;

/// A move must lower the energy by more than this fraction of it to be taken. The saddles of
/// members that would bow gave 7 to 83 % at the first move (`docs/bench.md`, "Saddles"); a
/// pinned elastica bent to D/L = 0.4 gave 2e-6, a shallow dip into a turn about the member's
/// chord, which its bend rows do not measure, that led 180 iterations away from the
/// elastica without converging.
const MIN_GAIN: f64 = 1e-3;

/// Product of the compressed distance rows' geometric stiffness `C` (the magnitude of their
/// negative `c (I - u u^T)`) with `v`, three entries per unknown.
fn compressed_product(p: &Problem, v: &[f64], out: &mut [f64]) {
    out.iter_mut().for_each(|o| *o = 0.0);
    for &(row, c, u) in &p.geometric {
        if c >= 0.0 {
            continue;
        }
        let parts = p.particles_of(row);
        let (ua, ub) = (p.unknown[parts[0]], p.unknown[parts[1]]);
        let part =
            |w: Option<usize>| w.map_or([0.0; 3], |j| [v[3 * j], v[3 * j + 1], v[3 * j + 2]]);
        let (va, vb) = (part(ua), part(ub));
        let d = [va[0] - vb[0], va[1] - vb[1], va[2] - vb[2]];
        let along = d[0] * u[0] + d[1] * u[1] + d[2] * u[2];
        let k = -c;
        for x in 0..3 {
            let f = k * (d[x] - along * u[x]);
            if let Some(j) = ua {
                out[3 * j + x] += f;
            }
            if let Some(j) = ub {
                out[3 * j + x] -= f;
            }
        }
    }
}

/// The motion of most negative curvature at the problem's last evaluation (with Jacobian),
/// scaled to a largest particle move of one, with its `1 - mu`; `None` when no motion has
/// negative curvature by the margin or the iteration breaks down. `normal` must hold the
/// factorisation of the tension-only matrix `M` at this point.
fn negative_motion(p: &Problem, normal: &mut NormalEquations) -> Option<(Vec<f64>, f64)> {
    if !p.geometric.iter().any(|g| g.1 < 0.0) {
        return None;
    }
    let n = 3 * p.unknowns;
    // A fixed start with a part along every direction, so that a solve is reproducible.
    let mut v = super::fixed_sequence(n, 0x5EED);
    let mut y = vec![0.0; n];
    let mut nu = 0.0;
    for step in 0..MAX_POWER_STEPS {
        compressed_product(p, &v, &mut y);
        let yv: f64 = y.iter().zip(&v).map(|(a, b)| a * b).sum();
        // `resolve` gives -M^-1 y.
        let w = normal.resolve(&y)?;
        let yw: f64 = -y.iter().zip(&w).map(|(a, b)| a * b).sum::<f64>();
        let norm = w.iter().map(|a| a * a).sum::<f64>().sqrt();
        if !(yv > 0.0 && yw.is_finite() && norm.is_finite() && norm > 0.0) {
            tracing::trace!(step, yv, yw, norm, "power iteration broke down");
            return None;
        }
        let estimate = yw / yv;
        v.iter_mut().zip(&w).for_each(|(a, b)| *a = -b / norm);
        let settled = (estimate - nu).abs() < POWER_TOLERANCE * estimate;
        nu = estimate;
        if settled && step > 0 {
            break;
        }
    }
    // Also refuses a NaN estimate.
    if nu.partial_cmp(&NEGATIVE_MARGIN) != Some(std::cmp::Ordering::Greater) {
        tracing::trace!(
            one_less_mu = nu,
            "no motion of negative curvature by the margin"
        );
        return None;
    }
    let largest = super::max_block_norm(&v);
    if !(largest > 0.0 && largest.is_finite()) {
        return None;
    }
    v.iter_mut().for_each(|a| *a /= largest);
    Some((v, nu))
}

/// The largest move of a free vertex in the flat motion `v` (whose largest particle move is
/// one).
fn vertex_part(p: &Problem, v: &[f64]) -> f64 {
    (0..p.vertex_count.min(p.unknown.len()))
        .filter_map(|i| p.unknown[i])
        .map(|u| {
            (v[3 * u] * v[3 * u] + v[3 * u + 1] * v[3 * u + 1] + v[3 * u + 2] * v[3 * u + 2]).sqrt()
        })
        .fold(0.0, f64::max)
}

/// Moves the problem off a saddle: along the motion of most negative curvature, when the
/// members' own points lead it (its free vertices move at most [`MAX_VERTEX_SHARE`] of its
/// largest move), to the side and the amplitude (doubling from [`FIRST_AMPLITUDE`], capped by
/// the problem's largest step) of lowest energy. Returns the new energy when the move lowered
/// `energy` (the problem's at its current point) by more than [`MIN_GAIN`] of it, with the
/// problem at the new point and evaluated there without Jacobian; otherwise the problem is
/// left at its point, evaluated without Jacobian, and `None` returned. `normal` must hold the
/// factorisation of the tension-only matrix at the current point, which must be the problem's
/// last evaluation with Jacobian.
pub(crate) fn leave_saddle(
    p: &mut Problem,
    normal: &mut NormalEquations,
    energy: f64,
) -> Option<f64> {
    let Some((v, nu)) = negative_motion(p, normal) else {
        tracing::trace!("no motion of negative curvature");
        return None;
    };
    let share = vertex_part(p, &v);
    if share > MAX_VERTEX_SHARE {
        tracing::trace!(
            curvature = 1.0 - nu,
            vertex_part = share,
            "the motion of negative curvature moves the form: not taken"
        );
        return None;
    }
    let cap = if p.max_step > 0.0 {
        p.max_step
    } else {
        f64::INFINITY
    };
    let origin = p.x.clone();
    let mut best: Option<(f64, f64)> = None;
    for sign in [1.0, -1.0] {
        let mut amplitude = FIRST_AMPLITUDE;
        let mut last = energy;
        for _ in 0..=MAX_DOUBLINGS {
            if amplitude > cap {
                break;
            }
            p.x.copy_from_slice(&origin);
            super::lm::apply(p, &v, sign * amplitude);
            p.evaluate(false);
            let e = p.energy();
            if !(e.is_finite() && e < last) {
                break;
            }
            if best.is_none_or(|(b, _)| e < b) {
                best = Some((e, sign * amplitude));
            }
            last = e;
            amplitude *= 2.0;
        }
    }
    p.x.copy_from_slice(&origin);
    let taken = best.filter(|&(e, _)| energy - e > MIN_GAIN * energy.abs().max(f64::MIN_POSITIVE));
    match taken {
        Some((e, a)) => {
            super::lm::apply(p, &v, a);
            p.evaluate(false);
            tracing::debug!(
                curvature = 1.0 - nu,
                vertex_part = share,
                amplitude = a,
                before = energy,
                after = e,
                "left a saddle along negative curvature"
            );
            Some(p.energy())
        }
        None => {
            p.evaluate(false);
            tracing::trace!(
                curvature = 1.0 - nu,
                "the energy does not fall along the motion of negative curvature"
            );
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Goal, Limits, Solver};
    use super::*;

    /// A strut of two springs of rest `rest` between fixed ends `2 rest (1 - squeeze)` apart,
    /// its middle particle on the straight line between them: the springs are compressed and
    /// the gradient is zero, a saddle. Along the line the middle is held (either way squeezes
    /// one spring more), across it both springs relax.
    fn strut(k: f64, rest: f64, squeeze: f64) -> Problem {
        let half = rest * (1.0 - squeeze);
        let mut p = Problem::default();
        p.add_particle([-half, 0.0, 0.0], true);
        p.add_particle([half, 0.0, 0.0], true);
        p.add_particle([0.0, 0.0, 0.0], false);
        let t = p.term("length");
        for end in [0, 1] {
            let row = p.add_row(t, k, &[end, 2]);
            p.goals.push(Goal::Distance { row, rest });
        }
        p.max_step = 0.05;
        p.leave_saddles = true;
        p
    }

    /// The fast solver leaves the strut's straight saddle and settles where both springs are
    /// at rest: the middle off the line by `rest sqrt(1 - (1 - squeeze)^2)`, the energy zero.
    #[test]
    fn a_compressed_strut_bows_out_instead_of_stopping_straight() {
        let (k, rest, squeeze) = (1e6, 0.1, 0.005);
        let mut p = strut(k, rest, squeeze);
        p.evaluate(false);
        let straight = p.energy();
        assert!(straight > 0.2, "the straight strut holds {straight} J");
        let mut ne = NormalEquations::default();
        let out = Solver::Fast.run(
            &mut p,
            &mut ne,
            Limits {
                tolerance: 1e-7,
                max_iterations: 100,
            },
        );
        assert!(out.converged, "{out:?}");
        assert!(out.energy < 1e-9 * straight, "{out:?}");
        let x = p.x[2];
        let off = (x[1] * x[1] + x[2] * x[2]).sqrt();
        let expected = rest * (1.0 - (1.0 - squeeze) * (1.0 - squeeze)).sqrt();
        assert!(x[0].abs() < 1e-7, "{x:?}");
        assert!(
            (off - expected).abs() < 1e-6,
            "{off} off the line, not {expected}"
        );
        // A problem that does not ask for it (the coarse pass) is certified at the saddle.
        let mut p = strut(k, rest, squeeze);
        p.leave_saddles = false;
        certified_at_the_saddle(p);
    }

    /// Solves `p` (a strut at its saddle) and asserts it is certified where it is.
    fn certified_at_the_saddle(mut p: Problem) {
        p.evaluate(false);
        let straight = p.energy();
        let out = Solver::Fast.run(
            &mut p,
            &mut NormalEquations::default(),
            Limits {
                tolerance: 1e-7,
                max_iterations: 100,
            },
        );
        assert!(
            out.converged && (out.energy - straight).abs() < 1e-12,
            "{out:?}"
        );
        assert_eq!(p.x[2], [0.0; 3]);
    }

    /// At the saddle the power iteration finds a motion across the line (the middle particle's
    /// only freedom that relaxes the springs) with negative curvature.
    #[test]
    fn the_motion_found_at_the_saddle_is_across_the_strut() {
        let mut p = strut(1e6, 0.1, 0.005);
        p.evaluate(true);
        let mut ne = NormalEquations::default();
        ne.assemble_with(&p, true);
        assert!(ne.solve_step(0.0).is_some());
        let (v, nu) = negative_motion(&p, &mut ne).expect("a motion of negative curvature");
        assert!(nu > 2.0, "1 - mu = {nu}");
        assert!(v[0].abs() < 1e-9, "{v:?}");
        assert!(
            ((v[1] * v[1] + v[2] * v[2]).sqrt() - 1.0).abs() < 1e-12,
            "{v:?}"
        );
    }

    /// Where the middle particle is a vertex, the motion across the strut moves the form: it is
    /// not taken, and the solve is certified at the saddle as before.
    #[test]
    fn a_saddle_whose_motion_moves_a_vertex_is_left_to_the_certificate() {
        let mut p = strut(1e6, 0.1, 0.005);
        p.vertex_count = 3;
        p.vertex_faces = vec![Vec::new(); 3];
        p.vertex_normal = vec![[0.0, 0.0, 1.0]; 3];
        certified_at_the_saddle(p);
    }

    /// A stretched strut (ends further apart than the rests) is at a minimum on the line:
    /// nothing of negative curvature is found and the solver leaves it where it is.
    #[test]
    fn a_stretched_strut_has_no_saddle_to_leave() {
        let mut p = strut(1e6, 0.1, -0.005);
        p.evaluate(true);
        let mut ne = NormalEquations::default();
        ne.assemble_with(&p, true);
        assert!(ne.solve_step(0.0).is_some());
        assert!(negative_motion(&p, &mut ne).is_none());
        let energy = p.energy();
        assert!(leave_saddle(&mut p, &mut ne, energy).is_none());
        assert_eq!(p.x[2], [0.0; 3]);
    }
}
