//! The motion of a solved problem's free vertices that its energy resists least.
//!
//! At the answer, the energy's Gauss-Newton Hessian `H` reduced to the free vertices (every
//! other particle following at its optimum, the Schur complement) has a smallest eigenvalue:
//! the stiffness of the motion the readings and the model's physics pin down least. Its
//! inverse is the vertex block of `H^-1`, so inverse iteration needs only solves with the
//! factor the solver's certificate already uses. A near-mechanism (a quad net that shears
//! where nothing anchors it, as a cylinder free at its top twists) shows as a stiffness
//! orders of magnitude below the rest, with a vertex motion that changes the readings only at
//! second order.

use super::NormalEquations;
use super::eval::Problem;

/// Inverse-iteration steps at most.
const MAX_ITERATIONS: usize = 100;
/// Converged when the eigenvalue changes by less than this fraction between two steps.
const TOLERANCE: f64 = 1e-7;

/// The softest vertex motion of a problem at its current point.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct SoftestMotion {
    /// Energy curvature along the motion whose free-vertex part has unit Euclidean norm,
    /// J/m^2.
    pub stiffness: f64,
    /// Per particle (fixed ones zero): the motion, its free-vertex part of unit norm, the
    /// other particles' part their optimal follow-up.
    pub motion: Vec<[f64; 3]>,
    /// Inverse-iteration steps run.
    pub iterations: usize,
    /// Whether the iteration met its tolerance.
    pub converged: bool,
}

/// The softest vertex motion of `problem` at its current point, from the full Hessian or,
/// where that is not positive definite (compressed rows), from its positive semi-definite
/// part; `None` without free vertices or when neither factors.
pub(crate) fn softest_vertex_motion(
    problem: &mut Problem,
    normal: &mut NormalEquations,
) -> Option<SoftestMotion> {
    problem.refresh_frozen();
    problem.evaluate(true);
    let dofs: Vec<usize> = (0..problem.vertex_count.min(problem.unknown.len()))
        .filter_map(|v| problem.unknown[v])
        .flat_map(|u| 3 * u..3 * u + 3)
        .collect();
    if dofs.is_empty() {
        return None;
    }
    for tension_only in [false, true] {
        normal.assemble_with(problem, tension_only);
        if let Some((stiffness, full, iterations, converged)) =
            normal.softest_reduced_mode(&dofs, MAX_ITERATIONS, TOLERANCE)
        {
            // Leave the full Hessian assembled; it already is unless its positive part was.
            if tension_only {
                normal.assemble_with(problem, false);
            }
            let motion = problem
                .unknown
                .iter()
                .map(|u| match u {
                    Some(u) => [full[3 * u], full[3 * u + 1], full[3 * u + 2]],
                    None => [0.0; 3],
                })
                .collect();
            return Some(SoftestMotion {
                stiffness,
                motion,
                iterations,
                converged,
            });
        }
    }
    normal.assemble_with(problem, false);
    None
}
