//! What T-Modules cannot build in a scene's mesh: interior vertices that do not join four
//! modules, vertices that coincide without being joined, parts of the mesh that no anchor
//! holds, no anchor at all, and faces that cross themselves in their own plane.
//!
//! None of these is an error: the model reconstructs any quad mesh, and a scene made of such a
//! mesh stays usable (for a study, or with the problem fixed later). They are what a person
//! designing a mesh in a modelling tool gets wrong without seeing it (a fifth edge at a pole,
//! two patches meeting by position only, a face whose corners were listed across the loop), so
//! `meshtwin generate` warns of them, each naming the vertices, parts or faces at fault, in a
//! bounded number of lines however many there are. [`mesh_problems`] is linear in the mesh.

use std::collections::HashMap;

use nalgebra::{Matrix3, Vector2, Vector3};

use crate::scene::Scene;

/// Vertices closer than this coincide, metres (a millimetre): two corners a modelling tool
/// shows as one, which the mesh does not join.
pub const COINCIDENT_DISTANCE: f64 = 1e-3;

/// How many instances a warning names before it says how many more there are.
const NAMED: usize = 5;

/// One connected part of a mesh: vertices joined by modules or faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Part {
    /// Its lowest vertex index, naming it.
    pub first: usize,
    /// How many vertices it has.
    pub vertices: usize,
    /// How many of them are anchors.
    pub anchors: usize,
}

/// What [`mesh_problems`] found; empty when T-Modules can build the mesh as far as these
/// checks see.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MeshProblems {
    /// Interior vertices (every side around them shared by two faces) that do not join four
    /// modules: `(vertex, modules)`, by vertex.
    pub irregular_vertices: Vec<(usize, usize)>,
    /// Vertex pairs `(a, b, distance)` closer than [`COINCIDENT_DISTANCE`], `a < b`, metres.
    pub coincident_vertices: Vec<(usize, usize, f64)>,
    /// Whether the search stopped listing coincident pairs early, at
    /// [`crate::overlap::MAX_CLOSE_PAIRS`] or at its budget of measured distances (there may
    /// be more).
    pub coincident_vertices_capped: bool,
    /// The mesh's connected parts, by their first vertex (one for a joined mesh).
    pub parts: Vec<Part>,
    /// Whether the scene has no anchor at all.
    pub no_anchors: bool,
    /// Faces two of whose opposite sides cross in the face's own plane (a "bowtie": corners
    /// listed across the loop instead of around it).
    pub self_crossing_faces: Vec<usize>,
}

impl MeshProblems {
    /// Whether nothing was found.
    pub fn is_empty(&self) -> bool {
        self.irregular_vertices.is_empty()
            && self.coincident_vertices.is_empty()
            && self.parts.iter().all(|p| p.anchors > 0)
            && !self.no_anchors
            && self.self_crossing_faces.is_empty()
    }

    /// The parts that hold no anchor (all of them when the scene has none).
    pub fn unanchored_parts(&self) -> impl Iterator<Item = &Part> {
        self.parts.iter().filter(|p| p.anchors == 0)
    }

    /// One sentence per kind found, naming the first few instances and counting the rest.
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !self.irregular_vertices.is_empty() {
            let n = self.irregular_vertices.len();
            let mut valences: Vec<usize> = self.irregular_vertices.iter().map(|v| v.1).collect();
            valences.sort_unstable();
            valences.dedup();
            let valences = valences
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(", ");
            out.push(format!(
                "{n} interior {} of valence {valences}, not 4 ({}): a T-Module vertex joins four modules",
                if n == 1 { "vertex is" } else { "vertices are" },
                named(&self.irregular_vertices, |&(v, k)| format!(
                    "vertex {v}: {k} modules"
                ))
            ));
        }
        if !self.coincident_vertices.is_empty() {
            let n = self.coincident_vertices.len();
            out.push(format!(
                "{}{n} vertex {} closer than {} mm without being one vertex ({}): the mesh is not joined there; weld them in the modelling tool",
                if self.coincident_vertices_capped { "at least " } else { "" },
                if n == 1 { "pair is" } else { "pairs are" },
                COINCIDENT_DISTANCE * 1e3,
                named(&self.coincident_vertices, |&(a, b, d)| format!(
                    "vertices {a} and {b}: {:.3} mm",
                    d * 1e3
                ))
            ));
        }
        if self.no_anchors {
            out.push(
                "the scene has no anchors: nothing holds the mesh in place, so its position and turn are set by no reading"
                    .to_string(),
            );
        } else {
            let free: Vec<Part> = self.unanchored_parts().copied().collect();
            if !free.is_empty() {
                out.push(format!(
                    "the mesh falls into {} parts that no module joins, and {} of them {} no anchor, so nothing holds {} in place ({})",
                    self.parts.len(),
                    free.len(),
                    if free.len() == 1 { "holds" } else { "hold" },
                    if free.len() == 1 { "it" } else { "them" },
                    named(&free, |p| format!(
                        "the part of vertex {}: {} vertices",
                        p.first, p.vertices
                    ))
                ));
            }
        }
        if !self.self_crossing_faces.is_empty() {
            let n = self.self_crossing_faces.len();
            out.push(format!(
                "{n} {} in {} own plane ({}): two opposite sides cross, so their modules would pass through each other; list the corners around the face's loop",
                if n == 1 { "face crosses itself" } else { "faces cross themselves" },
                if n == 1 { "its" } else { "their" },
                named(&self.self_crossing_faces, |f| format!("face {f}"))
            ));
        }
        out
    }
}

/// The first [`NAMED`] of `items` as `name` gives them, and how many more there are.
fn named<T>(items: &[T], name: impl Fn(&T) -> String) -> String {
    let mut s = items
        .iter()
        .take(NAMED)
        .map(name)
        .collect::<Vec<_>>()
        .join(", ");
    if items.len() > NAMED {
        s += &format!(", and {} more", items.len() - NAMED);
    }
    s
}

/// What T-Modules cannot build in `scene`'s mesh, at its start geometry (see the module's
/// documentation). Linear in the vertices, modules and faces (coincident vertices by a uniform
/// grid of cells [`COINCIDENT_DISTANCE`] wide). An error only for a scene changed into one
/// [`Scene::validate`] refuses.
pub fn mesh_problems(scene: &Scene) -> crate::Result<MeshProblems> {
    scene.validate()?;
    let t = scene.topology();
    let n = scene.vertices.len();
    // A vertex is on the boundary when a side at it borders one face only, or is a frame
    // side (not a module), or when no face is at it.
    let mut boundary = vec![false; n];
    for edge in t.edges() {
        if edge.faces.iter().any(Option::is_none) {
            edge.vertices.iter().for_each(|&v| boundary[v] = true);
        }
    }
    for (f, q) in t.faces().iter().enumerate() {
        for (k, side) in t.face_edges(f).iter().enumerate() {
            if side.is_none() {
                boundary[q[k]] = true;
                boundary[q[(k + 1) % 4]] = true;
            }
        }
    }
    let irregular_vertices = (0..n)
        .filter(|&v| !boundary[v] && !t.vertex_faces(v).is_empty())
        .map(|v| (v, t.vertex_edges(v).len()))
        .filter(|&(_, k)| k != 4)
        .collect();
    let (coincident_vertices, coincident_vertices_capped) =
        crate::overlap::close_pairs(&scene.vertices, COINCIDENT_DISTANCE);
    Ok(MeshProblems {
        irregular_vertices,
        coincident_vertices,
        coincident_vertices_capped,
        parts: parts(scene),
        no_anchors: scene.anchors.is_empty(),
        self_crossing_faces: (0..t.faces().len())
            .filter(|&f| crosses_itself(t.faces()[f].map(|v| scene.vertices[v])))
            .collect(),
    })
}

/// The connected parts of `scene`'s mesh (vertices joined by a module or a face), by their
/// first vertex, each with its size and anchors.
fn parts(scene: &Scene) -> Vec<Part> {
    let t = scene.topology();
    let mut parent: Vec<usize> = (0..scene.vertices.len()).collect();
    fn root(parent: &mut [usize], mut v: usize) -> usize {
        while parent[v] != v {
            parent[v] = parent[parent[v]];
            v = parent[v];
        }
        v
    }
    let mut join = |a: usize, b: usize| {
        let (ra, rb) = (root(&mut parent, a), root(&mut parent, b));
        if ra != rb {
            parent[ra.max(rb)] = ra.min(rb);
        }
    };
    t.edges()
        .iter()
        .for_each(|e| join(e.vertices[0], e.vertices[1]));
    for q in t.faces() {
        (1..4).for_each(|k| join(q[0], q[k]));
    }
    let mut by_root: HashMap<usize, Part> = HashMap::new();
    for v in 0..scene.vertices.len() {
        let r = root(&mut parent, v);
        let part = by_root.entry(r).or_insert(Part {
            first: v,
            vertices: 0,
            anchors: 0,
        });
        part.vertices += 1;
        part.anchors += usize::from(scene.is_anchor(v));
    }
    let mut parts: Vec<Part> = by_root.into_values().collect();
    parts.sort_by_key(|p| p.first);
    parts
}

/// Whether the quad with corners `p` crosses itself in its own plane (the least-squares plane
/// of its corners): whether side 0-1 crosses side 2-3, or side 1-2 crosses side 3-0. A quad
/// whose corners lie on a line, or any non-finite one, is not judged.
fn crosses_itself(p: [[f64; 3]; 4]) -> bool {
    let p = p.map(|c| Vector3::new(c[0], c[1], c[2]));
    if p.iter().any(|c| !c.iter().all(|x| x.is_finite())) {
        return false;
    }
    let centre = (p[0] + p[1] + p[2] + p[3]) / 4.0;
    let mut cov = Matrix3::zeros();
    for c in &p {
        let d = c - centre;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let mut order = [0, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    // The plane is spanned by the two largest axes; a line (second axis ~ 0) is not judged.
    let scale = eig.eigenvalues[order[0]];
    if !(scale.is_finite() && scale > 0.0) || eig.eigenvalues[order[1]] <= 1e-12 * scale {
        return false;
    }
    let (u, v) = (
        eig.eigenvectors.column(order[0]).into_owned(),
        eig.eigenvectors.column(order[1]).into_owned(),
    );
    let q = p.map(|c| Vector2::new((c - centre).dot(&u), (c - centre).dot(&v)));
    segments_cross(q[0], q[1], q[2], q[3]) || segments_cross(q[1], q[2], q[3], q[0])
}

/// Whether segments `a b` and `c d` of the plane cross: each one's ends strictly on both sides
/// of the other's line (touching at an end, or lying along each other, is not crossing).
fn segments_cross(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, d: Vector2<f64>) -> bool {
    let side = |p: Vector2<f64>, q: Vector2<f64>, r: Vector2<f64>| {
        let (u, w) = (q - p, r - p);
        u.x * w.y - u.y * w.x
    };
    let (d1, d2) = (side(a, b, c), side(a, b, d));
    let (d3, d4) = (side(c, d, a), side(c, d, b));
    d1 * d2 < 0.0 && d3 * d4 < 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generate::{Grid, Sides, cylinder, obj_scene, wall};
    use crate::{ModuleParams, Sensors};

    fn obj(text: &str, anchors: Vec<usize>) -> Scene {
        obj_scene(
            text.as_bytes(),
            1.0,
            anchors,
            Sensors::Outer,
            ModuleParams::default(),
        )
        .unwrap()
    }

    /// A `rows` x `cols` vertex grid 0.3 apart as OBJ text, faces counter-clockwise.
    fn grid_obj(rows: usize, cols: usize) -> String {
        let mut s = String::new();
        for i in 0..rows {
            for j in 0..cols {
                s += &format!("v {} {} 0\n", 0.3 * j as f64, 0.3 * i as f64);
            }
        }
        for i in 0..rows - 1 {
            for j in 0..cols - 1 {
                let v = |i: usize, j: usize| i * cols + j + 1;
                s += &format!(
                    "f {} {} {} {}\n",
                    v(i, j),
                    v(i, j + 1),
                    v(i + 1, j + 1),
                    v(i + 1, j)
                );
            }
        }
        s
    }

    #[test]
    fn generated_nets_have_nothing_to_warn_of_but_missing_anchors() {
        for s in [
            wall(),
            cylinder(4, 12, 0.6, 0.3).unwrap(),
            Grid::new(5, 6, 0.3, Sides::ALL).build().unwrap(),
            obj(&grid_obj(4, 4), vec![0, 1, 2, 3]),
        ] {
            let p = mesh_problems(&s).unwrap();
            assert!(p.is_empty(), "{p:?}");
            assert!(p.warnings().is_empty());
            assert_eq!(p.parts.len(), 1);
        }
        // A grid framed on no side: only that.
        let p = mesh_problems(&Grid::new(3, 3, 0.3, Sides::default()).build().unwrap()).unwrap();
        assert!(p.no_anchors, "{p:?}");
        let w = p.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(w[0].starts_with("the scene has no anchors"), "{w:?}");
    }

    /// The tester's pole: five quads around one interior vertex.
    #[test]
    fn an_interior_vertex_of_valence_five_is_named() {
        let mut text = "v 0 0 0\n".to_string();
        for k in 0..10 {
            let a = std::f64::consts::TAU * k as f64 / 10.0;
            let r = if k % 2 == 0 { 0.3 } else { 0.4 };
            text += &format!("v {} {} 0\n", r * a.cos(), r * a.sin());
        }
        for k in 0..5 {
            let c = |i: usize| 2 + (2 * k + i) % 10;
            text += &format!("f 1 {} {} {}\n", c(0), c(1), c(2));
        }
        let p = mesh_problems(&obj(&text, vec![1, 2, 3])).unwrap();
        assert_eq!(p.irregular_vertices, vec![(0, 5)], "{p:?}");
        let w = p.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert_eq!(
            w[0],
            "1 interior vertex is of valence 5, not 4 (vertex 0: 5 modules): a T-Module vertex joins four modules"
        );
    }

    #[test]
    fn a_closed_cube_has_eight_interior_vertices_of_valence_three_named_five() {
        let text = "v 0 0 0\nv 0.3 0 0\nv 0.3 0.3 0\nv 0 0.3 0\nv 0 0 0.3\nv 0.3 0 0.3\nv 0.3 0.3 0.3\nv 0 0.3 0.3\n\
                    f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";
        let p = mesh_problems(&obj(text, vec![0, 1])).unwrap();
        assert_eq!(
            p.irregular_vertices,
            (0..8).map(|v| (v, 3)).collect::<Vec<_>>()
        );
        let w = p.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with("8 interior vertices are of valence 3, not 4 (vertex 0: 3 modules, vertex 1: 3 modules, vertex 2: 3 modules, vertex 3: 3 modules, vertex 4: 3 modules, and 3 more)"),
            "{w:?}"
        );
    }

    /// The tester's two quads sharing an edge by coordinates only: two parts, the second
    /// holding no anchor, and two coincident pairs.
    #[test]
    fn quads_joined_by_position_only_are_two_parts_and_coincident_pairs() {
        let text = "v 0 0 0\nv 0.3 0 0\nv 0.3 0.3 0\nv 0 0.3 0\n\
                    v 0.3 0 0\nv 0.6 0 0\nv 0.6 0.3 0\nv 0.3 0.3 0.0002\n\
                    f 1 2 3 4\nf 5 6 7 8\n";
        let p = mesh_problems(&obj(text, vec![0, 3])).unwrap();
        assert_eq!(p.coincident_vertices.len(), 2, "{p:?}");
        assert_eq!(
            (p.coincident_vertices[0].0, p.coincident_vertices[0].1),
            (1, 4)
        );
        assert_eq!(
            (p.coincident_vertices[1].0, p.coincident_vertices[1].1),
            (2, 7)
        );
        assert_eq!(
            p.parts,
            vec![
                Part {
                    first: 0,
                    vertices: 4,
                    anchors: 2
                },
                Part {
                    first: 4,
                    vertices: 4,
                    anchors: 0
                }
            ]
        );
        let w = p.warnings();
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w[0].starts_with("2 vertex pairs are closer than 1 mm without being one vertex (vertices 1 and 4: 0.000 mm, vertices 2 and 7: 0.200 mm)"),
            "{w:?}"
        );
        assert_eq!(
            w[1],
            "the mesh falls into 2 parts that no module joins, and 1 of them holds no anchor, so nothing holds it in place (the part of vertex 4: 4 vertices)"
        );
        // Anchored in both parts: only the coincident pairs remain.
        let p = mesh_problems(&obj(text, vec![0, 5])).unwrap();
        assert_eq!(p.warnings().len(), 1, "{p:?}");
    }

    /// The tester's bowtie (`f 1 2 3 4` over (0, 0), (0.3, 0), (0, 0.3), (0.3, 0.3)), flat and
    /// lifted out of its plane at one corner; a dart (concave, not crossing) is not one.
    #[test]
    fn a_face_crossing_itself_in_its_plane_is_named() {
        let bowtie = "v 0 0 0\nv 0.3 0 0\nv 0 0.3 0\nv 0.3 0.3 0\nf 1 2 3 4\n";
        let p = mesh_problems(&obj(bowtie, vec![0, 1])).unwrap();
        assert_eq!(p.self_crossing_faces, vec![0], "{p:?}");
        let w = p.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with(
                "1 face crosses itself in its own plane (face 0): two opposite sides cross"
            ),
            "{w:?}"
        );
        let lifted = "v 0 0 0\nv 0.3 0 0\nv 0 0.3 0.05\nv 0.3 0.3 0\nf 1 2 3 4\n";
        assert_eq!(
            mesh_problems(&obj(lifted, vec![0, 1]))
                .unwrap()
                .self_crossing_faces,
            vec![0]
        );
        let dart = "v 0 0 0\nv 0.4 0 0\nv 0.1 0.1 0\nv 0 0.4 0\nf 1 2 3 4\n";
        assert!(mesh_problems(&obj(dart, vec![0, 1])).unwrap().is_empty());
        // Many faces: the warning names five and counts the rest.
        let mut many = String::new();
        for k in 0..7 {
            let x = 1.0 * k as f64;
            many += &format!(
                "v {x} 0 0\nv {} 0 0\nv {x} 0.3 0\nv {} 0.3 0\n",
                x + 0.3,
                x + 0.3
            );
            let b = 4 * k + 1;
            many += &format!("f {} {} {} {}\n", b, b + 1, b + 2, b + 3);
        }
        let anchors = (0..7).map(|k| 4 * k).collect();
        let w = mesh_problems(&obj(&many, anchors)).unwrap().warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].starts_with(
                "7 faces cross themselves in their own plane (face 0, face 1, face 2, face 3, face 4, and 2 more)"
            ),
            "{w:?}"
        );
    }

    #[test]
    fn segments_cross_only_through_each_other() {
        let p = Vector2::new;
        assert!(segments_cross(p(0., 0.), p(1., 1.), p(0., 1.), p(1., 0.)));
        assert!(!segments_cross(p(0., 0.), p(1., 0.), p(0., 1.), p(1., 1.)));
        // Touching at an end, or along each other.
        assert!(!segments_cross(p(0., 0.), p(1., 0.), p(1., 0.), p(1., 1.)));
        assert!(!segments_cross(p(0., 0.), p(2., 0.), p(1., 0.), p(3., 0.)));
        // The lines cross, the segments not.
        assert!(!segments_cross(p(0., 0.), p(1., 1.), p(3., 0.), p(2., 1.)));
    }
}
