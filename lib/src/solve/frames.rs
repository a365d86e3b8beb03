//! The frames the bend rows measure their angles in (vertex normals, members' bending-plane
//! normals and lateral axes), computed from the particles at every evaluation, with their
//! derivatives.
//!
//! A vertex normal is the normalised sum of its faces' unit diagonal crosses; a member's
//! bending-plane normal is `(n_a + n_b) x chord`, normalised, and its lateral axis
//! `chord / |chord| x m`. Both are functions of the particles, so a bend row depends on the
//! particles of its joint and on those its member's frame is made of (the member's ends and
//! every corner of the faces around its two end vertices). [`Problem::link_frames`] adds
//! those particles to the bend rows once, before a solve, and evaluation adds the frame's
//! derivative to their Jacobian blocks.
//!
//! Why not frozen frames, refreshed between steps (what the solvers did until issue 3): the
//! objective then moves under the solver after every accepted step, and where the frames turn
//! fast the energy climbs instead of falling (the cylinder's coarse pass, from 6e3 to 3e6 J;
//! its refinement wandered 118 mm off). With the frames inside the rows the energy is one
//! function of the particles, the one the least-squares peer (`bench/peer/`) has always
//! minimised. The price is a denser pattern: an iteration costs 2.4x to 3.5x more
//! (`docs/bench.md`, "Frames inside the rows").

use nalgebra::{Matrix3, Vector3};

use super::eval::{Goal, MemberFrame, Problem};

type V3 = Vector3<f64>;
type M3 = Matrix3<f64>;

/// How the frames depend on the particles, built once per problem by
/// [`Problem::link_frames`].
#[derive(Clone, Debug, Default)]
pub(crate) struct FrameLinks {
    /// Vertex v's star (the corners of its faces, sorted) is
    /// `star[star_offset[v]..star_offset[v + 1]]`.
    star_offset: Vec<usize>,
    star: Vec<usize>,
    /// For vertex v, face i of `vertex_faces[v]`, corner c: the corner's position in v's star,
    /// at `corner_slot[corner_offset[v] + 4 i + c]`.
    corner_offset: Vec<usize>,
    corner_slot: Vec<usize>,
    /// Member m's frame particles (its ends and its end vertices' stars, sorted) are
    /// `deps[deps_offset[m]..deps_offset[m + 1]]`.
    deps_offset: Vec<usize>,
    deps: Vec<usize>,
    /// Member m's end vertices' star entries, as positions among its frame particles: the
    /// first vertex's star, then the second's, from `star_slot_offset[m]`.
    star_slot_offset: Vec<usize>,
    star_slot: Vec<usize>,
    /// Positions of member m's first and last particle among its frame particles.
    ends: Vec<[usize; 2]>,
    /// For a bend goal's in-plane row: where its member's frame particles sit in the row's
    /// particle list, from `row_slot[row]` (`usize::MAX` for other rows).
    row_slot: Vec<usize>,
    slots: Vec<usize>,
}

/// Per-evaluation frame derivatives, aligned with [`FrameLinks`].
#[derive(Clone, Debug, Default)]
pub(crate) struct FrameJacobian {
    /// d n_v / d x_q for q in v's star.
    vertex: Vec<M3>,
    /// Whether vertex v's normal was computed at this evaluation (else kept, derivative 0).
    vertex_ok: Vec<bool>,
    /// d m / d x_q and d l / d x_q for q among the member's frame particles.
    normal: Vec<M3>,
    lateral: Vec<M3>,
}

fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

fn arr(v: V3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// `[a]x`: the matrix with `[a]x b = a x b`.
fn skew(a: V3) -> M3 {
    M3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// `I - u u^T` for a unit `u`.
fn projector(u: V3) -> M3 {
    M3::identity() - u * u.transpose()
}

impl Problem {
    /// Adds to every bend row the particles its member's frame is made of, once. Rows keep
    /// their own particles first (`[prev, mid, next]`), so everything that reads a bend row's
    /// joint reads the same three particles.
    pub fn link_frames(&mut self) {
        if self.links.is_some() {
            return;
        }
        let nv = self.vertex_count;
        let mut links = FrameLinks::default();
        links.star_offset.push(0);
        links.corner_offset.push(0);
        for v in 0..nv {
            let mut star: Vec<usize> = self
                .vertex_faces
                .get(v)
                .into_iter()
                .flatten()
                .flat_map(|&f| self.faces[f])
                .collect();
            star.sort_unstable();
            star.dedup();
            for &f in self.vertex_faces.get(v).into_iter().flatten() {
                for q in self.faces[f] {
                    links
                        .corner_slot
                        .push(star.binary_search(&q).unwrap_or_default());
                }
            }
            links.star.extend_from_slice(&star);
            links.star_offset.push(links.star.len());
            links.corner_offset.push(links.corner_slot.len());
        }
        links.deps_offset.push(0);
        links.star_slot_offset.push(0);
        for MemberFrame {
            particles,
            vertices,
        } in &self.members
        {
            let first = particles.first().copied().unwrap_or(0);
            let last = particles.last().copied().unwrap_or(0);
            let star_of = |v: usize| {
                if v < nv {
                    &links.star[links.star_offset[v]..links.star_offset[v + 1]]
                } else {
                    &[][..]
                }
            };
            let mut deps = vec![first, last];
            for &v in vertices {
                deps.extend_from_slice(star_of(v));
            }
            deps.sort_unstable();
            deps.dedup();
            let slot = |q: usize| deps.binary_search(&q).unwrap_or_default();
            let mut star_slot = Vec::new();
            for &v in vertices {
                star_slot.extend(star_of(v).iter().map(|&q| slot(q)));
            }
            links.ends.push([slot(first), slot(last)]);
            links.star_slot.extend(star_slot);
            links.star_slot_offset.push(links.star_slot.len());
            links.deps.extend_from_slice(&deps);
            links.deps_offset.push(links.deps.len());
        }
        // The bend rows' particle lists, extended by their frame particles.
        let rows = self.rows();
        // Per row: its member, and whether it is a goal's in-plane row (the lateral row after
        // it has the same particles and shares its slots).
        let mut member_of_row = vec![usize::MAX; rows];
        let mut in_plane = vec![false; rows];
        for g in &self.goals {
            if let Goal::Bend { row, member, .. } = *g
                && member < self.members.len()
                && row + 1 < rows
            {
                member_of_row[row] = member;
                member_of_row[row + 1] = member;
                in_plane[row] = true;
            }
            if let Goal::Turning { row, member, .. } = *g
                && member < self.members.len()
                && row < rows
            {
                member_of_row[row] = member;
                in_plane[row] = true;
            }
        }
        links.row_slot = vec![usize::MAX; rows];
        let mut offset = Vec::with_capacity(rows + 1);
        let mut particles = Vec::with_capacity(self.row_particles.len());
        offset.push(0);
        for (k, &member) in member_of_row.iter().enumerate() {
            let own = &self.row_particles[self.row_offset[k]..self.row_offset[k + 1]];
            let start = particles.len();
            particles.extend_from_slice(own);
            if member != usize::MAX {
                let deps = &links.deps[links.deps_offset[member]..links.deps_offset[member + 1]];
                for &q in deps {
                    if !own.contains(&q) {
                        particles.push(q);
                    }
                }
                if in_plane[k] {
                    let list = &particles[start..];
                    links.row_slot[k] = links.slots.len();
                    for &q in deps {
                        let pos = list.iter().position(|&p| p == q).unwrap_or_default();
                        links.slots.push(pos);
                    }
                }
            }
            offset.push(particles.len());
        }
        self.row_particles = particles;
        self.row_offset = offset;
        self.links = Some(links);
    }

    /// Recomputes the frames (vertex normals, bending-plane normals and lateral axes) at the
    /// current positions, without their derivatives. A frame that cannot be computed keeps
    /// its previous value.
    pub fn refresh(&mut self) {
        self.frames(false);
    }

    /// Refreshes the frames of a problem whose frames are frozen (not linked): the solvers
    /// call it after each accepted step. A linked problem's frames follow every evaluation,
    /// so this does nothing there.
    pub fn refresh_frozen(&mut self) {
        if self.links.is_none() {
            self.frames(false);
        }
    }

    /// The frames at the current positions and, with `jacobian` on a linked problem, their
    /// derivatives with respect to the particles.
    pub(crate) fn frames(&mut self, jacobian: bool) {
        let nv = self.vertex_count;
        if self.vertex_normal.len() != nv {
            self.vertex_normal = vec![[0.0; 3]; nv];
        }
        let with_jac = jacobian && self.links.is_some();
        let mut fj = std::mem::take(&mut self.frame_jacobian);
        if with_jac {
            let links = self.links.as_ref().expect("linked");
            fj.vertex.clear();
            fj.vertex.resize(links.star.len(), M3::zeros());
            fj.vertex_ok.clear();
            fj.vertex_ok.resize(nv, false);
            fj.normal.clear();
            fj.normal.resize(links.deps.len(), M3::zeros());
            fj.lateral.clear();
            fj.lateral.resize(links.deps.len(), M3::zeros());
        }
        for v in 0..nv {
            let mut n = V3::zeros();
            for (i, &f) in self.vertex_faces[v].iter().enumerate() {
                let q = self.faces[f];
                let d1 = v3(self.x[q[2]]) - v3(self.x[q[0]]);
                let d2 = v3(self.x[q[3]]) - v3(self.x[q[1]]);
                let c = d1.cross(&d2);
                let len = c.norm();
                if len > 0.0 && len.is_finite() {
                    let u = c / len;
                    n += u;
                    if with_jac {
                        let links = self.links.as_ref().expect("linked");
                        // d u = (I - u u^T) / |c| d c, with d c / d x for the corners
                        // q0..q3: [d2]x, -[d1]x, -[d2]x, [d1]x.
                        let pu = projector(u) / len;
                        let (a, b) = (pu * skew(d2), pu * skew(d1));
                        let base = links.star_offset[v];
                        let corners = links.corner_offset[v] + 4 * i;
                        for (c, block) in [a, -b, -a, b].into_iter().enumerate() {
                            fj.vertex[base + links.corner_slot[corners + c]] += block;
                        }
                    }
                }
            }
            let len = n.norm();
            let ok = len > 1e-9 && len.is_finite();
            if ok {
                self.vertex_normal[v] = arr(n / len);
            }
            if with_jac {
                let links = self.links.as_ref().expect("linked");
                let range = links.star_offset[v]..links.star_offset[v + 1];
                if ok {
                    let pn = projector(n / len) / len;
                    for block in &mut fj.vertex[range] {
                        *block = pn * *block;
                    }
                } else {
                    fj.vertex[range].fill(M3::zeros());
                }
                fj.vertex_ok[v] = ok;
            }
        }
        if self.member_normal.len() != self.members.len() {
            self.member_normal = vec![[0.0; 3]; self.members.len()];
            self.member_lateral = vec![[0.0; 3]; self.members.len()];
        }
        for m in 0..self.members.len() {
            let frame = &self.members[m];
            let first = v3(self.x[*frame.particles.first().unwrap_or(&0)]);
            let last = v3(self.x[*frame.particles.last().unwrap_or(&0)]);
            let chord = last - first;
            let [va, vb] = frame.vertices;
            let normal_of = |v: usize| self.vertex_normal.get(v).copied().map_or(V3::zeros(), v3);
            let sum = normal_of(va) + normal_of(vb);
            let prev = v3(self.member_normal[m]);
            // m = n x chord: a bulge toward the normal gives a positive in-plane angle.
            let mut axis = sum.cross(&chord);
            let smooth = !(axis.norm() < 1e-9 * chord.norm().max(1e-12) || sum.norm() < 1e-9);
            if !smooth {
                axis = self.fitted_member_normal(frame, chord, prev);
            }
            let len = axis.norm();
            let normal_ok = len > 0.0 && len.is_finite();
            if normal_ok {
                self.member_normal[m] = arr(axis / len);
            }
            let mn = v3(self.member_normal[m]);
            let clen = chord.norm();
            let t = chord / clen;
            let lateral = t.cross(&mn);
            let lateral_ok = lateral.iter().all(|c| c.is_finite());
            if lateral_ok {
                self.member_lateral[m] = arr(lateral);
            }
            if !(with_jac && smooth && normal_ok && lateral_ok) {
                // Where a frame is not the smooth formula (a fallback or a kept value), its
                // derivative is left out: the rows see it as frozen there.
                continue;
            }
            let links = self.links.as_ref().expect("linked");
            let base = links.deps_offset[m];
            let pm = projector(mn) / len;
            // d axis = -[chord]x d(n_a + n_b) + [n_a + n_b]x d chord.
            let through_normals = pm * -skew(chord);
            let mut slots = links.star_slot[links.star_slot_offset[m]..].iter();
            // A member whose two ends are one vertex (the coarse pass's line through a vertex)
            // has the sum 2 n_v: its star is walked once, twice over.
            let (ends_at, twice) = if va == vb {
                (&[va][..], 2.0)
            } else {
                (&[va, vb][..], 1.0)
            };
            let through_normals = through_normals * twice;
            for &v in ends_at {
                if v >= nv {
                    continue;
                }
                let star = links.star_offset[v]..links.star_offset[v + 1];
                for s in star {
                    let Some(&slot) = slots.next() else { break };
                    if fj.vertex_ok[v] {
                        fj.normal[base + slot] += through_normals * fj.vertex[s];
                    }
                }
            }
            let through_chord = pm * skew(sum);
            let [s_first, s_last] = links.ends[m];
            fj.normal[base + s_first] -= through_chord;
            fj.normal[base + s_last] += through_chord;
            // l = t x m: d l = -[m]x d t + [t]x d m, with d t = (I - t t^T) / |chord| d chord.
            let dt = -skew(mn) * projector(t) / clen;
            let tx = skew(t);
            for k in base..links.deps_offset[m + 1] {
                fj.lateral[k] = tx * fj.normal[k];
            }
            fj.lateral[base + s_first] -= dt;
            fj.lateral[base + s_last] += dt;
        }
        self.frame_jacobian = fj;
    }

    /// Adds the frame's part of a bend row's gradient. The bend goal's rows (`row` its
    /// in-plane row, `row + 1` its lateral one, `lateral` which one this is) depend on the
    /// frame through `n . cross` and `l . cross` (`n` the member's normal, `l` its lateral
    /// axis): with `scale` the row's derivatives with respect to those two products, its
    /// derivative through the frame is
    /// `scale[0] (d n / d x_q)^T cross + scale[1] (d l / d x_q)^T cross` for each frame
    /// particle q.
    pub(crate) fn add_frame_gradient(
        &mut self,
        row: usize,
        lateral: bool,
        member: usize,
        scale: [f64; 2],
        cross: V3,
    ) {
        let Some(links) = self.links.as_ref() else {
            return;
        };
        // Both rows list the same particles: the slots are the in-plane row's.
        let slot = links.row_slot.get(row).copied().unwrap_or(usize::MAX);
        if slot == usize::MAX || self.frame_jacobian.normal.len() != links.deps.len() {
            return;
        }
        let o = self.row_offset[row + usize::from(lateral)];
        let range = links.deps_offset[member]..links.deps_offset[member + 1];
        for (i, k) in range.enumerate() {
            let mut g = V3::zeros();
            if scale[0] != 0.0 {
                g += self.frame_jacobian.normal[k].transpose() * cross * scale[0];
            }
            if scale[1] != 0.0 {
                g += self.frame_jacobian.lateral[k].transpose() * cross * scale[1];
            }
            let pos = links.slots[slot + i];
            let e = &mut self.jac[o + pos];
            e[0] += g.x;
            e[1] += g.y;
            e[2] += g.z;
        }
    }

    /// Bending-plane normal of a member without vertex normals: the normal of the
    /// least-squares plane through its points that is perpendicular to the chord, oriented like
    /// the previous one; for a straight member, the previous normal made perpendicular to the
    /// chord, or any perpendicular.
    fn fitted_member_normal(&self, frame: &MemberFrame, chord: V3, prev: V3) -> V3 {
        let t = chord.normalize();
        if !t.iter().all(|c| c.is_finite()) {
            return prev;
        }
        let first = v3(self.x[frame.particles[0]]);
        // Largest offset from the chord line gives the bending direction y; m = y x t.
        let mut best = V3::zeros();
        for &p in &frame.particles {
            let d = v3(self.x[p]) - first;
            let off = d - t * d.dot(&t);
            if off.norm() > best.norm() {
                best = off;
            }
        }
        let mut axis = if best.norm() > 1e-9 * chord.norm() {
            best.cross(&t)
        } else {
            let p = prev - t * prev.dot(&t);
            if p.norm() > 1e-6 {
                p
            } else {
                let helper = if t.x.abs() < 0.9 { V3::x() } else { V3::y() };
                t.cross(&helper)
            }
        };
        if axis.dot(&prev) < 0.0 {
            axis = -axis;
        }
        axis
    }
}
