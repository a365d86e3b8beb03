//! A problem written out for another solver: the particles, the goals with their physical
//! weights and the start frames, as `meshtwin/problem@1`, so that a general-purpose
//! least-squares peer can be run on exactly the problem the pipeline solves.

use serde::{Deserialize, Serialize};

use super::eval::{Goal, Problem};

/// The format tag of an exported problem.
pub const PROBLEM_FORMAT: &str = "meshtwin/problem@1";

/// A member's particles, end vertices and start bending-plane normal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExportedMember {
    /// The polyline's particles, first vertex to second.
    pub particles: Vec<usize>,
    /// The two end vertices.
    pub vertices: [usize; 2],
    /// The bending-plane normal at the start (the fallback where it cannot be computed).
    pub normal: [f64; 3],
}

/// One goal with its physical weight (energy `1/2 w r^2` per row).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ExportedGoal {
    /// `|x_b - x_a| - rest`.
    Distance {
        /// `[a, b]`.
        particles: [usize; 2],
        /// Rest distance, metres.
        rest: f64,
        /// Row weight.
        weight: f64,
    },
    /// Turning at a joint: in-plane angle about the member's bending-plane normal minus
    /// `rest`, and the lateral angle about the chord-cross-normal axis.
    Bend {
        /// `[prev, mid, next]`.
        particles: [usize; 3],
        /// Rest in-plane angle, radians.
        rest: f64,
        /// The member whose bending plane is used.
        member: usize,
        /// Weight of the in-plane row.
        weight: f64,
        /// Weight of the lateral row.
        lateral_weight: f64,
    },
    /// A free span's turning between its clamps: the in-plane angle `t`, about the member's
    /// bending-plane normal, from `x_1 - x_0` to `x_3 - x_2`, minus `rest`, through the
    /// pseudo-Huber transform `r = t sqrt(2 / (s + 1))`, `s = sqrt(1 + (t / delta)^2)`.
    Turning {
        /// `[p0, p1, p2, p3]`.
        particles: [usize; 4],
        /// Rest turning, radians.
        rest: f64,
        /// The member whose bending plane is used.
        member: usize,
        /// Transition angle, radians.
        delta: f64,
        /// Row weight.
        weight: f64,
    },
    /// Distances of the points from their least-squares plane, one row per point.
    Coplanar {
        /// The vertex particle, then its members' attachment points.
        particles: Vec<usize>,
        /// The vertex whose normal orients the plane.
        vertex: usize,
        /// Weight of each row.
        weight: f64,
    },
    /// `normal . (x_b - x_a)`: an anchored cylinder's attachment point in its plane.
    AnchorPlane {
        /// `[vertex, attachment point]`.
        particles: [usize; 2],
        /// The anchored cylinder's axis.
        normal: [f64; 3],
        /// Row weight.
        weight: f64,
    },
}

/// A problem as `meshtwin/problem@1`: particle `v < vertex_count` is vertex `v`; vertex
/// normals are recomputed from `faces` at each evaluation (the start ones are the fallback),
/// member normals as `(n_a + n_b) x chord`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExportedProblem {
    /// The format tag, [`PROBLEM_FORMAT`].
    pub format: String,
    /// Start positions, metres.
    pub particles: Vec<[f64; 3]>,
    /// Which particles are fixed.
    pub fixed: Vec<bool>,
    /// Number of vertex particles.
    pub vertex_count: usize,
    /// Quad faces over vertex particles.
    pub faces: Vec<[usize; 4]>,
    /// Start vertex normals (unit, or zero where unknown).
    pub vertex_normals: Vec<[f64; 3]>,
    /// Members.
    pub members: Vec<ExportedMember>,
    /// Goals.
    pub goals: Vec<ExportedGoal>,
}

impl ExportedProblem {
    /// Writes out `prob` at its current positions, its frames refreshed there.
    pub(crate) fn of(prob: &Problem) -> Self {
        let mut prob = prob.clone();
        prob.refresh();
        let w = |row: usize| prob.row_true_weight[row];
        let goals = prob
            .goals
            .iter()
            .map(|g| match *g {
                Goal::Distance { row, rest } => {
                    let p = prob.particles_of(row);
                    ExportedGoal::Distance {
                        particles: [p[0], p[1]],
                        rest,
                        weight: w(row),
                    }
                }
                Goal::Bend { row, rest, member } => {
                    let p = prob.particles_of(row);
                    ExportedGoal::Bend {
                        particles: [p[0], p[1], p[2]],
                        rest,
                        member,
                        weight: w(row),
                        lateral_weight: w(row + 1),
                    }
                }
                Goal::Turning {
                    row,
                    rest,
                    member,
                    delta,
                } => {
                    let p = prob.particles_of(row);
                    ExportedGoal::Turning {
                        particles: [p[0], p[1], p[2], p[3]],
                        rest,
                        member,
                        delta,
                        weight: w(row),
                    }
                }
                Goal::Coplanar { row, vertex, .. } => ExportedGoal::Coplanar {
                    particles: prob.particles_of(row).to_vec(),
                    vertex,
                    weight: w(row),
                },
                Goal::AnchorPlane { row, normal } => {
                    let p = prob.particles_of(row);
                    ExportedGoal::AnchorPlane {
                        particles: [p[0], p[1]],
                        normal,
                        weight: w(row),
                    }
                }
            })
            .collect();
        ExportedProblem {
            format: PROBLEM_FORMAT.to_string(),
            fixed: prob.unknown.iter().map(|u| u.is_none()).collect(),
            vertex_count: prob.vertex_count,
            faces: prob.faces.clone(),
            vertex_normals: prob.vertex_normal.clone(),
            members: prob
                .members
                .iter()
                .zip(&prob.member_normal)
                .map(|(m, n)| ExportedMember {
                    particles: m.particles.clone(),
                    vertices: m.vertices,
                    normal: *n,
                })
                .collect(),
            goals,
            particles: prob.x.clone(),
        }
    }

    /// The energy `1/2 sum w r^2` of this problem at positions `x` (one per particle), as this
    /// crate evaluates it: a check that a peer solves the same problem.
    pub fn energy_at(&self, x: &[[f64; 3]]) -> Option<f64> {
        if x.len() != self.particles.len() {
            return None;
        }
        let mut prob = Problem {
            vertex_count: self.vertex_count,
            faces: self.faces.clone(),
            ..Default::default()
        };
        prob.vertex_faces = vec![Vec::new(); self.vertex_count];
        for (f, q) in self.faces.iter().enumerate() {
            for &v in q {
                prob.vertex_faces.get_mut(v)?.push(f);
            }
        }
        for (p, &fixed) in x.iter().zip(&self.fixed) {
            prob.add_particle(*p, fixed);
        }
        prob.vertex_normal = self.vertex_normals.clone();
        for m in &self.members {
            prob.members.push(super::eval::MemberFrame {
                particles: m.particles.clone(),
                vertices: m.vertices,
            });
            prob.member_normal.push(m.normal);
            prob.member_lateral.push([0.0; 3]);
        }
        let term = prob.term("all");
        let n = x.len();
        let ok = |ps: &[usize]| ps.iter().all(|&i| i < n);
        for g in &self.goals {
            match g {
                ExportedGoal::Distance {
                    particles,
                    rest,
                    weight,
                } => {
                    if !ok(particles) {
                        return None;
                    }
                    let row = prob.add_row(term, *weight, particles);
                    prob.goals.push(Goal::Distance { row, rest: *rest });
                }
                ExportedGoal::Bend {
                    particles,
                    rest,
                    member,
                    weight,
                    lateral_weight,
                } => {
                    if !ok(particles) || *member >= self.members.len() {
                        return None;
                    }
                    prob.add_bend(term, [*weight, *lateral_weight], particles, *rest, *member);
                }
                ExportedGoal::Turning {
                    particles,
                    rest,
                    member,
                    delta,
                    weight,
                } => {
                    if !ok(particles)
                        || *member >= self.members.len()
                        || delta.is_nan()
                        || *delta <= 0.0
                        || delta.is_infinite()
                    {
                        return None;
                    }
                    let row = prob.add_row(term, *weight, particles);
                    prob.goals.push(Goal::Turning {
                        row,
                        rest: *rest,
                        member: *member,
                        delta: *delta,
                    });
                }
                ExportedGoal::Coplanar {
                    particles,
                    vertex,
                    weight,
                } => {
                    if !ok(particles) || *vertex >= self.vertex_count {
                        return None;
                    }
                    let row = prob.add_row(term, *weight, particles);
                    for _ in 1..particles.len() {
                        prob.add_row(term, *weight, particles);
                    }
                    prob.goals.push(Goal::Coplanar {
                        row,
                        count: particles.len(),
                        vertex: *vertex,
                    });
                }
                ExportedGoal::AnchorPlane {
                    particles,
                    normal,
                    weight,
                } => {
                    if !ok(particles) {
                        return None;
                    }
                    let row = prob.add_row(term, *weight, particles);
                    prob.goals.push(Goal::AnchorPlane {
                        row,
                        normal: *normal,
                    });
                }
            }
        }
        prob.refresh();
        prob.evaluate(false);
        let e = prob.energy();
        e.is_finite().then_some(e)
    }
}
