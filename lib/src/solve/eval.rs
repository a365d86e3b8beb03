//! Particles, goals and their residual rows: evaluation of residuals and Jacobian blocks.

use nalgebra::{Matrix3, Vector3};

use super::frames::{FrameJacobian, FrameLinks};

type V3 = Vector3<f64>;

/// A goal: one or more residual rows of one kind. Particles of each row are listed in
/// [`Problem::row_particles`]; the goal holds what its rows need besides positions.
#[derive(Clone, Debug)]
pub(crate) enum Goal {
    /// `|p1 - p0| - rest` on row `row` (particles p0, p1).
    Distance {
        /// The row.
        row: usize,
        /// Rest distance, metres.
        rest: f64,
    },
    /// In-plane and lateral turning at a joint (particles prev, mid, next): row `row` is the
    /// signed in-plane angle minus `rest`, row `row + 1` the lateral angle. The axes come from
    /// the member's bending-plane normal (`frames.rs`); once frames are linked, the rows also
    /// hold the particles that normal is made of, after these three.
    Bend {
        /// The in-plane row; the lateral row follows it.
        row: usize,
        /// Rest in-plane angle, radians.
        rest: f64,
        /// The member whose bending plane is used.
        member: usize,
    },
    /// A free span's turning between its clamps: the in-plane angle, about `member`'s
    /// bending-plane normal, from the direction `p1 - p0` (the rigid part before the span) to
    /// `p3 - p2` (the rigid part after it), minus `rest`, on row `row` (particles p0..p3, then
    /// the member's frame particles once linked). The row's residual is the pseudo-Huber
    /// transform of that angle `t` with transition `delta`: `t sqrt(2 / (s + 1))`,
    /// `s = sqrt(1 + (t / delta)^2)`, so that `1/2 w r^2 = w delta^2 (s - 1)`: quadratic
    /// (`1/2 w t^2`) below `delta`, linear (`w delta |t|`) above it.
    Turning {
        /// The row.
        row: usize,
        /// Rest turning, radians.
        rest: f64,
        /// The member whose bending plane is used.
        member: usize,
        /// Transition angle of the pseudo-Huber transform, radians (> 0).
        delta: f64,
    },
    /// Coplanarity of `count` points (the vertex particle and its members' attachment points):
    /// rows `row..row + count`, row k the distance of point k from the least-squares plane.
    Coplanar {
        /// First row.
        row: usize,
        /// Number of points (and rows).
        count: usize,
        /// The vertex, whose normal orients the fitted plane (its sign only).
        vertex: usize,
    },
    /// An anchored vertex's cylinder keeps its orientation: the attachment point (second
    /// particle) stays in the plane through the vertex (first particle) with fixed `normal`.
    AnchorPlane {
        /// The row.
        row: usize,
        /// The anchored cylinder's axis.
        normal: [f64; 3],
    },
}

/// A member's particles and end vertices, for its bending-plane normal.
#[derive(Clone, Debug)]
pub(crate) struct MemberFrame {
    /// The particles of the polyline, first vertex to second.
    pub particles: Vec<usize>,
    /// The two end vertices (indices into the vertex normal table).
    pub vertices: [usize; 2],
}

/// A problem: particles, goals, rows, and the frames the goals refer to.
#[derive(Clone, Debug, Default)]
pub(crate) struct Problem {
    /// Particle positions.
    pub x: Vec<[f64; 3]>,
    /// For each particle, its unknown block index, or `None` when fixed.
    pub unknown: Vec<Option<usize>>,
    /// Number of unknown blocks.
    pub unknowns: usize,
    /// Largest move of one particle in one solver step, metres (0: no limit).
    pub max_step: f64,
    /// The goals.
    pub goals: Vec<Goal>,
    /// Term index of each row.
    pub row_term: Vec<usize>,
    /// Weight of each row (energy 1/2 w r^2) in the problem being minimised; differs from
    /// `row_true_weight` for stiff rows while the augmented-Lagrangian loop runs.
    pub row_weight: Vec<f64>,
    /// The physical weight of each row.
    pub row_true_weight: Vec<f64>,
    /// Weight above which a row is treated by the augmented-Lagrangian loop (infinite when
    /// never).
    pub row_cap: Vec<f64>,
    /// Shift added to each row's residual (the multiplier over the penalty, `f / c`).
    pub row_shift: Vec<f64>,
    /// Scale of each row's Gauss-Newton term `w J^T J` in the assembled matrix, 1 but for a
    /// row whose residual is a transform `r(t)` of a measure `t` with a known energy
    /// curvature: there it makes the term `E''(t) dt dt^T` (a span turning row past its
    /// transition, where `w r'(t)^2` would be many times too stiff). Set by evaluation with
    /// Jacobian; the gradient `w r J` is not scaled.
    pub row_curvature: Vec<f64>,
    /// Row k's particles are `row_particles[row_offset[k]..row_offset[k + 1]]`.
    pub row_offset: Vec<usize>,
    /// Particles of all rows, concatenated.
    pub row_particles: Vec<usize>,
    /// Names of the terms, indexed by `row_term`.
    pub term_names: Vec<&'static str>,
    /// Residual of each row (after [`Problem::evaluate`]).
    pub r: Vec<f64>,
    /// Gradient of each row's residual with respect to each of its particles, aligned with
    /// `row_particles` (after [`Problem::evaluate`] with Jacobian).
    pub jac: Vec<[f64; 3]>,
    /// Members, for bending-plane frames.
    pub members: Vec<MemberFrame>,
    /// Quad faces over vertex particles, for vertex normals.
    pub faces: Vec<[usize; 4]>,
    /// Faces incident to each vertex.
    pub vertex_faces: Vec<Vec<usize>>,
    /// Number of vertices (vertex v is particle v).
    pub vertex_count: usize,
    /// Vertex normals at the last evaluation (unit, or zero when unknown).
    pub vertex_normal: Vec<[f64; 3]>,
    /// Bending-plane normal of each member at the last evaluation (unit).
    pub member_normal: Vec<[f64; 3]>,
    /// Lateral bending axis of each member (chord direction x plane normal).
    pub member_lateral: Vec<[f64; 3]>,
    /// How the frames depend on the particles, once [`Problem::link_frames`] has run: until
    /// then the bend rows see their frames as frozen.
    pub links: Option<FrameLinks>,
    /// The frames' derivatives at the last evaluation with Jacobian.
    pub frame_jacobian: FrameJacobian,
    /// Whether the bend rows' frames are functions of the particles inside the rows
    /// ([`Problem::link_frames`] at the solve's start; `frames.rs`), or frozen during each
    /// step and refreshed after it.
    pub differentiate_frames: bool,

    /// Second-order (geometric stiffness) terms of the distance rows at the last evaluation
    /// with Jacobian: `(row, w r / |d|, u)`, adding `w r / |d| (I - u u^T)` to the Hessian.
    /// A spring's tension or compression is the constraint force of the near-inextensible
    /// members; leaving it out (plain Gauss-Newton) makes buckled members converge linearly.
    pub geometric: Vec<(usize, f64, [f64; 3])>,
    /// Residual shifts (multipliers over caps, `f / c`) the stiff rows' multiplier rounds start
    /// from, one per row: the last frame's, for a warm start. Empty: start from zero.
    pub warm_shift: Vec<f64>,
    /// Constant forces on particles (N): a linear potential `-f . x` in the energy, with no
    /// curvature (gravity on the members' weight, [`crate::reconstruct::Gravity`]). Fixed
    /// particles' loads only add a constant and are skipped.
    pub loads: Vec<(usize, [f64; 3])>,
    /// Whether the fast solver leaves a saddle it would certify (`escape.rs`): set for the
    /// refinement, whose members can bow, and not for the coarse pass, whose chords are the
    /// straight members' estimates and whose saddle lies nearer the shape than its minima.
    pub leave_saddles: bool,
    /// The stiff rows' shifts at the end of a solve (`w r / c` of the physical problem), one
    /// per row (zero for the others), for the next frame's [`Problem::warm_shift`].
    pub final_shift: Vec<f64>,
}

/// The gradients of the turn `atan2(m . (e1 x e2), e1 . e2)` about the unit axis `m` with
/// respect to `e1` and `e2`, given `cdot = e1 . e2`, `s_m = m . (e1 x e2)` and
/// `d0 = s_m^2 + cdot^2 > 0`: `d atan2(s, c) = (c ds - s dc) / (s^2 + c^2)`.
fn turn_gradients(e1: V3, e2: V3, m: V3, cdot: f64, s_m: f64, d0: f64) -> (V3, V3) {
    (
        (e2.cross(&m) * cdot - e2 * s_m) / d0,
        (m.cross(&e1) * cdot - e1 * s_m) / d0,
    )
}

/// Least scale of a span turning row's Gauss-Newton term in the assembled matrix
/// ([`Problem::row_curvature`]). Below it the row's stiffness is its energy's own curvature:
/// the Gauss-Newton term of the transformed residual is `s^3 / 2` times that past the
/// transition, and a nearly flat frame of ladder readings (turnings a 0.04 rad cell apart)
/// crawled to its 200-iteration budget at steps ten times too short. The floor (reached 2.4
/// transitions past the rest) because far past it the curvature, `delta^2 / |t|^3`, changes by
/// orders within one step: with no floor two stability cases (every member at 56 cm, the
/// contradictory lengths) crawled to their budget instead (`docs/bench.md`, "Turning rows'
/// curvature").
pub(crate) const TURNING_CURVATURE_FLOOR: f64 = 0.25;

fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

fn arr(v: V3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

impl Problem {
    /// Adds a particle; returns its index.
    pub fn add_particle(&mut self, p: [f64; 3], fixed: bool) -> usize {
        self.x.push(p);
        if fixed {
            self.unknown.push(None);
        } else {
            self.unknown.push(Some(self.unknowns));
            self.unknowns += 1;
        }
        self.x.len() - 1
    }

    /// Index of a term by name, adding it when new.
    pub fn term(&mut self, name: &'static str) -> usize {
        match self.term_names.iter().position(|n| *n == name) {
            Some(i) => i,
            None => {
                self.term_names.push(name);
                self.term_names.len() - 1
            }
        }
    }

    /// Adds a row over `particles`; returns its index.
    pub fn add_row(&mut self, term: usize, weight: f64, particles: &[usize]) -> usize {
        if self.row_offset.is_empty() {
            self.row_offset.push(0);
        }
        self.row_term.push(term);
        self.row_weight.push(weight);
        self.row_true_weight.push(weight);
        self.row_cap.push(f64::INFINITY);
        self.row_shift.push(0.0);
        self.row_curvature.push(1.0);
        self.row_particles.extend_from_slice(particles);
        self.row_offset.push(self.row_particles.len());
        self.row_term.len() - 1
    }

    /// Adds a bend goal over the joint `[prev, mid, next]` of `member`'s polyline: its
    /// in-plane row (weight `weights[0]`, rest angle `rest`) and right after it its lateral
    /// row (weight `weights[1]`, rest 0) over the same particles, which evaluation and
    /// assembly read as a pair. Returns the in-plane row's index.
    pub fn add_bend(
        &mut self,
        term: usize,
        weights: [f64; 2],
        joint: &[usize],
        rest: f64,
        member: usize,
    ) -> usize {
        let row = self.add_row(term, weights[0], joint);
        self.add_row(term, weights[1], joint);
        self.goals.push(Goal::Bend { row, rest, member });
        row
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.row_term.len()
    }

    /// The particles of row `k`.
    pub fn particles_of(&self, k: usize) -> &[usize] {
        &self.row_particles[self.row_offset[k]..self.row_offset[k + 1]]
    }

    /// Energy `1/2 sum w r^2` at the last evaluation, less the loads' work `sum f . x`.
    pub fn energy(&self) -> f64 {
        let rows: f64 = self
            .r
            .iter()
            .zip(&self.row_weight)
            .map(|(r, w)| 0.5 * w * r * r)
            .sum();
        rows - self.load_work()
    }

    /// The loads on unknown particles: (particle, its unknown block, force). Fixed particles'
    /// loads only add a constant to the energy and are skipped.
    pub fn unknown_loads(&self) -> impl Iterator<Item = (usize, usize, &[f64; 3])> + '_ {
        self.loads
            .iter()
            .filter_map(|(i, f)| self.unknown[*i].map(|u| (*i, u, f)))
    }

    /// The loads' work `sum f . x` over the unknown particles at their current positions.
    pub fn load_work(&self) -> f64 {
        self.unknown_loads()
            .map(|(i, _, f)| (0..3).map(|c| f[c] * self.x[i][c]).sum::<f64>())
            .sum()
    }

    /// Adds the loads' part of the energy's gradient, `-f` per loaded unknown particle, to `g`
    /// (three entries per unknown).
    pub fn add_load_gradient(&self, g: &mut [f64]) {
        for (_, u, f) in self.unknown_loads() {
            for c in 0..3 {
                g[3 * u + c] -= f[c];
            }
        }
    }

    /// Evaluates every row's residual and, with `jacobian`, its gradients.
    /// A linked problem's frames are recomputed at the current positions first (with their
    /// derivatives when `jacobian`), so its residuals are one function of the particles;
    /// otherwise the frames are the last refreshed ones.
    pub fn evaluate(&mut self, jacobian: bool) {
        if self.links.is_some() {
            self.frames(jacobian);
        }
        let rows = self.rows();
        self.r.resize(rows, 0.0);
        if jacobian {
            self.jac.resize(self.row_particles.len(), [0.0; 3]);
            self.geometric.clear();
        }
        for g in 0..self.goals.len() {
            match self.goals[g].clone() {
                Goal::Distance { row, rest } => self.eval_distance(row, rest, jacobian),
                Goal::Bend { row, rest, member } => self.eval_bend(row, rest, member, jacobian),
                Goal::Turning {
                    row,
                    rest,
                    member,
                    delta,
                } => self.eval_turning(row, rest, member, delta, jacobian),
                Goal::Coplanar { row, count, vertex } => {
                    self.eval_coplanar(row, count, vertex, jacobian)
                }
                Goal::AnchorPlane { row, normal } => {
                    let n = v3(normal);
                    let [a, b] = [self.particles_of(row)[0], self.particles_of(row)[1]];
                    self.r[row] = n.dot(&(v3(self.x[b]) - v3(self.x[a])));
                    if jacobian {
                        let o = self.row_offset[row];
                        self.jac[o] = arr(-n);
                        self.jac[o + 1] = arr(n);
                    }
                }
            }
        }
        for (r, s) in self.r.iter_mut().zip(&self.row_shift) {
            *r += s;
        }
        // A non-finite residual never leaves evaluation: such a row counts as unsatisfied
        // by a large but finite amount and contributes no direction.
        for k in 0..rows {
            if !self.r[k].is_finite() {
                self.r[k] = 1e6;
                if jacobian {
                    for o in self.row_offset[k]..self.row_offset[k + 1] {
                        self.jac[o] = [0.0; 3];
                    }
                }
            }
        }
    }

    fn eval_distance(&mut self, row: usize, rest: f64, jacobian: bool) {
        let o = self.row_offset[row];
        let (a, b) = (self.row_particles[o], self.row_particles[o + 1]);
        let d = v3(self.x[b]) - v3(self.x[a]);
        let len = d.norm();
        self.r[row] = len - rest;
        if jacobian {
            let u = if len > 1e-12 { d / len } else { V3::zeros() };
            self.jac[o] = arr(-u);
            self.jac[o + 1] = arr(u);
            if len > 1e-12 {
                let c = self.row_weight[row] * (len - rest + self.row_shift[row]) / len;
                self.geometric.push((row, c, arr(u)));
            }
        }
    }

    fn eval_bend(&mut self, row: usize, rest: f64, member: usize, jacobian: bool) {
        let o = self.row_offset[row];
        let (a, b, c) = (
            self.row_particles[o],
            self.row_particles[o + 1],
            self.row_particles[o + 2],
        );
        let e1 = v3(self.x[b]) - v3(self.x[a]);
        let e2 = v3(self.x[c]) - v3(self.x[b]);
        let m = v3(self.member_normal[member]);
        let lateral_axis = v3(self.member_lateral[member]);
        let cross = e1.cross(&e2);
        let cdot = e1.dot(&e2);
        let s_m = m.dot(&cross);
        let s_l = lateral_axis.dot(&cross);
        let (ro, mid, end) = (
            self.row_offset[row],
            self.row_offset[row + 1],
            self.row_offset[row + 2],
        );
        if jacobian {
            // The frame's particles after the joint's three.
            self.jac[ro + 3..mid].fill([0.0; 3]);
            self.jac[mid + 3..end].fill([0.0; 3]);
        }
        // In-plane: the turn about the member's normal, atan2(m.(e1 x e2), e1.e2), which runs
        // continuously through a right angle. Lateral: the tilt of the turn out of that plane,
        // atan2(l.(e1 x e2), hypot(e1.e2, m.(e1 x e2))), measured against the whole in-plane
        // part of the turn. Measured against e1.e2 alone, it would jump by pi where a joint
        // bent in plane crosses a right angle with any lateral tilt (e1.e2 changes sign under
        // a small l.(e1 x e2)), and a squeezed member's kink hit that wall
        // (docs/stability.md, "contradictory lengths").
        let h = cdot.hypot(s_m);
        let [d0, d1] = [s_m * s_m + cdot * cdot, s_l * s_l + h * h];
        if d0 < 1e-30 {
            self.r[row] = 0.0;
            if jacobian {
                self.jac[ro..ro + 3].fill([0.0; 3]);
            }
        } else {
            self.r[row] = s_m.atan2(cdot) - rest;
            if jacobian {
                let (g1, g2) = turn_gradients(e1, e2, m, cdot, s_m, d0);
                self.jac[ro] = arr(-g1);
                self.jac[ro + 1] = arr(g1 - g2);
                self.jac[ro + 2] = arr(g2);
                self.add_frame_gradient(row, false, member, [cdot / d0, 0.0], cross);
            }
        }
        if d1 < 1e-30 {
            self.r[row + 1] = 0.0;
            if jacobian {
                self.jac[mid..mid + 3].fill([0.0; 3]);
            }
        } else {
            self.r[row + 1] = s_l.atan2(h);
            if jacobian {
                // d atan2(s_l, h) = (h ds_l - s_l dh) / (s_l^2 + h^2), with
                // dh = (c dc + s_m ds_m) / h; both ratios are at most 1 (0 where h is).
                let (qc, qm) = if h > 0.0 {
                    (cdot / h, s_m / h)
                } else {
                    (0.0, 0.0)
                };
                let l = lateral_axis;
                let g1 = (e2.cross(&l) * h - (e2 * qc + e2.cross(&m) * qm) * s_l) / d1;
                let g2 = (l.cross(&e1) * h - (e1 * qc + m.cross(&e1) * qm) * s_l) / d1;
                self.jac[mid] = arr(-g1);
                self.jac[mid + 1] = arr(g1 - g2);
                self.jac[mid + 2] = arr(g2);
                self.add_frame_gradient(row, true, member, [-s_l * qm / d1, h / d1], cross);
            }
        }
    }

    fn eval_turning(&mut self, row: usize, rest: f64, member: usize, delta: f64, jacobian: bool) {
        let o = self.row_offset[row];
        let q: [usize; 4] = std::array::from_fn(|k| self.row_particles[o + k]);
        let e1 = v3(self.x[q[1]]) - v3(self.x[q[0]]);
        let e2 = v3(self.x[q[3]]) - v3(self.x[q[2]]);
        let m = v3(self.member_normal[member]);
        let cross = e1.cross(&e2);
        let cdot = e1.dot(&e2);
        let s_m = m.dot(&cross);
        let d0 = s_m * s_m + cdot * cdot;
        let end = self.row_offset[row + 1];
        if jacobian {
            self.jac[o..end].fill([0.0; 3]);
        }
        if d0 < 1e-30 {
            self.r[row] = 0.0;
            return;
        }
        let t = s_m.atan2(cdot) - rest;
        let u = t / delta;
        let s = (1.0 + u * u).sqrt();
        let f = (2.0 / (s + 1.0)).sqrt();
        self.r[row] = t * f;
        if jacobian {
            // The energy's own curvature in t, E'' = (w delta^2)(1 / delta^2 s^3), over the
            // Gauss-Newton one, w r'^2 = w / (s f)^2: 2 / (s (s + 1)), 1 at t = 0 and about
            // 2 delta^2 / t^2 past the transition, held at or above TURNING_CURVATURE_FLOOR.
            self.row_curvature[row] = (2.0 / (s * (s + 1.0))).max(TURNING_CURVATURE_FLOOR);
            // d r / d t = 1 / (s f); the turn's gradients as in the bend rows, e1 and e2 apart.
            let k = 1.0 / (s * f);
            let (g1, g2) = turn_gradients(e1, e2, m, cdot, s_m, d0);
            let (g1, g2) = (g1 * k, g2 * k);
            self.jac[o] = arr(-g1);
            self.jac[o + 1] = arr(g1);
            self.jac[o + 2] = arr(-g2);
            self.jac[o + 3] = arr(g2);
            self.add_frame_gradient(row, false, member, [cdot / d0 * k, 0.0], cross);
        }
    }

    fn eval_coplanar(&mut self, row: usize, count: usize, vertex: usize, jacobian: bool) {
        let o = self.row_offset[row];
        let pts: Vec<V3> = (0..count)
            .map(|k| v3(self.x[self.row_particles[o + k]]))
            .collect();
        let centroid = pts.iter().fold(V3::zeros(), |acc, p| acc + p) / count as f64;
        let mut scatter = Matrix3::zeros();
        for p in &pts {
            let d = p - centroid;
            scatter += d * d.transpose();
        }
        let eig = scatter.symmetric_eigen();
        let (imin, _) =
            eig.eigenvalues
                .iter()
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |best, (i, &l)| {
                        if l < best.1 { (i, l) } else { best }
                    },
                );
        let mut n: V3 = eig.eigenvectors.column(imin).into_owned();
        if !n.iter().all(|c| c.is_finite()) || n.norm() < 0.5 {
            n = v3(self.vertex_normal[vertex]);
        }
        if n.dot(&v3(self.vertex_normal[vertex])) < 0.0 {
            n = -n;
        }
        let inv = 1.0 / count as f64;
        let residuals: Vec<f64> = pts.iter().map(|p| n.dot(&(p - centroid))).collect();
        self.r[row..row + count].copy_from_slice(&residuals);
        if !jacobian {
            return;
        }
        // The exact Jacobian, plane normal included: with A = sum over the other eigenpairs
        // of v v^T / (lambda_i - lambda_min) and q_k = A (p_k - c),
        // d r_k / d p_j = n [(delta_jk - 1/m) - (p_j - c) . q_k] - r_j q_k.
        // A frozen normal would make turning a cylinder's plane look as stiff as bending its
        // attachment points out of it, and the solver would crawl.
        let lmin = eig.eigenvalues[imin];
        let mut a = Matrix3::zeros();
        for i in 0..3 {
            if i == imin {
                continue;
            }
            let gap = eig.eigenvalues[i] - lmin;
            if gap > 1e-12 * (eig.eigenvalues.abs().max() + 1e-300) {
                let v = eig.eigenvectors.column(i);
                a += v * v.transpose() / gap;
            }
        }
        for k in 0..count {
            let q = a * (pts[k] - centroid);
            let ro = self.row_offset[row + k];
            for j in 0..count {
                let f = if j == k { 1.0 - inv } else { -inv };
                let g = n * (f - (pts[j] - centroid).dot(&q)) - q * residuals[j];
                self.jac[ro + j] = arr(g);
            }
        }
    }

    /// Per term: (count, rms, max |r|, energy) at the last evaluation.
    pub fn term_residuals(&self) -> Vec<(usize, f64, f64, f64)> {
        let mut out = vec![(0usize, 0.0f64, 0.0f64, 0.0f64); self.term_names.len()];
        for k in 0..self.rows() {
            let t = &mut out[self.row_term[k]];
            let r = self.r[k];
            t.0 += 1;
            t.1 += r * r;
            t.2 = t.2.max(r.abs());
            t.3 += 0.5 * self.row_weight[k] * r * r;
        }
        for t in &mut out {
            if t.0 > 0 {
                t.1 = (t.1 / t.0 as f64).sqrt();
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turning_row_energy_is_pseudo_huber() {
        // A span turning by theta toward -z about the member's normal +y, from the direction
        // 0 -> 1 to 2 -> 3; its energy is w delta^2 (s - 1), s = sqrt(1 + (t / delta)^2).
        for (theta, rest, delta) in [
            (0.3, 0.1, 0.1),
            (-0.2, 0.05, 0.02),
            (0.1001, 0.1, 0.1),
            (0.25, 0.1, 0.1),
        ] {
            let mut p = Problem::default();
            let d = [f64::cos(theta), 0.0, -f64::sin(theta)];
            for q in [
                [0.0, 0.0, 0.0],
                [0.1, 0.0, 0.0],
                [0.2, 0.0, 0.0],
                [0.2 + 0.1 * d[0], 0.0, 0.1 * d[2]],
            ] {
                p.add_particle(q, false);
            }
            p.members = vec![MemberFrame {
                particles: vec![0, 1, 2, 3],
                vertices: [0, 3],
            }];
            p.member_normal = vec![[0.0, 1.0, 0.0]];
            p.member_lateral = vec![[0.0, 0.0, 1.0]];
            let term = p.term("turning");
            let row = p.add_row(term, 3.0, &[0, 1, 2, 3]);
            p.goals.push(Goal::Turning {
                row,
                rest,
                member: 0,
                delta,
            });
            p.evaluate(true);
            let t: f64 = theta - rest;
            let s = (1.0 + (t / delta).powi(2)).sqrt();
            assert!((p.energy() - 3.0 * delta * delta * (s - 1.0)).abs() < 1e-12);
            // Below the transition the row is the angle itself, above it grows as its root.
            assert!(p.r[row].abs() <= t.abs() + 1e-15);
            // The assembled term along a turn of the last segment, w c (J v)^2 with c the
            // row's curvature scale, is the energy's second derivative in the turn (by
            // central differences), not the Gauss-Newton w (J v)^2, down to the floor.
            let o = p.row_offset[row];
            let v = [-0.1 * theta.sin(), 0.0, -0.1 * theta.cos()];
            let jv: f64 = (0..3).map(|c| p.jac[o + 3][c] * v[c]).sum();
            let (assembled, gauss_newton) = (3.0 * p.row_curvature[row] * jv * jv, 3.0 * jv * jv);
            let energy_at = |a: f64| {
                let mut q = p.clone();
                q.x[3] = [0.2 + 0.1 * a.cos(), 0.0, -0.1 * a.sin()];
                q.evaluate(false);
                q.energy()
            };
            let h = 1e-4;
            let fd =
                (energy_at(theta + h) - 2.0 * energy_at(theta) + energy_at(theta - h)) / (h * h);
            let expected = fd.max(TURNING_CURVATURE_FLOOR * gauss_newton);
            assert!(
                (assembled - expected).abs() < 1e-5 * expected.abs().max(1.0),
                "theta {theta}: assembled {assembled}, energy's {fd}, Gauss-Newton {gauss_newton}"
            );
            if (t / delta).abs() > 1.0 {
                assert!(
                    gauss_newton > 1.5 * fd,
                    "past the transition Gauss-Newton is stiffer"
                );
            }
        }
    }

    /// Finite-difference check of every goal kind's Jacobian.
    #[test]
    fn jacobians_match_finite_differences() {
        let mut p = Problem::default();
        let pts = [
            [0.0, 0.0, 0.0],
            [0.3, 0.05, 0.01],
            [0.55, 0.02, 0.07],
            [0.8, -0.04, 0.03],
            [0.1, 0.3, 0.02],
            [-0.2, 0.1, 0.05],
            // Placed below: a joint bent past a right angle in plane, tilted out of it.
            [1.0, 0.0, 0.0],
        ];
        for q in pts {
            p.add_particle(q, false);
        }
        p.vertex_count = 6;
        p.vertex_faces = vec![vec![0], vec![0], vec![0], vec![], vec![0], vec![]];
        p.faces = vec![[0, 1, 2, 4]];
        p.members = vec![MemberFrame {
            particles: vec![0, 1, 2, 3],
            vertices: [0, 3],
        }];
        let t = p.term("t");
        let r0 = p.add_row(t, 1.0, &[0, 2]);
        p.goals.push(Goal::Distance { row: r0, rest: 0.4 });
        let r1 = p.add_bend(t, [1.0, 1.0], &[1, 2, 3], 0.1, 0);
        let r2 = p.add_row(t, 1.0, &[0, 1, 4, 5]);
        for _ in 1..4 {
            p.add_row(t, 1.0, &[0, 1, 4, 5]);
        }
        p.goals.push(Goal::Coplanar {
            row: r2,
            count: 4,
            vertex: 0,
        });
        let r3 = p.add_row(t, 1.0, &[0, 5]);
        p.goals.push(Goal::AnchorPlane {
            row: r3,
            normal: [0.0, 0.6, 0.8],
        });
        // A line through one vertex (the coarse pass's bias rows): both ends of its frame are
        // that vertex, whose normal then counts twice.
        p.members.push(MemberFrame {
            particles: vec![1, 0, 4],
            vertices: [0, 0],
        });
        let r4 = p.add_bend(t, [1.0, 1.0], &[1, 0, 4], -0.2, 1);
        let r5 = p.add_bend(t, [1.0, 1.0], &[2, 3, 6], 1.5, 0);
        // A span's turning from the direction 0 -> 1 to 2 -> 3, past its transition.
        let r6 = p.add_row(t, 1.0, &[0, 1, 2, 3]);
        p.goals.push(Goal::Turning {
            row: r6,
            rest: 0.05,
            member: 0,
            delta: 0.02,
        });
        p.refresh();
        // Particle 6 turns the polyline at particle 3 by `turn` about member 0's normal and
        // tilts it by about `tilt` about its lateral axis (its frame does not depend on 6).
        let place = |p: &Problem, turn: f64, tilt: f64| -> [f64; 3] {
            let (m, l) = (v3(p.member_normal[0]), v3(p.member_lateral[0]));
            let t1 = (v3(p.x[3]) - v3(p.x[2])).normalize();
            let e2 = t1 * turn.cos() + m.cross(&t1) * turn.sin() + l.cross(&t1) * tilt;
            arr(v3(p.x[3]) + e2 * 0.2)
        };
        p.x[6] = place(&p, 100f64.to_radians(), 0.1);
        p.link_frames();
        assert_eq!(p.particles_of(r4), &[1, 0, 4, 2]);
        // The member's frame is made of its ends and the face around vertex 0: its bend rows
        // now hold particles 0 and 4 too.
        assert_eq!(p.particles_of(r1), &[1, 2, 3, 0, 4]);
        assert_eq!(p.particles_of(r6), &[0, 1, 2, 3, 4]);
        p.evaluate(true);
        let base_r = p.r.clone();
        let jac = p.jac.clone();
        let coplanar = r2..r2 + 4;
        let coplanar_energy =
            |q: &Problem| -> f64 { coplanar.clone().map(|k| 0.5 * q.r[k] * q.r[k]).sum() };
        let e0 = coplanar_energy(&p);
        let h = 1e-7;
        for part in 0..p.x.len() {
            for c in 0..3 {
                let mut q = p.clone();
                q.x[part][c] += h;
                q.evaluate(false);
                let analytic_of = |k: usize| {
                    p.particles_of(k)
                        .iter()
                        .position(|&pp| pp == part)
                        .map(|j| jac[p.row_offset[k] + j][c])
                        .unwrap_or(0.0)
                };
                for k in 0..p.rows() {
                    let fd = (q.r[k] - base_r[k]) / h;
                    let analytic = analytic_of(k);
                    assert!(
                        (fd - analytic).abs() < 1e-5 * (1.0 + fd.abs()),
                        "row {k} particle {part} coord {c}: fd {fd} analytic {analytic}"
                    );
                }
                // The coplanarity rows freeze the fitted plane's normal (Gauss-Newton); by the
                // envelope theorem the gradient of their energy is still exact.
                let fd = (coplanar_energy(&q) - e0) / h;
                let analytic: f64 = coplanar.clone().map(|k| base_r[k] * analytic_of(k)).sum();
                assert!(
                    (fd - analytic).abs() < 1e-5 * (1.0 + fd.abs()) + 1e-7,
                    "coplanarity energy, particle {part} coord {c}: fd {fd} analytic {analytic}"
                );
            }
        }
        // The lateral row is continuous where the in-plane turn crosses a right angle (against
        // e1.e2 alone it jumped there from about 1.2 to 1.9 rad at this tilt).
        let lateral_at = |turn: f64| {
            let mut q = p.clone();
            q.x[6] = place(&q, turn.to_radians(), 0.05);
            q.evaluate(false);
            (q.r[r5], q.r[r5 + 1])
        };
        let (below, above) = (lateral_at(89.5), lateral_at(90.5));
        assert!(
            (above.0 - below.0 - 1f64.to_radians()).abs() < 1e-3,
            "{below:?} {above:?}"
        );
        assert!((above.1 - below.1).abs() < 1e-3, "{below:?} {above:?}");
        assert!(below.1.abs() < 0.2, "a small tilt reads small: {below:?}");
    }
}
