//! Where a form passes through itself: vertex cylinders closer than their diameter, faces
//! sheared flat (two members of a corner lying along each other), faces folded back onto
//! their neighbours, and faces whose opposite members cross (a twisted, "bowtie" face).
//!
//! The reconstruction model has no contact: members and cylinders pass through each other
//! freely. Where the readings leave a motion free (a net framed along one side can shear about
//! its anchors' axles until it lies folded on its frame), a solve may settle in a form no built
//! mesh can take, with every term satisfied. [`overlaps`] finds such forms from the vertex
//! positions alone, in time linear in the vertex count (a uniform grid of cells one cylinder
//! diameter wide), so that reconstruction can say so instead of returning them as answers.
//! [`overlaps_with_members`] adds what only the members' polylines show: two members of one
//! face that share no vertex coming within a cylinder's diameter of each other, with every
//! vertex far apart (a face twisted through itself), in time linear in the faces.

use std::collections::HashMap;

use nalgebra::Vector3;

use crate::topology::Topology;

/// A corner of a face whose two members make less than this angle: they lie along each other
/// (the guides and bands of two modules would pass through one another), radians (10 deg).
pub const MIN_CORNER_ANGLE: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// Two faces sharing a member whose normals turn by more than this are folded onto each other,
/// radians (120 deg): a single member cannot turn the surface that far.
pub const MAX_FOLD_ANGLE: f64 = 120.0 * std::f64::consts::PI / 180.0;

/// What [`overlaps`] found; empty when the form can be built.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Overlaps {
    /// Vertex pairs `(a, b, distance)` whose centres are closer than two cylinder radii,
    /// metres, `a < b`.
    pub close_vertices: Vec<(usize, usize, f64)>,
    /// Whether the search stopped listing close pairs early, at [`MAX_CLOSE_PAIRS`] or at its
    /// budget of measured distances (there may be more, and a closer one).
    pub close_vertices_capped: bool,
    /// Face corners `(face, vertex, angle)` whose two members make less than
    /// [`MIN_CORNER_ANGLE`], radians.
    pub flat_corners: Vec<(usize, usize, f64)>,
    /// Members `(edge, angle)` across which the two faces' normals turn by more than
    /// [`MAX_FOLD_ANGLE`], radians.
    pub folded_edges: Vec<(usize, f64)>,
    /// Faces whose opposite sides (two members, or a member and a frame side, sharing no
    /// vertex) come closer than two cylinder radii somewhere along their polylines, one entry
    /// per face for its closer pair: found by [`overlaps_with_members`] only.
    pub crossing_members: Vec<CrossingMembers>,
}

/// Two opposite sides of one face that come within a cylinder's diameter of each other.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrossingMembers {
    /// The face.
    pub face: usize,
    /// Its two sides: each a member's edge index, or `None` for a frame side (a rigid straight
    /// side between two anchors, not a module), in the face's loop order.
    pub edges: [Option<usize>; 2],
    /// The two sides' end vertices, `[[a, b], [c, d]]`, in the face's loop order.
    pub vertices: [[usize; 2]; 2],
    /// The least distance between the two sides' polylines, metres.
    pub distance: f64,
}

impl CrossingMembers {
    /// "members 1 and 3" or "member 1 and the frame side 2-3": how a warning names the pair.
    fn sides(&self) -> String {
        let name = |k: usize| match self.edges[k] {
            Some(e) => format!("member {e}"),
            None => format!(
                "the frame side {}-{}",
                self.vertices[k][0], self.vertices[k][1]
            ),
        };
        match self.edges {
            [Some(a), Some(b)] => format!("members {a} and {b}"),
            _ => format!("{} and {}", name(0), name(1)),
        }
    }
}

impl Overlaps {
    /// Whether nothing was found.
    pub fn is_empty(&self) -> bool {
        self.close_vertices.is_empty()
            && self.flat_corners.is_empty()
            && self.folded_edges.is_empty()
            && self.crossing_members.is_empty()
    }

    /// One sentence per kind found, naming the worst instance and the count.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(&(a, b, d)) = self
            .close_vertices
            .iter()
            .min_by(|x, y| x.2.total_cmp(&y.2))
        {
            out.push(format!(
                "the form passes through itself: {}{} vertex pair(s) closer than two cylinder radii (vertices {a} and {b}: {:.1} mm apart); no built mesh can take it (the model has no contact, and the readings do not rule it out)",
                if self.close_vertices_capped { "at least " } else { "" },
                self.close_vertices.len(),
                d * 1e3
            ));
        }
        if let Some(&(f, v, angle)) = self.flat_corners.iter().min_by(|x, y| x.2.total_cmp(&y.2)) {
            out.push(format!(
                "the form is sheared flat: {} face corner(s) whose members lie along each other (face {f} at vertex {v}: {:.1} deg)",
                self.flat_corners.len(),
                angle.to_degrees()
            ));
        }
        if let Some(&(e, angle)) = self.folded_edges.iter().max_by(|x, y| x.1.total_cmp(&y.1)) {
            out.push(format!(
                "the form folds over: {} member(s) across which the surface turns back on itself (edge {e}: {:.0} deg)",
                self.folded_edges.len(),
                angle.to_degrees()
            ));
        }
        if let Some(c) = self
            .crossing_members
            .iter()
            .min_by(|x, y| x.distance.total_cmp(&y.distance))
        {
            out.push(format!(
                "the form passes through itself: {} face(s) whose opposite members come closer than two cylinder radii (face {}, {}: {:.1} mm apart); the face is twisted through itself",
                self.crossing_members.len(),
                c.face,
                c.sides(),
                c.distance * 1e3
            ));
        }
        out
    }
}

pub(crate) type V3 = Vector3<f64>;

pub(crate) fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// The angle between two vectors, radians (`None` when either is zero).
fn angle(a: V3, b: V3) -> Option<f64> {
    (a.norm() > 0.0 && b.norm() > 0.0).then(|| a.cross(&b).norm().atan2(a.dot(&b)))
}

/// Most close vertex pairs listed ([`Overlaps::close_vertices`],
/// [`crate::buildable::MeshProblems::coincident_vertices`]): a form collapsed onto a point has
/// a pair for every two of its vertices, which the search stops listing here so that it stays
/// linear in the vertices in time and memory.
pub const MAX_CLOSE_PAIRS: usize = 10_000;

/// Most distances the close-pair search measures per vertex (beyond a fixed allowance of a
/// million): where the cells cannot separate the vertices (coordinates so large, or a reach
/// so small, that the cell indices saturate), it stops here instead of measuring every pair.
const MEASURED_PER_VERTEX: usize = 64;

/// The vertex pairs `(a, b, distance)`, `a < b`, whose positions are closer than `reach`
/// (none when `reach` is not a positive number), by a uniform grid of cells `reach` wide:
/// linear in the vertices. Non-finite positions are skipped. The search stops at
/// [`MAX_CLOSE_PAIRS`] pairs, or once it has measured [`MEASURED_PER_VERTEX`] distances a
/// vertex (and a million more); the flag says whether it did (there may be more).
pub(crate) fn close_pairs(vertices: &[[f64; 3]], reach: f64) -> (Vec<(usize, usize, f64)>, bool) {
    let mut pairs = Vec::new();
    if !(reach > 0.0 && reach.is_finite()) {
        return (pairs, false);
    }
    let budget = vertices.len().saturating_mul(MEASURED_PER_VERTEX) + 1_000_000;
    let mut measured = 0usize;
    // Cells are a filter only (every pair found is measured), so coordinates far beyond
    // any room (or a radius far below any module) may share the saturated end cells.
    let cell = |p: [f64; 3]| p.map(|c| ((c / reach).floor() as i64).clamp(-(1 << 52), 1 << 52));
    let mut grid: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (v, p) in vertices.iter().enumerate() {
        if p.iter().all(|c| c.is_finite()) {
            grid.entry(cell(*p)).or_default().push(v);
        }
    }
    for (v, p) in vertices.iter().enumerate() {
        if !p.iter().all(|c| c.is_finite()) {
            continue;
        }
        let c = cell(*p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(list) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                        continue;
                    };
                    for &u in list {
                        if u > v {
                            measured += 1;
                            if measured > budget {
                                pairs.sort_by_key(|&(a, b, _)| (a, b));
                                return (pairs, true);
                            }
                            let d = (v3(vertices[u]) - v3(*p)).norm();
                            if d < reach {
                                if pairs.len() == MAX_CLOSE_PAIRS {
                                    pairs.sort_by_key(|&(a, b, _)| (a, b));
                                    return (pairs, true);
                                }
                                pairs.push((v, u, d));
                            }
                        }
                    }
                }
            }
        }
    }
    pairs.sort_by_key(|&(a, b, _)| (a, b));
    (pairs, false)
}

/// The self-intersections of the form with vertex centres `vertices` over `topology`, for
/// vertex cylinders of radius `radius` (metres). Non-finite positions are skipped, and so
/// are the vertices `vertices` lacks (and the positions it has beyond them).
pub fn overlaps(topology: &Topology, vertices: &[[f64; 3]], radius: f64) -> Overlaps {
    // Positions beyond the topology's vertices are no vertices of the form.
    let vertices = &vertices[..vertices.len().min(topology.vertex_count())];
    let (close_vertices, close_vertices_capped) = close_pairs(vertices, 2.0 * radius);
    let mut found = Overlaps {
        close_vertices,
        close_vertices_capped,
        ..Overlaps::default()
    };
    // A vertex missing from `vertices` (too few positions for the topology) is skipped as a
    // non-finite one is.
    let finite = |q: &[usize]| {
        q.iter().all(|&v| {
            vertices
                .get(v)
                .is_some_and(|p| p.iter().all(|c| c.is_finite()))
        })
    };
    let mut normal = vec![None; topology.faces().len()];
    for (f, q) in topology.faces().iter().enumerate() {
        if !finite(q) {
            continue;
        }
        let p = q.map(|v| v3(vertices[v]));
        for k in 0..4 {
            let (prev, here, next) = (p[(k + 3) % 4], p[k], p[(k + 1) % 4]);
            if let Some(a) = angle(prev - here, next - here)
                && a < MIN_CORNER_ANGLE
            {
                found.flat_corners.push((f, q[k], a));
            }
        }
        let n = (p[2] - p[0]).cross(&(p[3] - p[1]));
        if n.norm() > 0.0 {
            normal[f] = Some(n);
        }
    }
    for (e, edge) in topology.edges().iter().enumerate() {
        if let [Some(f), Some(g)] = edge.faces
            && let (Some(a), Some(b)) = (normal[f], normal[g])
            && let Some(turn) = angle(a, b)
            && turn > MAX_FOLD_ANGLE
        {
            found.folded_edges.push((e, turn));
        }
    }
    found
}

/// [`overlaps`], and the faces whose opposite sides come within two cylinder radii of each
/// other along the members' polylines `members` (`members[e]` is edge `e`'s, from its first
/// vertex to its second, as in a geometry; a frame side is the straight line between its two
/// anchors). Two sides of a quad that share no vertex are a module's length or more apart in
/// any buildable face; where they come that close, the face is twisted through itself (a
/// "bowtie": its members cross), however far apart its vertices are.
///
/// Each face costs a fixed amount (its two pairs of opposite sides, each pair skipped unless
/// their bounding boxes come within reach, then every segment of one against every segment of
/// the other), so the whole check is linear in the faces. A polyline with a non-finite point,
/// fewer than two points, or a member missing from `members`, is skipped.
pub fn overlaps_with_members(
    topology: &Topology,
    vertices: &[[f64; 3]],
    members: &[Vec<[f64; 3]>],
    radius: f64,
) -> Overlaps {
    let mut found = overlaps(topology, vertices, radius);
    let reach = 2.0 * radius;
    if !(reach > 0.0 && reach.is_finite()) {
        return found;
    }
    let finite = |p: &[f64; 3]| p.iter().all(|c| c.is_finite());
    for (f, q) in topology.faces().iter().enumerate() {
        let sides = topology.face_edges(f);
        // Side k runs from corner k to corner k + 1 of the loop.
        let side = |k: usize| -> Option<Vec<V3>> {
            let points: Vec<V3> = match sides[k] {
                Some((e, _)) => members.get(e)?.iter().map(|&p| v3(p)).collect(),
                None => vec![v3(*vertices.get(q[k])?), v3(*vertices.get(q[(k + 1) % 4])?)],
            };
            (points.len() >= 2 && points.iter().all(|p| finite(&[p.x, p.y, p.z]))).then_some(points)
        };
        let mut closest: Option<CrossingMembers> = None;
        for k in 0..2 {
            let (Some(a), Some(b)) = (side(k), side(k + 2)) else {
                continue;
            };
            if let Some(d) = polyline_distance(&a, &b, reach)
                && d < reach
                && closest.is_none_or(|c| d < c.distance)
            {
                closest = Some(CrossingMembers {
                    face: f,
                    edges: [sides[k].map(|s| s.0), sides[k + 2].map(|s| s.0)],
                    vertices: [[q[k], q[k + 1]], [q[k + 2], q[(k + 3) % 4]]],
                    distance: d,
                });
            }
        }
        found.crossing_members.extend(closest);
    }
    found
}

/// The least distance between polylines `a` and `b`, or `None` when their bounding boxes are
/// `reach` or more apart (so no point of one is within `reach` of the other).
fn polyline_distance(a: &[V3], b: &[V3], reach: f64) -> Option<f64> {
    let bounds = |p: &[V3]| {
        p.iter()
            .fold((p[0], p[0]), |(lo, hi), q| (lo.inf(q), hi.sup(q)))
    };
    let ((alo, ahi), (blo, bhi)) = (bounds(a), bounds(b));
    let gap = (alo - bhi).sup(&(blo - ahi)).sup(&V3::zeros());
    if gap.norm() >= reach {
        return None;
    }
    let mut best = f64::INFINITY;
    for s in a.windows(2) {
        for t in b.windows(2) {
            best = best.min(segment_distance(s[0], s[1], t[0], t[1]));
        }
    }
    Some(best)
}

/// The least distance between segments `p0 p1` and `q0 q1` (either may be a point), after
/// Ericson, *Real-Time Collision Detection*, 5.1.9.
pub(crate) fn segment_distance(p0: V3, p1: V3, q0: V3, q1: V3) -> f64 {
    let (d1, d2, r) = (p1 - p0, q1 - q0, p0 - q0);
    let (a, e, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let (s, t) = if a <= f64::EPSILON * f64::EPSILON && e <= f64::EPSILON * f64::EPSILON {
        (0.0, 0.0)
    } else if a <= f64::EPSILON * f64::EPSILON {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else {
        let c = d1.dot(&r);
        if e <= f64::EPSILON * f64::EPSILON {
            ((-c / a).clamp(0.0, 1.0), 0.0)
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let mut s = if denom > 0.0 {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t = (b * s + f) / e;
            if t < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            }
            (s, t)
        }
    };
    ((p0 + d1 * s) - (q0 + d2 * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{Grid, Sides};

    fn grid() -> crate::Scene {
        Grid::new(3, 3, 0.3, Sides::ALL).build().unwrap()
    }

    #[test]
    fn a_built_form_has_no_overlaps() {
        let s = grid();
        assert!(overlaps(s.topology(), &s.vertices, 0.03).is_empty());
        // A bulge, a cylinder: still none.
        let mut bulged = s.vertices.clone();
        bulged[4][2] = 0.15;
        assert!(overlaps(s.topology(), &bulged, 0.03).is_empty());
        let c = crate::generate::cylinder(4, 12, 0.6, 0.3).unwrap();
        assert!(overlaps(c.topology(), &c.vertices, 0.03).is_empty());
    }

    #[test]
    fn extreme_scales_neither_overflow_nor_miss() {
        let s = grid();
        // A radius far below the coordinates: every cell index saturates.
        assert!(overlaps(s.topology(), &s.vertices, 1e-300).is_empty());
        // Coordinates far beyond a room, two vertices within reach of each other.
        let mut v = s.vertices.clone();
        for p in &mut v {
            p[2] = 1e300;
        }
        v[8] = [v[0][0] + 0.01, v[0][1], v[0][2]];
        let o = overlaps(s.topology(), &v, 0.03);
        assert_eq!(o.close_vertices.len(), 1);
        assert_eq!((o.close_vertices[0].0, o.close_vertices[0].1), (0, 8));
    }

    #[test]
    fn a_vertex_on_another_is_found() {
        let s = grid();
        let mut v = s.vertices.clone();
        v[8] = [v[0][0] + 0.01, v[0][1], v[0][2]];
        let o = overlaps(s.topology(), &v, 0.03);
        assert_eq!(o.close_vertices.len(), 1);
        let (a, b, d) = o.close_vertices[0];
        assert_eq!((a, b), (0, 8));
        assert!((d - 0.01).abs() < 1e-12);
        let w = o.warnings();
        assert!(w[0].contains("vertices 0 and 8: 10.0 mm apart"), "{w:?}");
        // Non-finite positions are skipped, not compared.
        v[8] = [f64::NAN; 3];
        assert!(overlaps(s.topology(), &v, 0.03).close_vertices.is_empty());
    }

    #[test]
    fn a_face_sheared_flat_and_a_fold_are_found() {
        let s = grid();
        // Shear the first face flat: its corner at vertex 1 closes to a few degrees.
        let mut v = s.vertices.clone();
        let face = s.topology().faces()[0];
        let (p0, p1) = (v[face[0]], v[face[1]]);
        let back = [p0[0] - p1[0], p0[1] - p1[1], p0[2] - p1[2]];
        let corner = face[2];
        v[corner] = [
            p1[0] + back[0] * 0.99 + 0.01,
            p1[1] + back[1] * 0.99 + 0.02,
            p1[2] + back[2] * 0.99,
        ];
        let o = overlaps(s.topology(), &v, 0.03);
        assert!(
            o.flat_corners
                .iter()
                .any(|&(f, _, a)| f == 0 && a < MIN_CORNER_ANGLE),
            "{o:?}"
        );
        // Fold the last column of a 2 x 3 strip back over the first.
        let strip = Grid::new(2, 3, 0.3, Sides::default()).build().unwrap();
        let mut v = strip.vertices.clone();
        for k in [2, 5] {
            v[k] = [v[k - 1][0] - 0.29, v[k][1], v[k - 1][2] + 0.01];
        }
        let o = overlaps(strip.topology(), &v, 0.03);
        assert!(!o.folded_edges.is_empty(), "{o:?}");
        assert!(o.warnings().iter().any(|w| w.contains("folds over")));
    }

    /// Each member as the straight line between its vertices, split into five segments as a
    /// geometry's six-point polylines are.
    fn chords(t: &Topology, v: &[[f64; 3]]) -> Vec<Vec<[f64; 3]>> {
        t.edges()
            .iter()
            .map(|e| {
                let [a, b] = e.vertices.map(|k| v3(v[k]));
                (0..6)
                    .map(|i| (a + (b - a) * (i as f64 / 5.0)).into())
                    .collect()
            })
            .collect()
    }

    #[test]
    fn a_built_form_has_no_crossing_members() {
        let s = grid();
        let m = chords(s.topology(), &s.vertices);
        assert!(overlaps_with_members(s.topology(), &s.vertices, &m, 0.03).is_empty());
        let c = crate::generate::cylinder(4, 12, 0.6, 0.3).unwrap();
        let m = chords(c.topology(), &c.vertices);
        assert!(overlaps_with_members(c.topology(), &c.vertices, &m, 0.03).is_empty());
        // The wall reconstructed bulging: its bowed members stay a module apart.
        let wall = crate::generate::wall();
        let mut bulged = wall.vertices.clone();
        for p in &mut bulged {
            p[2] = 0.2 * (p[0] * 2.0).sin() * (p[1] * 1.5).sin();
        }
        let m = chords(wall.topology(), &bulged);
        assert!(overlaps_with_members(wall.topology(), &bulged, &m, 0.03).is_empty());
    }

    /// The tester's twisted face: a quad over (0, 0), (0.3, 0), (0, 0.3), (0.3, 0.3), its
    /// vertices all 80 mm or more apart and its corners about 14 deg, whose members 1 and 3
    /// (the diagonals of the square its corners span) cross 0.21 mm apart. The vertex checks
    /// see nothing; the members' polylines do.
    #[test]
    fn a_face_twisted_through_itself_is_found_from_its_members() {
        let scene = crate::generate::obj_scene(
            "v 0 0 0\nv 0.3 0 0\nv 0 0.3 0\nv 0.3 0.3 0\nf 1 2 3 4\n".as_bytes(),
            1.0,
            vec![0, 1],
            crate::Sensors::OuterInner,
            crate::ModuleParams::default(),
        )
        .unwrap();
        let t = scene.topology();
        // Vertices of the reconstructed form; member 3 lifted 0.21 mm where it crosses 1.
        let v = [
            [0.0, 0.0, 0.0],
            [0.3, 0.0, 0.0],
            [-0.01, 0.0794, 0.0],
            [0.31, 0.0794, 0.0],
        ];
        let mut m = chords(t, &v);
        for p in &mut m[3] {
            p[2] = 0.00021;
        }
        let vertex_only = overlaps(t, &v, 0.03);
        assert!(vertex_only.is_empty(), "{vertex_only:?}");
        let o = overlaps_with_members(t, &v, &m, 0.03);
        assert_eq!(o.crossing_members.len(), 1, "{o:?}");
        let c = o.crossing_members[0];
        assert_eq!((c.face, c.edges), (0, [Some(1), Some(3)]));
        assert_eq!(c.vertices, [[1, 2], [3, 0]]);
        assert!((c.distance - 0.00021).abs() < 1e-9, "{c:?}");
        let w = o.warnings();
        assert!(
            w.iter().any(
                |w| w.contains("1 face(s) whose opposite members come closer")
                    && w.contains("face 0, members 1 and 3: 0.2 mm apart")
            ),
            "{w:?}"
        );
        // Members bowed apart by more than a cylinder's diameter where they cross do not.
        for p in &mut m[3][1..5] {
            p[2] = 0.07;
        }
        assert!(overlaps_with_members(t, &v, &m, 0.03).is_empty());
        // A non-finite or missing polyline is skipped, not compared.
        m[3][2] = [f64::NAN; 3];
        assert!(overlaps_with_members(t, &v, &m, 0.03).is_empty());
        assert!(overlaps_with_members(t, &v, &m[..2], 0.03).is_empty());
    }

    #[test]
    fn a_frame_side_crossing_a_member_is_named_as_such() {
        // One face over anchors 0 and 1 whose frame side 0-1 is not a module: the face is
        // twisted so that member 2-3 crosses the frame side.
        let scene = crate::Scene::new(
            vec![
                [0.0, 0.0, 0.0],
                [0.3, 0.0, 0.0],
                [0.0, -0.1, 0.0],
                [0.3, 0.1, 0.0],
            ],
            Some(&[[1, 2], [2, 3], [3, 0]]),
            &[[0, 1, 2, 3]],
            vec![0, 1],
            crate::Sensors::Outer,
            crate::ModuleParams::default(),
        )
        .unwrap();
        let t = scene.topology();
        let m = chords(t, &scene.vertices);
        let o = overlaps_with_members(t, &scene.vertices, &m, 0.03);
        assert_eq!(o.crossing_members.len(), 1, "{o:?}");
        assert!(o.crossing_members[0].distance < 1e-12);
        let w = o.warnings().join("; ");
        assert!(
            w.contains("face 0, the frame side 0-1 and member 1: 0.0 mm apart"),
            "{w}"
        );
    }

    #[test]
    fn segment_distances_are_exact_in_every_configuration() {
        let p = |x: f64, y: f64, z: f64| V3::new(x, y, z);
        // Crossing at a right angle, one above the other.
        let d = segment_distance(
            p(0., 0., 0.),
            p(1., 0., 0.),
            p(0.5, -1., 0.2),
            p(0.5, 1., 0.2),
        );
        assert!((d - 0.2).abs() < 1e-15);
        // Parallel, overlapping.
        let d = segment_distance(
            p(0., 0., 0.),
            p(1., 0., 0.),
            p(0.5, 0.3, 0.),
            p(2., 0.3, 0.),
        );
        assert!((d - 0.3).abs() < 1e-15);
        // Collinear, apart: end to end.
        let d = segment_distance(p(0., 0., 0.), p(1., 0., 0.), p(1.5, 0., 0.), p(2., 0., 0.));
        assert!((d - 0.5).abs() < 1e-15);
        // A point and a segment, and two points.
        let d = segment_distance(
            p(0.5, 0.4, 0.),
            p(0.5, 0.4, 0.),
            p(0., 0., 0.),
            p(1., 0., 0.),
        );
        assert!((d - 0.4).abs() < 1e-15);
        let d = segment_distance(p(0., 0., 0.), p(0., 0., 0.), p(3., 4., 0.), p(3., 4., 0.));
        assert!((d - 5.0).abs() < 1e-15);
        // Skew, closest points at an end of each.
        let d = segment_distance(p(0., 0., 0.), p(1., 0., 0.), p(2., 1., 1.), p(2., 2., 1.));
        assert!((d - (1.0f64 + 1.0 + 1.0).sqrt()).abs() < 1e-15);
    }
}
