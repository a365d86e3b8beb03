//! Where a form passes through itself: vertex cylinders closer than their diameter, faces
//! sheared flat (two members of a corner lying along each other) and faces folded back onto
//! their neighbours.
//!
//! The reconstruction model has no contact: members and cylinders pass through each other
//! freely. Where the readings leave a motion free (a net framed along one side can shear about
//! its anchors' axles until it lies folded on its frame), a solve may settle in a form no built
//! mesh can take, with every term satisfied. [`overlaps`] finds such forms from the vertex
//! positions alone, in time linear in the vertex count (a uniform grid of cells one cylinder
//! diameter wide), so that reconstruction can say so instead of returning them as answers.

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
    /// Face corners `(face, vertex, angle)` whose two members make less than
    /// [`MIN_CORNER_ANGLE`], radians.
    pub flat_corners: Vec<(usize, usize, f64)>,
    /// Members `(edge, angle)` across which the two faces' normals turn by more than
    /// [`MAX_FOLD_ANGLE`], radians.
    pub folded_edges: Vec<(usize, f64)>,
}

impl Overlaps {
    /// Whether nothing was found.
    pub fn is_empty(&self) -> bool {
        self.close_vertices.is_empty()
            && self.flat_corners.is_empty()
            && self.folded_edges.is_empty()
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
                "the form passes through itself: {} vertex pair(s) closer than two cylinder radii (vertices {a} and {b}: {:.1} mm apart); no built mesh can take it (the model has no contact, and the readings do not rule it out)",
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
        out
    }
}

type V3 = Vector3<f64>;

fn v3(a: [f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// The angle between two vectors, radians (`None` when either is zero).
fn angle(a: V3, b: V3) -> Option<f64> {
    (a.norm() > 0.0 && b.norm() > 0.0).then(|| a.cross(&b).norm().atan2(a.dot(&b)))
}

/// The self-intersections of the form with vertex centres `vertices` over `topology`, for
/// vertex cylinders of radius `radius` (metres). Non-finite positions are skipped.
pub fn overlaps(topology: &Topology, vertices: &[[f64; 3]], radius: f64) -> Overlaps {
    let mut found = Overlaps::default();
    let reach = 2.0 * radius;
    if reach > 0.0 && reach.is_finite() {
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
                                let d = (v3(vertices[u]) - v3(*p)).norm();
                                if d < reach {
                                    found.close_vertices.push((v, u, d));
                                }
                            }
                        }
                    }
                }
            }
        }
        found.close_vertices.sort_by_key(|&(a, b, _)| (a, b));
    }
    let finite = |q: &[usize]| q.iter().all(|&v| vertices[v].iter().all(|c| c.is_finite()));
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
}
