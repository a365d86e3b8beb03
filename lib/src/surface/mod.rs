//! The final form of a reconstructed mesh (the paper's post-processing): natural cubic
//! splines through the member polylines, a Coons patch on every quad face, the patches joined
//! into one surface, its tessellation, and the exact B-spline forms for CAD.
//!
//! Everything here takes plain data ([`Net`]) so that it does not depend on how a scene is
//! stored; [`SceneNet`] makes that data from a scene and a geometry, frame sides included.

mod bspline;
mod coons;
mod grid;
mod scene_net;
mod spline;
mod tessellate;
pub(crate) mod vec3;

use std::collections::HashMap;

pub use bspline::{BSplineCurve, BSplineSurface, merge_knots};
pub use coons::CoonsPatch;
pub use grid::{Grid, GridCell, NET_BUDGET, NetSize, NetSurface};
pub use scene_net::SceneNet;
pub use spline::{DUPLICATE_POINT_TOLERANCE, NaturalSpline};
pub use tessellate::TriMesh;

use crate::error::{Error, Result};
use vec3::dist;

/// How far (in metres) two member curves meeting at a face corner may end apart. Members
/// start and end at vertex centres, so in a solved geometry they meet exactly.
pub const CORNER_TOLERANCE: f64 = 1e-6;

/// The plain data a surface is built from.
#[derive(Clone, Copy, Debug)]
pub struct Net<'a> {
    /// Edge i joins vertices `edges[i][0]` and `edges[i][1]`.
    pub edges: &'a [[usize; 2]],
    /// Quad faces as vertex loops, counter-clockwise seen from the outer side.
    pub faces: &'a [[usize; 4]],
    /// `members[i]` is edge i's polyline from its first vertex to its second, in metres.
    pub members: &'a [Vec<[f64; 3]>],
}

/// One side of a face: the edge that bounds it and whether the edge runs against the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Side {
    /// Index of the edge (and member).
    pub edge: usize,
    /// True when the edge runs from the side's second loop vertex to its first.
    pub reversed: bool,
}

/// The joined surface: one spline per member, one Coons patch per face. Patches that share an
/// edge use the same member spline, so they meet along it (C0).
#[derive(Clone, Debug)]
pub struct Surface {
    /// One natural cubic spline per member, in edge order, from the edge's first vertex.
    pub curves: Vec<NaturalSpline>,
    /// One Coons patch per face, in face order.
    pub patches: Vec<CoonsPatch>,
    /// The vertex loop of each face.
    pub faces: Vec<[usize; 4]>,
    /// For each face, its sides `(v0,v1), (v1,v2), (v2,v3), (v3,v0)`.
    pub sides: Vec<[Side; 4]>,
}

/// The largest gap found along shared edges, and how many were checked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeamGap {
    /// Number of (edge, face pair) seams compared.
    pub seams: usize,
    /// Largest distance between the two patches' boundary points, in metres.
    pub max_gap: f64,
}

impl Surface {
    /// Fits the member splines and builds a Coons patch on every face.
    ///
    /// Errors name the member or face at fault: a member with fewer than two distinct points,
    /// a face side with no edge, a face whose corner curves end more than
    /// [`CORNER_TOLERANCE`] apart, or an index out of range.
    pub fn build(net: &Net) -> Result<Surface> {
        if net.edges.len() != net.members.len() {
            return Err(Error::invalid(
                "surface net",
                format!(
                    "{} edges but {} member polylines: one member per edge is needed",
                    net.edges.len(),
                    net.members.len()
                ),
            ));
        }
        let curves = net
            .members
            .iter()
            .enumerate()
            .map(|(i, m)| NaturalSpline::fit(m, &format!("member {i}")))
            .collect::<Result<Vec<_>>>()?;
        let mut by_pair: HashMap<(usize, usize), usize> = HashMap::new();
        for (i, &[a, b]) in net.edges.iter().enumerate() {
            by_pair.entry((a.min(b), a.max(b))).or_insert(i);
        }
        let mut patches = Vec::with_capacity(net.faces.len());
        let mut sides = Vec::with_capacity(net.faces.len());
        for (f, face) in net.faces.iter().enumerate() {
            let mut face_sides = [Side {
                edge: 0,
                reversed: false,
            }; 4];
            for s in 0..4 {
                let (a, b) = (face[s], face[(s + 1) % 4]);
                if a == b {
                    return Err(Error::invalid(
                        format!("face {f}"),
                        format!("side {s} joins vertex {a} to itself"),
                    ));
                }
                let Some(&edge) = by_pair.get(&(a.min(b), a.max(b))) else {
                    return Err(Error::invalid(
                        format!("face {f}"),
                        format!("no edge joins vertices {a} and {b} (side {s})"),
                    ));
                };
                face_sides[s] = Side {
                    edge,
                    reversed: net.edges[edge][0] != a,
                };
            }
            let oriented = |s: usize| {
                let c = &curves[face_sides[s].edge];
                if face_sides[s].reversed {
                    c.reversed()
                } else {
                    c.clone()
                }
            };
            let patch = CoonsPatch {
                bottom: oriented(0),
                right: oriented(1),
                top: oriented(2).reversed(),
                left: oriented(3).reversed(),
            };
            check_corners(&patch, f, face, &face_sides)?;
            patches.push(patch);
            sides.push(face_sides);
        }
        Ok(Surface {
            curves,
            patches,
            faces: net.faces.to_vec(),
            sides,
        })
    }

    /// Compares, for every edge shared by two faces, the two patches' boundary points at
    /// `samples` parameters along the edge (C0 check of the join).
    pub fn seam_gap(&self, samples: usize) -> SeamGap {
        let samples = samples.max(2);
        let mut users: HashMap<usize, Vec<(usize, usize)>> = HashMap::new();
        for (f, sides) in self.sides.iter().enumerate() {
            for (s, side) in sides.iter().enumerate() {
                users.entry(side.edge).or_default().push((f, s));
            }
        }
        let mut gap = SeamGap {
            seams: 0,
            max_gap: 0.0,
        };
        for (edge, faces) in &users {
            for a in 0..faces.len() {
                for b in a + 1..faces.len() {
                    gap.seams += 1;
                    for k in 0..samples {
                        let t = k as f64 / (samples - 1) as f64;
                        let pa = self.point_on_side(faces[a], *edge, t);
                        let pb = self.point_on_side(faces[b], *edge, t);
                        gap.max_gap = gap.max_gap.max(dist(pa, pb));
                    }
                }
            }
        }
        gap
    }

    /// Face `f`'s patch evaluated on its side `s` at edge parameter `t` (measured along the
    /// edge from its first vertex).
    fn point_on_side(&self, (f, s): (usize, usize), edge: usize, t: f64) -> [f64; 3] {
        debug_assert_eq!(self.sides[f][s].edge, edge);
        // Parameter along the side in loop direction.
        let w = if self.sides[f][s].reversed {
            1.0 - t
        } else {
            t
        };
        let p = &self.patches[f];
        match s {
            0 => p.eval(w, 0.0),
            1 => p.eval(1.0, w),
            2 => p.eval(1.0 - w, 1.0),
            _ => p.eval(0.0, 1.0 - w),
        }
    }

    /// The exact B-spline form of every member curve, in edge order.
    pub fn member_bsplines(&self) -> Vec<BSplineCurve> {
        self.curves.iter().map(NaturalSpline::to_bspline).collect()
    }

    /// The exact bicubic B-spline form of every patch, in face order.
    pub fn patch_bsplines(&self) -> Result<Vec<BSplineSurface>> {
        self.patches.iter().map(CoonsPatch::to_bspline).collect()
    }

    /// Triangulates the surface with `density` samples per patch side (corners included,
    /// at least 2), welding the samples shared by neighbouring patches; per-vertex normals
    /// are the patches' unit normals, averaged where patches meet.
    pub fn tessellate(&self, density: usize) -> Result<TriMesh> {
        tessellate::tessellate(self, density)
    }
}

/// Checks that the patch's four curves meet at the corners.
fn check_corners(p: &CoonsPatch, f: usize, face: &[usize; 4], sides: &[Side; 4]) -> Result<()> {
    // (corner index in the loop, the two curve ends that meet there, the sides they belong to)
    let pairs = [
        (0, p.bottom.eval(0.0), p.left.eval(0.0), 0, 3),
        (1, p.bottom.eval(1.0), p.right.eval(0.0), 0, 1),
        (2, p.top.eval(1.0), p.right.eval(1.0), 2, 1),
        (3, p.top.eval(0.0), p.left.eval(1.0), 2, 3),
    ];
    for (c, a, b, sa, sb) in pairs {
        let d = dist(a, b);
        // A NaN distance fails too.
        if d.is_nan() || d > CORNER_TOLERANCE {
            return Err(Error::invalid(
                format!("face {f} corner {c} (vertex {})", face[c]),
                format!(
                    "members {} and {} end {:.3} mm apart there",
                    sides[sa].edge,
                    sides[sb].edge,
                    d * 1e3
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A curved `nx` x `ny` grid net: vertex (i, j) at index j * (nx + 1) + i, horizontal edges
    /// first, then vertical ones; members are sampled from a smooth bump with `points` points.
    pub(crate) struct GridNet {
        pub edges: Vec<[usize; 2]>,
        pub faces: Vec<[usize; 4]>,
        pub members: Vec<Vec<[f64; 3]>>,
    }

    pub(crate) fn height(x: f64, y: f64) -> f64 {
        0.3 * (1.3 * x).sin() * (0.9 * y).cos() + 0.05 * x * y
    }

    pub(crate) fn grid_net(nx: usize, ny: usize, points: usize) -> GridNet {
        let cell = 0.25;
        let id = |i: usize, j: usize| j * (nx + 1) + i;
        let pos = |x: f64, y: f64| [x * cell, y * cell, height(x * cell, y * cell)];
        let mut edges = Vec::new();
        let mut members = Vec::new();
        let polyline = |a: (f64, f64), b: (f64, f64)| -> Vec<[f64; 3]> {
            (0..points)
                .map(|k| {
                    let s = k as f64 / (points - 1) as f64;
                    // A small sideways wobble so that members are not planar sections.
                    let w = 0.02 * (std::f64::consts::PI * s).sin();
                    pos(
                        a.0 + (b.0 - a.0) * s + w * (b.1 - a.1),
                        a.1 + (b.1 - a.1) * s + w * (b.0 - a.0),
                    )
                })
                .collect()
        };
        for j in 0..=ny {
            for i in 0..nx {
                edges.push([id(i, j), id(i + 1, j)]);
                members.push(polyline((i as f64, j as f64), ((i + 1) as f64, j as f64)));
            }
        }
        for i in 0..=nx {
            for j in 0..ny {
                // Every other vertical edge runs downwards, so reversed sides are exercised.
                if (i + j) % 2 == 0 {
                    edges.push([id(i, j), id(i, j + 1)]);
                    members.push(polyline((i as f64, j as f64), (i as f64, (j + 1) as f64)));
                } else {
                    edges.push([id(i, j + 1), id(i, j)]);
                    members.push(polyline((i as f64, (j + 1) as f64), (i as f64, j as f64)));
                }
            }
        }
        let mut faces = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        GridNet {
            edges,
            faces,
            members,
        }
    }

    /// An `n` x `n` test net, curved or flattened (z = 0: every row's members then
    /// have the same chord-length knots).
    pub(crate) fn square_net(n: usize, flat: bool) -> Surface {
        let mut g = grid_net(n, n, 6);
        if flat {
            g.members.iter_mut().flatten().for_each(|p| p[2] = 0.0);
        }
        Surface::build(&g.net()).unwrap()
    }

    impl GridNet {
        pub(crate) fn net(&self) -> Net<'_> {
            Net {
                edges: &self.edges,
                faces: &self.faces,
                members: &self.members,
            }
        }
    }

    #[test]
    fn seams_close_to_rounding() {
        let g = grid_net(3, 2, 7);
        let s = Surface::build(&g.net()).unwrap();
        let gap = s.seam_gap(101);
        // 3 x 2 grid: 2 * 2 interior vertical edges + 3 interior horizontal ones.
        assert_eq!(gap.seams, 7);
        assert!(gap.max_gap < 1e-14, "seam gap {}", gap.max_gap);
    }

    #[test]
    fn patches_follow_the_loop_orientation() {
        let g = grid_net(2, 2, 5);
        let s = Surface::build(&g.net()).unwrap();
        for p in &s.patches {
            // Loops are counter-clockwise seen from +z: normals point up.
            assert!(p.normal(0.5, 0.5)[2] > 0.0);
        }
    }

    #[test]
    fn missing_edge_is_an_error_naming_the_face() {
        let g = grid_net(2, 1, 4);
        let mut faces = g.faces.clone();
        faces[1] = [1, 2, 5, 3];
        let net = Net {
            faces: &faces,
            ..g.net()
        };
        let e = Surface::build(&net).unwrap_err().to_string();
        assert!(
            e.contains("face 1") && e.contains("no edge joins vertices"),
            "{e}"
        );
    }

    #[test]
    fn corner_mismatch_is_an_error_naming_face_and_members() {
        let mut g = grid_net(1, 1, 4);
        g.members[0][0][2] += 0.01;
        let e = Surface::build(&g.net()).unwrap_err().to_string();
        assert!(
            e.contains("face 0 corner 0 (vertex 0)") && e.contains("10.000 mm"),
            "{e}"
        );
    }

    #[test]
    fn member_count_must_match_edges() {
        let g = grid_net(1, 1, 4);
        let net = Net {
            members: &g.members[..3],
            ..g.net()
        };
        assert!(Surface::build(&net).is_err());
    }

    #[test]
    fn patch_bsplines_share_boundaries_across_seams() {
        let g = grid_net(2, 1, 6);
        let s = Surface::build(&g.net()).unwrap();
        let b = s.patch_bsplines().unwrap();
        // Faces 0 and 1 share face 0's right side (u = 1) and face 1's left side (u = 0).
        let mut worst: f64 = 0.0;
        for k in 0..=50 {
            let v = k as f64 / 50.0;
            worst = worst.max(dist(b[0].eval(1.0, v), b[1].eval(0.0, v)));
        }
        assert!(worst < 1e-13, "{worst}");
    }
}
