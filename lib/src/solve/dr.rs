//! Kangaroo-style dynamic relaxation (the baseline the paper ran in Rhino).
//!
//! Every goal proposes, for each of its particles, the move that would satisfy it alone;
//! each particle moves by the stiffness-weighted average of its proposals, which is the block
//! Jacobi step `-D_i^-1 g_i` with `D_i` the particle's 3x3 block of `J^T W J`. A momentum term
//! carries the motion between iterations (a damped heavy ball); when the energy rises the
//! velocities are reset (kinetic damping, as in Barnes's dynamic relaxation) and the step is
//! halved. The fixed point is where every particle's net force is zero: the same
//! equilibrium as the fast solver's.

use nalgebra::{Matrix3, Vector3};

use super::eval::Problem;
use super::lm::apply;
use super::normal::NormalEquations;
use super::{Limits, Outcome};

/// Momentum kept between iterations.
const MOMENTUM: f64 = 0.9;

pub(crate) fn solve(p: &mut Problem, normal: &mut NormalEquations, limits: Limits) -> Outcome {
    let n = 3 * p.unknowns;
    let mut velocity = vec![0.0; n];
    let mut omega: f64 = 1.0;
    let mut iterations = 0;
    p.refresh_frozen();
    p.evaluate(true);
    let mut energy = p.energy();
    // The particle-wise move: cheap to evaluate, and checked by the full certificate only
    // when it is already below tolerance (so the certificate is computed rarely).
    let check_every = 50;
    while iterations < limits.max_iterations {
        iterations += 1;
        let mv = jacobi_move(p);
        let move_norm = super::max_block_norm(&mv);
        if move_norm < 0.1 * limits.tolerance && iterations % check_every == 0 {
            let (step, _) = super::certify(p, normal);
            if step < limits.tolerance {
                break;
            }
        }
        for k in 0..n {
            velocity[k] = MOMENTUM * velocity[k] + omega * mv[k];
        }
        let saved = p.x.clone();
        apply(p, &velocity, 1.0);
        p.refresh_frozen();
        p.evaluate(true);
        let trial = p.energy();
        if !trial.is_finite() || trial > energy * (1.0 + 1e-12) + 1e-300 {
            // Kinetic damping: stop, go back, take a plain smaller step.
            p.x = saved;
            velocity.iter_mut().for_each(|v| *v = 0.0);
            omega = (omega * 0.5).max(1e-3);
            p.refresh_frozen();
            p.evaluate(true);
        } else {
            energy = trial;
            omega = (omega * 1.05).min(1.0);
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

/// `-D_i^-1 g_i` for every unknown particle: each goal's per-particle gradient and stiffness
/// accumulated over the rows, in one pass (no matrix is assembled).
fn jacobi_move(p: &Problem) -> Vec<f64> {
    let mut blocks = vec![Matrix3::<f64>::zeros(); p.unknowns];
    let mut grads = vec![Vector3::<f64>::zeros(); p.unknowns];
    for k in 0..p.rows() {
        let (w, r, o) = (p.row_weight[k], p.r[k], p.row_offset[k]);
        for (a, &pa) in p.particles_of(k).iter().enumerate() {
            if let Some(u) = p.unknown[pa] {
                let g = Vector3::from(p.jac[o + a]);
                grads[u] += g * (w * r);
                blocks[u] += g * g.transpose() * w;
            }
        }
    }
    for (_, u, f) in p.unknown_loads() {
        grads[u] -= Vector3::from(*f);
    }
    let mut out = vec![0.0; 3 * p.unknowns];
    for j in 0..p.unknowns {
        let m = blocks[j];
        let g = grads[j];
        let reg = Matrix3::identity() * (1e-9 * m.trace().abs() + 1e-300);
        if let Some(inv) = (m + reg).try_inverse() {
            let d = -(inv * g);
            if d.iter().all(|v| v.is_finite()) {
                out[3 * j] = d.x;
                out[3 * j + 1] = d.y;
                out[3 * j + 2] = d.z;
            }
        }
    }
    out
}
